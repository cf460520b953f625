"""Benchmark of the soft-priority controller tick (eq. 2.30) on the COMAN upper body.

``primo bench soft`` times one tick of the ch. 3 controller of ``coman_force`` and
``coman_tracking`` (their objectives, priorities and parameters; 11 DOF): ``FixValue`` of a new
state + ``Eval`` of ``torque`` (:func:`primo.analysis.bench.timing.time_controller_ticks`), on
seeded random states near the scenario's initial posture, with the compiled kernel
(:class:`~primo.systems.controllers.soft.fast_objectives.FastObjectives`, the simulations' path)
and with the objective classes (``fast=False``, the AutoDiffXd-capable path). A benchmark, never
a timed assertion in a test; no peer has these objectives (TSID has no soft-priority mixer).
"""

from __future__ import annotations

import numpy as np

from primo import models
from primo.analysis.bench.timing import time_controller_ticks
from primo.diagrams.registry import load_scenario
from primo.diagrams.soft_priority.build import check_scenario, resolved_parameters
from primo.systems.controllers.soft.mixer import SoftPriorityController


def bench_soft_tick(scenario_name: str, *, fast: bool, repeats: int = 2000) -> dict:
    """Median/p99 [µs] of the soft-priority tick of ``scenario_name``'s controller."""
    scenario = load_scenario(scenario_name)
    model = models.load(scenario.model)
    plant = model.plant
    config = scenario.controller
    params = resolved_parameters(scenario, model)
    controller = SoftPriorityController(
        plant, config.objectives, config.priorities, params, fast=fast
    )
    context = controller.CreateDefaultContext()
    q0 = check_scenario(scenario, plant)
    nv = plant.num_velocities()
    controller.get_priorities_input_port().FixValue(context, controller.default_priorities())
    m = len(params.ee_axes)
    for kind in ("position", "velocity", "acceleration"):
        port = f"ee_{kind}_desired"
        if controller.HasInputPort(port):
            controller.GetInputPort(port).FixValue(context, np.zeros(m))
    rng = np.random.default_rng(0)
    states = np.hstack(
        [q0 + rng.normal(scale=0.05, size=(repeats, nv)), rng.normal(scale=0.3, size=(repeats, nv))]
    )
    result = time_controller_ticks(controller, context, states, warmup=min(300, repeats // 4))
    result.update(dof=nv, objectives=len(config.objectives), compiled=controller.uses_fast_kernel())
    return result


def run_bench_soft(repeats: int = 2000) -> dict:
    """The COMAN ticks, compiled and with the objective classes, one line each."""
    results = {}
    for name in ("coman_force", "coman_tracking"):
        for fast in (True, False):
            count = repeats if fast else max(repeats // 10, 20)
            result = bench_soft_tick(name, fast=fast, repeats=count)
            key = f"{name}_{'compiled' if fast else 'classes'}"
            results[key] = result
            print(f"{key}: median {result['median_us']:.1f} µs, p99 {result['p99_us']:.1f} µs")
    return results


if __name__ == "__main__":
    run_bench_soft()
