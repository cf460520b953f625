"""Benchmarks of PIDC on the lwr_hand (D = 34).

The projection kernel (eq. 5.7), the whole controller tick, and the closed-loop real-time
factor of the hand scenarios.

- :func:`bench_pidc_projection`: ``pidc_torque`` alone [µs] (target ≤ 40 µs median).
- :func:`bench_hand_controller_tick`: one ``FixValue`` of a new state + the ``torque``
  evaluation of
  :class:`primo.systems.controllers.pidc.controller.ProjectedInverseDynamicsController` for the
  hand (model terms from the provider it chose, object model, constraint, object PD, eq. 5.7,
  diagnostics) [µs] (targets ≤ 150 µs median, ≤ 400 µs p99).
- :func:`bench_hand_realtime`: simulated time / wall time of a hand scenario (target ≥ 5×).
- :func:`bench_pidc`: all of them plus the ANYmal closed loop
  (:func:`primo.analysis.bench.anymal.bench_anymal_realtime`, target ≥ 3×) and a target summary.

Bounds (this 2-core VM): one SAP plant step costs ≈ 0.45–0.7 ms for the hand (34 DoF, the
plates' 12 feet) and ≈ 0.25–0.5 ms for ANYmal whatever the step size (idle vs slow VM
periods), so at the hand's 5 ms step (controller once per step, 200 Hz) the plant alone bounds
its factor at ≈ 7–11×, at ANYmal's 2.5 ms (400 Hz) at ≈ 5–10×; the rest of the wall time is
the controller tick (with the hand's ObjectStateEstimator) and the diagnostics, once per step.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from primo import models  # noqa: E402
from primo.analysis.bench.anymal import bench_anymal_realtime
from primo.analysis.bench.runner import time_controller_ticks
from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.simulate import SimulateBuilt
from primo.systems.controllers.pidc.contact_set import ContactPoint, ContactSet  # noqa: E402
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.controllers.pidc.pidc_projection import actuated_mask, pidc_torque  # noqa: E402
from primo.systems.dynamics.model_terms import ModelTerms  # noqa: E402


def bench_pidc_projection(repeats: int = 5000, seed: int = 0) -> dict:
    """Median/p90 µs per call of ``pidc_torque`` for the hand, point and full contacts.

    ``rows``: the full-row-rank constraint (ContactKinematics.J_c_rows, fused LAPACK path);
    ``eq_2_36``: the rank-deficient J_c of eq. 2.36 (pivoted-QR path).
    """
    model = models.load("lwr_hand")
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    rng = np.random.default_rng(seed)
    q = model.default_q.copy()
    q[:28] += 0.1 * rng.normal(size=28)
    terms.set_state(np.r_[q, 0.3 * rng.normal(size=34)])
    actuated = actuated_mask(model.plant)
    tau_u, tau_c = rng.normal(size=34), rng.normal(size=34)
    results = {}
    for kind in ("point", "full"):
        contacts = ContactSet(
            model,
            [ContactPoint(f"arm{i}.fingertip", kind) for i in range(4)],
            mode="relative",
            object_frame="object",
            virtual_object=True,
        )
        k = contacts.evaluate(terms)
        for name, J in (("rows", k.J_c_rows), ("eq_2_36", k.J_c)):
            for _ in range(100):  # warm-up
                pidc_torque(J, actuated, tau_u, tau_c)
            times = np.empty(repeats)
            for i in range(repeats):
                start = time.perf_counter()
                pidc_torque(J, actuated, tau_u, tau_c)
                times[i] = time.perf_counter() - start
            results[f"{kind}_{name}"] = {
                "shape": list(J.shape),
                "median_us": float(np.median(times) * 1e6),
                "p90_us": float(np.percentile(times, 90) * 1e6),
            }
    return results


def bench_hand_controller_tick(repeats: int = 3000, seed: int = 0) -> dict:
    """Median/p99 µs of the hand controller tick (object PD of hand_box_circle, estimator off)."""
    from primo.diagrams.contact.control import hand_pidc_config  # lazy: bench-only import
    from primo.diagrams.contact.schema import HandScenario as ContactScenario  # lazy: bench-only

    model = models.load("lwr_hand")
    controller = ProjectedInverseDynamicsController(model, hand_pidc_config(ContactScenario()))
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    fixed = {
        "position_desired": [0.0, 0.0, 0.31],
        "velocity_desired": [0.01, 0.0, 0.0],
        "acceleration_desired": np.zeros(3),
        "orientation_desired": [1.0, 0.0, 0.0, 0.0],
        "contact_force_desired": [100.0] * 4,
        "object_model": [9.2, 0.2, 0.2, 0.3, 0.0, 0.0, 0.0],
    }
    for name, value in fixed.items():
        controller.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    x0 = np.r_[model.default_q, np.zeros(34)]
    states = np.tile(x0, (repeats, 1))
    states[:, :28] += 1e-3 * rng.normal(size=(repeats, 28))
    states[:, 35:63] += 1e-2 * rng.normal(size=(repeats, 28))

    # The warm-up also loads (first run: compiles, ~20 s) the numba kernels of the fast tick.
    result = time_controller_ticks(controller, context, states, warmup=300)
    # The provider of the tick's model terms, chosen at construction ("forest", "drake_float").
    result["model_terms"] = controller.model_terms_reason().split(":")[0]
    # The tick after the ports: one fused compiled call ("fused") or the staged pipeline.
    result["tick_path"] = controller.fused_tick_reason().split(":")[0]
    result["load_average_1min"] = os.getloadavg()[0]  # the VM is shared: context for the numbers
    return result


def bench_hand_realtime(
    scenario_name: str = "hand_box_circle", duration: float = 3.0, overrides=()
) -> dict:
    """Real-time factor (simulated / wall time) of a hand scenario without the rerun recording.

    Runs the scenario's YAML configuration (plant step, control period, logger sampling) with
    ``overrides`` applied, after a 0.2 s warm-up run, and reports those settings with the
    factor.
    """
    scenario = load_scenario(scenario_name, list(overrides) + ["logger.rerun=false"])
    scenario.duration = float(duration)
    built = get_scenario(scenario_name).build(scenario)
    # Warm-up (as the ANYmal benchmark): loads the numba kernels' cache (≈ 0.1 s each on the
    # first call of a process), imports and allocations; then the timed run from the start.
    SimulateBuilt(built, min(0.2, scenario.duration))
    _, wall = SimulateBuilt(built, scenario.duration)
    return {
        "scenario": scenario_name,
        "simulated_s": scenario.duration,
        "wall_s": wall,
        "realtime_factor": scenario.duration / wall,
        # The scenario's own settings (the YAML plus ``overrides``), as users run it.
        "plant_time_step_s": scenario.time_step,
        "control_period_s": scenario.controller.period or scenario.time_step,
        "signal_period_s": scenario.logger.signal_period,
        "contact_approximation": scenario.contact_approximation,
        "overrides": list(overrides),
    }


TARGETS = {
    "pidc_projection_median_us": 40.0,  # ≤ (hand rows, D = 34)
    "hand_controller_tick_median_us": 150.0,  # ≤
    "hand_controller_tick_p99_us": 400.0,  # ≤
    "hand_realtime_factor": 5.0,  # ≥
    "anymal_realtime_factor": 3.0,  # ≥
}


def bench_pidc(
    quick: bool = False, *, repeats: int | None = None, duration: float | None = None
) -> dict:
    """All PIDC benchmarks (``primo bench pidc``) and a summary against the issue's targets.

    Returns the projection kernel, the hand controller tick, the closed-loop real-time factors
    of ``hand_box_circle`` and ``anymal_circle`` (with the ANYmal controller tick), the machine
    load (1-min load average; the VM is shared) and ``summary``: each target's value and
    whether it is met. ``quick`` (500 ticks, 1 s simulations), or ``repeats`` ticks and
    ``duration`` [s] simulations given explicitly (``primo bench pidc --quick``: a smoke run).
    """
    repeats = repeats or (500 if quick else 5000)
    load_before = os.getloadavg()[0]
    projection = bench_pidc_projection(repeats=repeats)
    tick = bench_hand_controller_tick(repeats=repeats)
    hand = bench_hand_realtime(duration=duration or (1.0 if quick else 3.0))
    anymal = bench_anymal_realtime(duration=duration or (1.0 if quick else 6.0))
    values = {
        "pidc_projection_median_us": projection["point_rows"]["median_us"],
        "hand_controller_tick_median_us": tick["median_us"],
        "hand_controller_tick_p99_us": tick["p99_us"],
        "hand_realtime_factor": hand["realtime_factor"],
        "anymal_realtime_factor": anymal["realtime_factor"],
    }
    summary = {
        name: {
            "value": value,
            "target": TARGETS[name],
            "met": bool(value >= TARGETS[name] if "factor" in name else value <= TARGETS[name]),
        }
        for name, value in values.items()
    }
    return {
        "pidc_projection": projection,
        "hand_controller_tick": tick,
        "hand_box_circle_realtime": hand,
        "anymal_circle_realtime": anymal,
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "summary": summary,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_pidc(), indent=1))
