"""Soft-priority scenarios of thesis ch. 3: reaching, force compensation, tracking, switching.

Four scenarios share one schema (:class:`SoftPriorityScenario`, ``kind`` selects the
experiment) and one builder (:func:`MakeSoftPriorityDiagram`):

- ``planar3_reaching`` (sec. 3.2): the planar3 arm reaches a target point (a *goal* = target +
  initial configuration) under GC + 9 objectives with λ_init of Table 3.1a; a goal simulation
  stops at rest, after 4 s, or at once on a joint angle/velocity limit violation, and is scored
  by d_end, t_end and b (eq. 3.4).
- ``coman_force`` (sec. 3.3): COMAN's upper body keeps its posture for 5 s under a smooth random
  force on the right forearm CoM (four DMPs, 10 N average), K = 6 objectives (ME, JM, JALP,
  JALD, JVLP, JVLD; Table 3.2), cost eq. 3.5.
- ``coman_tracking`` (sec. 3.4): the right forearm tip ``ee`` follows a 7 s minimum-jerk 3-D
  trajectory through waypoints, K = 8 objectives (Table 3.3), cost eq. 3.6.
- ``coman_switching`` (sec. 3.5): tracking as above, a disturbance during [3.5, 4.5) s, and the
  policy selector blending from the tracking to the force-compensation priorities and back with
  a hard switch (eq. 3.8) or a sigmoid (eq. 3.9); reports the peak torque rate |dτ/dt| of both.

Diagram (simulation)::

    references (constant / min-jerk) ──ee_*_desired──►┐
    priorities (constant / PolicySelector) ──────────►  SoftPriorityController ──torque──► plant
                                                       ▲                                  │ ▲
                                                       └──────────── state ◄──────────────┘ │
                                          DmpForceSource ──spatial_forces───────────────────┘

The learning helper calls :func:`simulate_goal` (plain data in, plain dict out, never raises
for a failed simulation) from worker processes; goal sets come from
:func:`planar3_training_goals` / :func:`planar3_test_goals`.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.scenario import LoggerConfig
from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.wall_time import AttachWallTimeLimit, CheckWallTimeLimit
from primo.systems.controllers.soft.goal_costs import (
    DisplacementTerm,
    EnergyTerm,
    ReachingScore,
    RegularizationTerm,
    TrackingTerm,
)
from primo.systems.controllers.soft.mixer import (
    PolicySelector,
    SoftPriorityController,
    check_priorities,
)
from primo.systems.controllers.soft.objectives import ObjectiveParameters
from primo.systems.core.errors import ConfigError, PrimoError, UnknownNameError
from primo.systems.core.ports import Connect

KINDS = ("reaching", "force", "tracking", "switching")

# ----------------------------------------------------------------------------------------------
# Schema
# ----------------------------------------------------------------------------------------------


@dataclass
class ControllerConfig:
    """The soft-priority controller: objectives (GC implicit), default λ, parameters."""

    objectives: list[str] = field(default_factory=list)  # learned objectives, in λ order
    priorities: list[float] = field(default_factory=list)  # λ (same order), ≥ 0
    parameters: ObjectiveParameters = field(default_factory=ObjectiveParameters)


@dataclass
class ReachingConfig:
    """Sec. 3.2: one reaching goal, the stop rule and the training/test goal sets."""

    FIELD_RULES: ClassVar[dict] = {  # primo.diagrams.validation
        "train_sectors": ((1, 1000), "angular sectors of the goal set"),
        "test_sectors": ((1, 1000), "angular sectors of the goal set"),
    }

    target: list[float] = field(default_factory=lambda: [0.45, 0.3])  # EE target (ee_axes) [m]
    rest_velocity: float = 0.01  # at rest: max |q̇_i| below this [rad/s] ...
    rest_hold: float = 0.05  # ... for this long [s]
    min_time: float = 0.2  # no rest test before this time (the arm starts at rest) [s]
    converged_distance: float = 0.05  # d_end below this counts as reached [m]
    nominal_q: list[float] = field(default_factory=lambda: [-1.5707963267948966, 0.0, 0.0])
    train_displacements: list[float] = field(default_factory=lambda: [-0.5, 0.5])  # [rad]
    test_displacements: list[float] = field(default_factory=lambda: [-0.25, 0.75])  # [rad]
    target_radius: float = 0.9  # targets lie in the disc of this radius [m] (reach 1 m)
    train_sectors: int = 2  # angular sectors of the right half disc (× 2 rings = 4 targets)
    test_sectors: int = 3  # (× 2 rings = 6 targets; × 8 initial configurations = 48 goals)


@dataclass
class DisturbanceConfig:
    """Sec. 3.3: the DMP force on a frame during a window."""

    # primo.diagrams.validation: a DMP with more basis functions than this is a typo, not a study.
    FIELD_RULES: ClassVar[dict] = {"n_basis": ((1, 1000), "DMP basis functions per axis")}

    enabled: bool = False
    frame: str = "r_forearm_com"  # model frame key of the point of application
    mean_force: float = 10.0  # time-averaged amplitude [N]
    t_start: float = 0.0  # [s]
    t_end: float = 5.0  # [s]
    seed: int = 0  # DMP parameter seed (a goal of coman_force)
    n_basis: int = 10
    weight_std: float = 150.0


@dataclass
class TrajectoryConfig:
    """Sec. 3.4: minimum-jerk segments through waypoints relative to the initial EE position."""

    offsets: list[list[float]] = field(default_factory=list)  # waypoints − x_ee(q0) [m]
    segment_durations: list[float] = field(default_factory=list)  # one per segment [s]
    start_time: float = 0.5  # [s]


@dataclass
class SwitchingConfig:
    """Sec. 3.5: policy selector switching to ``disturbed_priorities`` during the disturbance."""

    disturbed_priorities: list[float] = field(default_factory=list)  # λ_B
    blend: str = "sigmoid"  # "hard" (eq. 3.8) or "sigmoid" (eq. 3.9)
    k: float = 60.0  # sigmoid slope [1/s] (thesis k = 0.06 per 1 ms step)
    compare_blends: bool = True  # metrics/plots also simulate the other blend
    window_margin: float = 0.5  # peak |dτ/dt| is taken in [t_start − m, t_end + m] [s]


@dataclass
class ScoreConfig:
    """Score and cost factors (eqs. 3.4–3.6) and the worst values for failed runs."""

    alpha_distance: float = 15.0  # eq. 3.4 α
    beta_duration: float = 1.0  # eq. 3.4 β
    gamma_energy: float = 0.005  # eq. 3.4 γ
    d_max: float = 2.0  # largest tip–target distance in the 1 m disc [m]
    t_max: float = 4.0  # [s]
    b_max: float = 80.0  # effort limit 20 N·m × t_max [N·m·s]
    alpha_ee: float = 5000.0  # eq. 3.5 α
    beta_q: float = 8000.0  # eq. 3.5 β
    alpha_tracking: float = 25.0  # eq. 3.6 α
    beta_jerk: float = 0.06  # eq. 3.6 β
    gamma_regularization: float = 1.0  # eqs. 3.5/3.6 γ (0 or 1)
    cost_max: float = 1.0e4  # cost of a failed COMAN run


@dataclass
class SoftPriorityScenario:
    """Scenario schema of the chapter-3 experiments."""

    kind: str = "reaching"  # "reaching", "force", "tracking" or "switching"
    model: str = "planar3"  # a registered model name
    duration: float = 4.0  # [s]
    time_step: float = 1e-3  # plant time step [s]; 0 = continuous
    # Continuous plants only: Drake integrator name ("" = Drake's default, error-controlled
    # RK3) and its step: the fixed step of a fixed-step integrator such as
    # "semi_explicit_euler" (the control period of a sampled controller), else the max step.
    integrator: str = ""
    integrator_step: float = 1e-3  # [s]
    initial_q: list[float] = field(default_factory=list)  # [rad]; empty = model default
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reaching: ReachingConfig = field(default_factory=ReachingConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    switching: SwitchingConfig = field(default_factory=SwitchingConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    stop_on_limits: bool = True  # stop at once on a joint angle/velocity limit violation
    seed: int = 0  # random seed (goal sets use no randomness; the DMP seed is its own)


# ----------------------------------------------------------------------------------------------
# Goal sets (sec. 3.2, Fig. 3.1)
# ----------------------------------------------------------------------------------------------


def reaching_targets(radius: float, rings: int, sectors: int) -> np.ndarray:
    """Targets (y, z) [m] spread equally over the area of the right half disc (y ≥ 0).

    The half disc of ``radius`` is cut into ``rings`` annuli of equal area (boundaries
    r_k = R √(k/rings)) and each annulus into ``sectors`` equal angular sectors of the angles
    (−90°, 90°) from +y; a target sits in each cell at the area-median radius
    √((r_in² + r_out²)/2) and the mid angle. The planar3 arm under gravity is mirror-symmetric
    about the vertical axis, so the right half disc covers all targets (the thesis "exploited
    symmetry to reduce the number of targets").
    """
    targets = []
    for k in range(rings):
        r_in, r_out = radius * math.sqrt(k / rings), radius * math.sqrt((k + 1) / rings)
        r = math.sqrt((r_in**2 + r_out**2) / 2)
        for s in range(sectors):
            angle = -math.pi / 2 + (s + 0.5) * math.pi / sectors
            targets.append((r * math.cos(angle), r * math.sin(angle)))
    return np.array(targets)


def _goal_set(reaching: ReachingConfig, displacements, sectors: int) -> list[dict]:
    nominal = np.asarray(reaching.nominal_q, dtype=float)
    grids = np.meshgrid(*([np.asarray(displacements, dtype=float)] * nominal.size), indexing="ij")
    deltas = np.stack([g.ravel() for g in grids], axis=1)
    goals = []
    for target in reaching_targets(reaching.target_radius, 2, sectors):
        for delta in deltas:
            goals.append({"target": target.tolist(), "initial_q": (nominal + delta).tolist()})
    return goals


def planar3_training_goals(config) -> list[dict]:
    """The 32 training goals of Fig. 3.1b: 4 targets × 2³ initial joint displacements.

    Targets: :func:`reaching_targets` with 2 rings × ``train_sectors`` (2) sectors; initial
    configurations: ``nominal_q`` + δ with δ_i ∈ ``train_displacements`` for each joint (the
    thesis: "two different joint angle displacements for each joint"), starting at rest.
    """
    scenario = _as_scenario(config)
    r = scenario.reaching
    return _goal_set(r, r.train_displacements, r.train_sectors)


def planar3_test_goals(config) -> list[dict]:
    """The 48 test goals of Fig. 3.1c: 6 new targets × 2³ new initial displacements.

    Targets: 2 rings × ``test_sectors`` (3) sectors (none coincides with a training target);
    displacements δ_i ∈ ``test_displacements``.
    """
    scenario = _as_scenario(config)
    r = scenario.reaching
    return _goal_set(r, r.test_displacements, r.test_sectors)


# ----------------------------------------------------------------------------------------------
# Builder
# ----------------------------------------------------------------------------------------------


def _as_scenario(config) -> SoftPriorityScenario:
    """A SoftPriorityScenario from itself or from a plain dict (e.g. in a worker process)."""
    if isinstance(config, SoftPriorityScenario):
        return config
    if isinstance(config, dict):
        import yaml

        from primo.diagrams.config import load_config

        return load_config(SoftPriorityScenario, text=yaml.safe_dump(config))
    raise ConfigError(f"expected a SoftPriorityScenario or a dict, got {type(config).__name__}")


def scenario_to_dict(scenario: SoftPriorityScenario) -> dict:
    """The scenario as plain data (picklable, YAML-able) for :func:`simulate_goal`."""
    return dataclasses.asdict(scenario)


def with_goal(scenario: SoftPriorityScenario, lam=None, goal: dict | None = None):
    """A copy of ``scenario`` with priorities ``lam`` and a goal applied.

    Goal keys: ``target`` and ``initial_q`` (reaching), ``seed`` (the disturbance seed).

    Raises:
        ConfigError: an unknown goal key.
    """
    scenario = dataclasses.replace(
        scenario,
        controller=dataclasses.replace(scenario.controller),
        reaching=dataclasses.replace(scenario.reaching),
        disturbance=dataclasses.replace(scenario.disturbance),
    )
    if lam is not None:
        scenario.controller.priorities = [float(v) for v in np.asarray(lam).reshape(-1)]
    for key, value in (goal or {}).items():
        if key == "target":
            scenario.reaching.target = [float(v) for v in value]
        elif key == "initial_q":
            scenario.initial_q = [float(v) for v in value]
        elif key == "seed":
            scenario.disturbance.seed = int(value)
        else:
            raise ConfigError(f"unknown goal key {key!r} (target, initial_q, seed)", key=key)
    return scenario


def _check_scenario(scenario: SoftPriorityScenario, plant) -> np.ndarray:
    if scenario.kind not in KINDS:
        raise UnknownNameError("scenario kind", scenario.kind, KINDS)
    if not scenario.duration > 0:
        raise ConfigError(f"duration must be > 0 [s], got {scenario.duration}", key="duration")
    nq = plant.num_positions()
    q0 = np.asarray(scenario.initial_q, dtype=float) if scenario.initial_q else None
    if q0 is None:
        q0 = plant.GetDefaultPositions()
    if q0.shape != (nq,) or not np.all(np.isfinite(q0)):
        raise ConfigError(
            f"initial_q must have {nq} finite entries", key="initial_q", value=scenario.initial_q
        )
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    if np.any(q0 < lower) or np.any(q0 > upper):
        raise ConfigError(
            f"initial_q = {q0.tolist()} is outside the joint limits",
            key="initial_q",
            value=q0.tolist(),
        )
    point = scenario.controller.parameters.ee_point
    if len(point) not in (0, 3):
        raise ConfigError(
            f"controller.parameters.ee_point must be empty (the frame origin) or p_FoP_F, "
            f"3 entries [m]; got {point}",
            key="controller.parameters.ee_point",
            value=point,
        )
    return q0


def _resolved_parameters(scenario, ctrl_model) -> ObjectiveParameters:
    params = dataclasses.replace(scenario.controller.parameters)
    params.ee_frame = ctrl_model.frame(params.ee_frame).name()
    return params


def _ee_position(ctrl_model, params: ObjectiveParameters, q: np.ndarray) -> np.ndarray:
    """x_ee(q) of the EE task (the selected axes) on the controller model [m]."""
    from primo.systems.controllers.soft.objectives import make_ee_task
    from primo.systems.dynamics.model_terms import ModelTerms

    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    task = make_ee_task(plant, params)
    return ModelTerms(plant, context).position(task.frame, task.p_FoP_F)[task.rows]


def _trajectory_waypoints(scenario, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    trajectory = scenario.trajectory
    offsets = np.asarray(trajectory.offsets, dtype=float)
    if offsets.ndim != 2 or offsets.shape[1] != x0.size or offsets.shape[0] < 1:
        raise ConfigError(
            f"trajectory.offsets must be a list of {x0.size}-vectors",
            key="trajectory.offsets",
            value=trajectory.offsets,
        )
    waypoints = np.vstack([x0, x0 + offsets])
    durations = np.asarray(trajectory.segment_durations, dtype=float)
    if durations.shape != (waypoints.shape[0] - 1,) or not np.all(durations > 0):
        raise ConfigError(
            f"trajectory.segment_durations needs {waypoints.shape[0] - 1} positive entries",
            key="trajectory.segment_durations",
            value=trajectory.segment_durations,
        )
    return waypoints, durations


def _add_min_jerk_path(builder, waypoints: np.ndarray, durations: np.ndarray, t0: float):
    """Position/velocity/acceleration ports of min-jerk segments through ``waypoints``.

    Each segment k is a MinimumJerkSource from w_k to w_{k+1} starting at t0 + Σ_{j<k} T_j; it
    holds w_k before and w_{k+1} after its interval, so x(t) = Σ_k x_k(t) − Σ_{k≥1} w_k and the
    velocities and accelerations are plain sums.
    """
    from primo.systems.sources.trajectories import MinimumJerkSource_

    n_seg = durations.size
    m = waypoints.shape[1]
    starts = t0 + np.r_[0.0, np.cumsum(durations)[:-1]]
    segments = []
    for k in range(n_seg):
        source = builder.AddSystem(
            MinimumJerkSource_[float](waypoints[k], waypoints[k + 1], durations[k], starts[k])
        )
        source.set_name(f"min_jerk_{k}")
        segments.append(source)
    outputs = {}
    for kind in ("position", "velocity", "acceleration"):
        extra = 1 if (kind == "position" and n_seg > 1) else 0
        adder = builder.AddSystem(Adder(n_seg + extra, m))
        adder.set_name(f"ee_{kind}_sum")
        for k, source in enumerate(segments):
            Connect(builder, source.GetOutputPort(kind), adder.get_input_port(k))
        if extra:
            offset = builder.AddSystem(ConstantVectorSource(-waypoints[1:-1].sum(axis=0)))
            offset.set_name("ee_position_offset")
            Connect(builder, offset.get_output_port(), adder.get_input_port(n_seg))
        outputs[kind] = adder.get_output_port()
    return outputs


def _constant(builder, name: str, value) -> object:
    source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
    source.set_name(name)
    return source.get_output_port()


SETTLE_TIME = 10.0  # [s] simulated before the equilibrium search of a linearization build


def _settle(scenario: SoftPriorityScenario, q0: np.ndarray) -> np.ndarray:
    """Q after simulating the undisturbed closed loop for SETTLE_TIME from q0.

    Uses the linearization's references: the reaching target, or the start EE position held
    (tracking/switching are simulated as a hold, with λ of the controller). Falls back to q0
    when the run fails.
    """
    kind = scenario.kind if scenario.kind == "reaching" else "force"
    settle = dataclasses.replace(
        scenario,
        kind=kind,
        duration=SETTLE_TIME,
        initial_q=[float(v) for v in q0],
        stop_on_limits=False,
        disturbance=dataclasses.replace(scenario.disturbance, enabled=False),
        reaching=dataclasses.replace(scenario.reaching, rest_velocity=1e-9),
        logger=dataclasses.replace(scenario.logger, rerun=False),
    )
    built = MakeSoftPriorityDiagram(settle, log_signals=("state",))
    simulator, error = run_built(built, settle)
    if error:
        return q0
    q = built.plant.GetPositions(built.plant.GetMyContextFromRoot(simulator.get_context()))
    return np.asarray(q, dtype=float) if np.all(np.isfinite(q)) else q0


def _find_equilibrium(controller, plant, q_guess: np.ndarray, references: dict) -> np.ndarray:
    """The rest configuration q of the closed loop: τ_ctrl(q, 0) + τ_g(q) = 0 (least squares)."""
    from scipy.optimize import least_squares, root

    from primo.systems.core.ports import FixInput

    context = controller.CreateDefaultContext()
    for name, value in references.items():
        FixInput(controller.GetInputPort(name), context, value)
    plant_context = plant.CreateDefaultContext()
    nv = plant.num_velocities()

    def residual(q):
        FixInput(controller.get_state_input_port(), context, np.r_[q, np.zeros(nv)])
        plant.SetPositions(plant_context, q)
        tau = controller.get_torque_output_port().Eval(context)
        return tau + plant.CalcGravityGeneralizedForces(plant_context)

    lower = np.maximum(plant.GetPositionLowerLimits(), q_guess - 2 * np.pi)
    upper = np.minimum(plant.GetPositionUpperLimits(), q_guess + 2 * np.pi)
    q_guess = np.clip(q_guess, lower, upper)  # a settled continuous run may pass a limit
    result = least_squares(residual, q_guess, bounds=(lower, upper), xtol=1e-15, ftol=1e-15)
    candidates = [result.x]
    # Polish with a Newton-type root finder (the valley of ½‖g‖² can stall least squares).
    candidates.append(root(residual, result.x, method="hybr", options={"xtol": 1e-14}).x)
    # Minimum-norm Gauss-Newton steps: the rest configurations of ME form valleys (e.g. a
    # waist yaw that barely changes ‖g‖), where the residual's Jacobian is nearly singular
    # and hybr stalls; the pseudo-inverse step moves to the nearest point of the valley.
    candidates.append(_gauss_newton(residual, min(candidates, key=lambda q: _inf(residual(q)))))
    return min(candidates, key=lambda q: _inf(residual(q)))


def _inf(r) -> float:
    return float(np.max(np.abs(r), initial=0.0))


def _gauss_newton(residual, q, *, iterations: int = 50, step: float = 1e-7) -> np.ndarray:
    """Q ← q − J⁺ r(q) with a central-difference Jacobian, while the residual decreases."""
    r = residual(q)
    for _ in range(iterations):
        if _inf(r) < 1e-13:
            break
        J = np.empty((r.size, q.size))
        for i in range(q.size):
            dq = np.zeros(q.size)
            dq[i] = step
            J[:, i] = (residual(q + dq) - residual(q - dq)) / (2 * step)
        delta = np.linalg.lstsq(J, r, rcond=1e-10)[0]
        for scale in (1.0, 0.5, 0.25, 0.125):
            trial = q - scale * delta
            r_trial = residual(trial)
            if _inf(r_trial) < _inf(r):
                q, r = trial, r_trial
                break
        else:
            break
    return q


def MakeSoftPriorityDiagram(
    scenario: SoftPriorityScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    log_signals=None,
) -> BuiltDiagram:
    """Builds the closed loop of a chapter-3 scenario (see the module docstring).

    Args:
        scenario: the typed scenario (``kind`` selects reaching/force/tracking/switching).
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: build the continuous loop with constant references and priorities, no
            disturbance, about the rest configuration found from ``initial_q`` (for ``primo
            linearize``).
        log_signals: names of the signals to log (``None``: all of state, torque,
            weighted_torques, regularization, priorities, acceleration and the references);
            goal simulations log only what their score needs.

    Raises:
        ConfigError, UnknownNameError, PortSizeError, NegativePriorityError: inconsistent
            scenario values (all checked before a simulation can start).
    """
    builder = DiagramBuilder()
    time_step = 0.0 if linearization else scenario.time_step
    with_geometry = rerun_path is not None and scenario.logger.rerun and not linearization
    if with_geometry:
        sim = models.load(scenario.model, builder=builder, time_step=time_step)
    else:  # no viewer: a plant without SceneGraph (no geometry updates per step)
        sim = models.load(scenario.model, time_step=time_step)
        builder.AddSystem(sim.plant)
    ctrl_model = models.load(scenario.model)
    plant = sim.plant
    q0 = _check_scenario(scenario, plant)
    nq, nv = plant.num_positions(), plant.num_velocities()
    config = scenario.controller
    params = _resolved_parameters(scenario, ctrl_model)
    controller = builder.AddSystem(
        SoftPriorityController(ctrl_model.plant, config.objectives, config.priorities, params)
    )
    K = len(config.objectives)
    lam = controller.default_priorities()
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    has_ee = bool({"EEP", "EED"} & set(config.objectives))
    kind = scenario.kind
    info = {"kind": kind, "objective_names": controller.objective_names(), "priorities": lam}

    # End-effector references.
    ee_ports = {}
    m = len(params.ee_axes)
    x_start = _ee_position(ctrl_model, params, q0)
    info["ee_start"] = x_start
    if has_ee:
        if kind == "reaching" or linearization:
            target = np.asarray(scenario.reaching.target if kind == "reaching" else x_start)
            if target.shape != (m,):
                raise ConfigError(
                    f"reaching.target must have {m} entries (ee_axes {params.ee_axes!r})",
                    key="reaching.target",
                    value=scenario.reaching.target,
                )
            ee_ports = {
                "position": _constant(builder, "ee_target", target),
                "velocity": _constant(builder, "ee_velocity_zero", np.zeros(m)),
                "acceleration": _constant(builder, "ee_acceleration_zero", np.zeros(m)),
            }
            info["ee_target"] = target
            info["ee_target_source"] = ee_ports["position"].get_system()
        elif kind in ("tracking", "switching"):
            waypoints, durations = _trajectory_waypoints(scenario, x_start)
            ee_ports = _add_min_jerk_path(
                builder, waypoints, durations, scenario.trajectory.start_time
            )
            info["waypoints"] = waypoints
        else:  # an EE objective without a trajectory holds the start position
            ee_ports = {
                "position": _constant(builder, "ee_hold", x_start),
                "velocity": _constant(builder, "ee_velocity_zero", np.zeros(m)),
                "acceleration": _constant(builder, "ee_acceleration_zero", np.zeros(m)),
            }
        for name, port in ee_ports.items():
            Connect(builder, port, controller.GetInputPort(f"ee_{name}_desired"))
        info["ee_reference_ports"] = ee_ports

    # Priorities.
    disturbance = scenario.disturbance
    if kind == "switching" and not linearization:
        switching = scenario.switching
        lam_b = check_priorities(
            switching.disturbed_priorities,
            K,
            system="policy_selector",
            port="switching.disturbed_priorities",
        )
        selector = builder.AddSystem(
            PolicySelector(
                lam,
                [(disturbance.t_start, lam_b), (disturbance.t_end, lam)],
                switching.blend,
                switching.k,
            )
        )
        priorities_port = selector.get_priorities_output_port()
        info["blend"] = switching.blend
    else:
        priorities_port = _constant(builder, "priorities", lam)
        info["priorities_source"] = priorities_port.get_system()
    Connect(builder, priorities_port, controller.get_priorities_input_port())

    # Disturbance.
    force_source = None
    if disturbance.enabled and not linearization:
        from primo.systems.sources.disturbances import DmpForceSource

        force_source = builder.AddSystem(
            DmpForceSource(
                plant,
                sim.frame(disturbance.frame).name(),
                mean_force=disturbance.mean_force,
                t_start=disturbance.t_start,
                t_end=disturbance.t_end,
                seed=disturbance.seed,
                n_basis=disturbance.n_basis,
                weight_std=disturbance.weight_std,
            )
        )
        builder.Connect(
            force_source.GetOutputPort("spatial_forces"),
            plant.get_applied_spatial_force_input_port(),
        )
        info["disturbance_window"] = (disturbance.t_start, disturbance.t_end)

    loggers = {}
    equilibrium = None
    if not linearization:
        stop_rules = builder.AddSystem(
            StopRules(
                plant,
                check_limits=scenario.stop_on_limits,
                rest=scenario.reaching if kind == "reaching" else None,
            )
        )
        Connect(builder, plant.get_state_output_port(), stop_rules.get_state_input_port())
        info["stop_rules"] = stop_rules
    if linearization:
        references = {}
        if has_ee:
            references = {
                "ee_position_desired": info["ee_target"],
                "ee_velocity_desired": np.zeros(m),
                "ee_acceleration_desired": np.zeros(m),
            }
        float_controller = SoftPriorityController(
            ctrl_model.plant, config.objectives, config.priorities, params
        )
        # The static balance has spurious roots (e.g. planar3 stretched away from its target,
        # where Jᵀ F = 0): start the search from where the closed loop comes to rest.
        q_settled = _settle(scenario, q0)
        q_eq = _find_equilibrium(float_controller, ctrl_model.plant, q_settled, references)
        equilibrium = np.r_[q_eq, np.zeros(nv)]
    else:
        period = scenario.logger.signal_period
        ports = {
            "state": plant.get_state_output_port(),
            "torque": controller.get_torque_output_port(),
            "weighted_torques": controller.get_weighted_torques_output_port(),
            "regularization": controller.get_regularization_output_port(),
            "priorities": priorities_port,
            "acceleration": plant.get_generalized_acceleration_output_port(),
        }
        if has_ee:
            ports["ee_position_desired"] = ee_ports["position"]
        if force_source is not None:
            ports["force"] = force_source.GetOutputPort("force")
        for name, port in ports.items():
            if log_signals is None or name in log_signals:
                loggers[name] = LogVectorOutput(port, builder, period)
        if rerun_path is not None and scenario.logger.rerun:
            from primo.systems.recording.rerun_logger import AddRerunLogger

            names = controller.objective_names()
            joints = [f"v{j}" for j in range(nv)]
            extra = {
                "priorities": list(config.objectives),
                "weighted_torques": [f"{o}.{j}" for o in names for j in joints],
                "regularization": ["sum_lambda_norm_tau"],
            }
            if has_ee:
                extra["ee_position_desired"] = [f"ee_{a}" for a in params.ee_axes]
            if force_source is not None:
                extra["force"] = ["Fx", "Fy", "Fz"]
            rerun = AddRerunLogger(
                builder,
                plant,
                sim.scene_graph,
                path=rerun_path,
                extra_ports=extra,
                **scenario.logger.rerun_options(),
            )
            Connect(builder, controller.get_torque_output_port(), rerun.GetInputPort("torque"))
            for name in extra:
                Connect(builder, ports[name], rerun.GetInputPort(name))
            loggers["rerun"] = rerun

    diagram = builder.Build()
    diagram.set_name(f"soft_priority_{kind}")
    info["ctrl_model"] = ctrl_model
    info["ee_parameters"] = params
    info["nq"] = nq
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=None if linearization else q0,
        equilibrium=equilibrium,
        info=info,
        integrator=(
            (scenario.integrator, scenario.integrator_step)
            if scenario.integrator and scenario.time_step == 0 and not linearization
            else None
        ),
    )


# ----------------------------------------------------------------------------------------------
# Simulation with the stop rules
# ----------------------------------------------------------------------------------------------


class StopRules(LeafSystem):
    """Ends a run early: at a joint angle/velocity limit violation (a failure) or at rest.

    A per-step publish event reads the plant state and returns ``ReachedTermination`` (which
    makes ``Simulator.AdvanceTo`` return) when

    - the state is non-finite, or (``check_limits``) some q_i ∉ [q⁻_i, q⁺_i] or q̇_i ∉
      [q̇⁻_i, q̇⁺_i] — recorded as ``failed`` with a ``reason``;
    - (``rest`` given) t ≥ min_time and max_i |q̇_i| < rest_velocity for rest_hold seconds —
      recorded as ``at_rest``.

    The outcome lives on the system object (one simulation per diagram).

    .. pydrake_system::

        name: StopRules
        input_ports:
        - state
    """

    def __init__(self, plant, *, check_limits: bool, rest: ReachingConfig | None):
        super().__init__()
        self.set_name("stop_rules")
        self._nq = plant.num_positions()
        self._q_lower, self._q_upper = (
            plant.GetPositionLowerLimits(),
            plant.GetPositionUpperLimits(),
        )
        self._v_lower, self._v_upper = (
            plant.GetVelocityLowerLimits(),
            plant.GetVelocityUpperLimits(),
        )
        self._check_limits = check_limits
        # One comparison per step on the stacked state (NaN fails it too); the diagnosis
        # below only runs when it fails.
        infinite = np.full(plant.num_multibody_states(), np.inf)
        self._x_lower = np.r_[self._q_lower, self._v_lower] if check_limits else -infinite
        self._x_upper = np.r_[self._q_upper, self._v_upper] if check_limits else infinite
        self._rest = rest
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclarePerStepPublishEvent(self._check)
        self.reset()

    def reset(self) -> None:
        """Clears the recorded outcome."""
        self.failed, self.reason, self.at_rest, self._rest_since = False, "", False, None

    def get_state_input_port(self):
        """Input ``state`` (nq + nv)."""
        return self._state

    def _stop(self, reason: str, failed: bool):
        self.failed, self.reason = failed, reason
        return EventStatus.ReachedTermination(self, reason)

    def _check(self, context):
        t = context.get_time()
        x = self._state.Eval(context)
        q, v = x[: self._nq], x[self._nq :]
        if ((x >= self._x_lower) & (x <= self._x_upper)).all():
            return self._check_rest(t, v)
        if not np.all(np.isfinite(x)):
            return self._stop(f"non-finite state at t = {t:.4f} s", True)
        if self._check_limits:
            bad_q = np.flatnonzero((q < self._q_lower) | (q > self._q_upper))
            if bad_q.size:
                return self._stop(
                    f"joint angle limit violated at {bad_q.tolist()}, t = {t:.4f} s", True
                )
            bad_v = np.flatnonzero((v < self._v_lower) | (v > self._v_upper))
            if bad_v.size:
                return self._stop(
                    f"joint velocity limit violated at {bad_v.tolist()}, t = {t:.4f} s", True
                )
        return self._check_rest(t, v)

    def _check_rest(self, t: float, v: np.ndarray):
        rest = self._rest
        if rest is not None and t >= rest.min_time:
            if np.abs(v).max() < rest.rest_velocity:
                self._rest_since = t if self._rest_since is None else self._rest_since
                if t - self._rest_since >= rest.rest_hold:
                    self.at_rest = True
                    return self._stop("at rest", False)
            else:
                self._rest_since = None
        return EventStatus.DidNothing()


def run_built(built: BuiltDiagram, scenario: SoftPriorityScenario):
    """Simulates ``built`` (its StopRules may end it early); returns (simulator, error message).

    Errors raised inside the simulation (non-finite inputs/torques, solver failures) end the run
    and are returned as a message instead of propagating.
    """
    return run_built_in(built, scenario, built.diagram.CreateDefaultContext())


def run_built_in(built: BuiltDiagram, scenario: SoftPriorityScenario, context):
    """:func:`run_built` from a given root ``context`` (its plant state is overwritten)."""
    simulator = Simulator(built.diagram, context)
    built.configure_integrator(simulator)
    built.set_initial_state(context)
    stop_rules = built.info.get("stop_rules")
    if stop_rules is not None:
        stop_rules.reset()
    error = ""
    AttachWallTimeLimit(simulator, built.diagram)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.duration)
    except (PrimoError, RuntimeError, ArithmeticError, ValueError) as exc:
        CheckWallTimeLimit(simulator.get_context().get_time())  # a batch timeout, not a failure
        error = f"{type(exc).__name__}: {exc}"
    built.info["error"] = error
    return simulator, error


def _log(built, name: str, root_context):
    log = built.loggers[name].FindLog(root_context)
    return np.asarray(log.sample_times()), np.asarray(log.data())


def _ee_series(built, q: np.ndarray, v: np.ndarray, vdot: np.ndarray | None = None):
    """x, ẋ (and ẍ when v̇ is given) of the EE task point over samples (columns) [m, m/s, m/s²]."""
    from primo.systems.controllers.soft.objectives import make_ee_task
    from primo.systems.dynamics.model_terms import ModelTerms

    ctrl_model = built.info["ctrl_model"]
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    task = make_ee_task(plant, built.info["ee_parameters"])
    terms = ModelTerms(plant, context)
    xs, xds, xdds = [], [], []
    for k in range(q.shape[1]):
        plant.SetPositionsAndVelocities(context, np.r_[q[:, k], v[:, k]])
        J = terms.jacobian_translational(task.frame, task.p_FoP_F)[task.rows]
        xs.append(terms.position(task.frame, task.p_FoP_F)[task.rows])
        xds.append(J @ v[:, k])
        if vdot is not None:
            bias = terms.jdot_v_translational(task.frame, task.p_FoP_F)[task.rows]
            xdds.append(J @ vdot[:, k] + bias)
    out = (np.array(xs).T, np.array(xds).T)
    return out + (np.array(xdds).T,) if vdot is not None else out


def _full_ee_series(built, q: np.ndarray, frame_key: str = "ee"):
    """World position of a model frame over samples (3 × samples) [m]."""
    ctrl_model = built.info["ctrl_model"]
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    frame = ctrl_model.frame(frame_key)
    out = []
    for k in range(q.shape[1]):
        plant.SetPositions(context, q[:, k])
        out.append(frame.CalcPoseInWorld(context).translation())
    return np.array(out).T


def goal_components(built, scenario, root_context, error: str = "") -> dict:
    """Score components of one finished goal simulation (plain floats/bools/str).

    - reaching: ``d_end`` ‖x_ee(t_end) − target‖ [m], ``t_end`` [s], ``b`` = ∫ Σ_j |τ_j| dt / D
      [N·m·s], ``converged`` (at rest within ``converged_distance``);
    - force (eq. 3.5): ``ee_term`` = Σ_t α ‖x(t) − x(t−1)‖ Δt, ``q_term`` = Σ_t β/D ‖q(t) −
      q(t−1)‖ Δt, ``reg_term`` = Σ_t 1/D Σ_i λ_i ‖τ_i(t)‖ Δt, ``cost`` = ee + q + γ reg;
    - tracking/switching (eq. 3.6): ``tracking_term`` = Σ_t α ‖x_des − x‖ Δt, ``jerk_term`` =
      Σ_t β/D ‖ẍ(t) − ẍ(t−1)‖ Δt, ``reg_term`` as above, ``cost`` = tracking + jerk + γ reg;

    with Δt the logging period (the costs c(t) are integrated over time) and D = nv; every kind
    also gives ``failed``, ``reason`` and ``t_end``.
    """
    t, x = _log(built, "state", root_context)
    nq = built.info["nq"]
    D = built.plant.num_velocities()
    q, v = x[:nq], x[nq:]
    monitor = built.info.get("stop_rules")
    failed = bool(error) or (monitor is not None and monitor.failed)
    reason = error or (monitor.reason if monitor is not None else "")
    if not np.all(np.isfinite(x)):
        failed, reason = True, reason or "non-finite state"
    result = {"failed": failed, "reason": reason, "t_end": float(t[-1]) if t.size else 0.0}
    score = scenario.score
    if t.size < 2:  # the run ended (failed) before a second sample: worst values
        result.update(failed=True, reason=reason or "no samples")
        if scenario.kind == "reaching":
            result.update(d_end=score.d_max, b=0.0, at_rest=False, converged=False)
            result["score"] = reaching_score(result, score)
        else:
            result["cost"] = score.cost_max
        return result
    dt = float(np.median(np.diff(t)))
    _, u = _log(built, "torque", root_context)
    kind = scenario.kind
    reg_term = 0.0
    if kind != "reaching":
        _, reg = _log(built, "regularization", root_context)
        reg_term = RegularizationTerm(reg[0], dt, D)
    finite = np.all(np.isfinite(x), axis=0)
    if kind == "reaching":
        k_end = int(np.flatnonzero(finite)[-1])
        x_ee, _ = _ee_series(built, q[:, k_end : k_end + 1], v[:, k_end : k_end + 1])
        target = np.asarray(built.info["ee_target"])
        d_end = float(np.linalg.norm(x_ee[:, 0] - target))
        b = EnergyTerm(u[:, : k_end + 1], dt, D)
        at_rest = monitor is not None and monitor.at_rest
        result.update(
            d_end=d_end,
            t_end=float(t[k_end]),
            b=b,
            at_rest=bool(at_rest),
            converged=bool(at_rest and d_end <= scenario.reaching.converged_distance),
        )
        result["score"] = reaching_score(result, score)
        return result
    if kind == "force":
        x_ee = _full_ee_series(built, q)
        ee_term = DisplacementTerm(x_ee, dt, score.alpha_ee)
        q_term = DisplacementTerm(q, dt, score.beta_q / D)
        result.update(ee_term=ee_term, q_term=q_term, reg_term=reg_term)
        result["cost"] = ee_term + q_term + score.gamma_regularization * reg_term
        if failed:
            result["cost"] = score.cost_max
        return result
    # tracking / switching
    _, a = _log(built, "acceleration", root_context)
    _, x_des = _log(built, "ee_position_desired", root_context)
    x_ee, _, xdd = _ee_series(built, q, v, a)
    n = min(x_ee.shape[1], x_des.shape[1])
    error_norm = np.linalg.norm(x_des[:, :n] - x_ee[:, :n], axis=0)
    tracking_term = TrackingTerm(error_norm, dt, score.alpha_tracking)
    jerk_term = DisplacementTerm(xdd, dt, score.beta_jerk / D)
    result.update(
        tracking_term=tracking_term,
        jerk_term=jerk_term,
        reg_term=reg_term,
        tracking_error_max=float(error_norm.max()),
        tracking_error_rms=float(np.sqrt(np.mean(error_norm**2))),
    )
    result["cost"] = tracking_term + jerk_term + score.gamma_regularization * reg_term
    if failed:
        result["cost"] = score.cost_max
    return result


def reaching_score(result: dict, score: ScoreConfig) -> float:
    """Goal score s = −α d_end − β t_end − γ b (eq. 3.4) with the thesis' special cases.

    A failed run (limit violation) gets the worst score −α d_max − β t_max − γ b_max; a run that
    did not converge (not at rest near the target by t_max) uses d_end = d_max.
    """
    weights = dict(alpha=score.alpha_distance, beta=score.beta_duration, gamma=score.gamma_energy)
    if result["failed"]:
        return ReachingScore(score.d_max, score.t_max, score.b_max, **weights)
    d = result["d_end"] if result.get("converged") else score.d_max
    return ReachingScore(d, result["t_end"], result["b"], **weights)


def simulate_goal(config, lam, goal: dict | None = None) -> dict:
    """One goal simulation for the learning helper: build (once), simulate, score components.

    The diagram is built once per worker process and (scenario, disturbance seed) and reused:
    each goal gets a fresh context in which the priorities and the reaching target (constant
    sources) and the initial configuration are set (:func:`_cached_goal_diagram`).

    Args:
        config: the scenario as a :class:`SoftPriorityScenario` or plain dict
            (:func:`scenario_to_dict`); logging to rerun is off.
        lam: the K priorities (list of floats, configured objective order, GC excluded).
        goal: ``{"target": [y, z], "initial_q": [...]}`` (reaching), ``{"seed": s}`` (force:
            the disturbance), or ``{}``.

    Returns:
        The dict of :func:`goal_components` plus ``wall_time`` [s]. A failed simulation (limit
        violation, non-finite state, a solver error) returns ``failed=True`` and a ``reason``;
        only invalid configurations (ConfigError & co., raised before simulating) propagate.

    Raises:
        ConfigError: an unknown goal key, initial_q outside the limits.
        NegativePriorityError, PortSizeError: bad priorities.
    """
    import time

    start = time.perf_counter()
    base = _parsed_scenario(config)
    scenario = with_goal(base, lam, goal)
    scenario.logger = dataclasses.replace(scenario.logger, rerun=False)
    K = len(scenario.controller.objectives)
    lam = check_priorities(scenario.controller.priorities, K, system="soft_priority")
    built = _cached_goal_diagram(scenario)
    q0 = _check_scenario(scenario, built.plant)
    context = built.diagram.CreateDefaultContext()
    info = built.info
    if scenario.kind != "switching":
        source = info["priorities_source"]
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
            lam
        )
    info["priorities"] = lam
    if "ee_target_source" in info and scenario.kind == "reaching":
        target = np.asarray(scenario.reaching.target, dtype=float)
        if target.shape != info["ee_target"].shape:
            raise ConfigError(
                f"reaching.target must have {info['ee_target'].size} entries",
                key="reaching.target",
                value=scenario.reaching.target,
            )
        source = info["ee_target_source"]
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
            target
        )
        info["ee_target"] = target
    built.initial_q = q0
    simulator, error = run_built_in(built, scenario, context)
    result = goal_components(built, scenario, simulator.get_context(), error)
    result["wall_time"] = time.perf_counter() - start
    return result


_PARSED: dict = {}


def _parsed_scenario(config) -> SoftPriorityScenario:
    """:func:`_as_scenario` with the dict → dataclass parse cached per process."""
    if isinstance(config, SoftPriorityScenario):
        return config
    import json

    key = json.dumps(config, sort_keys=True, default=str) if isinstance(config, dict) else None
    if key is None:
        return _as_scenario(config)
    if key not in _PARSED:
        if len(_PARSED) > 16:
            _PARSED.clear()
        _PARSED[key] = _as_scenario(config)
    return _PARSED[key]


_GOAL_DIAGRAMS: dict = {}
# The signals each kind's score (goal_components) reads.
GOAL_SIGNALS = {
    "reaching": ("state", "torque"),
    "force": ("state", "torque", "regularization"),
    "tracking": ("state", "torque", "regularization", "acceleration", "ee_position_desired"),
    "switching": ("state", "torque", "regularization", "acceleration", "ee_position_desired"),
}
_GOAL_DIAGRAMS_SIZE = 4


def _cached_goal_diagram(scenario: SoftPriorityScenario) -> BuiltDiagram:
    """The goal diagram of ``scenario``, built once per process (small LRU cache).

    The key is the scenario with the per-goal values (priorities, reaching target, initial
    configuration) blanked: those are set per context; everything else (e.g. the disturbance
    seed, baked into the DMP source) selects its own diagram.
    """
    import json

    keyed = dataclasses.replace(
        scenario,
        initial_q=[],
        controller=dataclasses.replace(
            scenario.controller, priorities=[1.0] * len(scenario.controller.objectives)
        ),
        reaching=dataclasses.replace(scenario.reaching, target=[]),
    )
    if scenario.kind == "switching":  # λ_A is baked into the policy selector
        keyed.controller.priorities = list(scenario.controller.priorities)
    key = json.dumps(dataclasses.asdict(keyed), sort_keys=True)
    built = _GOAL_DIAGRAMS.pop(key, None)
    if built is None:
        build_scenario = dataclasses.replace(
            keyed, initial_q=list(scenario.initial_q), reaching=scenario.reaching
        )
        build_scenario.controller = dataclasses.replace(
            keyed.controller, priorities=list(scenario.controller.priorities)
        )
        built = MakeSoftPriorityDiagram(build_scenario, log_signals=GOAL_SIGNALS[scenario.kind])
        while len(_GOAL_DIAGRAMS) >= _GOAL_DIAGRAMS_SIZE:
            _GOAL_DIAGRAMS.pop(next(iter(_GOAL_DIAGRAMS)))
    _GOAL_DIAGRAMS[key] = built  # most recently used last
    return built


def simulate_planar3_goal(config, lam, goal: dict) -> dict:
    """:func:`simulate_goal` for planar3 reaching: d_end, t_end, b, failed, reason, score."""
    return simulate_goal(config, lam, goal)


# ----------------------------------------------------------------------------------------------
# Switching: peak torque rates
# ----------------------------------------------------------------------------------------------


def peak_torque_rate(t: np.ndarray, u: np.ndarray, window: tuple[float, float]) -> float:
    """max_{t_k ∈ window, j} |τ_j(t_k) − τ_j(t_{k−1})| / (t_k − t_{k−1}) [N·m/s]."""
    rates = np.abs(np.diff(u, axis=1)) / np.diff(t)[None, :]
    mask = (t[1:] >= window[0]) & (t[1:] <= window[1])
    return float(rates[:, mask].max()) if np.any(mask) else float("nan")


def run_switching(scenario: SoftPriorityScenario, blend: str) -> dict:
    """Simulates the switching scenario with ``blend``; returns logs and the peak |dτ/dt|."""
    scenario = dataclasses.replace(
        scenario,
        switching=dataclasses.replace(scenario.switching, blend=blend),
        logger=dataclasses.replace(scenario.logger, rerun=False),
    )
    built = MakeSoftPriorityDiagram(scenario)
    simulator, error = run_built(built, scenario)
    return _switching_summary(built, scenario, simulator.get_context(), error)


def _switching_summary(built, scenario, root_context, error) -> dict:
    t, u = _log(built, "torque", root_context)
    margin = scenario.switching.window_margin
    t0, t1 = scenario.disturbance.t_start, scenario.disturbance.t_end
    logs = {name: _log(built, name, root_context) for name in built.loggers if name != "rerun"}
    components = goal_components(built, scenario, root_context, error)
    return {
        "blend": scenario.switching.blend,
        "peak_torque_rate": peak_torque_rate(t, u, (t0 - margin, t1 + margin)),
        "components": components,
        "logs": logs,
        "objective_names": built.info["objective_names"],
        "velocity_names": _velocity_names(built.plant),
    }


def _velocity_names(plant) -> list[str]:
    names = [""] * plant.num_velocities()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        for k in range(joint.num_velocities()):
            names[joint.velocity_start() + k] = joint.name()
    return names


# ----------------------------------------------------------------------------------------------
# Metrics and plots (registry callbacks)
# ----------------------------------------------------------------------------------------------


def _torque_shares(built, root_context) -> dict:
    """Per objective: share of Σ_t Σ_j |λ_i τ_i,j| (as Tables 3.2/3.3 "τ" columns) [%]."""
    _, w = _log(built, "weighted_torques", root_context)
    names = built.info["objective_names"]
    nv = built.plant.num_velocities()
    totals = np.array([np.sum(np.abs(w[i * nv : (i + 1) * nv])) for i in range(len(names))])
    learned = totals[1:]
    denominator = learned.sum() if learned.sum() > 0 else 1.0
    return {name: float(100 * value / denominator) for name, value in zip(names[1:], learned)}


def soft_priority_metrics(built, scenario, root_context) -> dict:
    """Metrics of a chapter-3 run: the goal components, torque shares, switching peaks."""
    error = built.info.get("error", "")
    result = goal_components(built, scenario, root_context, error)
    result["torque_share_percent"] = _torque_shares(built, root_context)
    result["priorities"] = [float(v) for v in built.info["priorities"]]
    result["objectives"] = list(built.info["objective_names"][1:])
    if scenario.kind == "switching":
        this = _switching_summary(built, scenario, root_context, error)
        runs = {scenario.switching.blend: this}
        if scenario.switching.compare_blends:
            other = "hard" if scenario.switching.blend == "sigmoid" else "sigmoid"
            runs[other] = run_switching(scenario, other)
        built.info["switching_runs"] = runs
        for blend, run in runs.items():
            result[f"peak_torque_rate_{blend}"] = run["peak_torque_rate"]  # [N·m/s]
            result[f"tracking_error_max_{blend}"] = run["components"].get("tracking_error_max")
    return result


#: How the chapter-3 metrics are compared (primo.diagrams.metric_spec). The goal costs of eqs. 3.5
#: and 3.6 and their terms are higher-is-worse, the score of eq. 3.4 lower-is-worse.
SOFT_PRIORITY_METRIC_SPECS = (
    Exact("failed", "bool", "higher", "a limit violated or a non-finite state"),
    Exact("converged", "bool", "lower", "at rest within converged_distance"),
    Exact("at_rest", "bool", "lower", "the monitor saw the arm at rest"),
    MetricSpec("t_end", "s", "both", "end of the goal run"),
    MetricSpec("d_end", "m", "higher", "‖x_ee(t_end) − target‖"),
    MetricSpec("b", "N·m·s", "higher", "∫ Σ_j |τ_j| dt / D"),
    MetricSpec("score", "1", "lower", "eq. 3.4 goal score (higher is better)"),
    MetricSpec("cost", "1", "higher", "eq. 3.5 / 3.6 goal cost"),
    MetricSpec("*_term", "1", "higher", "a term of the eq. 3.5 / 3.6 cost"),
    MetricSpec("peak_torque_rate_*", "N·m/s", "higher", "peak |τ̇| around the switch"),
    MetricSpec("tracking_error_*", "m", "higher", "end-effector tracking error"),
)

#: planar3_reaching's λ_init run is not smooth in its start: a perturbation of the initial
#: angles by 1e-13 rad moves b by up to 0.037 N·m·s (two clusters, ≈ 1.403 and ≈ 1.437 over
#: the 1 s regression run; the same offset over 4 s), d_end by up to 8.0e-5 m (1 s; 3.2e-5 m
#: over 4 s) and the eq. 3.4 score by 1.8e-4 (eight perturbed runs, 2026-12-20). A bit-level
#: change anywhere in the tick (another summation order, an FMA) does the same, so these
#: three are compared at ≈ 3–6× that spread, not at CONTINUOUS_RTOL. d_end still catches a
#: changed controller: +10 % on λ_EEP or λ_EED moves it by 3.8e-3 / 4.0e-3 m (≈ 19× its
#: tolerance); b (+0.040 / +0.004) and the score are coarse checks only.
PLANAR3_REACHING_METRIC_SPECS = (
    MetricSpec("b", "N·m·s", "higher", "∫ Σ_j |τ_j| dt / D (1e-13 rad spread 0.037)", atol=0.1),
    MetricSpec("d_end", "m", "higher", "‖x_ee(t_end) − target‖ (spread 8e-5 m)", atol=2e-4),
    MetricSpec("score", "1", "lower", "eq. 3.4 goal score (spread 1.8e-4)", atol=1e-3),
    *SOFT_PRIORITY_METRIC_SPECS,
)


def _plot_reaching(built, scenario, root_context, out_dir: Path, plt) -> Path:
    t, x = _log(built, "state", root_context)
    _, w = _log(built, "weighted_torques", root_context)
    nq = built.info["nq"]
    names = built.info["objective_names"]
    nv = built.plant.num_velocities()
    ctrl_model = built.info["ctrl_model"]
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(3, nv)
    ax = fig.add_subplot(grid[0, :])
    snapshots = np.linspace(0, t.size - 1, 8).astype(int)
    frames = [ctrl_model.frame(f"link{i + 1}") for i in range(nv)] + [ctrl_model.frame("tip")]
    cmap = plt.get_cmap("viridis")
    for n, k in enumerate(snapshots):
        plant.SetPositions(context, x[:nq, k])
        points = np.array([f.CalcPoseInWorld(context).translation() for f in frames])
        ax.plot(points[:, 1] + 2.2 * n, points[:, 2], "-o", color=cmap(n / 8), markersize=3)
        ax.plot(built.info["ee_target"][0] + 2.2 * n, built.info["ee_target"][1], "rx")
        ax.text(2.2 * n, 1.05, f"t={t[k]:.2f}s", fontsize=7, ha="center")
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_ylabel("z [m]")
    ax.set_title("snapshots (red x: target)")
    for j in range(nv):
        axj = fig.add_subplot(grid[1, j])
        for i, name in enumerate(names):
            axj.plot(t, w[i * nv + j], label=name, linewidth=0.9)
        axj.set_title(f"joint {j + 1}: λ_i τ_i [N·m]", fontsize=9)
        axj.set_xlabel("t [s]")
        if j == 0:
            axj.legend(fontsize=6, ncol=2)
    ax_bar = fig.add_subplot(grid[2, :])
    means = np.array(
        [[np.mean(np.abs(w[i * nv + j])) for j in range(nv)] for i in range(len(names))]
    )
    width = 0.8 / nv
    for j in range(nv):
        ax_bar.bar(np.arange(len(names)) + j * width, means[:, j], width, label=f"joint {j + 1}")
    ax_bar.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names)
    ax_bar.set_ylabel("mean |λ_i τ_i| [N·m]")
    ax_bar.legend(fontsize=7)
    fig.suptitle("planar3 reaching with soft priorities (cf. thesis Fig. 3.3)")
    fig.tight_layout()
    path = Path(out_dir) / "reaching.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_coman(built, scenario, root_context, out_dir: Path, plt) -> Path:
    t, x = _log(built, "state", root_context)
    _, w = _log(built, "weighted_torques", root_context)
    nq = built.info["nq"]
    names = built.info["objective_names"]
    nv = built.plant.num_velocities()
    x_ee = _full_ee_series(built, x[:nq])
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    for a, label in enumerate("xyz"):
        (line,) = axes[0].plot(t, x_ee[a], label=f"ee {label}")
        if "ee_position_desired" in built.loggers:
            t_ref, x_ref = _log(built, "ee_position_desired", root_context)
            axes[0].plot(t_ref, x_ref[a], "--", color=line.get_color(), linewidth=0.8)
    axes[0].set_ylabel("ee position [m] (dashed: desired)")
    axes[0].legend(fontsize=7, ncol=3)
    if "force" in built.loggers:
        t_f, f = _log(built, "force", root_context)
        for a, label in enumerate("xyz"):
            axes[1].plot(t_f, f[a], label=f"F{label}")
        axes[1].plot(t_f, np.linalg.norm(f, axis=0), "k", linewidth=0.8, label="|F|")
        axes[1].legend(fontsize=7, ncol=4)
    axes[1].set_ylabel("disturbance [N]")
    for j in range(nq):
        axes[2].plot(t, x[j], linewidth=0.8)
    axes[2].set_ylabel("q [rad]")
    for i, name in enumerate(names):
        norms = np.linalg.norm(w[i * nv : (i + 1) * nv], axis=0)
        axes[3].plot(t, norms, label=name, linewidth=0.9)
    axes[3].set_ylabel("‖λ_i τ_i‖ [N·m]")
    axes[3].set_xlabel("t [s]")
    axes[3].legend(fontsize=7, ncol=5)
    fig.suptitle(f"COMAN {scenario.kind} with soft priorities (thesis sec. 3.3/3.4)")
    fig.tight_layout()
    path = Path(out_dir) / f"coman_{scenario.kind}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_switching(built, scenario, root_context, out_dir: Path, plt) -> Path:
    runs = built.info.get("switching_runs")
    if runs is None:
        this = _switching_summary(built, scenario, root_context, built.info.get("error", ""))
        runs = {scenario.switching.blend: this}
    blends = [b for b in ("hard", "sigmoid") if b in runs]
    fig, axes = plt.subplots(3, len(blends), figsize=(6 * len(blends), 9), squeeze=False)
    t0, t1 = scenario.disturbance.t_start, scenario.disturbance.t_end
    lo, hi = t0 - scenario.switching.window_margin, t1 + scenario.switching.window_margin
    for c, blend in enumerate(blends):
        run = runs[blend]
        joint = run["velocity_names"].index("RShLat")
        nv = len(run["velocity_names"])
        t, a = run["logs"]["acceleration"]
        _, w = run["logs"]["weighted_torques"]
        t_p, lam = run["logs"]["priorities"]
        mask = (t >= lo) & (t <= hi)
        axes[0, c].plot(t[mask], a[joint, mask])
        axes[0, c].set_ylabel("RShLat q̈ [rad/s²]")
        eq = "eq. 3.8" if blend == "hard" else f"eq. 3.9, k = {scenario.switching.k:g}/s"
        axes[0, c].set_title(
            f"{blend} ({eq}); peak |dτ/dt| = {run['peak_torque_rate']:.3g} N·m/s", fontsize=9
        )
        for i, name in enumerate(run["objective_names"]):
            axes[1, c].plot(t[mask], w[i * nv + joint, mask], label=name, linewidth=0.9)
        axes[1, c].set_ylabel("RShLat λ_i τ_i [N·m]")
        axes[1, c].legend(fontsize=6, ncol=3)
        mask_p = (t_p >= lo) & (t_p <= hi)
        for i, name in enumerate(run["objective_names"][1:]):
            axes[2, c].semilogy(t_p[mask_p], np.maximum(lam[i, mask_p], 1e-3), label=name)
        axes[2, c].set_ylabel("λ_i (floored at 1e-3)")
        axes[2, c].set_xlabel("t [s]")
        axes[2, c].legend(fontsize=6, ncol=3)
        for r in range(3):
            axes[r, c].axvspan(t0, t1, color="0.85", zorder=0)
    fig.suptitle("priority rearrangement (cf. thesis Fig. 3.8; shaded: disturbance)")
    fig.tight_layout()
    path = Path(out_dir) / "switching.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def soft_priority_plots(built, scenario, root_context, out_dir: Path) -> list[Path]:
    """Thesis-style figures: Fig. 3.3 (reaching), ee/force/torques (COMAN), Fig. 3.8 (switching)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if scenario.kind == "reaching":
        return [_plot_reaching(built, scenario, root_context, out_dir, plt)]
    paths = [_plot_coman(built, scenario, root_context, out_dir, plt)]
    if scenario.kind == "switching":
        paths.append(_plot_switching(built, scenario, root_context, out_dir, plt))
    return paths


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    description = {
        "planar3_reaching": "planar3 reaches a target under soft priorities (sec. 3.2, Tab. 3.1)",
        "coman_force": "COMAN upper body compensates a DMP force, K = 6 (sec. 3.3, Tab. 3.2)",
        "coman_tracking": "COMAN tracks a min-jerk ee trajectory, K = 8 (sec. 3.4, Tab. 3.3)",
        "coman_switching": "COMAN blends tracking/force priorities online (sec. 3.5, eqs 3.8/3.9)",
    }
    return {
        name: ScenarioEntry(
            schema=SoftPriorityScenario,
            filename=f"{name}.yaml",
            build=MakeSoftPriorityDiagram,
            metrics=soft_priority_metrics,
            plots=soft_priority_plots,
            metric_specs=PLANAR3_REACHING_METRIC_SPECS
            if name == "planar3_reaching"
            else SOFT_PRIORITY_METRIC_SPECS,
            description=text,
        )
        for name, text in description.items()
    }


SCENARIOS = _scenarios()
