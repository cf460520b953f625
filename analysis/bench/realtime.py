"""Closed-loop real-time factors of the hand and ANYmal, and where the wall time goes (issue 15).

:func:`run_bench_realtime` runs ``hand_box_circle`` at 5 ms and 1 ms plant steps and
``anymal_circle`` at 2.5 ms and 1 ms (``time_step=…`` overrides of the shipped YAML; the
controller is evaluated once per plant step, ``controller.period`` = 0), each as the scenario
builds it (the estimator, the references, the loggers; no rerun recording), and splits the
wall time of the timed run into

- **plant**: the same plant alone, replaying the torques the controller applied in that run
  (:func:`replay_plant`: the family's own plant builder, ``AddHandPlant`` / ``AddAnymalPlant``,
  one ``FixValue`` of the recorded u_k and one plant step per step; the replay ends in the
  closed loop's final plant state — ``replay_state_error``, 0 when the replay is the same
  computation);
- **controller**: the sum over the run of the controller's tick (the PIDC tick of
  :mod:`primo.systems.controllers.pidc.controller`, timed in the run by wrapping its
  ``_fused_tick`` / ``_run_tick``, without the estimator and the inputs below, each timed on
  its own);
- **rest** = total − plant − controller, in parts: ``estimator_s`` (the hand's object-state
  estimator, timed in the run), ``inputs_s`` (the controller's reference, force and
  object-model inputs — the cache entry of the fused tick, timed in the run — with the source
  systems that compute them) and ``framework_and_logging_s`` (what is left: Drake's simulator,
  ports and caches, the loggers).

plant + controller + rest equals the total by construction; plant is measured in another run
(the replay), so on a noisy machine rest can come out slightly negative (it is reported as
measured). Timing wrappers are exclusive (a nested timed call is subtracted from its caller)
and change no result: the scenario's signals equal an untimed run's (tested). Deterministic:
the scenarios' own seeds, fixed durations after a 0.2 s untimed warm-up. A benchmark, never a
timed assertion in a test.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402

from primo.analysis.machine import machine_description  # noqa: E402
from primo.diagrams.anymal.build import AddAnymalPlant  # noqa: E402
from primo.diagrams.contact.build import AddHandPlant  # noqa: E402
from primo.diagrams.registry import get_scenario, load_scenario  # noqa: E402
from primo.diagrams.simulate import SimulateBuilt  # noqa: E402
from primo.systems.core.errors import ConfigError  # noqa: E402

# (scenario, plant step [s]) of issue 15 item 4, and each family's plant builder.
CASES = (
    ("hand_box_circle", 0.005),
    ("hand_box_circle", 0.001),
    ("anymal_circle", 0.0025),
    ("anymal_circle", 0.001),
)
PLANT_BUILDERS = {"hand_box_circle": AddHandPlant, "anymal_circle": AddAnymalPlant}
DURATIONS = {"hand_box_circle": 3.0, "anymal_circle": 6.0}  # [s] simulated (full run)
QUICK_DURATION = 0.1  # [s] simulated (smoke run)
WARMUP = 0.2  # [s] simulated, untimed (numba caches, imports, allocations)


class ExclusiveTimer:
    """Sums the exclusive wall time of wrapped callables.

    A nested timed call is not counted twice: its time is subtracted from its caller's.
    """

    def __init__(self):
        self.totals: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self._stack: list[float] = []

    def wrap(self, name: str, function):
        """``function`` timed under ``name``."""
        self.totals.setdefault(name, 0.0)
        self.counts.setdefault(name, 0)
        stack, totals, counts, clock = self._stack, self.totals, self.counts, time.perf_counter

        def timed(*args):
            start = clock()
            stack.append(0.0)
            try:
                return function(*args)
            finally:
                elapsed = clock() - start
                nested = stack.pop()
                totals[name] += elapsed - nested
                counts[name] += 1
                if stack:
                    stack[-1] += elapsed

        return timed


def _instrument(built, timer: ExclusiveTimer, dt: float, torques: dict) -> list:
    """Wraps the controller's tick and the estimator (instance attributes); returns undo list.

    Every tick's u is recorded under its step k = round(t / dt) (the last one of a step wins).
    """
    controller = built.controller

    def recording(function):
        def tick(context, *args):
            result = function(context, *args)
            if result is not None:
                torques[round(context.get_time() / dt)] = np.array(result.u, dtype=float)
            return result

        return tick

    wrapped = [
        (controller, name, timer.wrap("controller", recording(getattr(controller, name))))
        for name in ("_fused_tick", "_run_tick")
    ]
    if getattr(controller, "_fused_args", None) is not None:  # its inputs' cache entry
        calc = timer.wrap("controller_inputs", controller._calc_fused_inputs)
        wrapped.append((controller, "_calc_fused_inputs", calc))
    estimator = getattr(built, "estimator", None)
    if estimator is not None:
        wrapped.append((estimator, "_calc", timer.wrap("estimator", estimator._calc)))
    for system, name, function in wrapped:
        setattr(system, name, function)
    return [(system, name) for system, name, _ in wrapped]


def replay_plant(scenario_name: str, scenario, initial_q, torques: list) -> tuple[float, object]:
    """(wall time [s], final plant state) of the scenario's plant alone driven by ``torques``.

    One ``FixValue`` of u_k on the actuation input and one plant step per recorded torque,
    from the closed loop's initial state (no other input: the pushes and mass changes of the
    scenarios start after the benchmarked durations).
    """
    builder = DiagramBuilder()
    sim = PLANT_BUILDERS[scenario_name](builder, scenario)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant = sim.plant
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, initial_q)
    port = plant.get_actuation_input_port()
    dt = scenario.time_step
    simulator.Initialize()
    start = time.perf_counter()
    for k, u in enumerate(torques):
        port.FixValue(plant_context, u)
        simulator.AdvanceTo((k + 0.5) * dt)  # the update at k·dt, not the next one
    wall = time.perf_counter() - start
    return wall, plant.GetPositionsAndVelocities(plant_context).copy()


def _check_case(scenario_name: str, scenario, built, duration: float) -> None:
    """The replay models the plant's inputs: only the actuation within ``duration``."""
    if scenario.controller.period:
        raise ConfigError(
            "the real-time breakdown needs the controller at every plant step",
            key="controller.period",
        )
    if hasattr(built, "force"):  # the hand: a push or a mass change on the object
        if built.force is not None:
            raise ConfigError("the replay drives the plant by the actuation only", key="push")
    elif scenario.push.start < duration:  # ANYmal's push on the torso
        raise ConfigError("the replay drives the plant by the actuation only", key="push.start")


def bench_realtime_case(scenario_name: str, time_step: float, duration: float) -> dict:
    """Real-time factor of one scenario at ``time_step`` and its plant/controller/rest split."""
    scenario = load_scenario(scenario_name, [f"time_step={time_step}", "logger.rerun=false"])
    scenario.duration = float(duration)
    built = get_scenario(scenario_name).build(scenario)
    _check_case(scenario_name, scenario, built, duration)
    SimulateBuilt(built, min(WARMUP, duration))  # untimed warm-up
    timer, torques = ExclusiveTimer(), {}
    undo = _instrument(built, timer, time_step, torques)
    try:
        simulator, wall = SimulateBuilt(built, duration)
    finally:
        for system, name in undo:
            delattr(system, name)
    steps = int(round(duration / time_step))
    missing = [k for k in range(steps) if k not in torques]
    if missing:
        raise ConfigError(f"no controller tick recorded at steps {missing[:5]}…", key="time_step")
    plant = built.plant
    x_loop = plant.GetPositionsAndVelocities(
        plant.GetMyContextFromRoot(simulator.get_context())
    ).copy()
    plant_wall, x_replay = replay_plant(
        scenario_name, scenario, built.initial_q, [torques[k] for k in range(steps)]
    )
    controller_wall = timer.totals["controller"]
    estimator_wall = timer.totals.get("estimator", 0.0)
    inputs_wall = timer.totals.get("controller_inputs", 0.0)
    rest = wall - plant_wall - controller_wall
    return {
        "scenario": scenario_name,
        "step": f"{time_step * 1e3:g} ms",  # the case's name beside the scenario's
        "plant_time_step_s": time_step,
        "simulated_s": duration,
        "counts": {"steps": steps, "controller_ticks": timer.counts["controller"]},
        "wall_s": wall,
        "realtime_factor": duration / wall,
        "plant_s": plant_wall,
        "controller_s": controller_wall,
        "rest_s": rest,
        "rest_parts": {
            "estimator_s": estimator_wall,
            "inputs_s": inputs_wall,
            "framework_and_logging_s": rest - estimator_wall - inputs_wall,
        },
        "timed_in_run_s": controller_wall + estimator_wall + inputs_wall,
        "shares": {"plant": plant_wall / wall, "controller": controller_wall / wall,
                   "rest": rest / wall},  # fmt: skip
        "plant_step_us": plant_wall / steps * 1e6,
        "controller_tick_us": controller_wall / max(timer.counts["controller"], 1) * 1e6,
        "controller_tick_path": built.controller.fused_tick_reason().split(":")[0],
        "replay_state_error": float(np.max(np.abs(x_replay - x_loop))),
        "final_state": x_loop,
    }


def run_bench_realtime(quick: bool = False) -> dict:
    """The four cases of :data:`CASES` (``quick``: :data:`QUICK_DURATION` each), with the machine.

    Returns ``{"machine": description, "load_average_1min": [before, after], "cases": [...]}``,
    each case as :func:`bench_realtime_case` gives it (``final_state`` dropped).
    """
    load_before = os.getloadavg()[0]
    machine = machine_description()
    cases = []
    for name, step in CASES:
        result = bench_realtime_case(name, step, QUICK_DURATION if quick else DURATIONS[name])
        result.pop("final_state")
        cases.append(result)
    return {
        "machine": machine,
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "cases": cases,
    }


def format_realtime(results: dict) -> str:
    """An aligned table of :func:`run_bench_realtime`'s cases."""
    lines = [
        f"machine: {results['machine']}",
        f"{'scenario':16s} {'step':>7s} {'RTF':>6s} {'wall':>7s} {'plant':>13s} "
        f"{'controller':>13s} {'rest':>13s} {'estim.':>7s} {'inputs':>7s} {'tick µs':>8s}",
    ]
    for c in results["cases"]:
        s = c["shares"]
        lines.append(
            f"{c['scenario']:16s} {c['plant_time_step_s'] * 1e3:5.1f}ms {c['realtime_factor']:6.2f}"
            f" {c['wall_s']:6.2f}s {c['plant_s']:6.2f}s {s['plant']:5.0%} "
            f"{c['controller_s']:6.2f}s {s['controller']:5.0%} {c['rest_s']:6.2f}s {s['rest']:5.0%}"
            f" {c['rest_parts']['estimator_s']:6.2f}s {c['rest_parts']['inputs_s']:6.2f}s"
            f" {c['controller_tick_us']:8.1f}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(format_realtime(run_bench_realtime(quick="--quick" in sys.argv)))
