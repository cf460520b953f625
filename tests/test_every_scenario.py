"""Every registered scenario: it builds, every port is named, a 0.2 s run is finite and repeatable.

One test per entry of the scenario registry (``primo list``), so a new scenario is checked
the moment it is registered:

- every port of every primo system in the diagram has a name of its own: Drake names an
  unnamed port ``u<k>`` / ``y<k>``, which a user cannot tell apart in a diagram or an error
  (Drake's own primitives — Multiplexer, ConstantVectorSource, … — keep their names);
- after 0.2 s of simulation every vector-valued output port of every subsystem evaluates to
  finite numbers (a NaN torque is never produced silently);
- two runs from the same scenario give bit-identical final states and metrics (the batch's
  determinism starts here: no hidden state on the system objects, no unseeded randomness).
"""

import math
import re

import numpy as np
import pytest
from pydrake.systems.framework import Diagram, PortDataType

from primo.diagrams.registry import scenario_names
from primo.diagrams.simulate import SimulateScenarioMetrics

DURATION = 0.2  # [s]
_DEFAULT_PORT_NAME = re.compile(r"^[uy]\d+$")


def _systems(diagram):
    """Every system of a diagram, nested diagrams' systems included (depth first)."""
    for system in diagram.GetSystems():
        yield system
        if isinstance(system, Diagram):
            yield from _systems(system)


def _run(name):
    _, built, _, context, metrics = SimulateScenarioMetrics(name, duration=DURATION)
    return built, context, metrics


def _state(context) -> np.ndarray:
    """The root context's whole numeric state: continuous, then every discrete group."""
    parts = [context.get_continuous_state_vector().CopyToVector()]
    parts += [
        context.get_discrete_state(i).value() for i in range(context.num_discrete_state_groups())
    ]
    return np.concatenate([np.asarray(p, dtype=float).reshape(-1) for p in parts])


def _same(a, b) -> bool:
    """Equal numbers (NaN equal to NaN), lists and dicts elementwise; other values by ==."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_builds_names_its_ports_runs_finite_and_repeats(name):
    """The scenario's diagram at 0.2 s: named ports, finite vector outputs, a repeatable run."""
    built, context, metrics = _run(name)
    unnamed = [
        f"{system.get_name()}.{port.get_name()}"
        for system in _systems(built.diagram)
        if type(system).__module__.startswith("primo.")
        for port in [system.get_input_port(i) for i in range(system.num_input_ports())]
        + [system.get_output_port(i) for i in range(system.num_output_ports())]
        if _DEFAULT_PORT_NAME.match(port.get_name())
    ]
    assert unnamed == []
    not_finite = []
    for system in _systems(built.diagram):
        sub_context = system.GetMyContextFromRoot(context)
        for i in range(system.num_output_ports()):
            port = system.get_output_port(i)
            if port.get_data_type() != PortDataType.kVectorValued:
                continue
            value = np.asarray(port.Eval(sub_context), dtype=float)
            if not np.all(np.isfinite(value)):
                not_finite.append(f"{system.get_name()}.{port.get_name()}")
    assert not_finite == []
    assert context.get_time() == pytest.approx(DURATION)
    state = _state(context)
    _, again_context, again = _run(name)
    timings = ("wall_time", "build_time", "realtime_factor")
    assert _same(
        {k: v for k, v in metrics.items() if k not in timings},
        {k: v for k, v in again.items() if k not in timings},
    )
    assert np.array_equal(state, _state(again_context))
