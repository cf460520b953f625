"""Scenario ``lwr_toppra_motion``: a toppra time-optimal waypoint motion of the LWR, tracked twice.

toppra (:class:`primo.systems.sources.trajectories.ToppraTrajectorySource`) times a joint-space path
through
waypoints of the KUKA LWR IV+ (a not-a-knot cubic spline q(s)) as fast as the limits allow:

- |q̇_j| ≤ v_max,j = ``limits.velocity_scale`` × the model's joint velocity limits,
- |q̈_j| ≤ a_max,j = ``limits.max_acceleration``,
- |τ_j| ≤ τ_max,j = ``limits.torque_scale`` × the model's effort limits, with τ the inverse
  dynamics τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) of the controller's own ``MultibodyPlant``
  (``CalcInverseDynamics`` with the plant's force elements, i.e. gravity; toppra's
  ``JointTorqueConstraint``, see the source's docstring for what it includes).

Three LWR arms stand side by side in one plant (``ARM_SPACING`` apart along y), each with its
own controller on its own model plant:

- ``toppra_pd``: the joint-space inverse-dynamics PD of thesis eq. 2.12 following toppra's
  q_des(t), q̇_des(t), q̈_des(t);
- ``toppra_dynghc``: DynGHC (thesis eq. 4.26, W = M⁻¹) with an end-effector position task
  ``ee`` (PD, eq. 2.13) strictly above a joint posture task ``posture`` following q_des
  (Ψ = [[0, 0], [1, 0]], eq. 4.25: the posture acts in the end-effector task's nullspace). The
  task reference is the forward kinematics of toppra's motion: x_des = p_ee(q_des),
  ẋ_des = J(q_des) q̇_des (eq. 2.1), ẍ_des = J q̈_des + J̇ q̇_des (eq. 2.2), sampled at
  ``reference_period`` into Drake's compiled ``TrajectorySource`` (exact at the knots);
- ``ruckig_pd``: eq. 2.12 following a ruckig motion through the same waypoints under the same
  velocity and acceleration limits (plus ruckig's jerk limit, no torque limit). ruckig's
  community version plans point-to-point motions to rest, so it stops at every waypoint: target
  k + 1 is commanded when the ruckig motion to target k has ended (the segment durations are
  planned with ruckig beforehand).

Diagram (simulation)::

    ToppraTrajectorySource ─q/q̇/q̈_des─┬─► InverseDynamicsPdController ─► plant[toppra_pd]
                                        └─► DynGhcController posture.* ─► plant[toppra_dynghc]
    TrajectorySource (FK of q_des) ─ee.*_desired─► DynGhcController   (torque ─► actuation)
    RuckigTrajectorySource ─q/q̇/q̈_des─► InverseDynamicsPdController ─► plant[ruckig_pd]
    plant[instance] ─state─► that instance's controller

Time-optimality. toppra's parameterization *is* the time-optimal one along its path under its
constraints (TOPP-RA), so the scenario checks (metrics, tests) that (a) some constraint is
active: the reference's largest ratio max_t (|q̇|/v_max, |q̈|/a_max, |τ_ID|/τ_max) lies in
[0.9, 1 + ``SATURATION_MARGIN``] (toppra's constant-acceleration parameterization exceeds a
limit slightly between its grid points); (b) the executed motions take toppra's duration, to
within ``DURATION_MARGIN``; (c) the executed motions keep the limits to within
``LIMIT_TOLERANCE``. ruckig stops at every waypoint, so through several waypoints it is slower
(``duration_ratio_ruckig_over_toppra`` > 1) although it plans each segment time-optimally.

For linearization (``linearization=True``): one arm, continuous plant, the controller
``linearize_controller`` (``"pd"`` or ``"dynghc"``) with constant references at waypoint
``linearize_waypoint`` (at rest: an equilibrium of either loop), no logger.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.scenario import JointPdConfig, LoggerConfig
from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms
from primo.systems.controllers.dynghc.controller import DynGhcController, TaskSpec
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.sources.trajectories import (
    RuckigTrajectorySource,
    ToppraTrajectorySource,
    TrajectoryGenerationError,
)

RUNS = ("toppra_pd", "toppra_dynghc", "ruckig_pd")  # model instance names and metric prefixes
ARM_SPACING = 2.5  # [m] between the arms' bases along y (the LWR reaches < 1.2 m)
PSI_EE_ABOVE_POSTURE = np.array([[0.0, 0.0], [1.0, 0.0]])  # eq. 4.25: posture in N(ee)
MAX_GRIDPOINTS = 10000  # toppra grid points; more only costs time (a 1e12 would never finish)
MAX_REFERENCE_KNOTS = 1_000_000  # knots of the tabulated end-effector reference
DENSE_SAMPLES = 4001  # samples of the planned motions for their peak ratios

# The tolerances of the scenario's claims (metrics, tests), with the shipped scenario's numbers:
# toppra's constant-acceleration parameterization may exceed a limit between its grid points
# (measured: 0.26 % in |q̇|, < 0.01 % in |q̈| and |τ|).
SATURATION_MARGIN = 0.02
# Executed |q̇| and |τ| exceed the reference's by the tracking feedback: |ė| ≤ 0.02 rad/s (1 % of
# the smallest v_max), M (K e + D ė) a few N·m at most; measured excess ≤ 0.4 %.
LIMIT_TOLERANCE = 0.02
# Executed |q̈| (differences of the discrete plant's q̇): at every step of toppra's piecewise-
# constant s̈ the eq. 2.12 command adds K e + D ė on top of q̈_des, ≤ (K e_max + D ė_max) / a_max
# = 5.5 % of a_max; measured 3.5 % (eq. 2.12), 3.7 % (DynGHC).
ACCELERATION_TOLERANCE = 0.06
# |T_executed / T_planned − 1|: the executed duration runs from leaving to entering the settle
# band (1e-3 rad), which the motion crosses in √(2·tol/a_max) ≈ 10 ms at each end (ruckig,
# jerk-limited: (6·tol/j_max)^(1/3) ≈ 23 ms); measured 0.7 % (toppra), 1.3 % (ruckig).
DURATION_MARGIN = 0.02
SETTLE_HOLD = 0.1  # [s] the run must go on this long after a motion's end for its duration


@dataclass
class WaypointPathConfig:
    """The joint-space path: waypoints of the LWR in path order."""

    waypoints: list[list[float]] = field(default_factory=list)  # [rad], 7 each, within limits
    start_time: float = 0.2  # the motions start here, at rest at waypoints[0] before [s]

    FIELD_RULES: ClassVar[dict] = {"start_time": ("non_negative", "a time [s]")}


@dataclass
class ToppraLimitsConfig:
    """toppra's constraints (the ruckig comparison shares the velocity/acceleration limits)."""

    velocity_scale: float = 1.0  # v_max = velocity_scale × the model's joint velocity limits
    max_acceleration: list[float] = field(default_factory=lambda: [20.0])  # a_max [rad/s²]
    torque_limit: bool = True  # add toppra's joint-torque constraint
    torque_scale: float = 0.4  # τ_max = torque_scale × the model's effort limits
    gridpoints: int = 0  # TOPP-RA grid points; 0 = toppra's automatic choice

    FIELD_RULES: ClassVar[dict] = {
        "velocity_scale": ("positive", "a fraction of the velocity limits"),
        "max_acceleration": ("positive", "an acceleration limit [rad/s²]"),
        "torque_scale": ("positive", "a fraction of the effort limits"),
        "gridpoints": ("non_negative", "0 = automatic"),
    }


@dataclass
class DynGhcTrackingConfig:
    """Gains of the DynGHC run's tasks (PD, eq. 2.13)."""

    kp_ee: float = 400.0  # K of the end-effector position task [1/s²]
    kd_ee: float = 40.0  # D [1/s]
    kp_posture: float = 400.0  # K of the joint posture task [1/s²]
    kd_posture: float = 40.0  # D [1/s]


@dataclass
class RuckigComparisonConfig:
    """The ruckig motion through the same waypoints (stopping at each)."""

    max_jerk: float = 500.0  # [rad/s³] (toppra has no jerk limit: a high one)
    period: float = 1e-3  # ruckig's control period [s]

    FIELD_RULES: ClassVar[dict] = {
        "max_jerk": ("positive", "a jerk limit [rad/s³]"),
        "period": ("positive", "ruckig's control period [s]"),
    }


@dataclass
class ToppraMotionScenario:
    """Scenario schema of ``lwr_toppra_motion``."""

    duration: float = 3.6  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    path: WaypointPathConfig = field(default_factory=WaypointPathConfig)
    limits: ToppraLimitsConfig = field(default_factory=ToppraLimitsConfig)
    pd: JointPdConfig = field(default_factory=JointPdConfig)  # eq. 2.12 gains (both PD runs)
    dynghc: DynGhcTrackingConfig = field(default_factory=DynGhcTrackingConfig)
    ruckig: RuckigComparisonConfig = field(default_factory=RuckigComparisonConfig)
    reference_period: float = 1e-3  # knots of the tabulated end-effector reference [s]
    settle_tolerance: float = 1e-3  # ‖q − waypoint‖∞ band for the executed durations [rad]
    linearize_controller: str = "pd"  # the loop `primo linearize` builds: "pd" or "dynghc"
    linearize_waypoint: int = 0  # its equilibrium: this waypoint, at rest
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    FIELD_RULES: ClassVar[dict] = {"settle_tolerance": ("positive", "a band [rad]")}


# =============================================================================================
# Planning: inverse dynamics, toppra, ruckig, the end-effector reference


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


def _reference_knots(scenario: ToppraMotionScenario, source) -> np.ndarray:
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


def _add_frame_reference(builder, reference: dict, times: np.ndarray) -> dict:
    """TrajectorySources of a sampled reference: x and ẋ cubic Hermite, ẍ first-order hold."""
    position = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.CubicHermite(times, reference["position"], reference["velocity"])
        )
    )
    velocity = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, reference["velocity"]))
    )
    acceleration = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, reference["acceleration"]))
    )
    ports = {}
    for name, system in (
        ("position", position),
        ("velocity", velocity),
        ("acceleration", acceleration),
    ):
        system.set_name(f"ee_{name}_reference")
        ports[name] = system.get_output_port()
    return ports


def _peak_ratios(q, v, a, limits: dict, inverse_dynamics) -> dict:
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
    ``ruckig_peaks`` (:func:`_peak_ratios`, over :data:`DENSE_SAMPLES` samples).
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
        "toppra_peaks": _peak_ratios(q, v, a, limits, inverse_dynamics),
        "ruckig_peaks": _peak_ratios(rq, rv, ra, limits, inverse_dynamics),
    }


def dynghc_tasks(scenario: ToppraMotionScenario) -> list[TaskSpec]:
    """``ee``: the flange position (eq. 2.13), ``posture``: all 7 joints (eq. 2.13)."""
    gains = scenario.dynghc
    return [
        TaskSpec("ee", kind="position", frame="ee", kp=gains.kp_ee, kd=gains.kd_ee),
        TaskSpec("posture", kind="posture", kp=gains.kp_posture, kd=gains.kd_posture),
    ]


# =============================================================================================
# Builder


def _check_choices(scenario: ToppraMotionScenario, count: int) -> None:
    for name in ("kp", "kd"):
        gain = getattr(scenario.pd, name)
        if len(gain) not in (1, 7):
            raise ConfigError(
                f"pd.{name} must have 1 or 7 entries, got {len(gain)}", key=f"pd.{name}", value=gain
            )
    if scenario.linearize_controller not in ("pd", "dynghc"):
        raise ConfigError(
            f"linearize_controller must be 'pd' or 'dynghc', got {scenario.linearize_controller!r}",
            key="linearize_controller",
            value=scenario.linearize_controller,
        )
    if not -count <= scenario.linearize_waypoint < count:
        raise ConfigError(
            f"linearize_waypoint must index one of the {count} waypoints, got "
            f"{scenario.linearize_waypoint}",
            key="linearize_waypoint",
            value=scenario.linearize_waypoint,
        )


def _make_controller(kind: str, scenario: ToppraMotionScenario, ctrl_plant):
    if kind == "dynghc":
        return DynGhcController(
            ctrl_plant, dynghc_tasks(scenario), PSI_EE_ABOVE_POSTURE, "inverse_inertia"
        )
    return InverseDynamicsPdController(ctrl_plant, kp=scenario.pd.kp, kd=scenario.pd.kd)


def _connect_joint_reference(builder, source, controller, prefix: str) -> None:
    for name in ("position", "velocity", "acceleration"):
        port = controller.GetInputPort(f"{prefix}{name}_desired")
        Connect(builder, source.GetOutputPort(name), port)


def _make_linearization(scenario: ToppraMotionScenario, ctrl_model) -> BuiltDiagram:
    builder = DiagramBuilder()
    sim = models.load("lwr", builder=builder, time_step=0.0)
    waypoints = waypoints_of(scenario, sim.plant)
    _check_choices(scenario, len(waypoints))
    q_eq = waypoints[scenario.linearize_waypoint]
    kind = scenario.linearize_controller
    controller = builder.AddSystem(_make_controller(kind, scenario, ctrl_model.plant))
    Connect(builder, sim.plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), sim.plant.get_actuation_input_port())
    nv = sim.plant.num_velocities()
    references = {"position": q_eq, "velocity": np.zeros(nv), "acceleration": np.zeros(nv)}
    if kind == "dynghc":
        context = ctrl_model.plant.CreateDefaultContext()
        ctrl_model.plant.SetPositions(context, q_eq)
        x_eq = ctrl_model.frame("ee").CalcPoseInWorld(context).translation()
        inputs = {f"posture.{name}": value for name, value in references.items()}
        inputs.update({"ee.position": x_eq, "ee.velocity": np.zeros(3)})
        inputs["ee.acceleration"] = np.zeros(3)
    else:
        inputs = references
    for name, value in inputs.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        source.set_name(f"{name}_reference")
        Connect(builder, source.get_output_port(), controller.GetInputPort(f"{name}_desired"))
    diagram = builder.Build()
    diagram.set_name("lwr_toppra_motion_linearization")
    return BuiltDiagram(
        diagram=diagram,
        plant=sim.plant,
        controller=controller,
        equilibrium=np.concatenate([q_eq, np.zeros(nv)]),
        info={"linearize_controller": kind},
    )


def MakeToppraMotionDiagram(
    scenario: ToppraMotionScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> BuiltDiagram:
    """Builds the three LWR loops (toppra + eq. 2.12, toppra + DynGHC, ruckig + eq. 2.12).

    Args:
        scenario: the typed scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: build one continuous loop with constant references at
            ``scenario.linearize_waypoint`` for Drake's ``Linearize`` instead.

    Raises:
        ConfigError: bad waypoints, limits or choices (named by their dotted key), a torque
            scale below what gravity needs on the path.
        TrajectoryGenerationError: toppra or ruckig fails otherwise.
    """
    from primo.models.lwr import add_lwr_arm

    ctrl_model = models.load("lwr")
    ctrl_plant = ctrl_model.plant
    if linearization:
        return _make_linearization(scenario, ctrl_model)
    _check_choices(scenario, len(waypoints_of(scenario, ctrl_plant)))
    plans = plan_motions(scenario, ctrl_plant)
    source = plans["source"]
    waypoints = source.waypoints()

    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=scenario.time_step)
    if scenario.time_step > 0:
        config.discrete_contact_approximation = "sap"
    plant, scene_graph = AddMultibodyPlant(config, builder)
    instances = {
        run: add_lwr_arm(plant, run, RigidTransform([0.0, k * ARM_SPACING, 0.0]))
        for k, run in enumerate(RUNS)
    }
    plant.Finalize()

    builder.AddSystem(source)
    source.set_name("toppra")
    ruckig_plan = plans["ruckig"]
    ruckig = builder.AddSystem(
        RuckigTrajectorySource(
            waypoints.shape[1],
            max_velocity=plans["limits"]["v_max"],
            max_acceleration=plans["limits"]["a_max"],
            max_jerk=scenario.ruckig.max_jerk,
            dt=scenario.ruckig.period,
            initial_position=waypoints[0],
            targets=ruckig_plan["schedule"],
        )
    )
    ruckig.set_name("ruckig")
    knots = _reference_knots(scenario, source)
    ee_reference = _add_frame_reference(
        builder, frame_reference(ctrl_plant, ctrl_model.frame("ee"), source, knots), knots
    )

    controllers = {}
    for run in RUNS:
        kind = "dynghc" if run == "toppra_dynghc" else "pd"
        controller = builder.AddSystem(_make_controller(kind, scenario, ctrl_plant))
        controller.set_name(f"{run}.controller")
        instance = instances[run]
        Connect(builder, plant.get_state_output_port(instance), controller.get_state_input_port())
        Connect(
            builder, controller.get_torque_output_port(), plant.get_actuation_input_port(instance)
        )
        controllers[run] = controller
    _connect_joint_reference(builder, source, controllers["toppra_pd"], "")
    _connect_joint_reference(builder, source, controllers["toppra_dynghc"], "posture.")
    _connect_joint_reference(builder, ruckig, controllers["ruckig_pd"], "")
    for name, port in ee_reference.items():
        Connect(builder, port, controllers["toppra_dynghc"].GetInputPort(f"ee.{name}_desired"))

    period = scenario.logger.signal_period
    loggers = {}
    for run, controller in controllers.items():
        loggers[f"{run}.state"] = LogVectorOutput(
            plant.get_state_output_port(instances[run]), builder, period
        )
        loggers[f"{run}.torque"] = LogVectorOutput(
            controller.get_torque_output_port(), builder, period
        )
    for task in ("ee", "posture"):
        loggers[f"toppra_dynghc.{task}.error"] = LogVectorOutput(
            controllers["toppra_dynghc"].get_error_output_port(task), builder, period
        )
    for name, system in (("toppra", source), ("ruckig", ruckig)):
        for port in ("position", "velocity", "acceleration"):
            loggers[f"{name}.{port}"] = LogVectorOutput(system.GetOutputPort(port), builder, period)
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        nq = waypoints.shape[1]
        rerun = AddRerunLogger(
            builder,
            plant,
            scene_graph,
            path=rerun_path,
            extra_ports={"toppra_position": nq, "ruckig_position": nq, "dynghc_ee_error": 3},
            **scenario.logger.rerun_options(),
        )
        Connect(builder, plant.get_net_actuation_output_port(), rerun.GetInputPort("torque"))
        Connect(builder, source.GetOutputPort("position"), rerun.GetInputPort("toppra_position"))
        Connect(builder, ruckig.GetOutputPort("position"), rerun.GetInputPort("ruckig_position"))
        Connect(
            builder,
            controllers["toppra_dynghc"].get_error_output_port("ee"),
            rerun.GetInputPort("dynghc_ee_error"),
        )
        loggers["rerun"] = rerun

    diagram = builder.Build()
    diagram.set_name("lwr_toppra_motion")
    context = plant.CreateDefaultContext()
    for instance in instances.values():
        plant.SetPositions(context, instance, waypoints[0])
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controllers["toppra_pd"],
        loggers=loggers,
        initial_q=plant.GetPositions(context),
        info={"plans": plans, "instances": instances, "controllers": controllers},
    )


# =============================================================================================
# Metrics and plots


def _run_arrays(built, run: str, root_context):
    """(t [s], q, q̇, τ) of one run, each (7 × samples)."""
    t, x = log_arrays(built, f"{run}.state", root_context)
    _, u = log_arrays(built, f"{run}.torque", root_context)
    n = min(t.size, u.shape[1])
    nq = x.shape[0] // 2
    return t[:n], x[:nq, :n], x[nq:, :n], u[:, :n]


def _reference_of(run: str) -> str:
    return "ruckig" if run.startswith("ruckig") else "toppra"


def _executed_duration(t, q, q_start, q_end, tolerance: float) -> float:
    """From leaving ``q_start`` to staying within ``tolerance`` of ``q_end`` (‖·‖∞) [s]."""
    away = np.max(np.abs(q - q_start[:, None]), axis=0) > tolerance
    outside = np.max(np.abs(q - q_end[:, None]), axis=0) > tolerance
    if not np.any(away) or outside[-1]:
        return float("inf")
    depart = t[np.argmax(away)]
    arrive = t[np.flatnonzero(outside)[-1] + 1] if np.any(outside) else t[0]
    return float(arrive - depart)


def toppra_metrics(built, scenario: ToppraMotionScenario, root_context) -> dict:
    """The plans' durations and peaks, and per run the executed limits, durations and errors.

    Planned (from the build): ``toppra.duration`` (time-optimal under all constraints) and
    ``toppra.duration_without_torque_limit`` [s], their ratio ``toppra.torque_limit_slowdown``,
    the reference's peak ratios ``toppra.peak_{velocity,acceleration,torque}_ratio`` (per joint
    under ``…_per_joint``) and ``toppra.saturation`` (their max, in [0.9, 1 + 2 %] for a
    time-optimal motion), the same for ``ruckig.*`` (its torques relative to toppra's τ_max,
    which ruckig does not know) and ``duration_ratio_ruckig_over_toppra``.

    Executed, for each run in :data:`RUNS`: ``<run>.peak_velocity_ratio`` (max |q̇_j|/v_max,j),
    ``<run>.peak_acceleration_ratio`` (of the finite differences of the logged q̇),
    ``<run>.peak_torque_ratio`` (max |τ_j|/τ_max,j of the command; per joint under
    ``…_per_joint``), ``<run>.tracking_error_max`` / ``_rms`` (‖q_ref − q‖∞ [rad]),
    ``<run>.velocity_error_max`` (‖q̇_ref − q̇‖∞ [rad/s]),
    ``<run>.executed_duration`` (leaving waypoint 0 until staying within ``settle_tolerance``
    of the last waypoint [s]) and ``<run>.duration_ratio`` (that / the planned duration);
    ``toppra_dynghc.ee_error_max`` [m] and ``posture_error_max`` [rad]; and
    ``executed_duration_ratio_ruckig_over_toppra``, ``peak_torque_ruckig_over_toppra``
    (executed, the two eq. 2.12 runs).
    """
    plans = built.info["plans"]
    limits = plans["limits"]
    metrics = Metrics()
    planned = {"toppra": plans["duration"], "ruckig": plans["ruckig"]["duration"]}
    metrics["toppra.duration"] = planned["toppra"]
    metrics["toppra.duration_without_torque_limit"] = plans["duration_free"]
    metrics["toppra.torque_limit_slowdown"] = planned["toppra"] / plans["duration_free"]
    metrics["ruckig.duration"] = planned["ruckig"]
    metrics["ruckig.segment_durations"] = plans["ruckig"]["segments"]
    metrics["duration_ratio_ruckig_over_toppra"] = planned["ruckig"] / planned["toppra"]
    for name in ("toppra", "ruckig"):
        peaks = plans[f"{name}_peaks"]
        for kind, values in peaks.items():
            metrics[f"{name}.peak_{kind}_ratio"] = float(np.max(values))
            metrics[f"{name}.peak_{kind}_ratio_per_joint"] = values.tolist()
        metrics[f"{name}.saturation"] = float(max(np.max(v) for v in peaks.values()))

    start = scenario.path.start_time
    waypoints = plans["source"].waypoints()
    for run in RUNS:
        t, q, v, u = _run_arrays(built, run, root_context)
        reference = _reference_of(run)
        _, q_ref = log_arrays(built, f"{reference}.position", root_context)
        _, v_ref = log_arrays(built, f"{reference}.velocity", root_context)
        n = min(t.size, q_ref.shape[1], v_ref.shape[1])
        error = np.max(np.abs(q_ref[:, :n] - q[:, :n]), axis=0)
        metrics.window(f"{run}.tracking_error_max", error, np.max, "samples")
        metrics.window(f"{run}.tracking_error_rms", error, rms, "samples")
        velocity_error = np.max(np.abs(v_ref[:, :n] - v[:, :n]), axis=0)
        metrics.window(f"{run}.velocity_error_max", velocity_error, np.max, "samples")
        velocity = np.abs(v) / limits["v_max"][:, None]
        metrics.window(f"{run}.peak_velocity_ratio", velocity.reshape(-1), np.max, "samples")
        torque = np.abs(u) / limits["tau_max"][:, None]
        metrics.window(f"{run}.peak_torque_ratio", torque.reshape(-1), np.max, "samples")
        metrics.window(f"{run}.peak_torque_ratio_per_joint", torque, np.max, "samples")
        # The discrete plant's q̇ is piecewise constant per step: its differences are q̈.
        acceleration = np.abs(np.diff(v, axis=1)) / np.diff(t)[None, :] / limits["a_max"][:, None]
        metrics.window(
            f"{run}.peak_acceleration_ratio", acceleration.reshape(-1), np.max, "two samples"
        )
        end = start + planned[reference] + SETTLE_HOLD
        duration = _executed_duration(t, q, waypoints[0], waypoints[-1], scenario.settle_tolerance)
        metrics.window(
            f"{run}.executed_duration",
            t[t >= end],
            lambda _, axis, duration=duration: duration,
            f"samples after t = {end:.3f} s (path.start_time + the {reference} motion's "
            f"{planned[reference]:.3f} s + {SETTLE_HOLD:g} s)",
        )
        executed = metrics[f"{run}.executed_duration"]
        if executed is None:
            why = metrics.missing[f"{run}.executed_duration"]
            metrics.mark_missing(f"{run}.duration_ratio", why)
        else:
            metrics[f"{run}.duration_ratio"] = executed / planned[reference]
    for task in ("ee", "posture"):
        _, e = log_arrays(built, f"toppra_dynghc.{task}.error", root_context)
        norm = np.max(np.abs(e), axis=0) if task == "posture" else np.linalg.norm(e, axis=0)
        metrics.window(f"toppra_dynghc.{task}_error_max", norm, np.max, "samples")
    for key, ratio_key in (
        ("executed_duration", "executed_duration_ratio_ruckig_over_toppra"),
        ("peak_torque_ratio", "peak_torque_ruckig_over_toppra"),
    ):
        ruckig_value, toppra_value = metrics[f"ruckig_pd.{key}"], metrics[f"toppra_pd.{key}"]
        if ruckig_value is None or toppra_value is None:
            why = metrics.missing.get(f"ruckig_pd.{key}") or metrics.missing.get(f"toppra_pd.{key}")
            metrics.mark_missing(ratio_key, why)
        else:
            metrics[ratio_key] = ruckig_value / toppra_value
    return metrics


#: How the toppra/ruckig metrics are compared (primo.diagrams.metric_spec): planned durations and
# the
#: ratios that define the experiment two-sided; errors and peaks higher-is-worse.
TOPPRA_METRIC_SPECS = (
    MetricSpec("*.duration", "s", "both", "planned motion duration"),
    MetricSpec("*.duration_without_torque_limit", "s", "both", "toppra without τ limits"),
    MetricSpec("*.torque_limit_slowdown", "1", "both", "toppra duration with / without τ"),
    MetricSpec("*duration_ratio*", "1", "both", "executed or planned duration ratio"),
    MetricSpec("*.executed_duration", "s", "higher", "until settled at the last waypoint"),
    MetricSpec("*.saturation", "1", "both", "max of the plan's peak ratios (≈ 1: optimal)"),
    MetricSpec("toppra.peak_*_ratio", "1", "both", "planned peak / limit"),
    MetricSpec("ruckig.peak_*_ratio", "1", "both", "planned peak / limit"),
    MetricSpec("*.peak_*_ratio", "1", "higher", "executed peak / limit"),
    MetricSpec("peak_torque_ruckig_over_toppra", "1", "both", "executed peak τ ratio"),
    MetricSpec("*.tracking_error_*", "rad", "higher", "‖q_ref − q‖∞"),
    MetricSpec("*.velocity_error_max", "rad/s", "higher", "‖q̇_ref − q̇‖∞"),
    MetricSpec("toppra_dynghc.ee_error_max", "m", "higher", "DynGHC end-effector error"),
    MetricSpec("toppra_dynghc.posture_error_max", "rad", "higher", "DynGHC posture error"),
)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def toppra_plots(built, scenario: ToppraMotionScenario, root_context, out_dir: Path) -> list:
    """``toppra_motion.png``: limit ratios over time (q̇, q̈, τ) of the runs, tracking errors."""
    plt = _pyplot()
    limits = built.info["plans"]["limits"]
    styles = {
        "toppra_pd": ("tab:blue", "toppra + eq. 2.12"),
        "toppra_dynghc": ("tab:green", "toppra + DynGHC"),
        "ruckig_pd": ("tab:red", "ruckig + eq. 2.12"),
    }
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for run, (color, label) in styles.items():
        t, q, v, u = _run_arrays(built, run, root_context)
        line = {"color": color, "ls": "--" if run == "toppra_dynghc" else "-"}
        axes[0].plot(t, np.max(np.abs(v) / limits["v_max"][:, None], axis=0), label=label, **line)
        if t.size > 1:
            a = np.abs(np.diff(v, axis=1)) / np.diff(t)[None, :]
            axes[1].plot(t[1:], np.max(a / limits["a_max"][:, None], axis=0), lw=0.8, **line)
        axes[2].plot(t, np.max(np.abs(u) / limits["tau_max"][:, None], axis=0), **line)
        _, q_ref = log_arrays(built, f"{_reference_of(run)}.position", root_context)
        n = min(t.size, q_ref.shape[1])
        error = np.max(np.abs(q_ref[:, :n] - q[:, :n]), axis=0)
        axes[3].semilogy(t[:n], np.maximum(error, 1e-9), label=label, **line)
    t, e = log_arrays(built, "toppra_dynghc.ee.error", root_context)
    axes[3].semilogy(
        t, np.maximum(np.linalg.norm(e, axis=0), 1e-9), "g:", label="DynGHC ‖x̃_ee‖ [m]"
    )
    for ax in axes[:3]:
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("max_j |q̇_j| / v_max,j")
    axes[1].set_ylabel("max_j |q̈_j| / a_max,j")
    axes[2].set_ylabel("max_j |τ_j| / τ_max,j")
    axes[3].set_ylabel("‖q_ref − q‖∞ [rad]")
    axes[3].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[3].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    plans = built.info["plans"]
    fig.suptitle(
        f"LWR through {len(plans['source'].waypoints())} waypoints: toppra "
        f"{plans['duration']:.3f} s (time-optimal, torque ≤ {scenario.limits.torque_scale:g} × "
        f"effort) vs ruckig {plans['ruckig']['duration']:.3f} s (stops at each waypoint)",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(out_dir) / "toppra_motion.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    return {
        "lwr_toppra_motion": ScenarioEntry(
            schema=ToppraMotionScenario,
            filename="lwr_toppra_motion.yaml",
            build=MakeToppraMotionDiagram,
            metrics=toppra_metrics,
            plots=toppra_plots,
            metric_specs=TOPPRA_METRIC_SPECS,
            description="toppra time-optimal LWR motion under v/a/τ limits: eq. 2.12, DynGHC, "
            "vs ruckig",
        ),
    }


SCENARIOS = _scenarios()
