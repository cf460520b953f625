"""The closed loop of ``anymal_circle`` / ``anymal_ramp``: PIDC on the ANYmal quadruped.

- ``anymal_circle`` (thesis sec. 5.5.2, Fig. 5.11): on flat ground the torso tracks a
  horizontal circle while the feet are commanded to push into the ground; a short push on the
  torso at 18 s. The metrics report the tracking error, the recovery time after the push and
  whether every foot kept contact (a contact force > 0 throughout) without slipping.
- ``anymal_ramp`` (sec. 5.5.3): standing on the two 45° surfaces (``primo.models.anymal``,
  ``anymal_ramp``), the torso impedance is compliant in x and stiff in y and z; a sustained
  push on the torso gives a mass-spring-damper response (static deflection F/K) while the feet
  keep contact. With zero commanded contact forces (``--set controller.contact_force=0``) the
  same push makes the robot slip or lose contact (thesis: "commanding zero contact forces ...
  the robot fails to maintain contact on the ramp").

The controller is
:class:`~primo.systems.controllers.pidc.controller.ProjectedInverseDynamicsController` in its
underactuated form (eq. 5.7, S of eq. 5.15 = the 12 leg joints): the feet are point
contacts of the absolute constraint J_c = J_ee (sec. 5.5.1), the motion task is the 6-D torso
pose (the thesis's "position and orientation of the robot torso ... as the operational
space"), with the Cartesian impedance of eq. 5.17 (K [N/m, N·m/rad], D [N·s/m, N·m·s/rad]);
the desired contact forces push into each contact surface along −n (sec. 5.5.2) with a
configured magnitude. The fault-study keys are described in :mod:`primo.diagrams.anymal.schema`.

Diagram (simulation)::

    torso reference (CircleSource → BlendFromRest, or constant) ─position/velocity/accel─┐
    contact_force_desired (constant), orientation_desired (constant) ────────────────────┤
                                                                                         ▼
             plant.state ───────────────────────────────────────────────────────► PIDC (eq. 5.7)
                                                                                         │ torque
    plant ◄─ actuation ◄── [ZeroOrderHold (controller.period > 0)] ◄─────────────────────┘
      ▲ applied_spatial_force ◄── ScheduledForceSource "push" (torso push)
      └─ contact_results ──► FootContactMonitor ──foot_forces, normal_forces──► logs / rerun

Rates (the thesis gives none for ANYmal): the SAP plant steps at ``time_step`` = 2.5 ms and
the controller is evaluated once per plant step (``controller.period: 0``, direct feedthrough:
the torque computed from x(t_k) is held over [t_k, t_k+1)), i.e. PIDC at 400 Hz as before
with one SAP step per control period. The former setting (1 ms plant, 400 Hz behind a
ZeroOrderHold) gives the same test metrics to within ≈ 1e-4 m (push peak error 17.1 vs
17.0 mm, error after recovery 4.91 vs 4.96 mm) and runs 1.2–1.6× slower; it is
``--set time_step=0.001 controller.period=0.0025``. ``controller.period > 0`` puts the torque
through a zero-order hold at that period (a multiple of ``time_step``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, ZeroOrderHold

from primo import models
from primo.diagrams.anymal.schema import AnymalFootLiftScenario, AnymalScenario, PushConfig
from primo.diagrams.built import BuiltDiagram
from primo.models.anymal import contact_surfaces
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.monitors.foot_contact_monitor import FootContactMonitor
from primo.systems.sources.blend_from_rest import BlendFromRest
from primo.systems.sources.closed_form_references import CircleSource_
from primo.systems.sources.disturbances import PushForce
from primo.systems.sources.scheduled_force import ScheduledForceSource
from primo.systems.sources.tabulated_reference import MakeTabulatedReference

LEGS = ("LF", "RF", "LH", "RH")
SCENES = {"anymal": "flat", "anymal_ramp": "ramp"}  # model name → contact scene


@dataclass(kw_only=True)
class AnymalBuilt(BuiltDiagram):
    """The ANYmal closed loop with the facts its metrics and plots need.

    Attributes:
        p0: the torso (base) position of the initial standing pose, world [m] (3).
        normals: outward unit normals of the surfaces under LF, RF, LH, RH, world (4 × 3).
        push_window: (start, end) of the torso push [s] (end = start: no push).
        push_force_W: the push's constant force F_W, world [N] (3).
        foot_frames: the four ``<leg>_FOOT`` frames of the simulated plant (LEGS order).
        base_frame: the simulated plant's ``base`` (torso) frame.
    """

    p0: np.ndarray
    normals: np.ndarray
    push_window: tuple[float, float]
    push_force_W: np.ndarray
    foot_frames: list
    base_frame: object


def _vector3(value, key: str) -> np.ndarray:
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{key} must be a finite 3-vector, got {value!r}", key=key, value=value)
    return array


def _push_direction(push: PushConfig):
    """``push.force``, or (d_x, d_y, 0) of ``push.horizontal_direction`` (with a magnitude)."""
    if not push.horizontal_direction:
        return push.force
    if len(push.horizontal_direction) != 2 or push.magnitude <= 0:
        raise ConfigError(
            "push.horizontal_direction must be (d_x, d_y) and needs push.magnitude > 0, got "
            f"{push.horizontal_direction!r} with magnitude {push.magnitude!r}",
            key="push.horizontal_direction",
            value=push.horizontal_direction,
        )
    return [float(push.horizontal_direction[0]), float(push.horizontal_direction[1]), 0.0]


def foot_normals(model_name: str) -> np.ndarray:
    """Outward unit normals (4 × 3) of the surfaces under LF, RF, LH, RH for the model's scene."""
    if model_name not in SCENES:
        raise ConfigError(
            f"model must be one of {sorted(SCENES)}, got {model_name!r}",
            key="model",
            value=model_name,
        )
    by_leg = {}
    for normal, _, legs in contact_surfaces(SCENES[model_name]).values():
        for leg in legs:
            by_leg[leg] = np.asarray(normal, dtype=float)
    return np.array([by_leg[leg] for leg in LEGS])


def check_time_step(scenario: AnymalScenario | AnymalFootLiftScenario) -> None:
    """Raises ConfigError (key ``time_step``) unless the SAP plant's step is finite and > 0 [s].

    Shared by every ANYmal scenario (``anymal_circle``/``_ramp``, ``anymal_foot_lift``): the
    scenario only needs a ``time_step`` field.
    """
    if not (np.isfinite(scenario.time_step) and scenario.time_step > 0):
        raise ConfigError("time_step must be > 0 (discrete SAP plant) [s]", key="time_step")


def check_scenario(scenario: AnymalScenario) -> None:
    """Raises ConfigError (naming the key) for inconsistent ``anymal_circle``/``_ramp`` values."""
    c, r = scenario.controller, scenario.reference
    check_time_step(scenario)
    if not (np.isfinite(c.contact_force) and c.contact_force >= 0):
        raise ConfigError(
            f"controller.contact_force must be ≥ 0 [N], got {c.contact_force}",
            key="controller.contact_force",
            value=c.contact_force,
        )
    if not (np.isfinite(c.period) and c.period >= 0):
        raise ConfigError("controller.period must be ≥ 0 [s]", key="controller.period")
    if not (np.isfinite(c.base_mass_error) and c.base_mass_error > -1.0):
        raise ConfigError(
            f"controller.base_mass_error must be a finite number > −1 (m_ctrl = (1 + e)·m > 0), "
            f"got {c.base_mass_error}",
            key="controller.base_mass_error",
            value=c.base_mass_error,
        )
    if r.kind not in ("circle", "hold"):
        raise ConfigError(
            f"reference.kind must be 'circle' or 'hold', got {r.kind!r}",
            key="reference.kind",
            value=r.kind,
        )
    if r.kind == "circle" and not (np.isfinite(r.radius) and r.radius > 0):
        raise ConfigError("reference.radius must be > 0 [m]", key="reference.radius")


def AddTorsoReference(builder, scenario: AnymalScenario, p0: np.ndarray) -> dict:
    """The torso position reference's ``position``/``velocity``/``acceleration`` ports.

    ``circle``: the closed-form circle blended from rest (:class:`BlendFromRest`), tabulated at
    the controller ticks (MakeTabulatedReference: the exact values there, no Python per
    simulation step); ``hold``: constants at p0 + ``reference.offset``.
    """
    r, c = scenario.reference, scenario.controller
    if r.kind == "circle":
        exact = DiagramBuilder()
        u = np.array([1.0, 0.0, 0.0])
        circle = exact.AddSystem(
            CircleSource_[float](
                center=p0 - r.radius * u,  # θ(0) = 0 puts the circle's start at p0
                radius=r.radius,
                axis_u=u,
                axis_w=(0.0, 1.0, 0.0),
                frequency=r.frequency,
            )
        )
        circle.set_name("circle")
        blend = exact.AddSystem(BlendFromRest(p0, r.ramp_time, key="reference.ramp_time"))
        for name in ("position", "velocity", "acceleration"):
            Connect(exact, circle.GetOutputPort(name), blend.GetInputPort(f"{name}_in"))
            exact.ExportOutput(blend.GetOutputPort(name), name)
        period = c.period or scenario.time_step
        count = int(math.ceil((scenario.duration + 1.0) / period)) + 1
        reference = builder.AddSystem(
            MakeTabulatedReference(exact.Build(), period * np.arange(count), name="torso_reference")
        )
        return {
            name: reference.GetOutputPort(name) for name in ("position", "velocity", "acceleration")
        }
    p_ref = p0 + _vector3(r.offset, "reference.offset")  # [m]
    ports = {}
    for name, value in (
        ("position", p_ref),
        ("velocity", np.zeros(3)),
        ("acceleration", np.zeros(3)),
    ):
        source = builder.AddSystem(ConstantVectorSource(value))
        source.set_name(f"torso_{name}_reference")
        ports[name] = source.get_output_port()
    return ports


def AddAnymalPlant(builder, scenario: AnymalScenario):
    """Adds the simulated robot and its scene (SAP plant) to ``builder``; returns the model.

    The plant of :func:`MakeAnymalDiagram` alone (also the plant-alone replay of
    :mod:`primo.analysis.bench.realtime`).
    """
    return models.load(
        scenario.model,
        builder=builder,
        time_step=scenario.time_step,
        mu=scenario.mu,
        visuals=scenario.visuals,
    )


def MakeAnymalDiagram(
    scenario: AnymalScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> AnymalBuilt:
    """Builds the closed loop of ``anymal_circle`` / ``anymal_ramp`` (module docstring).

    Args:
        scenario: the typed scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: not supported (the loop is closed through SAP contact, for which Drake's
            AutoDiffXd geometry queries are not available); raises ConfigError.

    Raises:
        ConfigError: inconsistent scenario values, or ``linearization=True``.
        UnknownNameError: unknown model name.
    """
    if linearization:
        raise ConfigError(
            "the anymal scenarios cannot be linearized (contact through the discrete SAP "
            "plant); use `primo simulate`",
            key="linearization",
        )
    check_scenario(scenario)
    normals = foot_normals(scenario.model)
    builder = DiagramBuilder()
    sim = AddAnymalPlant(builder, scenario)
    # The controller's own model plant: the same robot, its torso mass off by base_mass_error
    # (set in the URDF before Finalize, so it is the plant's default: the controller's own
    # context and its kinematic forest are made from the defaults, not from our context).
    ctrl_model = models.load(
        scenario.model,
        mu=scenario.mu,
        base_mass_scale=1.0 + scenario.controller.base_mass_error,
    )
    plant = sim.plant
    nu = plant.num_actuators()

    # Initial torso pose (standing, model default) and the reference.
    default_context = plant.CreateDefaultContext()
    X_WB0 = sim.frame("base").CalcPoseInWorld(default_context)
    p0 = np.asarray(X_WB0.translation(), dtype=float)  # [m]
    quaternion0 = X_WB0.rotation().ToQuaternion().wxyz()

    c = scenario.controller
    config = PidcConfig(
        contacts=tuple(
            Contact(f"{leg}_FOOT", "point", tuple(normals[i])) for i, leg in enumerate(LEGS)
        ),
        constraint="absolute",
        force_direction="normal",
        mu=scenario.mu,
        motion="object",
        law=c.law,
        kp=tuple(c.kp),
        kd=tuple(c.kd),
        task_frame="base",
        delta=c.delta,
    )
    controller = builder.AddSystem(ProjectedInverseDynamicsController(ctrl_model, config))
    controller.set_name("pidc")
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    # The applied torque (logged from here, so loggers do not evaluate the controller again).
    torque_port = controller.get_torque_output_port()
    if c.period > 0:
        hold = builder.AddSystem(ZeroOrderHold(c.period, nu))
        hold.set_name("torque_hold")
        Connect(builder, torque_port, hold.get_input_port())
        torque_port = hold.get_output_port()
    Connect(builder, torque_port, plant.get_actuation_input_port())

    ports = AddTorsoReference(builder, scenario, p0)
    for name, port in ports.items():
        Connect(builder, port, controller.get_reference_input_port(f"{name}_desired"))
    orientation = builder.AddSystem(ConstantVectorSource(quaternion0))
    orientation.set_name("torso_orientation_reference")
    Connect(
        builder,
        orientation.get_output_port(),
        controller.get_reference_input_port("orientation_desired"),
    )
    forces = builder.AddSystem(ConstantVectorSource(np.full(len(LEGS), c.contact_force)))
    forces.set_name("contact_force_desired")
    Connect(builder, forces.get_output_port(), controller.get_contact_force_desired_input_port())

    pu = scenario.push
    push_force_W = PushForce(_push_direction(pu), pu.magnitude, key="push")  # [N]
    if not (
        np.isfinite(pu.start) and pu.start >= 0 and np.isfinite(pu.duration) and pu.duration >= 0
    ):
        raise ConfigError(
            f"push window must have start ≥ 0 and duration ≥ 0 [s], got {pu.start}, {pu.duration}",
            key="push",
            value=(pu.start, pu.duration),
        )
    push_window = (float(pu.start), float(pu.start + pu.duration))  # [s]
    push = builder.AddSystem(
        ScheduledForceSource(
            sim.frame("base"), [(*push_window, push_force_W)], name="push", keys=["push"]
        )
    )
    builder.Connect(
        push.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port()
    )
    foot_frames = [sim.frame(f"{leg}_FOOT") for leg in LEGS]
    monitor = builder.AddSystem(FootContactMonitor(plant, foot_frames, normals))
    builder.Connect(
        plant.get_contact_results_output_port(), monitor.get_contact_results_input_port()
    )

    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(torque_port, builder, period),
        "position_desired": LogVectorOutput(ports["position"], builder, period),
        "foot_forces": LogVectorOutput(monitor.get_foot_forces_output_port(), builder, period),
        "normal_forces": LogVectorOutput(monitor.get_normal_forces_output_port(), builder, period),
        "slip_speeds": LogVectorOutput(monitor.get_slip_speeds_output_port(), builder, period),
        "push_force": LogVectorOutput(push.get_force_output_port(), builder, period),
    }
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger  # lazy: the rerun SDK

        extra = {
            "torso_position_desired": ["x", "y", "z"],
            "foot_normal_forces": list(LEGS),
            "push_force": ["fx", "fy", "fz"],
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
        Connect(builder, ports["position"], rerun.GetInputPort("torso_position_desired"))
        Connect(
            builder,
            monitor.get_normal_forces_output_port(),
            rerun.GetInputPort("foot_normal_forces"),
        )
        Connect(builder, push.get_force_output_port(), rerun.GetInputPort("push_force"))
        loggers["rerun"] = rerun

    diagram = builder.Build()
    diagram.set_name("anymal_ramp" if scenario.model == "anymal_ramp" else "anymal_circle")
    return AnymalBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=np.asarray(sim.default_q, dtype=float),
        equilibrium=None,
        p0=p0,
        normals=normals,
        push_window=push_window,
        push_force_W=push_force_W,
        foot_frames=foot_frames,
        base_frame=sim.frame("base"),
    )
