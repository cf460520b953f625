"""The typed schemas of ``anymal_circle``, ``anymal_ramp`` (sec. 5.5) and ``anymal_foot_lift``.

Fault-study keys (their defaults change nothing):

- ``push.magnitude`` [N]: > 0 makes the push F_W = magnitude · force/‖force‖
  (:func:`primo.systems.sources.disturbances.PushForce`), so a batch can draw ``push.force``
  from an isotropic Gaussian (a uniform direction) and the magnitude on its own; 0 applies
  ``push.force`` as given.
- ``push.horizontal_direction`` (d_x, d_y): when given, the push's direction is (d_x, d_y, 0)
  instead of ``push.force``'s (a batch draws it from a 2-D isotropic Gaussian: a uniform
  horizontal heading; Drake's Gaussian refuses a zero standard deviation for z).
- ``controller.base_mass_error`` e [-], > −1: the controller's model (its own plant, a second
  ``primo.models.load`` of the same model, never the simulated one) has the torso mass and
  inertia (1 + e) times the URDF's (``primo.models.anymal`` ``base_mass_scale``, set before
  Finalize, so the controller's default context and its kinematic forest see it: M, h and
  gravity); the simulated robot keeps the true mass.

``reference.kind`` stays a string choosing the torso reference ("circle": ``radius``,
``frequency``, ``ramp_time``; "hold": ``offset``) with both variants' fields: a typed variant
(a ``Union`` of two dataclasses) would need a YAML tag (``reference: !HoldReference {...}``)
and change the shipped YAMLs and the ``--set reference.kind=hold`` overrides.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from typing import ClassVar

from primo.diagrams.joint_motion.schema import LoggerConfig
from primo.diagrams.validation import DISCRETE_CONTACT_STEP
from primo.systems.sources.contact_schedule import FootLiftSchedule


@dataclass
class AnymalControllerConfig:
    """PIDC (eq. 5.7) with the torso-pose impedance (eq. 5.17) and pushing feet (sec. 5.5.2)."""

    law: str = "impedance"  # "impedance" (eq. 5.17, K [N/m]) or "pd" (K [1/s²])
    # K and D of the torso pose [x, y, z, rx, ry, rz] (world axes):
    kp: list[float] = field(default_factory=lambda: [1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0])
    kd: list[float] = field(default_factory=lambda: [350.0, 350.0, 350.0, 40.0, 40.0, 40.0])
    contact_force: float = 50.0  # desired force of each foot into its surface, along −n [N]
    delta: float = 0.0  # joint velocity damping δ of τ_0 = −δ q̇ (eq. 5.16) [N·m·s/rad]
    period: float = 0.0  # control period (zero-order hold on the torque) [s]; 0: every step
    # Relative error of the torso (base) mass in the controller's model, m_ctrl = (1 + e)·m [-],
    # > −1 (mass and inertia scaled, CoM kept; primo.models.anymal base_mass_scale); the simulated
    # robot keeps its true mass.
    base_mass_error: float = 0.0


@dataclass
class TorsoReferenceConfig:
    """The torso position reference: a horizontal circle (sec. 5.5.2) or the standing pose."""

    kind: str = "circle"  # "circle" or "hold"
    radius: float = 0.05  # [m]
    frequency: float = 0.2  # revolutions per second [Hz]
    ramp_time: float = 2.0  # the circle is blended in from rest over this time [s]
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # hold: p_ref − p0 [m]


@dataclass
class PushConfig:
    """A constant force on the torso (base frame origin) during a window.

    F_W = :func:`primo.systems.sources.disturbances.PushForce` (``force``, ``magnitude``):
    ``force`` as given for ``magnitude`` = 0, else ``magnitude`` along the direction of
    ``force`` (a batch draws the direction from an isotropic Gaussian and the magnitude on its
    own).
    """

    force: list[float] = field(default_factory=lambda: [0.0, 40.0, 0.0])  # F_W [N]
    magnitude: float = 0.0  # ‖F_W‖ [N], ≥ 0; 0: F_W = force
    # (d_x, d_y): the push's direction is (d_x, d_y, 0) instead of force's (needs magnitude > 0)
    # [-]; [] = force's direction
    horizontal_direction: list[float] = field(default_factory=list)
    start: float = 18.0  # [s]
    duration: float = 0.2  # [s]; 0 disables the push


@dataclass
class AnymalMetricsConfig:
    """Thresholds of the metrics."""

    contact_check_start: float = 0.05  # feet-in-contact and slip are checked from here on [s]
    recovery_tolerance: float = 0.01  # recovered: horizontal torso error stays below this [m]
    slip_tolerance: float = 0.005  # a foot moving more than this along its surface slips [m]
    fall_height: float = 0.1  # the torso dropping more than this below p0 counts as a fall [m]


@dataclass
class AnymalScenario:
    """Scenario schema of ``anymal_circle`` and ``anymal_ramp``."""

    # primo.diagrams.validation: the plant must be discrete (time_step = 0 would hang in stiff
    # contact).
    FIELD_RULES: ClassVar[dict] = {"time_step": DISCRETE_CONTACT_STEP}

    model: str = "anymal"  # "anymal" (flat ground) or "anymal_ramp" (two 45° surfaces)
    duration: float = 24.0  # [s]
    time_step: float = 2.5e-3  # plant time step (SAP) [s]
    mu: float = 0.8  # Coulomb friction of feet and surfaces (URDF Gazebo mu)
    visuals: str = "primitive"  # simulated plant's visuals: "primitive" (drawn by rerun) or "mesh"
    controller: AnymalControllerConfig = field(default_factory=AnymalControllerConfig)
    reference: TorsoReferenceConfig = field(default_factory=TorsoReferenceConfig)
    push: PushConfig = field(default_factory=PushConfig)
    metrics: AnymalMetricsConfig = field(default_factory=AnymalMetricsConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0  # unused (deterministic scenario), kept for batch runs


@dataclass
class FootLiftControllerConfig:
    """The Ψ-shaped PIDC of ``anymal_foot_lift``: levels [swing foot, torso pose, leg posture]."""

    law: str = "impedance"  # torso pose law: "impedance" (eq. 5.17, K [N/m]) or "pd" ([1/s²])
    # K and D of the torso pose [x, y, z, rx, ry, rz] (world axes), as anymal_circle:
    kp: list[float] = field(default_factory=lambda: [1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0])
    kd: list[float] = field(default_factory=lambda: [350.0, 350.0, 350.0, 40.0, 40.0, 40.0])
    swing_kp: float = 400.0  # swing-foot position PD (eq. 2.13) [1/s²]
    swing_kd: float = 40.0  # [1/s] (critical damping for swing_kp = 400)
    posture_kp: float = 25.0  # leg posture PD toward the standing joint angles [1/s²]
    posture_kd: float = 10.0  # [1/s]


@dataclass
class FootLiftMetricsConfig:
    """Windows and thresholds of the foot-lift metrics."""

    transition_window: float = 0.1  # torque-rate windows: [t − w, t + w] around t₁ and t_td [s]
    slip_tolerance: float = 0.005  # a stance foot moving more than this horizontally slips [m]
    fall_height: float = 0.1  # the torso dropping more than this below p0 counts as a fall [m]


@dataclass
class AnymalFootLiftScenario:
    """Scenario schema of ``anymal_foot_lift`` (issue 16 item 2: 4 → 3 → 4 contacts)."""

    FIELD_RULES: ClassVar[dict] = {"time_step": DISCRETE_CONTACT_STEP}

    model: str = "anymal"  # flat ground only
    duration: float = 3.0  # [s]
    time_step: float = 2.5e-3  # plant time step (SAP) [s]; the controller runs once per step
    mu: float = 0.8  # Coulomb friction of feet and ground (URDF Gazebo mu)
    visuals: str = "primitive"  # simulated plant's visuals: "primitive" or "mesh"
    controller: FootLiftControllerConfig = field(default_factory=FootLiftControllerConfig)
    # The lift (primo.systems.sources.contact_schedule): mode faded | hard, foot, times, apex.
    schedule: FootLiftSchedule = field(default_factory=FootLiftSchedule)
    # The CoM target is c₀ + com_shift_fraction · (centroid of the stance triangle − c₀) [-], in
    # (0, 1]; 1 puts the CoM on the centroid.
    com_shift_fraction: float = 0.6
    # The swing task's point P: this far along the lifting foot's z axis from its sole centre
    # [m], > 0 (a task on the contact point itself is a zero level while the foot is a contact:
    # no torque, (SP.4a) of shaped_pidc.py).
    swing_point_offset: float = 0.05
    # `primo linearize`: the frozen instant, "mid_swing" (3 stance feet) or "release" (t₁−).
    linearize_instant: str = "mid_swing"
    metrics: FootLiftMetricsConfig = field(default_factory=FootLiftMetricsConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0  # unused (deterministic scenario), kept for batch runs
