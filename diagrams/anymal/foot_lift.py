"""``anymal_foot_lift``: ANYmal lifts one foot and puts it back (4 → 3 → 4 contacts), issue 16.

The closed loop of :mod:`primo.diagrams.anymal.shaped` (same SAP plant, feet as point
contacts, :class:`~primo.systems.controllers.pidc.shaped_controller.ShapedPidcController`) with
three levels, [swing foot, torso pose, leg posture], driven by a
:class:`~primo.systems.sources.contact_schedule.ContactSchedule` (its docstring derives
(CS.1)–(CS.7)): the torso moves the CoM over the stance triangle while the lifting foot's
desired normal force fades out (eq. 4.35's cosine), the foot leaves the contact set as its
position task enters at the top of Ψ, the swing task and the torso swap priorities (eqs.
4.35–4.36) so the torso is on top during the swing, and the reverse at touchdown.
``schedule.mode: hard`` is the baseline: the contact set, the force distribution and the swing
task change in one step at release and touchdown, with the torso on top throughout.

Planning (at build time, on the simulated plant's standing pose): the CoM target is
c₀ + ``com_shift_fraction`` (centroid of the stance triangle − c₀); the torso shift Δ_T that
puts the CoM there with the feet kept in place is found by a leg inverse kinematics (Newton
on the 12 leg joints, feet fixed: :func:`primo.diagrams.anymal.shaped.feet_fixed_ik`) and two
fixed-point corrections of Δ_T, and the CoM of that pose is the plan's c₁ (the legs move less
than the torso, so Δ_T > c₁ − c₀). CoM and weight are the robot's alone (the scene's welded
ground body has a mass of its own). The swing task's point P is ``swing_point_offset`` up the
lifting foot from its sole centre (not the contact point itself: see
:mod:`primo.systems.sources.contact_schedule`), and its start p_F0 is latched from the measured
state at the release (:class:`SwingStartLatch`: the stance foot's sphere rolls as the torso
shifts, so a planned p_F0 would be ≈ 2 cm off).

Diagram::

    ContactSchedule ─priorities, contact_active, contact_force_desired──────────┐
        ├─torso_position/velocity/acceleration──► torso_position.*_desired      │
        └─swing_position/velocity/acceleration──► swing_foot.*_desired          │
    plant.body_poses ─► SwingStartLatch ─swing_start─► ContactSchedule           │
    quaternion₀ (constant) ─► torso_orientation.position_desired                 ▼
    plant.state ──────────────────────────────────────────────► ShapedPidcController ─torque─► plant
    plant.contact_results ─► FootContactMonitor ─normal_forces, foot_forces, slip_speeds─► logs

The controller runs once per SAP step (direct feedthrough, as ``anymal_circle``); the latch
updates at the same period.

**Linearization** (``primo linearize anymal_foot_lift``,
:func:`MakeAnymalFootLiftLinearizationDiagram`). The SAP plant cannot be differentiated, so the
loop is linearized on the stance chart of
:func:`primo.diagrams.anymal.shaped_linearization.MakeShapedAnymalLinearizationDiagram` (the
stance feet welded to the ground, the same three levels and gains) at an instant t* of the
schedule, frozen: Ψ(t*), the stance set and forces f(t*) of (CS.4)–(CS.7), the torso shift
s(t*) Δ_T of (CS.1)–(CS.2) from this scenario's own :func:`plan_stance`, and the swing task's
point P h b(u) − d S(u) straight above its standing position (CS.3). ``mid_swing`` (the CLI's
instant): u = ½, three stance feet, the torso on top (α_{0,1} = 1, eq. 4.35 done);
``release``: t₁−, four feet with the weight shifted, the lifting foot at λ_r of its force and
the swing task removed (α_{0,0} = 1). ``primo linearize anymal_foot_lift`` takes the instant from
the scenario key ``linearize_instant`` (default ``mid_swing``; ``--set linearize_instant=release``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from primo import models
from primo.diagrams.anymal.build import LEGS, AddAnymalPlant, check_time_step, foot_normals
from primo.diagrams.anymal.schema import (
    AnymalControllerConfig,
    AnymalFootLiftScenario,
    AnymalScenario,
)
from primo.diagrams.anymal.shaped import (
    AddTorsoOrientationHold,
    feet_fixed_ik,
    leg_posture_spec,
    torso_pose_level,
)
from primo.diagrams.anymal.shaped_linearization import (
    MakeShapedAnymalLinearizationDiagram,
    StanceLinearizationBuilt,
)
from primo.diagrams.built import BuiltDiagram
from primo.models.anymal import FOOT_SPHERE_RADIUS
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.pidc.config import Contact
from primo.systems.controllers.pidc.shaped_controller import ShapedPidcController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.monitors.foot_contact_monitor import FootContactMonitor
from primo.systems.sources.contact_schedule import (
    TIME_SNAP,
    ContactSchedule,
    StanceGeometry,
    SwingStartLatch,
)

SWING_TASK = "swing_foot"
LINEARIZATION_INSTANTS = ("mid_swing", "release")  # the instants t* of the linearization


@dataclass(kw_only=True)
class FootLiftBuilt(BuiltDiagram):
    """The foot-lift loop with the facts its metrics and plots need.

    Attributes:
        p0: the torso position of the standing pose, world [m] (3).
        quaternion0: the torso orientation of the standing pose (w, x, y, z).
        normals: outward unit normals of the ground under LF, RF, LH, RH (4 × 3).
        foot_frames: the four ``<leg>_FOOT`` (sole centre) frames of the simulated plant.
        base_frame: the simulated plant's ``base`` frame.
        schedule: the :class:`ContactSchedule` (its ``values(t)``, ``foot_index``).
        geometry: the :class:`StanceGeometry` it was planned on.
        swing_point: p_FP, the swing task's point in the lifting foot's frame (3) [m].
    """

    p0: np.ndarray
    quaternion0: np.ndarray
    normals: np.ndarray
    foot_frames: list
    base_frame: object
    schedule: ContactSchedule
    geometry: StanceGeometry
    swing_point: np.ndarray


def swing_point_offset(scenario: AnymalFootLiftScenario) -> np.ndarray:
    """p_FP_F: the swing task's point P in the lifting foot's sole-centre frame (3) [m].

    Raises:
        ConfigError: ``swing_point_offset`` ≤ 0 (module docstring: the kernel's zero level).
    """
    offset = scenario.swing_point_offset
    if not (np.isfinite(offset) and offset > 0.0):
        raise ConfigError(
            f"swing_point_offset must be > 0 [m] (a task on the contact point itself is a zero "
            f"level of the shaped PIDC while the foot is a contact), got {offset!r}",
            key="swing_point_offset",
            value=offset,
        )
    return np.array([0.0, 0.0, float(offset)])


def plan_stance(sim, scenario: AnymalFootLiftScenario) -> StanceGeometry:
    """The :class:`StanceGeometry` of the standing pose with the CoM shift (module docstring).

    Raises:
        ConfigError: ``com_shift_fraction`` outside (0, 1] or a shift the legs cannot reach
            with the feet in place, an unknown foot.
    """
    fraction = scenario.com_shift_fraction
    if not (np.isfinite(fraction) and 0.0 < fraction <= 1.0):
        raise ConfigError(
            f"com_shift_fraction must be in (0, 1], got {fraction!r}",
            key="com_shift_fraction",
            value=fraction,
        )
    if scenario.schedule.foot not in LEGS:
        raise ConfigError(
            f"schedule.foot must be one of {LEGS}, got {scenario.schedule.foot!r}",
            key="schedule.foot",
            value=scenario.schedule.foot,
        )
    plant = sim.plant
    context = plant.CreateDefaultContext()
    foot_frames = [sim.frame(f"{leg}_FOOT") for leg in LEGS]
    p_feet = np.array([f.CalcPoseInWorld(context).translation() for f in foot_frames])  # [m]
    lifting = LEGS.index(scenario.schedule.foot)
    base = sim.frame("base")
    p0 = np.asarray(base.CalcPoseInWorld(context).translation(), dtype=float)  # [m]
    robot = [sim.instances["anymal"]]  # not the scene's welded ground body (it has a mass)
    com0 = plant.CalcCenterOfMassPositionInWorld(context, robot)  # [m]
    c0 = com0[:2]
    gravity = float(-plant.gravity_field().gravity_vector()[2])  # [m/s²]
    weight = float(plant.CalcTotalMass(context, robot) * gravity)  # [N]
    ground_z = float(p_feet[:, 2].mean()) - FOOT_SPHERE_RADIUS  # [m] (flat ground)
    stance = [k for k in range(len(LEGS)) if k != lifting]
    target = c0 + fraction * (p_feet[stance, :2].mean(axis=0) - c0)  # [m]
    q0 = plant.GetPositions(context)
    shift = np.zeros(3)
    shift[:2] = target - c0
    for k in range(3):  # c₁(Δ_T) and two fixed-point corrections of Δ_T toward the target
        q = q0.copy()
        q[4:7] = p0 + shift  # base position (q = [quaternion, p_WB, legs])
        plant.SetPositions(context, q)
        feet_fixed_ik(plant, context, foot_frames, p_feet, key="com_shift_fraction")
        c1 = plant.CalcCenterOfMassPositionInWorld(context, robot)[:2]
        if k < 2:
            shift[:2] += target - c1
    # P on the shifted pose (the foot turned about its contact point): where the task takes over.
    p_swing = foot_frames[lifting].CalcPoseInWorld(context) @ swing_point_offset(scenario)
    return StanceGeometry(
        foot_names=LEGS,
        p_feet_W=p_feet,
        com_W=np.asarray(c0, dtype=float),
        com_shifted_W=np.asarray(c1, dtype=float),
        weight=weight,
        p_torso_W=p0,
        torso_shift_W=shift,
        p_swing_W=np.asarray(p_swing, dtype=float),
        com_height=float(com0[2]) - ground_z,
        gravity=gravity,
    )


def _check(scenario: AnymalFootLiftScenario) -> None:
    if scenario.model != "anymal":
        raise ConfigError(
            f"anymal_foot_lift runs on flat ground: model must be 'anymal', got {scenario.model!r}",
            key="model",
            value=scenario.model,
        )
    check_time_step(scenario)


def _levels(scenario: AnymalFootLiftScenario, ctrl_model) -> list:
    """The controller's levels [swing foot, torso pose, leg posture] (module docstring)."""
    c = scenario.controller
    return [
        TaskSpec(
            SWING_TASK,
            frame=f"{scenario.schedule.foot}_FOOT",
            axes="xyz",
            offset=tuple(swing_point_offset(scenario)),
            kp=c.swing_kp,
            kd=c.swing_kd,
        ),
        torso_pose_level(c),
        leg_posture_spec(ctrl_model, kp=c.posture_kp, kd=c.posture_kd),
    ]


def _schedule(scenario: AnymalFootLiftScenario, geometry, K: int) -> ContactSchedule:
    """The scenario's :class:`ContactSchedule` of K levels on ``geometry``."""
    return ContactSchedule(
        scenario.schedule,
        geometry,
        K,
        key_prefix="schedule.",
        geometry_key="com_shift_fraction",
    )


def MakeAnymalFootLiftLinearizationDiagram(
    scenario: AnymalFootLiftScenario, *, instant: str = "mid_swing"
) -> StanceLinearizationBuilt:
    """The stance-chart loop of the foot lift at ``instant`` (module docstring, Linearization).

    Args:
        scenario: the typed scenario (its schedule, plan, gains and mode).
        instant: ``"mid_swing"`` (t₁ + swing/2, 3 stance feet) or ``"release"`` (t₁−, 4 feet).

    Raises:
        ConfigError: an unknown instant, inconsistent scenario values (named by key).
    """
    if instant not in LINEARIZATION_INSTANTS:
        raise ConfigError(
            f"instant must be one of {LINEARIZATION_INSTANTS}, got {instant!r}",
            key="instant",
            value=instant,
        )
    _check(scenario)
    sim = AddAnymalPlant(DiagramBuilder(), scenario)  # the plan's plant only (not simulated)
    geometry = plan_stance(sim, scenario)
    ctrl_model = models.load(scenario.model, mu=scenario.mu)
    levels = _levels(scenario, ctrl_model)
    s = scenario.schedule
    # t₁− : the last instant before the release ((CS.6) switches at t₁ − TIME_SNAP)
    t = s.release + 0.5 * s.swing_duration if instant == "mid_swing" else s.release - 2 * TIME_SNAP
    values = _schedule(scenario, geometry, len(levels)).values(t)
    stance = values.contact_active > 0.5
    p_swing = values.swing[0]  # (CS.3) from the planned start geometry.p_swing_W [m]
    c = scenario.controller
    return MakeShapedAnymalLinearizationDiagram(
        AnymalScenario(
            model=scenario.model,
            mu=scenario.mu,
            controller=AnymalControllerConfig(law=c.law, kp=list(c.kp), kd=list(c.kd)),
        ),
        stance_feet=tuple(leg for leg, active in zip(LEGS, stance) if active),
        levels=levels,
        priorities=values.priorities,
        lift=float(p_swing[2] - geometry.p_swing_W[2]) if not stance.all() else 0.0,
        lift_point=swing_point_offset(scenario),  # the task's point P rises, as in (CS.3)
        torso_shift=values.torso[0] - geometry.p_torso_W,  # s(t*) Δ_T (CS.2) [m]
        contact_force=values.contact_force_desired[stance],
    )


def MakeAnymalFootLiftDiagram(
    scenario: AnymalFootLiftScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> FootLiftBuilt:
    """Builds the foot-lift closed loop (module docstring).

    Args:
        scenario: the typed scenario (``schedule.mode``: ``faded`` or ``hard``).
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: the stance-chart loop at ``scenario.linearize_instant`` instead
            (:func:`MakeAnymalFootLiftLinearizationDiagram`).

    Raises:
        ConfigError: inconsistent scenario values (named by key).
    """
    if linearization:
        if scenario.linearize_instant not in LINEARIZATION_INSTANTS:
            raise ConfigError(
                f"linearize_instant must be one of {LINEARIZATION_INSTANTS}, got "
                f"{scenario.linearize_instant!r}",
                key="linearize_instant",
                value=scenario.linearize_instant,
            )
        return MakeAnymalFootLiftLinearizationDiagram(scenario, instant=scenario.linearize_instant)
    _check(scenario)
    normals = foot_normals(scenario.model)
    builder = DiagramBuilder()
    sim = AddAnymalPlant(builder, scenario)
    plant = sim.plant
    geometry = plan_stance(sim, scenario)
    ctrl_model = models.load(scenario.model, mu=scenario.mu)
    foot = scenario.schedule.foot
    levels = _levels(scenario, ctrl_model)
    schedule = builder.AddSystem(_schedule(scenario, geometry, len(levels)))
    latch = builder.AddSystem(
        SwingStartLatch(
            plant,
            sim.frame(f"{foot}_FOOT"),
            swing_point_offset(scenario),
            scenario.schedule.release,
            scenario.time_step,
            geometry.p_swing_W,
        )
    )
    Connect(builder, plant.get_body_poses_output_port(), latch.get_input_port())
    Connect(builder, latch.get_output_port(), schedule.get_swing_start_input_port())
    contacts = tuple(
        Contact(f"{leg}_FOOT", "point", tuple(normals[i])) for i, leg in enumerate(LEGS)
    )
    controller = builder.AddSystem(
        ShapedPidcController(ctrl_model, levels, contacts, schedule.values(0.0).priorities)
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    torque_port = controller.get_torque_output_port()
    Connect(builder, torque_port, plant.get_actuation_input_port())
    for name in ("priorities", "contact_active", "contact_force_desired"):
        Connect(builder, schedule.GetOutputPort(name), controller.GetInputPort(name))
    for source, task in (("torso", "torso_position"), ("swing", SWING_TASK)):
        for kind in ("position", "velocity", "acceleration"):
            Connect(
                builder,
                schedule.GetOutputPort(f"{source}_{kind}"),
                controller.get_reference_input_port(task, kind),
            )
    X_WB0 = sim.frame("base").CalcPoseInWorld(plant.CreateDefaultContext())
    quaternion0 = X_WB0.rotation().ToQuaternion().wxyz()
    AddTorsoOrientationHold(builder, controller, quaternion0)
    foot_frames = [sim.frame(f"{leg}_FOOT") for leg in LEGS]
    monitor = builder.AddSystem(FootContactMonitor(plant, foot_frames, normals))
    builder.Connect(
        plant.get_contact_results_output_port(), monitor.get_contact_results_input_port()
    )
    period = scenario.logger.signal_period
    logged = {
        "state": plant.get_state_output_port(),
        "torque": torque_port,
        "torso_position_desired": schedule.GetOutputPort("torso_position"),
        "swing_position_desired": schedule.GetOutputPort("swing_position"),
        "contact_force_desired": schedule.GetOutputPort("contact_force_desired"),
        "priorities": schedule.GetOutputPort("priorities"),
        "foot_forces": monitor.get_foot_forces_output_port(),
        "normal_forces": monitor.get_normal_forces_output_port(),
        "slip_speeds": monitor.get_slip_speeds_output_port(),
    }
    loggers = {name: LogVectorOutput(port, builder, period) for name, port in logged.items()}
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger  # lazy: the rerun SDK

        extra = {
            "torso_position_desired": ["x", "y", "z"],
            "swing_position_desired": ["x", "y", "z"],
            "foot_normal_forces": list(LEGS),
        }
        rerun = AddRerunLogger(
            builder,
            plant,
            sim.scene_graph,
            path=rerun_path,
            extra_ports=extra,
            **scenario.logger.rerun_options(),
        )
        Connect(builder, torque_port, rerun.GetInputPort("torque"))
        for name in ("torso_position_desired", "swing_position_desired"):
            Connect(builder, logged[name], rerun.GetInputPort(name))
        Connect(
            builder,
            monitor.get_normal_forces_output_port(),
            rerun.GetInputPort("foot_normal_forces"),
        )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name(f"anymal_foot_lift_{scenario.schedule.mode}")
    return FootLiftBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=np.asarray(sim.default_q, dtype=float),
        p0=geometry.p_torso_W,
        quaternion0=quaternion0,
        normals=normals,
        foot_frames=foot_frames,
        base_frame=sim.frame("base"),
        schedule=schedule,
        geometry=geometry,
        swing_point=swing_point_offset(scenario),
    )
