"""The closed loops of the ch. 5 PIDC experiments: the four-arm hand, and the dispatch.

:func:`MakeContactDiagram` builds the experiment of a scenario's schema
(:mod:`primo.diagrams.contact.schema`): ``lwr_wiping`` by
:func:`primo.diagrams.contact.build_wiping.MakeWipingDiagram`, the hand experiments by
:func:`MakeHandDiagram`:

- ``hand_box_circle`` (sec. 5.4.2, Fig. 5.7): the 9.2 kg box held by friction only; squeeze
  ramp, minimum-jerk lift by +0.1 m, then a horizontal circle of 0.1 m diameter under
  Cartesian PD; with ``neglect_object`` the controller's object model is m_o = 0, I_o = 0.
- ``hand_cylinder_mass_change`` (sec. 5.4.3, Fig. 5.9): the 3 kg cylinder at rest; from
  ``mass_change.time`` the *simulated* object is pulled down by m_add·g (an external force
  on the object's CoM through the plant's applied-spatial-force input — equivalent to 3 kg of
  sand for the translational dynamics, the sand's inertia is not modelled), and the
  controller's object model is increased in 1 kg steps at ``mass_change.update_times``.
- ``hand_gravity_assist`` (sec. 5.4.4): impedance law with K = 0, zero desired velocity and
  damping only; an external push moves the object, which then stays where it was left.

Fingertips (``fingertip``, :mod:`primo.models.lwr_hand`): ``"plate"`` (the YAMLs; the thesis'
triangular plate with three rubber feet) or ``"sphere"`` (one contact sphere). The controller
has one controlled contact point per finger either way (the plate centre in the feet's contact
plane, ``FINGERTIP_POINT``), so it treats the fingertip's rotation as free: a sphere rolls on
the object (box circle: flange rotation up to 73° relative to the box, 14 mm contact drift, an
estimated yaw 0.017–0.023 rad off), the plates hold it (1.2°, 0.4 mm, 3e-5 rad). The plates
resist only a limited moment (normal force × a few cm), so the nullspace posture gains are weak
(box: 0 / 10, damping only as eq. 5.16; cylinder 25 / 10): a stiff posture (400 / 40, needed
against the sphere's rolling) tips them during the lift (≈ 35°) and, in the mass-change
experiment, carries the extra load through the plates' moments (the cylinder sinks 1 mm instead
of the 27 mm the impedance predicts). Any posture stiffness toward the fixed target default_q
(the grasp before the lift) pushes a lifted box down: the torque the point-contact model spends
on rotating the plates about their contact points is held by the plates' moments, and each
arm's 6-D plate wrench then has a vertical force (K = 5 after the 0.1 m lift: 0.27 N·m and
2.16 N down per finger, 8.6 N in all, a steady 2.2 mm height error; issue 17). Fast lifts tip
the plates too (≈ 12° for a 0.8 s lift, the sphere ≈ 45°): the controller's inverse dynamics
moves the flange in directions its point-contact model treats as free.

Diagram (hand)::

    sources (lift/circle, squeeze ramp, object model) ──► PIDC ──torque──► plant ──state──┐
                                        ▲                                    ▲            │
                                        └── state ── ObjectStateEstimator ◄──┼────────────┘
                       ScheduledForceSource "object_force" ──spatial_forces──┘

Rates of the hand scenarios (the thesis gives none; the real arms ran through the KUKA FRI): the SAP
plant steps at ``time_step`` = 5 ms and the controller is evaluated once per plant step
(``controller.period: 0``: the torque from x(t_k) is held over the step), i.e. 200 Hz; the signals
are logged every 10 ms (a multiple of the step, so the loggers do not evaluate the controller
between steps); the object reference is tabulated at the controller ticks
(:func:`primo.systems.sources.tabulated_reference.MakeTabulatedReference`). With the plate
fingertips every claim holds at 5 ms; full runs 2.5 → 5 ms: box circle RMS 0.58 → 0.71 mm,
mass-change final error 0.25 → 0.46 mm (posture K = 5), gravity-assist drift 0.04 → 0.07 mm/s. What
remains of the box's height error with the exact model is SAP's regularized stiction: the feet creep
down the box at ≈ 74 µm/s at 5 ms (15 µm/s at 1 ms, ∝ the step) under ≈ 7.5 N of tangential load
each, and the estimator follows the fingertips (hold error 0.21 / 0.10 / 0.036 mm at 5 / 2.5 / 1 ms;
0.03 mm with the true object state). (With the single sphere fingertips the cylinder slipped out at
5 ms after the first model update; they were run at 2.5 ms.) ``--set time_step=0.0025`` or ``0.001``
runs the finer steps. ``controller.period > 0`` adds a zero-order hold at that period instead (its
state starts at the torque of the initial state). Only the fingertips, the object and the table are
collision geometry candidates (:func:`primo.models.lwr_hand.filter_arm_link_collisions`), and the
plant's output ports are not sampled (the loop reads only its state).

For ``primo linearize`` (hand scenarios) the closed loop is built with a *continuous* plant
in which each fingertip is welded to the object (the rigid-grasp constrained dynamics; Drake
cannot differentiate through the discrete SAP contact solver), the controller fed the true
state, constant references at the hold pose; see
:mod:`primo.diagrams.contact.linearization`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import ProximityProperties, RoleAssign
from pydrake.multibody.plant import CoulombFriction
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.contact.build_wiping import MakeWipingDiagram, WipingBuilt
from primo.diagrams.contact.control import (
    FINGERTIP_POINT,
    FINGERTIPS,
    hand_pidc_config,
    object_model_schedule,
    object_model_vector_from_body,
)
from primo.diagrams.contact.linearization import MakeHandLinearizationDiagram, RigidGraspBuilt
from primo.diagrams.contact.schema import (
    KINDS,
    ContactScenario,
    HandScenario,
    WipingScenario,
)
from primo.models.lwr_hand import filter_arm_link_collisions
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.core.ports import Connect
from primo.systems.monitors.estimators import ObjectStateEstimator
from primo.systems.monitors.sensor_noise import AddJointEncoderNoise
from primo.systems.sources.closed_form_references import CircleSource, MinimumJerkSource
from primo.systems.sources.disturbances import PushForce
from primo.systems.sources.scheduled_force import ScheduledForceSource
from primo.systems.sources.switched_reference import SwitchedReference
from primo.systems.sources.tabulated_reference import MakeTabulatedReference

GRAVITY = 9.81  # [m/s²]


@dataclass(kw_only=True)
class HandBuilt(BuiltDiagram):
    """A hand loop whose torque may pass a zero-order hold (``hold``; None: no hold).

    The hold's state starts at the controller's torque at the initial state (not at zero), so
    the first control period is not an unactuated drop.

    Attributes:
        scene_graph: the simulated plant's SceneGraph (friction of the fingertips, object).
        p0: the object's initial position, world [m] (3).
        model: the controller's own RobotModel of the hand and object.
        estimator: the ObjectStateEstimator feeding the controller.
        force: the ScheduledForceSource on the object (mass change and push; None: neither).
        push_force_W: the push's F_W, world [N] (3; None: no push).
        hold: the torque's ZeroOrderHold (None: ``controller.period`` = 0).
    """

    scene_graph: object
    p0: np.ndarray
    model: object
    estimator: ObjectStateEstimator
    force: ScheduledForceSource | None = None
    push_force_W: np.ndarray | None = None
    hold: ZeroOrderHold | None = None

    def set_initial_state(self, diagram_context) -> None:
        """The plant's initial state, then the hold's sample of the torque at it."""
        super().set_initial_state(diagram_context)
        if self.hold is not None:
            tau = self.controller.get_torque_output_port().Eval(
                self.controller.GetMyContextFromRoot(diagram_context)
            )
            self.hold.GetMyMutableContextFromRoot(diagram_context).SetDiscreteState(tau)


def MakeContactDiagram(
    scenario: ContactScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> WipingBuilt | HandBuilt | RigidGraspBuilt:
    """Builds the experiment of ``scenario``'s schema (:func:`MakeWipingDiagram` / hand).

    Args:
        scenario: a :class:`WipingScenario` or :class:`HandScenario`.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: the hand's rigid-grasp loop (wiping has none).

    Raises:
        UnknownNameError: ``kind`` is neither "wiping" nor "hand".
        ConfigError: ``kind`` is not the schema's own.
    """
    if scenario.kind not in KINDS:
        raise UnknownNameError("contact scenario kind", scenario.kind, KINDS)
    own = "wiping" if isinstance(scenario, WipingScenario) else "hand"
    if scenario.kind != own:
        raise ConfigError(
            f"kind must be {own!r} for a {type(scenario).__name__} (the keys of the other kind "
            f"are not in its schema), got {scenario.kind!r}",
            key="kind",
            value=scenario.kind,
        )
    if own == "wiping":
        return MakeWipingDiagram(scenario, rerun_path=rerun_path, linearization=linearization)
    return MakeHandDiagram(scenario, rerun_path=rerun_path, linearization=linearization)


def SetFingertipObjectFriction(plant, scene_graph, mu: float) -> list:
    """Sets the simulated fingertip–object Coulomb friction of the hand to ``mu`` [-].

    The proximity properties of the object's and of every fingertip's collision geometries get
    ``material/coulomb_friction`` = (μ, μ) (static = dynamic), replaced in the SceneGraph model
    (call it before a context is made), so the combined coefficient of a fingertip–object pair,
    Drake's 2 μ₁μ₂/(μ₁ + μ₂), is μ. The object's friction with the table changes with it.

    Returns:
        The GeometryIds changed (the object's first).

    Raises:
        ConfigError: μ negative or not finite (key ``contact_mu``).
    """
    if not (math.isfinite(mu) and mu >= 0):
        raise ConfigError(
            f"contact_mu must be a finite friction coefficient ≥ 0, got {mu}",
            key="contact_mu",
            value=mu,
        )
    bodies = [plant.GetBodyByName("object")] + [
        plant.GetBodyByName("fingertip", plant.GetModelInstanceByName(f"arm{i}"))
        for i in range(len(FINGERTIPS))
    ]
    inspector = scene_graph.model_inspector()
    changed = []
    for body in bodies:
        for geometry in plant.GetCollisionGeometriesForBody(body):
            properties = ProximityProperties(inspector.GetProximityProperties(geometry))
            properties.UpdateProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
            scene_graph.AssignRole(plant.get_source_id(), geometry, properties, RoleAssign.kReplace)
            changed.append(geometry)
    return changed


def _hand_reference_sources(builder, scenario, p0):
    """Lift (min-jerk) then circle (sec. 5.4.2); returns the system with the 3 outputs."""
    m = scenario.motion
    p_lift = p0 + np.array([0.0, 0.0, m.lift])
    lift = builder.AddSystem(
        MinimumJerkSource(p0, p_lift, duration=m.lift_duration, t0=m.lift_start)
    )
    lift.set_name("lift")
    if m.circle_diameter <= 0:
        return lift
    r = 0.5 * m.circle_diameter
    # θ(t_c) = 0 at p_lift: center −r along x, counter-clockwise in x-y.
    circle = builder.AddSystem(
        CircleSource(
            p_lift - np.array([r, 0.0, 0.0]),
            r,
            frequency=m.circle_frequency,
            phase=-2 * math.pi * m.circle_frequency * m.circle_start,
        )
    )
    circle.set_name("circle")
    switch = builder.AddSystem(SwitchedReference(3, m.circle_start))
    for name in ("position", "velocity", "acceleration"):
        Connect(builder, lift.GetOutputPort(name), switch.GetInputPort(f"a_{name}"))
        Connect(builder, circle.GetOutputPort(name), switch.GetInputPort(f"b_{name}"))
    return switch


def _add_hand_references(builder, scenario, p0):
    """The hand's object reference: the closed-form sources, tabulated at the control period.

    :func:`primo.systems.sources.tabulated_reference.MakeTabulatedReference` samples them at every
    controller tick (multiples of the control period, through the run's end + 1 s), so the
    controller sees the closed-form values and the simulation runs no Python reference code
    per step.
    """
    exact = DiagramBuilder()
    source = _hand_reference_sources(exact, scenario, p0)
    for name in ("position", "velocity", "acceleration"):
        exact.ExportOutput(source.GetOutputPort(name), name)
    period = scenario.controller.period or scenario.time_step
    if not (period > 0):
        period = 1e-3  # a continuous plant: the reference's knots every millisecond
    count = int(math.ceil((scenario.duration + 1.0) / period)) + 1
    reference = builder.AddSystem(
        MakeTabulatedReference(exact.Build(), period * np.arange(count), name="object_reference")
    )
    return reference


def AddHandReferences(
    builder: DiagramBuilder,
    scenario: HandScenario,
    p0: np.ndarray,
    controller: ProjectedInverseDynamicsController,
):
    """Adds the object's pose reference of a hand loop and connects it to the PIDC ``controller``.

    The tabulated ``object_reference`` (lift, then circle) drives the controller's
    ``{position, velocity, acceleration}_desired``; a constant ``orientation_reference``, the
    identity quaternion (w, x, y, z), its ``orientation_desired``. Shared by
    :func:`MakeHandDiagram` and :func:`primo.diagrams.contact.regrasp.MakeHandRegraspDiagram`.

    Args:
        builder: the loop's DiagramBuilder.
        scenario: the hand scenario (its motion, controller period, time step, duration).
        p0: the object's initial position, world [m] (3).
        controller: the :class:`ProjectedInverseDynamicsController` in ``builder``.

    Returns:
        the reference system (outputs ``position``, ``velocity``, ``acceleration``).
    """
    reference = _add_hand_references(builder, scenario, p0)
    for name in ("position", "velocity", "acceleration"):
        Connect(builder, reference.GetOutputPort(name), controller.GetInputPort(f"{name}_desired"))
    orientation = builder.AddSystem(ConstantVectorSource([1.0, 0.0, 0.0, 0.0]))
    orientation.set_name("orientation_reference")
    Connect(builder, orientation.get_output_port(), controller.GetInputPort("orientation_desired"))
    return reference


def AddHandLoggers(
    builder: DiagramBuilder,
    scenario: HandScenario,
    sim,
    torque_port,
    reference,
    signals: dict,
    rerun_path: str | None,
    rerun_signals: dict,
) -> dict:
    """Adds the loggers of a hand loop (and its rerun logger) and returns them by name.

    Every hand loop logs the plant's ``state``, the applied ``torque`` and the object's
    ``reference`` position, then the loop's own ``signals``, each every
    ``logger.signal_period``; with a ``rerun_path`` and ``logger.rerun`` a rerun logger
    (``loggers["rerun"]``) gets the torque and the loop's ``rerun_signals``. Shared by
    :func:`MakeHandDiagram` and :func:`primo.diagrams.contact.regrasp.MakeHandRegraspDiagram`.

    Args:
        builder: the loop's DiagramBuilder.
        scenario: the hand scenario (its ``logger``).
        sim: the simulated RobotModel (``.plant``, ``.scene_graph``).
        torque_port: the torque applied to the plant (logged here, so the loggers do not
            evaluate the controller again).
        reference: the system of :func:`AddHandReferences`.
        signals: logger name → output port, logged in this order after the three above.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        rerun_signals: rerun series name → (its size or labels, output port), in this order.

    Returns:
        the loggers by name (``"rerun"``: the rerun logger, if added).
    """
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(sim.plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(torque_port, builder, period),
        "reference": LogVectorOutput(reference.GetOutputPort("position"), builder, period),
    }
    for name, port in signals.items():
        loggers[name] = LogVectorOutput(port, builder, period)
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger  # lazy: the rerun SDK

        rerun = AddRerunLogger(
            builder,
            sim.plant,
            sim.scene_graph,
            path=rerun_path,
            extra_ports={name: size for name, (size, _) in rerun_signals.items()},
            **scenario.logger.rerun_options(),
        )
        Connect(builder, torque_port, rerun.GetInputPort("torque"))
        for name, (_, port) in rerun_signals.items():
            Connect(builder, port, rerun.GetInputPort(name))
        loggers["rerun"] = rerun
    return loggers


def AddHandPlant(builder, scenario: HandScenario):
    """Adds the simulated hand (SAP plant, object, contact settings) to ``builder``.

    The plant of :func:`MakeHandDiagram` alone (also the plant-alone replay of
    :mod:`primo.analysis.bench.realtime`); returns the loaded RobotModel (``.plant``,
    ``.scene_graph``).
    """
    sim = models.load(
        "lwr_hand",
        builder=builder,
        time_step=scenario.time_step,
        discrete_contact_approximation=scenario.contact_approximation,
        obj=scenario.obj,
        fingertip=scenario.fingertip,
        sampled_output_ports=False,  # the loop reads only the state (no contact results)
    )
    filter_arm_link_collisions(sim.plant, sim.scene_graph)  # fingertip/object pairs only
    SetFingertipObjectFriction(sim.plant, sim.scene_graph, scenario.contact_mu)
    return sim


def MakeHandDiagram(
    scenario: HandScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> HandBuilt | RigidGraspBuilt:
    """Builds a hand experiment (module docstring).

    Args:
        scenario: the typed hand scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: the rigid-grasp loop of
            :func:`primo.diagrams.contact.linearization.MakeHandLinearizationDiagram` instead.

    Raises:
        ConfigError, UnknownNameError: inconsistent scenario values.
    """
    if linearization:
        return MakeHandLinearizationDiagram(scenario)
    period = scenario.controller.period
    if not (np.isfinite(period) and period >= 0):
        raise ConfigError(
            f"controller.period must be ≥ 0 [s], got {period}",
            key="controller.period",
            value=period,
        )
    builder = DiagramBuilder()
    sim = AddHandPlant(builder, scenario)
    ctrl_model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    plant = sim.plant
    estimator = builder.AddSystem(
        ObjectStateEstimator(
            ctrl_model,
            FINGERTIPS,
            "object",
            source=scenario.controller.state_source,
            offsets=[FINGERTIP_POINT] * len(FINGERTIPS),
        )
    )
    controller = builder.AddSystem(
        ProjectedInverseDynamicsController(ctrl_model, hand_pidc_config(scenario))
    )
    noise = scenario.sensor_noise
    encoders = AddJointEncoderNoise(
        builder,
        plant,
        position_std=noise.position_std,
        velocity_std=noise.velocity_std,
        period=noise.period or scenario.time_step,
        seed=noise.seed,
    )
    measured = plant.get_state_output_port() if encoders is None else encoders.get_output_port()
    Connect(builder, measured, estimator.get_plant_state_input_port())
    Connect(builder, estimator.get_state_output_port(), controller.get_state_input_port())
    # The applied torque (logged from here, so the loggers do not evaluate the controller again).
    torque_port, hold = controller.get_torque_output_port(), None
    if scenario.controller.period > 0:
        hold = builder.AddSystem(
            ZeroOrderHold(scenario.controller.period, plant.num_actuated_dofs())
        )
        hold.set_name("torque_hold")
        Connect(builder, torque_port, hold.get_input_port())
        torque_port = hold.get_output_port()
    Connect(builder, torque_port, plant.get_actuation_input_port())

    object_body = plant.GetBodyByName("object")
    p0 = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), object_body).translation()
    reference = AddHandReferences(builder, scenario, p0, controller)

    m = scenario.motion
    squeeze = PiecewisePolynomial.FirstOrderHold(
        [0.0, max(m.squeeze_ramp, 1e-6)],
        np.tile([[m.squeeze_start, m.squeeze]], (4, 1)),
    )
    squeeze_source = builder.AddSystem(TrajectorySource(squeeze))
    squeeze_source.set_name("squeeze")
    Connect(
        builder, squeeze_source.get_output_port(), controller.GetInputPort("contact_force_desired")
    )

    nominal = object_model_vector_from_body(object_body)
    times, values = object_model_schedule(scenario, nominal)
    if len(times) == 1:
        model_source = builder.AddSystem(ConstantVectorSource(values[0]))
    else:
        model_source = builder.AddSystem(
            TrajectorySource(
                PiecewisePolynomial.ZeroOrderHold(
                    times + [max(scenario.duration, times[-1]) + 1.0],
                    np.array(values + [values[-1]]).T,
                )
            )
        )
    model_source.set_name("object_model")
    Connect(builder, model_source.get_output_port(), controller.GetInputPort("object_model"))

    pieces, keys = [], []
    if scenario.mass_change.enabled:
        mc = scenario.mass_change
        pieces.append((mc.time, math.inf, [0.0, 0.0, -mc.mass * GRAVITY]))
        keys.append("mass_change")
    push_force_W = None
    if scenario.push.enabled:
        pu = scenario.push
        push_force_W = PushForce(pu.force, pu.magnitude, key="push")  # [N]
        pieces.append((pu.start, pu.start + pu.duration, push_force_W))
        keys.append("push")
    force_source = None
    if pieces:
        force_source = builder.AddSystem(
            ScheduledForceSource(object_body.body_frame(), pieces, name="object_force", keys=keys)
        )
        builder.Connect(
            force_source.get_spatial_forces_output_port(),
            plant.get_applied_spatial_force_input_port(),
        )

    signals = {
        "object_estimated": estimator.GetOutputPort("object_pose_estimated"),
        "object_true": estimator.GetOutputPort("object_pose_true"),
        "object_model": model_source.get_output_port(),
    }
    for name in ("contact_force", "friction_margin", "friction_violation", "slip", "task_error"):
        signals[name] = controller.GetOutputPort(name)
    rerun_signals = {
        "object_position_desired": (["x", "y", "z"], reference.GetOutputPort("position")),
        "object_pose_estimated": (7, estimator.GetOutputPort("object_pose_estimated")),
        "object_pose_true": (7, estimator.GetOutputPort("object_pose_true")),
        "friction_margin": (4, controller.GetOutputPort("friction_margin")),
        "friction_violation": (1, controller.GetOutputPort("friction_violation")),
        "slip": (1, controller.GetOutputPort("slip")),
    }
    loggers = AddHandLoggers(
        builder, scenario, sim, torque_port, reference, signals, rerun_path, rerun_signals
    )
    diagram = builder.Build()
    diagram.set_name(f"hand_{scenario.obj}")
    return HandBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=sim.default_q.copy(),
        scene_graph=sim.scene_graph,
        p0=p0,
        model=ctrl_model,
        estimator=estimator,
        force=force_source,
        push_force_W=push_force_W,
        hold=hold,
    )
