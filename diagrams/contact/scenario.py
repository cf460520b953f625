"""PIDC scenarios of thesis ch. 5: LWR wiping a table and the four-arm hand holding an object.

One schema (:class:`ContactScenario`, ``kind`` selects the experiment) and two builders:

- ``lwr_wiping`` (sec. 5.1, Figs. 5.1–5.3): the LWR presses its tool with 5 N on a table while
  the tool tip follows a circle of radius 0.1 m in x-y with its orientation held and the posture
  as secondary task; PIDC (eqs. 2.49/2.51) or the Stack-of-Tasks baseline (eq. 2.41). The
  metrics run both and report mean/std of the contact force, the tracking error and the mean
  |τ| (``compare_sot``). The controller's contact is one normal row at the frame ``tool_tip``
  (``Contact("tool_tip", "normal", (0, 0, 1))``: only the normal velocity is constrained, the
  tangential wiping motion is free). Simulation choices that make the simulated force the
  commanded one (each tested): a ball tool (``wiping.tool = "ball"``, one contact point at
  ``tool_tip``; the flat disc of ``primo.models.lwr`` is flush with the flange face and rocks on its
  rim), the ``lagged`` discrete contact approximation (SAP's convex friction model lifts a
  sliding contact off the table every step, normal velocity ≈ μ‖v_t‖, so the force is
  impulsive), a table only under the circle (the upper arm hits a larger one), and a circle
  that starts at the tool and runs away from the base (the elbow limit A4 = 120° is reached
  near the base). The desired force ramps up in ``force_ramp``; optional PI feedback of the
  measured normal force (:class:`NormalForceCommand`) rejects the normal force the unmodeled
  table friction induces through the arm's inertia coupling (≈ Λ_c J_c M⁻¹J_tᵀ f_t, ±0.5 N
  without it). With the exact model PIDC and SoT give the same τ (proof in
  :mod:`primo.systems.controllers.pidc.controller`), so their numbers agree to rounding.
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

Fault-study keys (for Monte-Carlo batches; their defaults change no number):

- ``push.magnitude`` [N] (hand): > 0 makes the push F_W = magnitude · force/‖force‖
  (:func:`primo.systems.sources.disturbances.PushForce`), so a batch can draw ``push.force`` from an
  isotropic
  Gaussian (a uniform direction) and the magnitude on its own; 0 applies ``push.force`` as given.
- ``contact_mu`` [-] (hand): the *simulated* fingertip–object Coulomb friction (static =
  dynamic). The plant's proximity properties of the object and of every fingertip geometry
  (sphere or the plate's feet) are replaced by μ (SceneGraph ``RoleAssign.kReplace``, before a
  context exists), so Drake's combined coefficient of a pair, 2 μ₁μ₂/(μ₁ + μ₂), is μ (the model's
  own values are 1.0 and 1.0, the default). The object's μ also enters its friction with the
  table (0.5 there; the held object never touches it). ``controller.mu`` is the controller's
  *belief* and does not follow: a study of the real friction asks how the nominal controller
  (μ = 1, the thesis' value) copes when the real contact is more slippery, and its
  ``friction_margin`` / ``friction_violation`` outputs are computed with that belief (override
  both keys for a controller that knows μ).
- ``wiping.surface_height_error`` e [m] (wiping): the real table top is e higher (+) than the
  controller believes. The controllers have no surface height of their own (PIDC and SoT
  constrain the normal velocity and command the normal force; the circle is x-y only, and the
  posture, whose target ``start_q`` has the tool on the nominal surface, acts in the contact's
  nullspace): their nominal surface is where the tool tip is at ``start_q``, the initial state
  of every run. So only the simulated table moves (its top at the start tool tip's height + e);
  the controllers' models, references and the initial state stay. e > 0: the ball starts e
  inside the table (+5 mm: a 59 N force in the first 1 ms sample); e < 0: it starts |e| above
  it and the commanded force accelerates it down until it lands (−5 mm: at 0.115 s, a 45 N
  impact). Either way the force error is below 0.2 N from 1.2 s on and 0.035 N from 1.5 s on
  (the force integral unwinds), so a study of e wants ``wiping.skip`` ≥ 1.5 s: with the 1 s
  default ``contact_force_error_max`` sees the tail (0.78 N at −5 mm, 0.55 N at +5 mm).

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
                                         ObjectForceSource ──spatial_forces──┘

Rates of the hand scenarios (the thesis gives none; the real arms ran through the KUKA FRI):
the SAP plant steps at ``time_step`` = 5 ms and the controller is evaluated once per plant
step (``controller.period: 0``: the torque from x(t_k) is held over the step), i.e. 200 Hz; the
signals are logged every 10 ms (a multiple of the step, so the loggers do not evaluate the
controller between steps); the object reference is tabulated at the controller ticks
(:func:`primo.systems.sources.trajectories.MakeTabulatedReference`). With the plate fingertips every
claim
holds at 5 ms; full runs 2.5 → 5 ms: box circle RMS 0.58 → 0.71 mm, mass-change final error
0.25 → 0.46 mm (posture K = 5), gravity-assist drift 0.04 → 0.07 mm/s. What remains of the
box's height error with the exact model is SAP's regularized stiction: the feet creep down the
box at ≈ 74 µm/s at 5 ms (15 µm/s at 1 ms, ∝ the step) under ≈ 7.5 N of tangential load each,
and the estimator follows the fingertips (hold error 0.21 / 0.10 / 0.036 mm at 5 / 2.5 / 1 ms;
0.03 mm with the true object state). (With the single
sphere fingertips the cylinder slipped out at 5 ms after the first model update; they were
run at 2.5 ms.) ``--set time_step=0.0025`` or ``0.001`` runs the finer steps.
``controller.period > 0`` adds a zero-order hold at that period instead (its state starts at
the torque of the initial state). Only the fingertips, the object and the table are collision
geometry candidates (:func:`primo.models.lwr_hand.filter_arm_link_collisions`), and the plant's
output ports are not sampled (the loop reads only its state).

For ``primo linearize`` (hand scenarios) the closed loop is built with a *continuous* plant
in which each fingertip is welded to the object (the rigid-grasp constrained dynamics; Drake
cannot differentiate through the discrete SAP contact solver), the controller fed the true
state, constant references at the hold pose; see :func:`MakeHandDiagram`.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.scenario import LoggerConfig, SensorNoiseConfig
from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms
from primo.diagrams.validation import DISCRETE_CONTACT_STEP
from primo.models.lwr_hand import FINGERTIP_CONTACT_OFFSET
from primo.systems.controllers.pidc.controller import (
    Contact,
    PidcConfig,
    ProjectedInverseDynamicsController,
    StackOfTasksContactController,
    object_model_vector,
)
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.core.ports import Connect
from primo.systems.monitors.sensor_noise import AddJointEncoderNoise
from primo.systems.sources.disturbances import PushForce

KINDS = ("wiping", "hand")
GRAVITY = 9.81  # [m/s²]

# ----------------------------------------------------------------------------------------------
# Schema
# ----------------------------------------------------------------------------------------------


@dataclass
class WipingConfig:
    """Sec. 5.1: the wiping task."""

    scheme: str = "pidc"  # "pidc" or "sot" (the simulated controller)
    compare_sot: bool = True  # metrics also simulate the other scheme
    force: float = 5.0  # desired normal force [N]
    radius: float = 0.1  # circle radius [m]
    frequency: float = 0.25  # revolutions per second [Hz]
    # Circle center − (start tool tip + radius·x) [m]: 0 puts the start on the circle (at its
    # −x point; the circle runs counterclockwise away from the base).
    center_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])
    # Ball tool tip at (0.50, 0, 0.30) m, tool axis down (planar IK, q1 = q3 = q5 = q7 = 0) [rad]
    start_q: list[float] = field(
        default_factory=lambda: [0.0, -0.5387, 0.0, 1.7459, 0.0, -0.857, 0.0]
    )
    kp: list[float] = field(default_factory=lambda: [2500.0])  # task K [1/s²] (x, y)
    kd: list[float] = field(default_factory=lambda: [100.0])  # task D [1/s]
    orientation_kp: float = 1.0e4  # [1/s²] (stiff: the tool rim must not tilt)
    orientation_kd: float = 200.0  # [1/s]
    posture_kp: float = 25.0  # nullspace posture K [1/s²]
    posture_kd: float = 10.0  # [1/s]
    table_mu: float = 0.2  # Coulomb friction table ↔ tool
    # The real (simulated) table top is this much higher (+) than the controller believes [m]:
    # the table moves, the controllers' nominal surface (the tool tip at start_q, the initial
    # state) stays (module docstring).
    surface_height_error: float = 0.0
    tool: str = "ball"  # LWR tool shape (primo.models.lwr TOOL_SHAPES): "ball" or "disc"
    table_stiffness: float = 2e4  # point-contact stiffness of the table surface [N/m]
    table_dissipation: float = 20.0  # Hunt-Crossley dissipation [s/m] (lagged, similar)
    table_relaxation_time: float = 0.1  # SAP's Kelvin-Voigt dissipation time scale [s]
    force_ramp: float = 0.2  # the desired force ramps from 0 to ``force`` in this time [s]
    force_kp: float = 0.0  # proportional feedback of the measured normal force [-]
    force_ki: float = 50.0  # integral feedback of the measured normal force [1/s] (0: off)
    skip: float = 1.0  # metrics ignore the first seconds (contact settling) [s]


@dataclass
class HandMotionConfig:
    """Secs. 5.4.2–5.4.4: squeeze, lift, circle."""

    squeeze_start: float = 100.0  # desired normal force per finger at t = 0 [N]
    squeeze: float = 100.0  # after the ramp [N]
    squeeze_ramp: float = 0.3  # ramp duration [s]
    lift: float = 0.1  # lift height [m] (0: hold at rest)
    lift_start: float = 0.5  # [s]
    lift_duration: float = 1.5  # [s]
    circle_diameter: float = 0.1  # [m] (0: no circle)
    circle_start: float = 2.5  # [s]
    circle_frequency: float = 0.2  # [Hz]


@dataclass
class HandControllerConfig:
    """Object PD / impedance and nullspace terms."""

    law: str = "pd"  # "pd" (sec. 5.4.2) or "impedance" (eq. 5.17)
    kp: list[float] = field(default_factory=lambda: [400.0, 400.0, 400.0, 400.0, 400.0, 400.0])
    kd: list[float] = field(default_factory=lambda: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0])
    posture_kp: float = 25.0  # nullspace posture K [1/s²]
    posture_kd: float = 10.0  # [1/s]
    delta: float = 0.0  # joint damping δ [N·m·s/rad]
    mu: float = 1.0  # friction used for the margins
    neglect_object: bool = False  # controller object model m_o = 0, I_o = 0
    # A model error of the controller's object model (the simulated object is unchanged):
    object_mass_error: float = 0.0  # [kg] added to the controller's object mass m_o
    object_inertia_scale: float = 1.0  # the controller's I_o × this (≥ 0)
    state_source: str = "estimated"  # "estimated" (fingertips) or "true"
    # Contact forces: "heuristic" (the thesis: squeeze toward the centroid) or "qp" (beyond the
    # thesis: the squeeze closest to it that keeps the predicted forces in the friction cones
    # with qp_margin [N] and ≥ qp_force_min [N] normal force; PidcConfig).
    force_distribution: str = "heuristic"
    qp_solver: str = "osqp"
    qp_margin: float = 2.0  # [N]
    qp_force_min: float = 1.0  # [N]
    # Control period [s]: the torque is sampled into a zero-order hold at this rate (a multiple
    # of the plant step); 0: the controller is evaluated at every plant step (no hold).
    period: float = 0.0


@dataclass
class MassChangeConfig:
    """Sec. 5.4.3: extra mass on the simulated object, then model updates."""

    enabled: bool = False
    time: float = 1.0  # the extra mass appears [s]
    mass: float = 3.0  # [kg]
    update_times: list[float] = field(default_factory=lambda: [3.0, 5.0, 7.0])  # [s]
    update_step: float = 1.0  # [kg] added to the controller's model at each update


@dataclass
class PushConfig:
    """Sec. 5.4.4: an external push on the object."""

    # primo.diagrams.validation: a push magnitude is ≥ 0 (PushForce checks it again at the build).
    FIELD_RULES: ClassVar[dict] = {"magnitude": ("non_negative", "a push magnitude [N]")}

    enabled: bool = False
    force: list[float] = field(default_factory=lambda: [20.0, 0.0, 0.0])  # F_W [N]
    # ‖F_W‖ [N], ≥ 0; 0: F_W = force; > 0: magnitude along force/‖force‖ (PushForce).
    magnitude: float = 0.0
    start: float = 1.0  # [s]
    duration: float = 1.0  # [s]
    drift_window: float = 1.0  # drift measured over this window after settling [s]
    settle: float = 1.0  # time after the push before the drift window [s]


@dataclass
class ContactScenario:
    """Scenario schema of the ch. 5 PIDC experiments."""

    # primo.diagrams.validation: the plant must be discrete (time_step = 0 would hang in stiff
    # contact).
    FIELD_RULES: ClassVar[dict] = {"time_step": DISCRETE_CONTACT_STEP}

    kind: str = "hand"  # "wiping" or "hand"
    obj: str = "box"  # hand object: "box" or "cylinder"
    fingertip: str = "plate"  # hand fingertips: "plate" (3 feet, primo.models.lwr_hand) or "sphere"
    # Hand only: the simulated fingertip–object Coulomb friction [-] (plant geometry, static =
    # dynamic); controller.mu, the controller's belief, does not follow (module docstring).
    contact_mu: float = 1.0
    duration: float = 10.0  # [s]
    time_step: float = 1e-3  # plant step [s]
    contact_approximation: str = "sap"  # Drake discrete contact approximation (sap, lagged, ...)
    wiping: WipingConfig = field(default_factory=WipingConfig)
    motion: HandMotionConfig = field(default_factory=HandMotionConfig)
    controller: HandControllerConfig = field(default_factory=HandControllerConfig)
    mass_change: MassChangeConfig = field(default_factory=MassChangeConfig)
    sensor_noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)  # hand only
    push: PushConfig = field(default_factory=PushConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0  # unused (deterministic scenarios), kept for batch runs


# ----------------------------------------------------------------------------------------------
# Small sources
# ----------------------------------------------------------------------------------------------


class ObjectForceSource(LeafSystem):
    """External forces on a body's origin from a schedule of (t_start, t_end, F_W) pieces.

    .. pydrake_system::

        name: ObjectForceSource
        output_ports:
        - spatial_forces
        - force

    Args:
        plant: the simulated plant; body: the body the forces act on (at its origin).
        pieces: (t_start [s], t_end [s], F_W (3) [N]); the active pieces are summed.
    """

    def __init__(self, plant, body, pieces):
        super().__init__()
        self._body_index = body.index()
        self._pieces = [(float(a), float(b), np.asarray(f, float)) for a, b, f in pieces]
        ticket = {self.time_ticket()}
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "force", 3, lambda c, o: o.SetFromVector(self.force_at(c.get_time())), ticket
        )
        self.set_name("object_force")

    def force_at(self, t: float) -> np.ndarray:
        """F_W(t) [N]."""
        total = np.zeros(3)
        for start, end, force in self._pieces:
            if start <= t < end:
                total += force
        return total

    def _calc_spatial(self, context, output):
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = np.zeros(3)
        force.F_Bq_W = SpatialForce(np.zeros(3), self.force_at(context.get_time()))
        output.set_value([force])


class SwitchedReference(LeafSystem):
    """Position/velocity/acceleration of source ``a`` before ``t_switch``, of ``b`` after.

    .. pydrake_system::

        name: SwitchedReference
        input_ports:
        - a_position
        - a_velocity
        - a_acceleration
        - b_position
        - b_velocity
        - b_acceleration
        output_ports:
        - position
        - velocity
        - acceleration
    """

    def __init__(self, n: int, t_switch: float):
        super().__init__()
        self._t_switch = float(t_switch)
        self._inputs = {}
        for source in ("a", "b"):
            for name in ("position", "velocity", "acceleration"):
                key = f"{source}_{name}"
                self._inputs[key] = self.DeclareVectorInputPort(key, n)
        for name in ("position", "velocity", "acceleration"):
            self.DeclareVectorOutputPort(name, n, self._calc(name))
        self.set_name("reference_switch")

    def _calc(self, name):
        def calc(context, output):
            source = "a" if context.get_time() < self._t_switch else "b"
            output.SetFromVector(self._inputs[f"{source}_{name}"].Eval(context))

        return calc


# ----------------------------------------------------------------------------------------------
# Hand
# ----------------------------------------------------------------------------------------------

FINGERTIPS = tuple(f"arm{i}.fingertip" for i in range(4))
# The controlled point in the fingertip frame (z along the flange axis, toward the object): the
# sphere's surface point facing the object / the plate centre in the feet's contact plane.
FINGERTIP_POINT = FINGERTIP_CONTACT_OFFSET


def hand_pidc_config(scenario: ContactScenario) -> PidcConfig:
    """The PIDC configuration of the hand experiments (rigid grasp, object pose task)."""
    c = scenario.controller
    return PidcConfig(
        contacts=tuple(Contact(frame, "point", offset=FINGERTIP_POINT) for frame in FINGERTIPS),
        constraint="rigid_grasp",
        object_frame="object",
        force_direction="centroid",
        mu=c.mu,
        motion="object",
        law=c.law,
        kp=tuple(c.kp),
        kd=tuple(c.kd),
        posture_kp=c.posture_kp,
        posture_kd=c.posture_kd,
        delta=c.delta,
        force_distribution=c.force_distribution,
        qp_solver=c.qp_solver,
        qp_margin=c.qp_margin,
        qp_force_min=c.qp_force_min,
    )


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
    from pydrake.geometry import ProximityProperties, RoleAssign
    from pydrake.multibody.plant import CoulombFriction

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


def _controller_object_model(scenario, true_model: np.ndarray) -> np.ndarray:
    """The controller's object model (7) from the true one.

    ``neglect_object``: zeros; else the true mass + ``object_mass_error`` and the inertia ×
    ``object_inertia_scale``.

    Raises:
        ConfigError: a model mass < 0 or an inertia scale < 0.
    """
    c = scenario.controller
    if c.neglect_object:
        return np.zeros(7)
    model = true_model.copy()
    model[0] += c.object_mass_error
    if model[0] < 0:
        raise ConfigError(
            f"controller.object_mass_error = {c.object_mass_error:g} kg leaves a negative model "
            f"mass ({model[0]:g} kg; the object weighs {true_model[0]:g} kg)",
            key="controller.object_mass_error",
            value=c.object_mass_error,
        )
    if c.object_inertia_scale < 0:
        raise ConfigError(
            f"controller.object_inertia_scale must be ≥ 0, got {c.object_inertia_scale:g}",
            key="controller.object_inertia_scale",
            value=c.object_inertia_scale,
        )
    model[1:] *= c.object_inertia_scale
    return model


def _object_model_schedule(scenario, nominal: np.ndarray):
    """(times, values) of the controller's object model (7) over the run."""
    nominal = _controller_object_model(scenario, nominal)
    value = nominal.copy()
    times, values = [0.0], [value.copy()]
    if scenario.mass_change.enabled and not scenario.controller.neglect_object:
        times_given = np.asarray(scenario.mass_change.update_times, dtype=float)
        if np.any(times_given <= 0) or np.any(np.diff(times_given) <= 0):
            raise ConfigError(
                "mass_change.update_times must be increasing times > 0 [s], got "
                f"{scenario.mass_change.update_times}",
                key="mass_change.update_times",
                value=scenario.mass_change.update_times,
            )
        scale = 1.0
        for t in scenario.mass_change.update_times:
            new_mass = nominal[0] * scale + scenario.mass_change.update_step
            scale = new_mass / nominal[0]
            value = nominal * scale  # inertia scaled with the mass (same shape, more sand)
            times.append(float(t))
            values.append(value.copy())
    return times, values


def _hand_reference_sources(builder, scenario, p0):
    """Lift (min-jerk) then circle (sec. 5.4.2); returns the system with the 3 outputs."""
    from primo.systems.sources.trajectories import CircleSource, MinimumJerkSource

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

    :func:`primo.systems.sources.trajectories.MakeTabulatedReference` samples them at every
    controller tick
    (multiples of the control period, through the run's end + 1 s), so the controller sees the
    closed-form values and the simulation runs no Python reference code per step.
    """
    from pydrake.systems.framework import DiagramBuilder

    from primo.systems.sources.trajectories import MakeTabulatedReference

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


def MakeHandDiagram(
    scenario: ContactScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """Builds a hand experiment (module docstring).

    Raises:
        ConfigError, UnknownNameError: inconsistent scenario values.
    """
    if linearization:
        return _make_hand_linearization(scenario)
    period = scenario.controller.period
    if not (np.isfinite(period) and period >= 0):
        raise ConfigError(
            f"controller.period must be ≥ 0 [s], got {period}",
            key="controller.period",
            value=period,
        )
    builder = DiagramBuilder()
    sim = models.load(
        "lwr_hand",
        builder=builder,
        time_step=scenario.time_step,
        discrete_contact_approximation=scenario.contact_approximation,
        obj=scenario.obj,
        fingertip=scenario.fingertip,
        sampled_output_ports=False,  # the loop reads only the state (no contact results)
    )
    from primo.models.lwr_hand import filter_arm_link_collisions

    filter_arm_link_collisions(sim.plant, sim.scene_graph)  # fingertip/object pairs only
    SetFingertipObjectFriction(sim.plant, sim.scene_graph, scenario.contact_mu)
    ctrl_model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    plant = sim.plant
    from primo.systems.monitors.estimators import ObjectStateEstimator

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
    reference = _add_hand_references(builder, scenario, p0)
    for name in ("position", "velocity", "acceleration"):
        Connect(builder, reference.GetOutputPort(name), controller.GetInputPort(f"{name}_desired"))
    orientation = builder.AddSystem(ConstantVectorSource([1.0, 0.0, 0.0, 0.0]))
    orientation.set_name("orientation_reference")
    Connect(builder, orientation.get_output_port(), controller.GetInputPort("orientation_desired"))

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
    times, values = _object_model_schedule(scenario, nominal)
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

    pieces = []
    if scenario.mass_change.enabled:
        mc = scenario.mass_change
        pieces.append((mc.time, math.inf, [0.0, 0.0, -mc.mass * GRAVITY]))
    push_force_W = None
    if scenario.push.enabled:
        pu = scenario.push
        push_force_W = PushForce(pu.force, pu.magnitude, key="push")  # [N]
        pieces.append((pu.start, pu.start + pu.duration, push_force_W))
    force_source = None
    if pieces:
        force_source = builder.AddSystem(ObjectForceSource(plant, object_body, pieces))
        builder.Connect(
            force_source.GetOutputPort("spatial_forces"),
            plant.get_applied_spatial_force_input_port(),
        )

    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(torque_port, builder, period),
        "reference": LogVectorOutput(reference.GetOutputPort("position"), builder, period),
        "object_estimated": LogVectorOutput(
            estimator.GetOutputPort("object_pose_estimated"), builder, period
        ),
        "object_true": LogVectorOutput(
            estimator.GetOutputPort("object_pose_true"), builder, period
        ),
        "object_model": LogVectorOutput(model_source.get_output_port(), builder, period),
    }
    for name in ("contact_force", "friction_margin", "friction_violation", "slip", "task_error"):
        loggers[name] = LogVectorOutput(controller.GetOutputPort(name), builder, period)
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        rerun = AddRerunLogger(
            builder,
            plant,
            sim.scene_graph,
            path=rerun_path,
            extra_ports={
                "object_position_desired": ["x", "y", "z"],
                "object_pose_estimated": 7,
                "object_pose_true": 7,
                "friction_margin": 4,
                "friction_violation": 1,
                "slip": 1,
            },
            **scenario.logger.rerun_options(),
        )
        Connect(builder, torque_port, rerun.GetInputPort("torque"))
        Connect(
            builder,
            reference.GetOutputPort("position"),
            rerun.GetInputPort("object_position_desired"),
        )
        for name in ("object_pose_estimated", "object_pose_true"):
            Connect(builder, estimator.GetOutputPort(name), rerun.GetInputPort(name))
        for name in ("friction_margin", "friction_violation", "slip"):
            Connect(builder, controller.GetOutputPort(name), rerun.GetInputPort(name))
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name(f"hand_{scenario.obj}")
    return HeldTorqueBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=sim.default_q.copy(),
        info={
            "p0": p0,
            "model": ctrl_model,
            "estimator": estimator,
            "force": force_source,
            "push_force_W": push_force_W,  # [N] (None: no push)
            "scene_graph": sim.scene_graph,
        },
        hold=hold,
    )


@dataclass
class HeldTorqueBuilt(BuiltDiagram):
    """A BuiltDiagram whose torque passes a zero-order hold (``hold``; None: no hold).

    The hold's state starts at the controller's torque at the initial state (not at zero), so
    the first control period is not an unactuated drop.
    """

    hold: object = None

    def set_initial_state(self, diagram_context) -> None:
        """The plant's initial state, then the hold's sample of the torque at it."""
        super().set_initial_state(diagram_context)
        if self.hold is not None:
            tau = self.controller.get_torque_output_port().Eval(
                self.controller.GetMyContextFromRoot(diagram_context)
            )
            self.hold.GetMyMutableContextFromRoot(diagram_context).SetDiscreteState(tau)


def object_model_vector_from_body(body) -> np.ndarray:
    """The ``object_model`` vector (7) of a rigid body's default mass and inertia about its CoM."""
    from primo.systems.controllers.pidc.object_dynamics import ObjectModel

    inertia = body.default_rotational_inertia().CopyToFullMatrix3()  # about Bo = CoM here
    return object_model_vector(ObjectModel(body.default_mass(), inertia))


# ----------------------------------------------------------------------------------------------
# Rigid-grasp linearization (primo linearize)
# ----------------------------------------------------------------------------------------------


def _rigid_grasp_rows(terms, tips, offset, object_frame, T):
    """J_c (12 × nv) and J̇_c v of the fingertip points relative to the object (world rows).

    An implementation independent of :mod:`primo.systems.controllers.pidc.controller` (Drake's
    Jacobians of the object
    frame instead of the free-body selection), for the simulated constrained dynamics.
    """
    from primo.systems.controllers.pidc.contact import drake_to_thesis_rows, skew

    v = terms.v()
    p_O = terms.position(object_frame)
    J_O = drake_to_thesis_rows(terms.jacobian_spatial(object_frame))
    a_O = drake_to_thesis_rows(terms.jdot_v_spatial(object_frame))
    rows, bias = [], []
    for frame in tips:
        p = terms.position(frame, offset)
        J = terms.jacobian_translational(frame, offset)
        a = terms.jdot_v_translational(frame, offset)
        S = skew(p - p_O)
        r_dot = J @ v - J_O[:3] @ v
        rows.append(J - J_O[:3] + S @ J_O[3:])
        bias.append(a - a_O[:3] + S @ a_O[3:] + skew(r_dot) @ (J_O[3:] @ v))
    return np.concatenate(rows), np.concatenate(bias)


def _make_rigid_grasp_chart():
    from pydrake.systems.framework import LeafSystem_
    from pydrake.systems.scalar_conversion import TemplateSystem

    from primo.systems.controllers.interface import plant_for_scalar
    from primo.systems.dynamics.model_terms import ModelTerms
    from primo.systems.numerics import linalg

    @TemplateSystem.define("RigidGraspChart_")
    def RigidGraspChart_(T):
        class Impl(LeafSystem_[T]):
            """The hand with the fingertips rigidly attached to the object, in local coordinates.

            The rigid-grasp constrained dynamics (KKT: M v̇ + h + J_cᵀλ = Bu, J_c v̇ + J̇_c v = 0)
            written in coordinates z = [a; b] of the constraint's tangent space at the
            equilibrium x*: δθ = Z a (positions in velocity coordinates, the object's rotation
            as a world rotation vector), v = Z b, Z an orthonormal basis of null(J_c(x*)).
            ż = [Zᵀ v; Zᵀ v̇] is exact to first order at x* (all Linearize needs) and removes
            the quaternion-norm and constraint-violation directions (structural zero
            eigenvalues of the full-state linearization).

            .. pydrake_system::

                name: RigidGraspChart
                input_ports:
                - actuation
                output_ports:
                - state
            """

            def _construct(self, model, x_star, converter=None):
                LeafSystem_[T].__init__(self, converter)
                self._model, self._x_star = model, np.asarray(x_star, float)
                plant_f = model.plant
                self._plant = plant_for_scalar(plant_f, T)
                self._context = self._plant.CreateDefaultContext()
                self._terms = ModelTerms(self._plant, self._context)
                self._tips = [self._plant.get_frame(model.frame(f).index()) for f in FINGERTIPS]
                self._object = self._plant.get_frame(model.frame("object").index())
                body = model.frame("object").body()
                self._qs, self._vs = (
                    body.floating_positions_start(),
                    (body.floating_velocities_start_in_v()),
                )
                nq, nv = plant_f.num_positions(), plant_f.num_velocities()
                self.nq, self.nv = nq, nv
                # Z from the float plant at x*.
                context = plant_f.CreateDefaultContext()
                plant_f.SetPositionsAndVelocities(context, self._x_star)
                J_c, _ = _rigid_grasp_rows(
                    ModelTerms(plant_f, context),
                    [model.frame(f) for f in FINGERTIPS],
                    np.asarray(FINGERTIP_POINT),
                    model.frame("object"),
                    float,
                )
                _, s, Vt = np.linalg.svd(J_c)
                rank = int(np.sum(s > 1e-9 * s[0]))
                self._Z = Vt[rank:].T  # nv × (nv − rank)
                self._B = plant_f.MakeActuationMatrix()
                k = self._Z.shape[1]
                self.DeclareContinuousState(2 * k)
                self._u = self.DeclareVectorInputPort("actuation", plant_f.num_actuators())
                self.DeclareVectorOutputPort(
                    "state", nq + nv, self._calc_state, {self.all_state_ticket()}
                )

            def _construct_copy(self, other, converter=None):
                Impl._construct(self, other._model, other._x_star, converter=converter)

            def _x(self, context):
                z = context.get_continuous_state_vector().CopyToVector()
                k = self._Z.shape[1]
                d_theta, v = self._Z @ z[:k], self._Z @ z[k:]
                q = np.array(self._x_star[: self.nq], dtype=z.dtype) + 0.0 * z[0]
                qs, vs = self._qs, self._vs
                arm = np.r_[0:qs] if qs > 0 else np.zeros(0, int)
                arm_v = np.r_[0:vs] if vs > 0 else np.zeros(0, int)
                q[arm] = q[arm] + d_theta[arm_v]
                w = d_theta[vs : vs + 3]
                q0 = self._x_star[qs : qs + 4]
                dq = np.array([1.0 + 0.0 * w[0], 0.5 * w[0], 0.5 * w[1], 0.5 * w[2]])
                dq = dq / np.sqrt(dq @ dq)
                a0, a1, a2, a3 = dq
                b0, b1, b2, b3 = q0
                q[qs : qs + 4] = [
                    a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                    a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                    a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                    a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
                ]
                q[qs + 4 : qs + 7] = q[qs + 4 : qs + 7] + d_theta[vs + 3 : vs + 6]
                return np.concatenate([q, v]), z

            def _calc_state(self, context, output):
                output.SetFromVector(self._x(context)[0])

            def DoCalcTimeDerivatives(self, context, derivatives):
                x, z = self._x(context)
                terms = self._terms
                terms.set_state(x)
                M, h = terms.mass_matrix(), terms.h()
                J_c, Jdot_v = _rigid_grasp_rows(
                    terms, self._tips, np.asarray(FINGERTIP_POINT), self._object, T
                )
                u = self._u.Eval(context)
                m = J_c.shape[0]
                zero = np.zeros((m, m)) if T is float else np.full((m, m), 0.0 * z[0])
                K = np.block([[M, J_c.T], [J_c, zero]])
                rhs = np.concatenate([self._B @ u - h, -Jdot_v])
                vdot = linalg.solve(K, rhs)[: self.nv]
                derivatives.get_mutable_vector().SetFromVector(
                    np.concatenate([self._Z.T @ x[self.nq :], self._Z.T @ vdot])
                )

        return Impl

    return RigidGraspChart_


RigidGraspChart_ = _make_rigid_grasp_chart()
RigidGraspChart = RigidGraspChart_[None]


def _make_hand_linearization(scenario: ContactScenario) -> BuiltDiagram:
    """Rigid-grasp closed loop at rest (constant references, true state) for Linearize."""
    builder = DiagramBuilder()
    ctrl_model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    x_star = np.r_[ctrl_model.default_q, np.zeros(ctrl_model.plant.num_velocities())]
    chart = builder.AddSystem(RigidGraspChart(ctrl_model, x_star))
    chart.set_name("rigid_grasp_hand")
    controller = builder.AddSystem(
        ProjectedInverseDynamicsController(ctrl_model, hand_pidc_config(scenario))
    )
    Connect(builder, chart.GetOutputPort("state"), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), chart.GetInputPort("actuation"))
    body = ctrl_model.plant.GetBodyByName("object")
    context = ctrl_model.plant.CreateDefaultContext()
    p0 = ctrl_model.plant.EvalBodyPoseInWorld(context, body).translation()
    nominal = object_model_vector_from_body(body)
    constants = {
        "position_desired": p0,
        "velocity_desired": np.zeros(3),
        "acceleration_desired": np.zeros(3),
        "orientation_desired": np.array([1.0, 0.0, 0.0, 0.0]),
        "contact_force_desired": np.full(4, scenario.motion.squeeze),
        "object_model": _controller_object_model(scenario, nominal),
    }
    for name, value in constants.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        source.set_name(f"{name}_constant")
        Connect(builder, source.get_output_port(), controller.GetInputPort(name))
    diagram = builder.Build()
    diagram.set_name("hand_rigid_grasp_linearization")

    class _Built(BuiltDiagram):
        def set_initial_state(self, diagram_context) -> None:
            diagram_context.SetContinuousState(np.zeros(diagram_context.num_continuous_states()))

    return _Built(diagram=diagram, plant=chart, controller=controller, equilibrium=x_star)


# ----------------------------------------------------------------------------------------------
# Wiping (sec. 5.1)
# ----------------------------------------------------------------------------------------------


class NormalForceCommand(LeafSystem):
    """The normal-force magnitude for the controller: a ramped reference plus PI feedback.

    f_ref(t) = f_des min(1, t / T_ramp); e = f_ref − f_n with f_n = n·F_meas the measured normal
    force (the table's force on the tool); f_cmd = max(0, f_ref + k_p e + k_i z), ż = e (forward
    Euler at ``period``, the integral clamped to |k_i z| ≤ f_des). With k_p = k_i = 0 it is the
    open-loop (feedforward) force of the thesis' PIDC.

    .. pydrake_system::

        name: NormalForceCommand
        input_ports:
        - force_measured
        output_ports:
        - force_command
    """

    def __init__(self, force, ramp, kp, ki, period, normal=(0.0, 0.0, 1.0)):
        super().__init__()
        if not (force >= 0 and ramp >= 0 and kp >= 0 and ki >= 0 and period > 0):
            raise ConfigError(
                f"wiping force command: need force, ramp, kp, ki ≥ 0 and period > 0, got "
                f"{(force, ramp, kp, ki, period)}",
                key="wiping.force",
            )
        self._force, self._ramp, self._kp, self._ki = float(force), float(ramp), kp, ki
        self._period = float(period)
        self._normal = np.asarray(normal, float)
        self._measured = self.DeclareVectorInputPort("force_measured", 3)
        self._integral = self.DeclareDiscreteState(1)  # ∫ e dt [N·s]
        if ki > 0:
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareVectorOutputPort("force_command", 1, self._calc)
        self.set_name("normal_force_command")

    def reference(self, t: float) -> float:
        """f_ref(t) [N]."""
        if self._ramp <= 0:
            return self._force
        return self._force * min(1.0, t / self._ramp)

    def _error(self, context) -> float:
        return self.reference(context.get_time()) - float(
            self._normal @ self._measured.Eval(context)
        )

    def _update(self, context, state):
        z = context.get_discrete_state(self._integral).GetAtIndex(0)
        z = z + self._period * self._error(context)
        bound = self._force / self._ki
        state.get_mutable_vector(self._integral).SetAtIndex(0, min(max(z, -bound), bound))

    def _calc(self, context, output):
        z = context.get_discrete_state(self._integral).GetAtIndex(0)
        f = self.reference(context.get_time())
        if self._kp or self._ki:
            f = f + self._kp * self._error(context) + self._ki * z
        output.SetFromVector([max(f, 0.0)])


def wiping_pidc_config(scenario: ContactScenario) -> PidcConfig:
    """Normal contact of the tool (z), x-y circle + orientation task, posture in the nullspace."""
    w = scenario.wiping
    return PidcConfig(
        contacts=(Contact("tool_tip", "normal", (0.0, 0.0, 1.0)),),
        constraint="absolute",
        force_direction="normal",
        mu=w.table_mu,
        motion="task",
        task_frame="tool_tip",
        task_axes="xy",
        task_orientation=True,
        kp=tuple(w.kp),
        kd=tuple(w.kd),
        orientation_kp=w.orientation_kp,
        orientation_kd=w.orientation_kd,
        posture_q=tuple(w.start_q),
        posture_kp=w.posture_kp,
        posture_kd=w.posture_kd,
    )


def MakeWipingDiagram(
    scenario: ContactScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    scheme: str | None = None,
) -> BuiltDiagram:
    """Builds ``lwr_wiping`` (module docstring); ``scheme`` overrides ``wiping.scheme``.

    Raises:
        ConfigError: ``linearization`` (the wiping contact is unilateral; not provided).
    """
    from primo.systems.sources.trajectories import CircleSource

    if linearization:
        raise ConfigError("lwr_wiping has no linearization (a sliding unilateral contact)")
    w = scenario.wiping
    scheme = scheme or w.scheme
    if scheme not in ("pidc", "sot"):
        raise UnknownNameError("wiping scheme", scheme, ["pidc", "sot"])
    builder = DiagramBuilder()
    ctrl_model = models.load("lwr", tool_shape=w.tool)
    q0 = np.asarray(w.start_q, float)
    if q0.shape != (7,):
        raise ConfigError("wiping.start_q must have 7 entries", key="wiping.start_q")
    if len(w.center_offset) != 2:
        raise ConfigError(
            f"wiping.center_offset must be [dx, dy] (2 entries) [m], got {w.center_offset}",
            key="wiping.center_offset",
            value=w.center_offset,
        )
    context = ctrl_model.plant.CreateDefaultContext()
    ctrl_model.plant.SetPositions(context, q0)
    X_WE = ctrl_model.frame("tool_tip").CalcPoseInWorld(context)
    p_tool = X_WE.translation()
    center = p_tool + np.array([w.center_offset[0] + w.radius, w.center_offset[1], 0.0])
    if not math.isfinite(w.surface_height_error):
        raise ConfigError(
            f"wiping.surface_height_error must be finite [m], got {w.surface_height_error}",
            key="wiping.surface_height_error",
            value=w.surface_height_error,
        )
    # Only the simulated table moves: the controllers' nominal surface is the start tool tip.
    p_table_top = center + np.array([0.0, 0.0, w.surface_height_error])  # p_WT [m]
    plant, scene_graph = _lwr_with_table(
        builder, scenario.time_step, scenario.contact_approximation, p_table_top, w
    )
    config = wiping_pidc_config(scenario)
    cls = ProjectedInverseDynamicsController if scheme == "pidc" else StackOfTasksContactController
    controller = builder.AddSystem(cls(ctrl_model, config))
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    circle = builder.AddSystem(CircleSource(center, w.radius, frequency=w.frequency, phase=math.pi))
    circle.set_name("circle")
    selector = np.zeros((2, 3))
    selector[0, 0] = selector[1, 1] = 1.0
    from pydrake.systems.primitives import MatrixGain

    for name in ("position", "velocity", "acceleration"):
        gain = builder.AddSystem(MatrixGain(selector))
        gain.set_name(f"{name}_xy")
        Connect(builder, circle.GetOutputPort(name), gain.get_input_port())
        Connect(builder, gain.get_output_port(), controller.GetInputPort(f"{name}_desired"))
    quat = X_WE.rotation().ToQuaternion().wxyz()
    orientation = builder.AddSystem(ConstantVectorSource(quat))
    Connect(builder, orientation.get_output_port(), controller.GetInputPort("orientation_desired"))
    meter = _add_contact_force_meter(builder, plant)
    force = builder.AddSystem(
        NormalForceCommand(
            w.force, w.force_ramp, w.force_kp, w.force_ki, scenario.time_step or 1e-3
        )
    )
    Connect(builder, meter, force.GetInputPort("force_measured"))
    Connect(
        builder,
        force.GetOutputPort("force_command"),
        controller.GetInputPort("contact_force_desired"),
    )
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(controller.get_torque_output_port(), builder, period),
        "reference": LogVectorOutput(circle.GetOutputPort("position"), builder, period),
        "contact_force_sim": LogVectorOutput(meter, builder, period),
        "force_command": LogVectorOutput(force.GetOutputPort("force_command"), builder, period),
        "task_error": LogVectorOutput(controller.GetOutputPort("task_error"), builder, period),
    }
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        rerun = AddRerunLogger(
            builder,
            plant,
            scene_graph,
            path=rerun_path,
            extra_ports={"ee_position_desired": ["x", "y", "z"], "task_error": 5},
            **scenario.logger.rerun_options(),
        )
        Connect(builder, controller.get_torque_output_port(), rerun.GetInputPort("torque"))
        Connect(
            builder, circle.GetOutputPort("position"), rerun.GetInputPort("ee_position_desired")
        )
        Connect(builder, controller.GetOutputPort("task_error"), rerun.GetInputPort("task_error"))
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name(f"lwr_wiping_{scheme}")
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0,
        info={
            "scheme": scheme,
            "p_tool": p_tool,  # the start tool tip: the controllers' nominal surface [m]
            "p_table_top": p_table_top,  # p_WT: the simulated table top's centre [m]
            "force_command": force,
            "scene_graph": scene_graph,
        },
    )


TABLE_SIZE = (0.5, 0.5, 0.05)  # [m] (only under the circle: the upper arm must not touch it)


def _lwr_with_table(builder, time_step: float, approximation: str, p_top, w: WipingConfig):
    """The simulated LWR (registry add function) plus a static table box welded to the world.

    The table's top face is at p_top (the tool tip's start height), centered at p_top's x-y
    (the circle center); Coulomb friction ``w.table_mu``, point-contact stiffness and
    dissipation (Hunt-Crossley for ``lagged``/``similar``, relaxation time for ``sap``) from
    ``w``; ``approximation`` is the plant's discrete contact approximation.
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig

    from primo.models import sdf
    from primo.models.registry import get_add_function

    config = MultibodyPlantConfig(time_step=time_step)
    if time_step > 0:
        config.discrete_contact_approximation = approximation
    plant, scene_graph = AddMultibodyPlant(config, builder)
    get_add_function("lwr")(plant, tool_shape=w.tool)
    center = (float(p_top[0]), float(p_top[1]), float(p_top[2]) - TABLE_SIZE[2] / 2)
    # A compliant, damped table surface (a wiping pad).
    body = sdf.collision("top", sdf.box(TABLE_SIZE), center, mu_static=w.table_mu).replace(
        "</drake:proximity_properties>",
        f"<drake:point_contact_stiffness>{w.table_stiffness:.17g}</drake:point_contact_stiffness>"
        f"<drake:hunt_crossley_dissipation>{w.table_dissipation:.17g}"
        "</drake:hunt_crossley_dissipation>"
        f"<drake:relaxation_time>{w.table_relaxation_time:.17g}</drake:relaxation_time>"
        "</drake:proximity_properties>",
    )
    body += sdf.visual("top_visual", sdf.box(TABLE_SIZE), center, rgba=(0.6, 0.45, 0.3, 1))
    Parser(plant).AddModelsFromString(
        sdf.model("table", [sdf.link("table", body)], static=True), "sdf"
    )
    plant.Finalize()
    plant.set_name("lwr")
    return plant, scene_graph


class ContactForceMeter(LeafSystem):
    """The contact force on a frame from the plant's generalized contact forces [N] (world).

    F = (Jᵀ)⁺ τ_contact with J the frame's 6 × nv spatial Jacobian (the wrench at the frame's
    origin that produces the robot's generalized contact forces; a force/torque sensor at
    the tool). The force part [f_x, f_y, f_z] is the output.

    .. pydrake_system::

        name: ContactForceMeter
        input_ports:
        - state
        - generalized_contact_forces
        output_ports:
        - force
    """

    def __init__(self, plant, frame_name: str, instance):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._frame = plant.GetFrameByName(frame_name, instance)
        n = plant.num_positions() + plant.num_velocities()
        self._state = self.DeclareVectorInputPort("state", n)
        self._tau = self.DeclareVectorInputPort(
            "generalized_contact_forces", plant.num_velocities(instance)
        )
        self.DeclareVectorOutputPort("force", 3, self._calc)

    def _calc(self, context, output):
        from pydrake.multibody.tree import JacobianWrtVariable

        plant = self._plant
        plant.SetPositionsAndVelocities(self._context, self._state.Eval(context))
        world = plant.world_frame()
        J = plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._frame, np.zeros(3), world, world
        )
        wrench = np.linalg.lstsq(J.T, self._tau.Eval(context), rcond=None)[0]  # [m; f]
        output.SetFromVector(wrench[3:])


def _add_contact_force_meter(builder, plant):
    instance = plant.GetModelInstanceByName("lwr")
    meter = builder.AddSystem(ContactForceMeter(plant, "tool_tip", instance))
    meter.set_name("contact_force_meter")
    builder.Connect(plant.get_state_output_port(), meter.GetInputPort("state"))
    builder.Connect(
        plant.get_generalized_contact_forces_output_port(instance),
        meter.GetInputPort("generalized_contact_forces"),
    )
    return meter.GetOutputPort("force")


# ----------------------------------------------------------------------------------------------
# Metrics and plots
# ----------------------------------------------------------------------------------------------


def _log(built, name, root_context):

    return log_arrays(built, name, root_context)


def wiping_signals(built, root_context, skip: float) -> dict:
    """Contact force, tracking error and mean |τ| of one wiping run (after ``skip`` s).

    ``contact_force_error_max`` [N] is max |f_n − f_ref| over the samples after ``skip``, f_n
    the simulated normal force (the meter's f_z) and f_ref(t) the desired force (its ramp,
    :meth:`NormalForceCommand.reference`; ``wiping.force`` after the ramp), the success measure
    of a fault study ("within ±0.5 N of 5 N after the transient"); ``_50ms`` is the same of the
    50 ms running mean (the per-sample force carries the lagged contact's step-to-step noise).

    Returns a :class:`primo.diagrams.signals.Metrics`: each number is None, with the reason, when
    the
    run ended before ``skip``.
    """
    t, force = _log(built, "contact_force_sim", root_context)
    _, error = _log(built, "task_error", root_context)
    _, u = _log(built, "torque", root_context)
    keep = t >= skip
    needs = f"samples after wiping.skip = {skip:g} s"
    fz = force[2, keep]
    window = max(1, int(round(0.05 / max(t[1] - t[0], 1e-9)))) if t.size > 1 else 1
    smooth = np.convolve(fz, np.ones(window) / window, mode="valid") if fz.size >= window else fz
    tracking = np.linalg.norm(error[:2, keep], axis=0)
    command = built.info["force_command"]
    force_error = fz - np.array([command.reference(tk) for tk in t[keep]])  # f_n − f_ref [N]
    smooth_error = (
        np.convolve(force_error, np.ones(window) / window, mode="valid")
        if force_error.size >= window
        else force_error
    )
    out = Metrics()
    out.window("contact_force_mean", fz, np.mean, needs)  # [N]
    out.window("contact_force_std", fz, np.std, needs)  # [N], per sample (signal_period)
    out.window("contact_force_std_50ms", smooth, np.std, needs)  # [N], of the 50 ms mean
    out.window("contact_force_error_max", np.abs(force_error), np.max, needs)  # [N]
    out.window("contact_force_error_max_50ms", np.abs(smooth_error), np.max, needs)  # [N]
    out.window("tracking_error_rms", tracking, rms, needs)  # [m]
    out.window("tracking_error_max", tracking, np.max, needs)  # [m]
    out.window("orientation_error_max", np.abs(error[2:, keep]).ravel(), np.max, needs)  # [rad]
    out.window("torque_abs_mean", np.abs(u[:, keep]).ravel(), np.mean, needs)  # [N·m]
    return out


def wiping_metrics(built, scenario, root_context) -> dict:
    """Sec. 5.1 numbers for the simulated scheme and (``compare_sot``) the other one."""
    from primo.diagrams.simulate import SimulateBuilt

    w = scenario.wiping
    scheme = built.info["scheme"]
    runs = {scheme: wiping_signals(built, root_context, w.skip)}
    if w.compare_sot:
        other = "sot" if scheme == "pidc" else "pidc"
        built_other = MakeWipingDiagram(scenario, scheme=other)
        simulator, _ = SimulateBuilt(built_other, scenario.duration)
        runs[other] = wiping_signals(built_other, simulator.get_context(), w.skip)
        built.info["other"] = (built_other, simulator)
    out = Metrics(scheme=scheme)
    for name, signals in runs.items():
        for key, value in signals.items():
            out[f"{name}_{key}"] = value
        out.missing.update({f"{name}_{key}": why for key, why in signals.missing.items()})
    return out


def plot_wiping(built, scenario, root_context, out_dir: Path) -> list:
    """Fig. 5.3-like: contact force of both schemes and the mean |τ| per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(built.info["scheme"], built, root_context)]
    if "other" in built.info:
        other, simulator = built.info["other"]
        runs.append((other.info["scheme"], other, simulator.get_context()))
    fig, axes = plt.subplots(3, 1, figsize=(9, 9))
    for name, b, ctx in runs:
        t, force = _log(b, "contact_force_sim", ctx)
        window = max(1, min(50, t.size))  # 50 samples (50 ms), fewer in a shorter run
        smooth = np.convolve(force[2], np.ones(window) / window, mode="same")
        axes[0].plot(t, smooth, label=f"{name} (50 ms mean)")
        _, error = _log(b, "task_error", ctx)
        axes[1].plot(t, np.linalg.norm(error[:2], axis=0) * 1e3, label=name)
        _, u = _log(b, "torque", ctx)
        keep = t >= scenario.wiping.skip
        if not keep.any():  # the run ended before wiping.skip: no mean |τ| to show
            continue
        axes[2].bar(
            np.arange(u.shape[0]) + (0.2 if name == "sot" else -0.2),
            np.abs(u[:, keep]).mean(axis=1),
            width=0.4,
            label=name,
        )
    axes[0].axhline(scenario.wiping.force, color="k", linestyle="--", linewidth=0.8)
    axes[0].set_ylabel("contact force f_z [N]")
    axes[1].set_ylabel("x-y tracking error [mm]")
    axes[1].set_xlabel("t [s]")
    axes[2].set_ylabel("mean |τ| [N·m]")
    axes[2].set_xlabel("joint")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:  # a run shorter than wiping.skip has no bars
            ax.legend(fontsize=8)
    fig.suptitle("lwr_wiping: PIDC vs Stack-of-Tasks (thesis Fig. 5.3)")
    fig.tight_layout()
    path = Path(out_dir) / "wiping.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _fingertips_in_object(built, root_context, stride: int):
    """Per logged sample (every ``stride``-th): the four ``fingertip`` frames' poses X_OF.

    In the object's body frame, from the true simulated state.
    """
    _, x = _log(built, "state", root_context)
    plant = built.plant
    context = plant.CreateDefaultContext()
    frames = [
        plant.GetFrameByName("fingertip", plant.GetModelInstanceByName(f"arm{i}")) for i in range(4)
    ]
    body = plant.GetBodyByName("object")
    for k in range(0, x.shape[1], stride):
        plant.SetPositionsAndVelocities(context, x[:, k])
        X_OW = plant.EvalBodyPoseInWorld(context, body).inverse()
        yield [X_OW.multiply(f.CalcPoseInWorld(context)) for f in frames]


def contact_drift(built, root_context, stride: int = 10) -> np.ndarray:
    """Largest fingertip-point displacement in the object frame per sample [m].

    Relative to its grasp-time position [m] (true simulated state: slip / rolling).
    """
    point = np.asarray(FINGERTIP_POINT)
    reference, drift = None, []
    for X_OF in _fingertips_in_object(built, root_context, stride):
        p = np.array([X.multiply(point) for X in X_OF])
        if reference is None:
            reference = p
        drift.append(np.linalg.norm(p - reference, axis=1).max())
    return np.array(drift)


def fingertip_rotation(built, root_context, stride: int = 10) -> np.ndarray:
    """Largest fingertip rotation relative to the object per sample [rad].

    The angle of R_OF(t) R_OF(0)ᵀ (true simulated state), the worst of the four fingertips: a
    point contact rolls (the sphere), the plate's three feet hold the orientation.
    """
    reference, angles = None, []
    for X_OF in _fingertips_in_object(built, root_context, stride):
        R = [X.rotation() for X in X_OF]
        if reference is None:
            reference = R
        angles.append(
            max(Ri.multiply(R0.inverse()).ToAngleAxis().angle() for Ri, R0 in zip(R, reference))
        )
    return np.array(angles)


def _yaw_error(estimated: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Yaw (about world z) of the estimated minus the true object orientation [rad] per sample.

    Columns of ``estimated``/``true`` are poses [p; q_wxyz] (7).
    """
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RollPitchYaw

    def yaw(q):
        return RollPitchYaw(Quaternion(q / np.linalg.norm(q))).yaw_angle()

    d = np.array([yaw(e) - yaw(t) for e, t in zip(estimated[3:7].T, true[3:7].T)])
    return (d + np.pi) % (2 * np.pi) - np.pi


def hand_metrics(built, scenario, root_context) -> dict:
    """Tracking, hold, slip/drop and (mass change / push) numbers of a hand run.

    Windowed numbers the run did not reach are None with the reason (``Metrics.missing``).
    """
    m, mc, pu = scenario.motion, scenario.mass_change, scenario.push
    t, ref = _log(built, "reference", root_context)
    _, true = _log(built, "object_true", root_context)
    _, est = _log(built, "object_estimated", root_context)
    _, violation = _log(built, "friction_violation", root_context)
    _, slip = _log(built, "slip", root_context)
    _, margin = _log(built, "friction_margin", root_context)
    p0 = built.info["p0"]
    error = ref - true[:3]
    out = {
        "duration": float(t[-1]),
        "object_drop_max": float(max(0.0, (p0[2] - true[2]).max())),  # below the start [m]
        "object_height_final": float(true[2, -1] - p0[2]),  # [m] relative to the start
        "estimate_error_max": float(np.linalg.norm(est[:3] - true[:3], axis=0).max()),  # [m]
        "contact_drift_max": float(contact_drift(built, root_context).max()),  # [m]
        "fingertip_rotation_max": float(fingertip_rotation(built, root_context).max()),  # [rad]
        "yaw_error_max": float(np.abs(_yaw_error(est, true)).max()),  # [rad] estimated − true
        "friction_violation_fraction": float(violation.mean()),
        "slip_flag_fraction": float(slip.mean()),
        "friction_margin_min": float(margin.min()),  # [N]
    }
    out = Metrics(out)
    lift_end = m.lift_start + m.lift_duration
    hold_end = m.circle_start if m.circle_diameter > 0 else scenario.duration
    hold = (t >= lift_end + 0.3) & (t <= hold_end)
    needs = f"samples in the hold window [{lift_end + 0.3:g}, {hold_end:g}] s"
    out.window("hold_error_mean", np.linalg.norm(error[:, hold], axis=0), np.mean, needs)  # [m]
    out.window("hold_error_z_mean", error[2, hold], np.mean, needs)  # [m] (+: below target)
    if m.circle_diameter > 0:
        circle = t > m.circle_start
        needs = f"samples after motion.circle_start = {m.circle_start:g} s"
        e = np.linalg.norm(error[:, circle], axis=0)
        out.window("circle_rms_error", e, rms, needs)  # [m]
        out.window("circle_max_error", e, np.max, needs)  # [m]
        e_est = np.linalg.norm(ref[:, circle] - est[:3, circle], axis=0)
        out.window("circle_rms_error_estimated", e_est, rms, needs)  # [m]
    if mc.enabled:
        z = true[2] - ref[2]
        before = t < mc.time
        needs = f"samples before mass_change.time = {mc.time:g} s"
        out.window("z_error_before_mass_change", np.abs(z[before]), np.max, needs)
        needs = f"samples after mass_change.time = {mc.time:g} s"
        out.window("z_drop_after_mass_change", -z[t >= mc.time], np.max, needs)  # [m]
        last = mc.update_times[-1] if mc.update_times else mc.time
        if t[-1] >= last + 0.5:
            tail = t >= max(last + 0.5, t[-1] - 0.3)  # settled, at the end
            out["z_error_final"] = float(np.abs(z[tail]).max())  # [m]
        else:
            out.mark_missing(
                "z_error_final",
                f"needs the run to reach the last model update + 0.5 s = {last + 0.5:g} s",
            )
        for k, tu in enumerate(mc.update_times):
            window = (t >= tu - 0.2) & (t < tu)
            needs = f"samples in [{tu - 0.2:g}, {tu:g}) s before model update {k + 1}"
            out.window(f"z_error_before_update_{k + 1}", z[window], np.mean, needs)
    if pu.enabled:
        start, end = pu.start, pu.start + pu.duration
        after, before = t >= end, t < start
        if after.any() and before.any():
            moved = true[:3, after].mean(axis=1) - true[:3, before].mean(axis=1)
            out["push_displacement"] = float(np.linalg.norm(moved))  # [m]
        else:
            out.mark_missing(
                "push_displacement", f"needs samples before {start:g} s and after {end:g} s"
            )
        w0 = end + pu.settle
        window = (t >= w0) & (t <= w0 + pu.drift_window)
        tw = t[window]
        if tw.size > 1 and tw[-1] > tw[0]:
            p = true[:3, window]
            out["drift_speed"] = float(np.linalg.norm(p[:, -1] - p[:, 0]) / (tw[-1] - tw[0]))
        else:
            out.mark_missing(
                "drift_speed",
                f"needs two samples in the drift window [{w0:g}, {w0 + pu.drift_window:g}] s",
            )
    return out


def plot_hand(built, scenario, root_context, out_dir: Path) -> list:
    """Fig. 5.7 (x-y circle, desired vs estimated vs true) and Fig. 5.9-like height plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, ref = _log(built, "reference", root_context)
    _, true = _log(built, "object_true", root_context)
    _, est = _log(built, "object_estimated", root_context)
    _, model = _log(built, "object_model", root_context)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    ax.plot(ref[0], ref[1], "r", label="desired")
    ax.plot(est[0], est[1], "b", label="estimated")
    ax.plot(true[0], true[1], "c--", linewidth=0.8, label="true")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8)
    ax.set_title("object x-y (Fig. 5.7)")
    ax = axes[0, 1]
    ax.plot(t, ref[2], "r", label="desired")
    ax.plot(t, est[2], "b", label="estimated")
    ax.plot(t, true[2], "c--", linewidth=0.8, label="true")
    ax.set_ylabel("z [m]")
    ax.set_title("object height (Fig. 5.9)")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.semilogy(t, np.maximum(np.linalg.norm(ref - true[:3], axis=0), 1e-9), label="‖error‖")
    ax.set_ylabel("position error [m]")
    ax.set_xlabel("t [s]")
    ax = axes[1, 1]
    ax.plot(t, model[0], label="controller m_o")
    ax.set_ylabel("object model mass [kg]")
    ax.set_xlabel("t [s]")
    fig.suptitle(f"{built.diagram.get_name()}: underactuated PIDC (eq. 5.7)")
    fig.tight_layout()
    path = Path(out_dir) / "hand.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def MakeContactDiagram(
    scenario: ContactScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """Dispatches on ``scenario.kind`` to :func:`MakeWipingDiagram` / :func:`MakeHandDiagram`."""
    if scenario.kind == "wiping":
        return MakeWipingDiagram(scenario, rerun_path=rerun_path, linearization=linearization)
    if scenario.kind == "hand":
        return MakeHandDiagram(scenario, rerun_path=rerun_path, linearization=linearization)
    raise UnknownNameError("contact scenario kind", scenario.kind, KINDS)


def _metrics(built, scenario, root_context):
    if scenario.kind == "wiping":
        return wiping_metrics(built, scenario, root_context)
    return hand_metrics(built, scenario, root_context)


def _plots(built, scenario, root_context, out_dir):
    if scenario.kind == "wiping":
        return plot_wiping(built, scenario, root_context, out_dir)
    return plot_hand(built, scenario, root_context, out_dir)


#: How the chapter-5 contact metrics are compared (primo.diagrams.metric_spec); one tuple for the
#: four scenarios (wiping metrics carry the scheme's prefix ``pidc_`` / ``sot_``).
CONTACT_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("*_contact_force_mean", "N", "both", "mean normal force after the skip (5 N)"),
    MetricSpec("*_contact_force_std*", "N", "higher", "normal force deviation (raw, 50 ms)"),
    MetricSpec("*_contact_force_error_max*", "N", "higher", "max |f_n − f_ref| after the skip"),
    MetricSpec("*_orientation_error_max", "rad", "higher", "tool tilt"),
    MetricSpec("*_torque_abs_mean", "N·m", "higher", "mean |τ| (Fig. 5.3)"),
    MetricSpec("*_tracking_error_*", "m", "higher", "x-y circle tracking error"),
    MetricSpec("friction_margin_min", "N", "lower", "smallest distance to the friction cone"),
    MetricSpec("*_fraction", "1", "higher", "share of samples slipping / outside the cone"),
    MetricSpec("object_height_final", "m", "both", "object height at the end"),
    MetricSpec("hold_error_z_mean", "m", "both", "mean signed height error while held (+: low)"),
    MetricSpec("*_rotation_max", "rad", "higher", "fingertip rotation"),
    MetricSpec("yaw_error_max", "rad", "higher", "object yaw error"),
    MetricSpec("drift_speed", "m/s", "higher", "object drift under assisted gravity compensation"),
    MetricSpec("*", "m", "higher", "an object position error, drop, drift or displacement"),
)


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    descriptions = {
        "lwr_wiping": "LWR wipes a table with 5 N, PIDC vs Stack-of-Tasks (sec. 5.1)",
        "hand_box_circle": "4-arm hand lifts the 9.2 kg box and tracks a circle (sec. 5.4.2)",
        "hand_cylinder_mass_change": "hand holds the cylinder; +3 kg, model updated (sec. 5.4.3)",
        "hand_gravity_assist": "hand in assisted gravity compensation, pushed (sec. 5.4.4)",
    }
    return {
        name: ScenarioEntry(
            schema=ContactScenario,
            filename=f"{name}.yaml",
            build=MakeContactDiagram,
            metrics=_metrics,
            plots=_plots,
            description=description,
            metric_specs=CONTACT_METRIC_SPECS,
        )
        for name, description in descriptions.items()
    }


SCENARIOS = _scenarios()
