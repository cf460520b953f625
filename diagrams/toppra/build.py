"""Builder of ``lwr_toppra_motion``: a toppra time-optimal waypoint motion, tracked twice.

toppra (:class:`primo.systems.sources.toppra_source.ToppraTrajectorySource`) times a joint-space
path through waypoints of the KUKA LWR IV+ (a not-a-knot cubic spline q(s)) as fast as the
limits allow (planning: :mod:`primo.diagrams.toppra.planning`):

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

The metrics (:mod:`primo.diagrams.toppra.metrics`) check that the motion is time-optimal.
ruckig stops at every waypoint, so through several waypoints it is slower
(``duration_ratio_ruckig_over_toppra`` > 1) although it plans each segment time-optimally.

For linearization (``linearization=True``): one arm, continuous plant, the controller
``linearize_controller`` (``"pd"`` or ``"dynghc"``) with constant references at waypoint
``linearize_waypoint`` (at rest: an equilibrium of either loop), no logger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.toppra.planning import (
    frame_reference,
    plan_motions,
    reference_knots,
    waypoints_of,
)
from primo.diagrams.toppra.schema import ToppraMotionScenario
from primo.models.lwr import add_lwr_arm
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.sources.ruckig_source import RuckigTrajectorySource

RUNS = ("toppra_pd", "toppra_dynghc", "ruckig_pd")  # model instance names and metric prefixes
ARM_SPACING = 2.5  # [m] between the arms' bases along y (the LWR reaches < 1.2 m)
PSI_EE_ABOVE_POSTURE = np.array([[0.0, 0.0], [1.0, 0.0]])  # eq. 4.25: posture in N(ee)


@dataclass(kw_only=True)
class ToppraBuilt(BuiltDiagram):
    """A built ``lwr_toppra_motion`` diagram with the facts its metrics and plots need.

    Attributes:
        plans: the motions planned at build time (``plan_motions`` of
            :mod:`primo.diagrams.toppra.planning`: ``source``, ``duration``,
            ``duration_free``, ``ruckig``, ``limits``, ``toppra_peaks``, ``ruckig_peaks``);
            empty for a linearization build.
        instances: the plant's model instance of each run in :data:`RUNS`.
        controllers: the controller system of each run in :data:`RUNS`.
        linearize_controller: the loop a linearization build holds (``"pd"`` or ``"dynghc"``;
            ``""`` for a simulation build).
    """

    plans: dict = field(default_factory=dict)
    instances: dict = field(default_factory=dict)
    controllers: dict = field(default_factory=dict)
    linearize_controller: str = ""


def dynghc_tasks(scenario: ToppraMotionScenario) -> list[TaskSpec]:
    """``ee``: the flange position (eq. 2.13), ``posture``: all 7 joints (eq. 2.13)."""
    gains = scenario.dynghc
    return [
        TaskSpec("ee", kind="position", frame="ee", kp=gains.kp_ee, kd=gains.kd_ee),
        TaskSpec("posture", kind="posture", kp=gains.kp_posture, kd=gains.kd_posture),
    ]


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


def _connect_joint_reference(builder, source, controller, prefix: str) -> None:
    for name in ("position", "velocity", "acceleration"):
        port = controller.GetInputPort(f"{prefix}{name}_desired")
        Connect(builder, source.GetOutputPort(name), port)


def _make_linearization(scenario: ToppraMotionScenario, ctrl_model) -> ToppraBuilt:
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
    return ToppraBuilt(
        diagram=diagram,
        plant=sim.plant,
        controller=controller,
        equilibrium=np.concatenate([q_eq, np.zeros(nv)]),
        linearize_controller=kind,
    )


def MakeToppraMotionDiagram(
    scenario: ToppraMotionScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> ToppraBuilt:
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
    knots = reference_knots(scenario, source)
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
        # Lazy: rerun's import (≈ 1.4 s) only when recording.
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
    return ToppraBuilt(
        diagram=diagram,
        plant=plant,
        controller=controllers["toppra_pd"],
        loggers=loggers,
        initial_q=plant.GetPositions(context),
        plans=plans,
        instances=instances,
        controllers=controllers,
    )
