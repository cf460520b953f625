"""Builder of the ch. 3 soft-priority scenarios: reaching, force, tracking, switching.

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

Goal simulations (the learning helper's workers) reuse these diagrams:
:mod:`primo.diagrams.soft_priority.goal_simulation`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.soft_priority.equilibrium import find_equilibrium
from primo.diagrams.soft_priority.run import run_built
from primo.diagrams.soft_priority.schema import KINDS, SoftPriorityScenario
from primo.systems.controllers.soft.mixer import (
    PolicySelector,
    SoftPriorityController,
    check_priorities,
)
from primo.systems.controllers.soft.objectives import ObjectiveParameters, make_ee_task
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.core.ports import Connect
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.monitors.stop_rules import RestCondition, StopRules
from primo.systems.sources.closed_form_references import MinimumJerkSource_
from primo.systems.sources.disturbances import DmpForceSource


@dataclass(kw_only=True)
class SoftPriorityBuilt(BuiltDiagram):
    """A built chapter-3 loop with the facts its runs, scores, metrics and plots need.

    Attributes:
        kind: the scenario's kind ("reaching", "force", "tracking" or "switching").
        objective_names: the controller's objectives, GC first (``objective_names()``).
        priorities: λ of the learned objectives (size K), as last set for a run.
        ee_start: x_ee(q0) of the EE task (its selected axes) [m].
        ee_target: the constant EE reference (reaching, or a linearization) [m]; ``None``: none.
        ee_target_source: the ``ConstantVectorSource`` of ``ee_target`` (``None``: none).
        waypoints: the EE waypoints of a tracking/switching path (rows) [m]; ``None``: none.
        ee_reference_ports: ``position``/``velocity``/``acceleration`` output ports of the EE
            reference (empty without an EE objective).
        blend: the policy selector's blend (switching), ``""`` otherwise.
        priorities_source: the ``ConstantVectorSource`` of λ (``None`` when a policy selector
            feeds them).
        disturbance_window: (t_start, t_end) of the DMP force [s]; ``None``: no disturbance.
        stop_rules: the :class:`~primo.systems.monitors.stop_rules.StopRules` of a simulation
            build (``None`` for a linearization build).
        ctrl_model: the controller's own model (plant and named frames).
        ee_parameters: the objective parameters with the EE frame resolved.
        nq: the plant's number of positions.
        error: the error message of the last :func:`~primo.diagrams.soft_priority.run.run_built`
            (``""``: none).
        switching_runs: the switching runs of each blend computed by the metrics (reused by
            the plots), ``None`` until then.
    """

    kind: str = ""
    objective_names: list = field(default_factory=list)
    priorities: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ee_start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ee_target: np.ndarray | None = None
    ee_target_source: object = None
    waypoints: np.ndarray | None = None
    ee_reference_ports: dict = field(default_factory=dict)
    blend: str = ""
    priorities_source: object = None
    disturbance_window: tuple[float, float] | None = None
    stop_rules: StopRules | None = None
    ctrl_model: object = None
    ee_parameters: ObjectiveParameters | None = None
    nq: int = 0
    error: str = ""
    switching_runs: dict | None = None


def check_scenario(scenario: SoftPriorityScenario, plant) -> np.ndarray:
    """The initial configuration q0 [rad] of ``scenario`` on ``plant``, checked.

    Raises:
        UnknownNameError: an unknown ``kind``.
        ConfigError: a non-positive duration, a bad ``initial_q`` (size, finite, limits) or
            ``controller.parameters.ee_point``.
    """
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


def resolved_parameters(scenario, ctrl_model) -> ObjectiveParameters:
    """The scenario's objective parameters with ``ee_frame`` resolved to the model's frame name."""
    params = dataclasses.replace(scenario.controller.parameters)
    params.ee_frame = ctrl_model.frame(params.ee_frame).name()
    return params


def ee_position(ctrl_model, params: ObjectiveParameters, q: np.ndarray) -> np.ndarray:
    """x_ee(q) of the EE task (the selected axes) on the controller model [m]."""
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    task = make_ee_task(plant, params)
    return ModelTerms(plant, context).position(task.frame, task.p_FoP_F)[task.rows]


def trajectory_waypoints(scenario, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tracked path's waypoints (x0, then x0 + each offset) [m] and segment durations [s].

    Raises:
        ConfigError: offsets of the wrong shape, or durations that are not one per segment > 0.
    """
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


def AddMinJerkPath(builder, waypoints: np.ndarray, durations: np.ndarray, t0: float):
    """Position/velocity/acceleration ports of min-jerk segments through ``waypoints``.

    Each segment k is a MinimumJerkSource from w_k to w_{k+1} starting at t0 + Σ_{j<k} T_j; it
    holds w_k before and w_{k+1} after its interval, so x(t) = Σ_k x_k(t) − Σ_{k≥1} w_k and the
    velocities and accelerations are plain sums.
    """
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


def MakeSoftPriorityDiagram(
    scenario: SoftPriorityScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    log_signals=None,
) -> SoftPriorityBuilt:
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
    q0 = check_scenario(scenario, plant)
    nq, nv = plant.num_positions(), plant.num_velocities()
    config = scenario.controller
    params = resolved_parameters(scenario, ctrl_model)
    controller = builder.AddSystem(
        SoftPriorityController(ctrl_model.plant, config.objectives, config.priorities, params)
    )
    K = len(config.objectives)
    lam = controller.default_priorities()
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    has_ee = bool({"EEP", "EED"} & set(config.objectives))
    kind = scenario.kind
    # The SoftPriorityBuilt fields, collected while building.
    facts = {"kind": kind, "objective_names": controller.objective_names(), "priorities": lam}

    # End-effector references.
    ee_ports = {}
    m = len(params.ee_axes)
    x_start = ee_position(ctrl_model, params, q0)
    facts["ee_start"] = x_start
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
            facts["ee_target"] = target
            facts["ee_target_source"] = ee_ports["position"].get_system()
        elif kind in ("tracking", "switching"):
            waypoints, durations = trajectory_waypoints(scenario, x_start)
            ee_ports = AddMinJerkPath(
                builder, waypoints, durations, scenario.trajectory.start_time
            )
            facts["waypoints"] = waypoints
        else:  # an EE objective without a trajectory holds the start position
            ee_ports = {
                "position": _constant(builder, "ee_hold", x_start),
                "velocity": _constant(builder, "ee_velocity_zero", np.zeros(m)),
                "acceleration": _constant(builder, "ee_acceleration_zero", np.zeros(m)),
            }
        for name, port in ee_ports.items():
            Connect(builder, port, controller.GetInputPort(f"ee_{name}_desired"))
        facts["ee_reference_ports"] = ee_ports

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
        facts["blend"] = switching.blend
    else:
        priorities_port = _constant(builder, "priorities", lam)
        facts["priorities_source"] = priorities_port.get_system()
    Connect(builder, priorities_port, controller.get_priorities_input_port())

    # Disturbance.
    force_source = None
    if disturbance.enabled and not linearization:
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
        facts["disturbance_window"] = (disturbance.t_start, disturbance.t_end)

    loggers = {}
    equilibrium = None
    if not linearization:
        reaching = scenario.reaching
        rest = RestCondition(reaching.min_time, reaching.rest_velocity, reaching.rest_hold)
        stop_rules = builder.AddSystem(
            StopRules(
                plant,
                check_limits=scenario.stop_on_limits,
                rest=rest if kind == "reaching" else None,
            )
        )
        Connect(builder, plant.get_state_output_port(), stop_rules.get_state_input_port())
        facts["stop_rules"] = stop_rules
    if linearization:
        references = {}
        if has_ee:
            references = {
                "ee_position_desired": facts["ee_target"],
                "ee_velocity_desired": np.zeros(m),
                "ee_acceleration_desired": np.zeros(m),
            }
        float_controller = SoftPriorityController(
            ctrl_model.plant, config.objectives, config.priorities, params
        )
        # The static balance has spurious roots (e.g. planar3 stretched away from its target,
        # where Jᵀ F = 0): start the search from where the closed loop comes to rest.
        q_settled = _settle(scenario, q0)
        q_eq = find_equilibrium(float_controller, ctrl_model.plant, q_settled, references)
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
            # Lazy: rerun's import (≈ 1.4 s) only when recording.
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
    facts["ctrl_model"] = ctrl_model
    facts["ee_parameters"] = params
    facts["nq"] = nq
    return SoftPriorityBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=None if linearization else q0,
        equilibrium=equilibrium,
        **facts,
        integrator=(
            (scenario.integrator, scenario.integrator_step)
            if scenario.integrator and scenario.time_step == 0 and not linearization
            else None
        ),
    )
