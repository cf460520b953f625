"""Planning of ``lwr_toppra_motion``: inverse dynamics, toppra, ruckig, the end-effector reference.

toppra (:class:`primo.systems.sources.toppra_source.ToppraTrajectorySource`) times a joint-space
path through waypoints of the KUKA LWR IV+ (a not-a-knot cubic spline q(s)) as fast as the
limits allow (|q̇_j| ≤ v_max,j, |q̈_j| ≤ a_max,j, |τ_j| ≤ τ_max,j with τ the inverse dynamics of
eq. 2.9); ruckig plans the comparison motion through the same waypoints, stopping at each.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces

from primo.diagrams.toppra.schema import ToppraMotionScenario
from primo.systems.core.errors import ConfigError, TrajectoryGenerationError
from primo.systems.sources.toppra_source import ToppraTrajectorySource

MAX_GRIDPOINTS = 10000  # toppra grid points; more only costs time (a 1e12 would never finish)
MAX_REFERENCE_KNOTS = 1_000_000  # knots of the tabulated end-effector reference
DENSE_SAMPLES = 4001  # samples of the planned motions for their peak ratios


def plant_inverse_dynamics(plant) -> Callable:
    """τ = ID(q, q̇, q̈) = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) on ``plant`` [N·m] (eq. 2.9, no contact).

    ``MultibodyPlant.CalcInverseDynamics`` with the generalized forces of the plant's force
    elements (``CalcForceElementsContribution``: gravity, and joint damping if any — the LWR has
    none), so at zero tracking error it equals the eq. 2.12 command M q̈_des + h. Uses its own
    context of ``plant`` (float).
    """
    context = plant.CreateDefaultContext()
    forces = MultibodyForces(plant)

    def inverse_dynamics(q, v, vdot) -> np.ndarray:
        plant.SetPositions(context, np.asarray(q, dtype=float))
        plant.SetVelocities(context, np.asarray(v, dtype=float))
        plant.CalcForceElementsContribution(context, forces)
        return plant.CalcInverseDynamics(context, np.asarray(vdot, dtype=float), forces)

    return inverse_dynamics


def waypoints_of(scenario: ToppraMotionScenario, plant) -> np.ndarray:
    """The checked waypoints (m × 7) [rad].

    Raises:
        ConfigError: fewer than 2, not 7 entries each, outside the joint limits, or two
            consecutive waypoints equal (names ``path.waypoints[k]``).
    """
    nq = plant.num_positions()
    raw = scenario.path.waypoints
    if len(raw) < 2:
        raise ConfigError(
            f"path.waypoints must hold at least 2 waypoints, got {len(raw)}",
            key="path.waypoints",
            value=raw,
        )
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for k, q in enumerate(raw):
        if len(q) != nq:
            raise ConfigError(
                f"path.waypoints[{k}] must have {nq} entries [rad], got {len(q)}",
                key=f"path.waypoints[{k}]",
                value=q,
            )
        outside = [j for j in range(nq) if not lower[j] <= q[j] <= upper[j]]
        if outside:
            j = outside[0]
            raise ConfigError(
                f"path.waypoints[{k}] is outside the joint limits: q[{j}] = {q[j]:g} not in "
                f"[{lower[j]:.4g}, {upper[j]:.4g}] rad",
                key=f"path.waypoints[{k}]",
                value=q,
            )
    waypoints = np.asarray(raw, dtype=float)
    for k in range(1, len(waypoints)):
        if np.max(np.abs(waypoints[k] - waypoints[k - 1])) <= 1e-9:
            raise ConfigError(
                f"path.waypoints[{k}] repeats path.waypoints[{k - 1}]",
                key=f"path.waypoints[{k}]",
                value=raw[k],
            )
    return waypoints


def limits_of(scenario: ToppraMotionScenario, plant) -> dict:
    """``v_max`` [rad/s], ``a_max`` [rad/s²], ``tau_max`` [N·m] (size nv each) of the scenario.

    Raises:
        ConfigError: ``limits.max_acceleration`` not 1 or nv entries; ``limits.gridpoints``
            1 or above :data:`MAX_GRIDPOINTS`.
    """
    nv = plant.num_velocities()
    limits = scenario.limits
    a_max = np.asarray(limits.max_acceleration, dtype=float)
    if a_max.size == 1:
        a_max = np.full(nv, a_max[0])
    if a_max.shape != (nv,):
        raise ConfigError(
            f"limits.max_acceleration must have 1 or {nv} entries [rad/s²], got {a_max.size}",
            key="limits.max_acceleration",
            value=limits.max_acceleration,
        )
    if limits.gridpoints == 1 or limits.gridpoints > MAX_GRIDPOINTS:
        raise ConfigError(
            f"limits.gridpoints must be 0 (automatic) or in [2, {MAX_GRIDPOINTS}], "
            f"got {limits.gridpoints}",
            key="limits.gridpoints",
            value=limits.gridpoints,
        )
    return {
        "v_max": limits.velocity_scale * plant.GetVelocityUpperLimits(),
        "a_max": a_max,
        "tau_max": limits.torque_scale * plant.GetEffortUpperLimits(),
    }


def MakeToppraSource(scenario: ToppraMotionScenario, plant, *, torque_limit: bool | None = None):
    """The toppra source of the scenario, timed on the controller model ``plant``.

    Args:
        scenario: the typed scenario.
        plant: the controller's own model plant (its limits and inverse dynamics).
        torque_limit: add the torque constraint (default: ``scenario.limits.torque_limit``).

    Raises:
        ConfigError: bad waypoints or limits; a timed path that leaves the joint limits (the
            spline overshoots between waypoints); torque limits below the static torque on the
            path (names ``limits.torque_scale`` with the smallest feasible scale).
        TrajectoryGenerationError: toppra fails otherwise.
    """
    waypoints = waypoints_of(scenario, plant)
    limits = limits_of(scenario, plant)
    use_torque = scenario.limits.torque_limit if torque_limit is None else torque_limit
    options = {
        "max_velocity": limits["v_max"],
        "max_acceleration": limits["a_max"],
        "start_time": scenario.path.start_time,
        "gridpoints": scenario.limits.gridpoints or None,
    }
    if not use_torque:
        source = ToppraTrajectorySource(waypoints, **options)
        _check_path_within_limits(source, plant)
        return source
    inverse_dynamics = plant_inverse_dynamics(plant)
    try:
        source = ToppraTrajectorySource(
            waypoints, inverse_dynamics=inverse_dynamics, max_torque=limits["tau_max"], **options
        )
    except TrajectoryGenerationError as error:
        free = ToppraTrajectorySource(waypoints, **options)
        static = _static_torque_ratio(free, inverse_dynamics, plant.GetEffortUpperLimits())
        raise ConfigError(
            f"toppra found no motion within limits.torque_scale = "
            f"{scenario.limits.torque_scale:g} of the effort limits ({error}); holding the "
            f"path against gravity alone needs torque_scale > {static:.3g}",
            key="limits.torque_scale",
            value=scenario.limits.torque_scale,
        ) from None
    _check_path_within_limits(source, plant)
    return source


def _dense_times(source, samples: int = DENSE_SAMPLES) -> np.ndarray:
    return source.start_time + np.linspace(0.0, source.duration(), samples)


def _check_path_within_limits(source, plant) -> None:
    times = _dense_times(source)
    q = np.array([source.evaluate(t, 0) for t in times])
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    bad = np.argwhere((q < lower) | (q > upper))
    if bad.size:
        k, j = bad[0]
        raise ConfigError(
            f"toppra's spline through path.waypoints leaves the joint limits between waypoints: "
            f"q[{j}] = {q[k, j]:.4g} rad at t = {times[k]:.3f} s (limits ±{upper[j]:.4g} rad); "
            "move the waypoints away from the limits",
            key="path.waypoints",
        )


def _static_torque_ratio(source, inverse_dynamics, effort: np.ndarray) -> float:
    """The torque scale gravity alone needs: max over the path of |ID(q, 0, 0)| / effort."""
    zero = np.zeros(effort.size)
    q = [source.evaluate(t, 0) for t in _dense_times(source, 501)]
    return float(max(np.max(np.abs(inverse_dynamics(qk, zero, zero)) / effort) for qk in q))


def plan_ruckig(
    waypoints: np.ndarray, v_max, a_max, j_max: float, period: float, start_time: float
) -> dict:
    """The ruckig motion through ``waypoints``, stopping at each: its schedule and samples.

    Every segment is ruckig's time-optimal jerk-limited motion from rest at waypoint k to rest
    at waypoint k + 1 (all joints synchronized to finish together). The online source advances
    in steps of ``period``, so segment k lasts ⌈T_k / period⌉ periods; target k + 1 is switched
    in half a period before the step that starts its segment (robust to the rounding of the
    event times).

    Returns:
        ``schedule`` ([(t_switch [s], q_target)] for :class:`RuckigTrajectorySource`),
        ``duration`` (the motion's duration [s], a multiple of ``period``), ``segments``
        (the planned ruckig durations [s]) and ``samples`` (t [s], q, q̇, q̈ at ``period``).

    Raises:
        TrajectoryGenerationError: ruckig reports an error for a segment.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    n = waypoints.shape[1]
    planner, inp = Ruckig(n), InputParameter(n)
    inp.max_velocity = np.asarray(v_max, dtype=float).tolist()
    inp.max_acceleration = np.asarray(a_max, dtype=float).tolist()
    inp.max_jerk = [float(j_max)] * n
    schedule, segments, steps = [], [], 0
    times, q, v, a = [], [], [], []
    for k in range(1, len(waypoints)):
        inp.current_position = waypoints[k - 1].tolist()
        inp.target_position = waypoints[k].tolist()
        for name in ("current_velocity", "current_acceleration"):
            setattr(inp, name, [0.0] * n)
        for name in ("target_velocity", "target_acceleration"):
            setattr(inp, name, [0.0] * n)
        trajectory = Trajectory(n)
        result = planner.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryGenerationError("ruckig_plan", "ruckig", str(result), f"segment {k}")
        segments.append(float(trajectory.duration))
        schedule.append((start_time + (steps - 0.5) * period, waypoints[k]))
        count = int(np.ceil(trajectory.duration / period - 1e-9))
        local = np.minimum(np.arange(count + 1) * period, trajectory.duration)
        for j, tau in enumerate(local[:-1] if k < len(waypoints) - 1 else local):
            position, velocity, acceleration = trajectory.at_time(float(tau))
            times.append(start_time + (steps + j) * period)
            q.append(position), v.append(velocity), a.append(acceleration)
        steps += count
    return {
        "schedule": schedule,
        "duration": steps * period,
        "segments": segments,
        "samples": (np.array(times), np.array(q), np.array(v), np.array(a)),
    }


def frame_reference(plant, frame, source, times: np.ndarray) -> dict:
    """x_des, ẋ_des, ẍ_des of ``frame``'s origin along ``source``'s joint motion, at ``times``.

    x = p_WF(q_des), ẋ = J(q_des) q̇_des (eq. 2.1), ẍ = J q̈_des + J̇ q̇_des (eq. 2.2) on the
    controller's ``plant`` (world = the controller's base frame), each (3 × len(times)) [m, m/s,
    m/s²].
    """
    context = plant.CreateDefaultContext()
    world = plant.world_frame()
    origin = np.zeros(3)
    x, xd, xdd = [], [], []
    for t in times:
        q, v, vdot = source.evaluate(t)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, origin, world, world
        )
        bias = plant.CalcBiasTranslationalAcceleration(
            context, JacobianWrtVariable.kV, frame, origin, world, world
        )
        x.append(plant.CalcPointsPositions(context, frame, origin, world)[:, 0])
        xd.append(J @ v)
        xdd.append(J @ vdot + bias[:, 0])
    return {"position": np.array(x).T, "velocity": np.array(xd).T, "acceleration": np.array(xdd).T}


def reference_knots(scenario: ToppraMotionScenario, source) -> np.ndarray:
    """Knots from the start to one period past the end (the reference holds outside)."""
    period = scenario.reference_period
    count = int(np.ceil(source.duration() / period)) + 2
    if count > MAX_REFERENCE_KNOTS:
        raise ConfigError(
            f"reference_period = {period:g} s gives {count} knots over the {source.duration():.3g}"
            f" s motion (at most {MAX_REFERENCE_KNOTS})",
            key="reference_period",
            value=period,
        )
    return source.start_time + period * np.arange(count)


def peak_ratios(q, v, a, limits: dict, inverse_dynamics) -> dict:
    """Per-joint peaks of |q̇|/v_max, |q̈|/a_max and |ID(q, q̇, q̈)|/τ_max of sampled motion."""
    tau = np.array([inverse_dynamics(*sample) for sample in zip(q, v, a)])
    return {
        "velocity": np.max(np.abs(v) / limits["v_max"], axis=0),
        "acceleration": np.max(np.abs(a) / limits["a_max"], axis=0),
        "torque": np.max(np.abs(tau) / limits["tau_max"], axis=0),
    }


def plan_motions(scenario: ToppraMotionScenario, plant) -> dict:
    """Both plans on the controller model ``plant``: toppra (with/without torque) and ruckig.

    Returns a dict with the toppra ``source``, its ``duration`` [s], the duration without the
    torque constraint ``duration_free`` [s], the ``ruckig`` plan (:func:`plan_ruckig`), the
    ``limits`` and the planned motions' per-joint peak ratios ``toppra_peaks`` /
    ``ruckig_peaks`` (:func:`peak_ratios`, over :data:`DENSE_SAMPLES` samples).
    """
    source = MakeToppraSource(scenario, plant)
    free = MakeToppraSource(scenario, plant, torque_limit=False)
    limits = limits_of(scenario, plant)
    inverse_dynamics = plant_inverse_dynamics(plant)
    times = _dense_times(source)
    q, v, a = (np.array([source.evaluate(t, order) for t in times]) for order in range(3))
    ruckig = plan_ruckig(
        source.waypoints(),
        limits["v_max"],
        limits["a_max"],
        scenario.ruckig.max_jerk,
        scenario.ruckig.period,
        scenario.path.start_time,
    )
    _, rq, rv, ra = ruckig["samples"]
    return {
        "source": source,
        "duration": source.duration(),
        "duration_free": free.duration(),
        "ruckig": ruckig,
        "limits": limits,
        "toppra_peaks": peak_ratios(q, v, a, limits, inverse_dynamics),
        "ruckig_peaks": peak_ratios(rq, rv, ra, limits, inverse_dynamics),
    }
