"""Where the wall time of one step of ``lwr_joint_motion`` goes (``primo bench demo``).

:func:`demo_step_breakdown` simulates nested variants of the demo loop (1 ms discrete plant, the
eq. 2.12 joint PD, the ruckig source, three signal loggers) from the scenario's initial state
and attributes the wall time per simulated step [µs] by difference:

- ``plant``: the discrete plant alone (its own diagram with the SceneGraph, the actuation fixed
  to the gravity compensation of the initial posture; the step of a contact-free LWR costs the
  same whatever the torque, as long as no joint limit is active) — Drake's step and the
  Simulator's per-step work;
- ``controller``: plant + controller with constant references (holding the initial posture)
  minus ``plant``: the controller tick and the framework evaluating it through the plant's
  actuation input;
- ``ruckig``: the ruckig source alone (its own Simulator, the same schedule): its periodic
  discrete update;
- ``changing_references``: the loop without loggers minus plant + controller minus ``ruckig``:
  what references that change every step cost elsewhere (the controller re-reads its three
  reference ports, the framework propagates the source's new state);
- ``loggers``: the full loop (no rerun) minus the loop without loggers (three
  ``LogVectorOutput`` at 1 ms);
- ``total``: the full loop, and ``realtime_factor`` = 1 ms / ``total``.

Besides, ``controller_tick`` is the controller's own tick outside any diagram (FixValue of a
new state + ``torque`` Eval, references fixed), the part of ``controller`` that is the
controller's code. Each variant is simulated ``rounds`` times, interleaved (variant order
reversed every round, so slow periods of a shared machine fall on all), and the medians are
reported.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.analysis.bench.timing import time_controller_ticks
from primo.diagrams.joint_motion.build import MakeJointMotionDiagram
from primo.diagrams.registry import load_scenario

__all__ = ["demo_step_breakdown"]


def _plant_alone(scenario):
    """A diagram of the scenario's discrete plant alone, actuation = gravity compensation at q0."""
    builder = DiagramBuilder()
    sim = models.load(scenario.model, builder=builder, time_step=scenario.time_step)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant = sim.plant
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    q0 = np.asarray(scenario.initial_q, dtype=float) if scenario.initial_q else sim.default_q
    plant.SetPositions(plant_context, q0)
    plant.get_actuation_input_port().FixValue(
        plant_context, -plant.CalcGravityGeneralizedForces(plant_context)
    )
    return simulator


def _ruckig_alone(scenario):
    """The scenario's ruckig source in its own Simulator (the builder's own construction)."""
    built = MakeJointMotionDiagram(scenario, log_signals=False)
    ruckig = built.diagram.GetSubsystemByName("ruckig")
    return Simulator(ruckig)


def _built_simulator(built):
    simulator = Simulator(built.diagram)
    built.set_initial_state(simulator.get_mutable_context())
    return simulator


def _wall_per_step(simulator, duration: float, time_step: float) -> float:
    """Wall time per simulated step [µs] of ``AdvanceTo(duration)`` after ``Initialize``."""
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return (time.perf_counter() - start) / (duration / time_step) * 1e6


def _controller_tick(scenario, repeats: int) -> float:
    built = MakeJointMotionDiagram(scenario, log_signals=False, constant_references=True)
    controller = built.controller
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(0)
    nq = built.plant.num_positions()
    for name in ("position_desired", "velocity_desired", "acceleration_desired"):
        controller.GetInputPort(name).FixValue(context, rng.normal(scale=0.5, size=nq))
    states = rng.normal(scale=0.5, size=(repeats, 2 * nq))
    return time_controller_ticks(controller, context, states, warmup=200)["median_us"]


def demo_step_breakdown(
    scenario_name: str = "lwr_joint_motion",
    *,
    duration: float = 2.0,
    rounds: int = 3,
    tick_repeats: int = 2000,
) -> dict:
    """Wall time per 1 ms step of the demo loop by component [µs] (module docstring).

    Args:
        scenario_name: a joint-motion scenario.
        duration: simulated time of each variant run [s].
        rounds: interleaved runs of every variant (medians reported).
        tick_repeats: ticks of the isolated controller-tick timing.

    Returns:
        ``{"plant_us", "controller_us", "ruckig_us", "changing_references_us", "loggers_us",
        "total_us",
        "controller_tick_us", "realtime_factor", "time_step_s", "duration_s"}``.
    """
    scenario = load_scenario(scenario_name)
    dt = scenario.time_step
    variants = {
        "plant": lambda: _plant_alone(scenario),
        "plant_controller": lambda: _built_simulator(
            MakeJointMotionDiagram(scenario, log_signals=False, constant_references=True)
        ),
        "ruckig": lambda: _ruckig_alone(scenario),
        "no_loggers": lambda: _built_simulator(MakeJointMotionDiagram(scenario, log_signals=False)),
        "full": lambda: _built_simulator(MakeJointMotionDiagram(scenario)),
    }
    names = list(variants)
    walls: dict[str, list[float]] = {name: [] for name in names}
    for round_index in range(rounds):
        for name in names if round_index % 2 == 0 else names[::-1]:
            walls[name].append(_wall_per_step(variants[name](), duration, dt))
    median = {name: float(np.median(values)) for name, values in walls.items()}
    total = median["full"]
    return {
        "plant_us": median["plant"],
        "controller_us": median["plant_controller"] - median["plant"],
        "ruckig_us": median["ruckig"],
        "changing_references_us": median["no_loggers"]
        - median["plant_controller"]
        - median["ruckig"],
        "loggers_us": median["full"] - median["no_loggers"],
        "total_us": total,
        "controller_tick_us": _controller_tick(scenario, tick_repeats),
        "realtime_factor": dt * 1e6 / total,
        "time_step_s": dt,
        "duration_s": duration,
    }
