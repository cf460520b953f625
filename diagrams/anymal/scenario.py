"""Scenarios ``anymal_circle`` and ``anymal_ramp``: PIDC on the ANYmal quadruped (thesis sec. 5.5).

- ``anymal_circle`` (sec. 5.5.2, Fig. 5.11): on flat ground the torso tracks a horizontal circle
  while the feet are commanded to push into the ground; a short push on the torso at 18 s. The
  metrics report the tracking error, the recovery time after the push and whether every foot
  kept contact (a contact force > 0 throughout) without slipping.
- ``anymal_ramp`` (sec. 5.5.3): standing on the two 45° surfaces (``primo.models.anymal``,
  ``anymal_ramp``), the torso impedance is compliant in x and stiff in y and z; a sustained
  push on the torso gives a mass-spring-damper response (static deflection F/K) while the feet
  keep contact. With zero commanded contact forces (``--set controller.contact_force=0``) the
  same push makes the robot slip or lose contact (thesis: "commanding zero contact forces ...
  the robot fails to maintain contact on the ramp").

Fault-study keys (their defaults change nothing):

- ``push.magnitude`` [N]: > 0 makes the push F_W = magnitude · force/‖force‖
  (:func:`primo.systems.sources.disturbances.PushForce`), so a batch can draw ``push.force`` from an
  isotropic
  Gaussian (a uniform direction) and the magnitude on its own; 0 applies ``push.force`` as given.
- ``push.horizontal_direction`` (d_x, d_y): when given, the push's direction is (d_x, d_y, 0)
  instead of ``push.force``'s (a batch draws it from a 2-D isotropic Gaussian: a uniform
  horizontal heading; Drake's Gaussian refuses a zero standard deviation for z).
- ``controller.base_mass_error`` e [-], > −1: the controller's model (its own plant, a second
  ``primo.models.load`` of the same model, never the simulated one) has the torso mass and inertia
  (1 + e) times the URDF's (``primo.models.anymal`` ``base_mass_scale``, set before Finalize, so the
  controller's default context and its kinematic forest see it: M, h and gravity); the simulated
  robot keeps the true mass.

The controller is
:data:`primo.systems.controllers.pidc.controller.ProjectedInverseDynamicsController` in its
underactuated
form (eq. 5.7, S of eq. 5.15 = the 12 leg joints): the feet are point contacts of the absolute
constraint J_c = J_ee (sec. 5.5.1), the motion task is the 6-D torso pose (the thesis's
"position and orientation of the robot torso ... as the operational space"), with the
Cartesian impedance of eq. 5.17 (K [N/m, N·m/rad], D [N·s/m, N·m·s/rad]); the desired contact
forces push into each contact surface along −n (sec. 5.5.2) with a configured magnitude.

Diagram (simulation)::

    torso reference (CircleSource → BlendFromRest, or constant) ─position/velocity/accel─┐
    contact_force_desired (constant), orientation_desired (constant) ────────────────────┤
                                                                                         ▼
             plant.state ───────────────────────────────────────────────────────► PIDC (eq. 5.7)
                                                                                         │ torque
    plant ◄─ actuation ◄── [ZeroOrderHold (controller.period > 0)] ◄─────────────────────┘
      ▲ applied_spatial_force ◄── PushForceSource (torso push)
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

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, ZeroOrderHold

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.scenario import LoggerConfig
from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms
from primo.diagrams.validation import DISCRETE_CONTACT_STEP
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.sources.disturbances import PushForce

LEGS = ("LF", "RF", "LH", "RH")
SCENES = {"anymal": "flat", "anymal_ramp": "ramp"}  # model name → contact scene
GRAVITY = 9.81  # [m/s²]

# ----------------------------------------------------------------------------------------------
# Schema
# ----------------------------------------------------------------------------------------------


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

    F_W = :func:`primo.systems.sources.disturbances.PushForce` (``force``, ``magnitude``): ``force``
    as given
    for ``magnitude`` = 0, else ``magnitude`` along the direction of ``force`` (a batch draws
    the direction from an isotropic Gaussian and the magnitude on its own).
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


# ----------------------------------------------------------------------------------------------
# Small systems of these scenarios
# ----------------------------------------------------------------------------------------------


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


class PushForceSource(LeafSystem):
    """A constant force F_W on a point of a body during [start, start + duration).

    .. pydrake_system::

        name: PushForceSource
        output_ports:
        - spatial_forces
        - force

    - ``spatial_forces``: [ExternallyAppliedSpatialForce] for
      ``MultibodyPlant.get_applied_spatial_force_input_port()`` (zero outside the window);
    - ``force`` (3): the applied F_W [N], for logging.

    Args:
        plant: the simulated plant (finalized).
        frame: a frame fixed in the pushed body; its origin is the point of application.
        force: F_W, in world [N].
        start: window start [s], ≥ 0.
        duration: window length [s], ≥ 0 (0: never pushes).

    Raises:
        ConfigError: a non-finite force or a negative start/duration.
    """

    def __init__(self, plant: MultibodyPlant, frame, force, start: float, duration: float):
        super().__init__()
        self._force_W = _vector3(force, "push.force")  # [N]
        if not (np.isfinite(start) and start >= 0 and np.isfinite(duration) and duration >= 0):
            raise ConfigError(
                f"push window must have start ≥ 0 and duration ≥ 0 [s], got {start}, {duration}",
                key="push",
                value=(start, duration),
            )
        self._start, self._end = float(start), float(start + duration)  # [s]
        self._body_index = frame.body().index()
        self._p_BoBq_B = np.asarray(frame.GetFixedPoseInBodyFrame().translation(), dtype=float)
        ticket = {self.time_ticket()}
        self._spatial = self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial,
            prerequisites_of_calc=ticket,
        )
        self._force = self.DeclareVectorOutputPort(
            "force", 3, self._calc_force, prerequisites_of_calc=ticket
        )
        self.set_name("push")

    @property
    def window(self) -> tuple[float, float]:
        """(start, end) [s]."""
        return self._start, self._end

    def force_at(self, t: float) -> np.ndarray:
        """F_W(t) [N]."""
        return self._force_W.copy() if self._start <= t < self._end else np.zeros(3)

    def get_spatial_forces_output_port(self):
        """Returns the ``spatial_forces`` output port."""
        return self._spatial

    def get_force_output_port(self):
        """Returns the ``force`` output port."""
        return self._force

    def _calc_spatial(self, context, output) -> None:
        applied = ExternallyAppliedSpatialForce()
        applied.body_index = self._body_index
        applied.p_BoBq_B = self._p_BoBq_B
        applied.F_Bq_W = SpatialForce(np.zeros(3), self.force_at(context.get_time()))
        output.set_value([applied])

    def _calc_force(self, context, output) -> None:
        output.SetFromVector(self.force_at(context.get_time()))


def smoothstep5(s: float) -> tuple[float, float, float]:
    """σ(s) = 10s³ − 15s⁴ + 6s⁵ on [0, 1] (clamped) and its first two derivatives in s."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        s**3 * (10.0 - 15.0 * s + 6.0 * s**2),
        30.0 * s**2 * (1.0 - s) ** 2,
        60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


class BlendFromRest(LeafSystem):
    """Blends a reference c(t) in from a rest point p₀: p = p₀ + σ(t/T)(c − p₀) (and derivatives).

    With the quintic σ (σ̇ = σ̈ = 0 at both ends):

        p = p₀ + σ (c − p₀),   ṗ = σ̇ (c − p₀) + σ ċ,   p̈ = σ̈ (c − p₀) + 2 σ̇ ċ + σ c̈

    (σ̇ = dσ/dt = σ'(s)/T, σ̈ = σ''(s)/T²), so a reference that starts at p₀ with a nonzero
    velocity (a circle) is entered from rest: ṗ(0) = 0.

    .. pydrake_system::

        name: BlendFromRest
        input_ports:
        - position_in
        - velocity_in
        - acceleration_in
        output_ports:
        - position
        - velocity
        - acceleration

    Args:
        p0: the rest point p₀ [m] (3).
        ramp_time: T [s], > 0.

    Raises:
        ConfigError: ramp_time ≤ 0 or a non-finite p₀.
    """

    def __init__(self, p0, ramp_time: float):
        super().__init__()
        self._p0 = _vector3(p0, "p0")  # [m]
        if not (np.isfinite(ramp_time) and ramp_time > 0):
            raise ConfigError(
                f"reference.ramp_time must be > 0 [s], got {ramp_time}",
                key="reference.ramp_time",
                value=ramp_time,
            )
        self._T = float(ramp_time)  # [s]
        self._inputs = [
            self.DeclareVectorInputPort(name, 3)
            for name in ("position_in", "velocity_in", "acceleration_in")
        ]
        for name, calc in (
            ("position", self._calc_position),
            ("velocity", self._calc_velocity),
            ("acceleration", self._calc_acceleration),
        ):
            self.DeclareVectorOutputPort(name, 3, calc)
        self.set_name("blend_from_rest")

    def _sigma(self, context):
        s0, s1, s2 = smoothstep5(context.get_time() / self._T)
        return s0, s1 / self._T, s2 / self._T**2

    def _calc_position(self, context, output):
        sigma, _, _ = self._sigma(context)
        c = self._inputs[0].Eval(context)
        output.SetFromVector(self._p0 + sigma * (c - self._p0))

    def _calc_velocity(self, context, output):
        sigma, sigma_dot, _ = self._sigma(context)
        c, c_dot = self._inputs[0].Eval(context), self._inputs[1].Eval(context)
        output.SetFromVector(sigma_dot * (c - self._p0) + sigma * c_dot)

    def _calc_acceleration(self, context, output):
        sigma, sigma_dot, sigma_ddot = self._sigma(context)
        c, c_dot, c_ddot = (port.Eval(context) for port in self._inputs)
        output.SetFromVector(sigma_ddot * (c - self._p0) + 2.0 * sigma_dot * c_dot + sigma * c_ddot)


class FootContactMonitor(LeafSystem):
    """Per-foot contact forces of the simulated plant, from its ``contact_results`` output.

    For each foot body, the sum over all point-pair contacts involving it of the force the
    environment exerts on the foot (world frame) [N], and its normal component n_i · F_i along the
    outward normal of the foot's surface (> 0: the surface pushes the foot: in contact).

    .. pydrake_system::

        name: FootContactMonitor
        input_ports:
        - contact_results
        output_ports:
        - foot_forces
        - normal_forces
        - slip_speeds

    ``slip_speeds``: per foot, the tangential speed of the foot relative to the surface at its
    contact point (``PointPairContactInfo.slip_speed``) [m/s]; rolling of the foot sphere is
    not slip.

    Args:
        plant: the simulated (discrete, point-contact) plant.
        foot_frames: one frame per foot (fixed in the foot body).
        normals_W: outward unit normal of each foot's contact surface (B × 3).

    Raises:
        ConfigError: the numbers of feet and normals differ, or a normal is not a unit vector.
    """

    def __init__(self, plant: MultibodyPlant, foot_frames, normals_W):
        super().__init__()
        normals = np.asarray(normals_W, dtype=float).reshape(-1, 3)
        if normals.shape[0] != len(foot_frames):
            raise ConfigError(
                f"FootContactMonitor: {len(foot_frames)} feet but {normals.shape[0]} normals",
                key="normals_W",
            )
        if not np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9):
            raise ConfigError("FootContactMonitor: normals must be unit vectors", key="normals_W")
        self._normals = normals
        self._bodies = [frame.body().index() for frame in foot_frames]
        n = len(self._bodies)
        self._contact_results = self.DeclareAbstractInputPort(
            "contact_results",
            AbstractValue.Make(plant.get_contact_results_output_port().Allocate().get_value()),
        )
        self._per_foot = self.DeclareCacheEntry(
            "per_foot",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_per_foot),
            prerequisites_of_calc={self._contact_results.ticket()},
        )
        self._foot_forces = self.DeclareVectorOutputPort("foot_forces", 3 * n, self._calc_forces)
        self._normal_forces = self.DeclareVectorOutputPort("normal_forces", n, self._calc_normal)
        self._slip_speeds = self.DeclareVectorOutputPort("slip_speeds", n, self._calc_slip)
        self.set_name("foot_contact_monitor")

    def get_contact_results_input_port(self):
        """Returns the ``contact_results`` input port."""
        return self._contact_results

    def forces(self, context) -> np.ndarray:
        """F_i (B × 3) [N] on each foot from the environment."""
        return self._per_foot.Eval(context)[0]

    def slip_speeds(self, context) -> np.ndarray:
        """Per foot, the largest tangential relative speed of its contact points [m/s]."""
        return self._per_foot.Eval(context)[1]

    def _calc_per_foot(self, context, value):
        """(forces B × 3, slip speeds B) in one pass over the point-pair contacts."""
        results = self._contact_results.Eval(context)
        forces = np.zeros((len(self._bodies), 3))
        speeds = np.zeros(len(self._bodies))
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            f_Bc_W = info.contact_force()  # on body B, at the contact point
            a, b = info.bodyA_index(), info.bodyB_index()
            for i, body in enumerate(self._bodies):
                if a == body:
                    forces[i] -= f_Bc_W
                elif b == body:
                    forces[i] += f_Bc_W
                if body in (a, b):
                    speeds[i] = max(speeds[i], info.slip_speed())
        value.set_value((forces, speeds))

    def _calc_slip(self, context, output):
        output.SetFromVector(self.slip_speeds(context))

    def _calc_forces(self, context, output):
        output.SetFromVector(self.forces(context).reshape(-1))

    def _calc_normal(self, context, output):
        output.SetFromVector(np.einsum("ij,ij->i", self.forces(context), self._normals))


# ----------------------------------------------------------------------------------------------
# Builder
# ----------------------------------------------------------------------------------------------


def foot_normals(model_name: str) -> np.ndarray:
    """Outward unit normals (4 × 3) of the surfaces under LF, RF, LH, RH for the model's scene."""
    from primo.models.anymal import contact_surfaces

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


def _check(scenario: AnymalScenario) -> None:
    c, r = scenario.controller, scenario.reference
    if not (np.isfinite(scenario.time_step) and scenario.time_step > 0):
        raise ConfigError("time_step must be > 0 (discrete SAP plant) [s]", key="time_step")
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


def MakeAnymalDiagram(
    scenario: AnymalScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> BuiltDiagram:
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
    from primo.systems.controllers.pidc.controller import (
        Contact,
        PidcConfig,
        ProjectedInverseDynamicsController,
    )
    from primo.systems.sources.trajectories import CircleSource_, MakeTabulatedReference

    if linearization:
        raise ConfigError(
            "the anymal scenarios cannot be linearized (contact through the discrete SAP "
            "plant); use `primo simulate`",
            key="linearization",
        )
    _check(scenario)
    normals = foot_normals(scenario.model)
    builder = DiagramBuilder()
    sim = models.load(
        scenario.model,
        builder=builder,
        time_step=scenario.time_step,
        mu=scenario.mu,
        visuals=scenario.visuals,
    )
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

    r = scenario.reference
    if r.kind == "circle":
        # The closed-form circle blended from rest, tabulated at the controller ticks
        # (MakeTabulatedReference: the exact values there, no Python per simulation step).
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
        blend = exact.AddSystem(BlendFromRest(p0, r.ramp_time))
        for name in ("position", "velocity", "acceleration"):
            Connect(exact, circle.GetOutputPort(name), blend.GetInputPort(f"{name}_in"))
            exact.ExportOutput(blend.GetOutputPort(name), name)
        period = c.period or scenario.time_step
        count = int(math.ceil((scenario.duration + 1.0) / period)) + 1
        reference = builder.AddSystem(
            MakeTabulatedReference(exact.Build(), period * np.arange(count), name="torso_reference")
        )
        ports = {
            name: reference.GetOutputPort(name) for name in ("position", "velocity", "acceleration")
        }
    else:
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

    push_force_W = PushForce(_push_direction(scenario.push), scenario.push.magnitude, key="push")
    push = builder.AddSystem(
        PushForceSource(
            plant,
            sim.frame("base"),
            push_force_W,
            scenario.push.start,
            scenario.push.duration,
        )
    )
    builder.Connect(
        push.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port()
    )
    monitor = builder.AddSystem(
        FootContactMonitor(plant, [sim.frame(f"{leg}_FOOT") for leg in LEGS], normals)
    )
    builder.Connect(
        plant.get_contact_results_output_port(), monitor.get_contact_results_input_port()
    )

    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(torque_port, builder, period),
        "position_desired": LogVectorOutput(ports["position"], builder, period),
        "foot_forces": LogVectorOutput(monitor.GetOutputPort("foot_forces"), builder, period),
        "normal_forces": LogVectorOutput(monitor.GetOutputPort("normal_forces"), builder, period),
        "slip_speeds": LogVectorOutput(monitor.GetOutputPort("slip_speeds"), builder, period),
        "push_force": LogVectorOutput(push.get_force_output_port(), builder, period),
    }
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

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
            monitor.GetOutputPort("normal_forces"),
            rerun.GetInputPort("foot_normal_forces"),
        )
        Connect(builder, push.get_force_output_port(), rerun.GetInputPort("push_force"))
        loggers["rerun"] = rerun

    diagram = builder.Build()
    diagram.set_name("anymal_ramp" if scenario.model == "anymal_ramp" else "anymal_circle")
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=np.asarray(sim.default_q, dtype=float),
        equilibrium=None,
        info={
            "p0": p0,
            "normals": normals,
            "push_window": push.window,
            "push_force_W": push_force_W,
            "foot_frames": [sim.frame(f"{leg}_FOOT") for leg in LEGS],
            "base_frame": sim.frame("base"),
        },
    )


# ----------------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------------


def first_time_staying_below(t: np.ndarray, error: np.ndarray, tolerance: float) -> float:
    """The first time from which ``error`` stays below ``tolerance`` to the end (inf if never)."""
    above = np.flatnonzero(error >= tolerance)
    if above.size == 0:
        return float(t[0]) if t.size else float("inf")
    if above[-1] == error.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def fit_spring_damper_mass(t, x, x_dot, stiffness: float, damping: float):
    """The mass m that best explains a free response by m ẍ + D ẋ + K x = 0 (K, D known).

    The free response from (x(0), ẋ(0)) is [x; ẋ](t) = expm(A t)[x(0); ẋ(0)] with
    A = [[0, 1], [−K/m, −D/m]]; m is found by a bounded scalar least-squares fit of x(t).

    Returns:
        (m [kg], rms residual / max |x|): a small residual means the motion is that of a
        mass-spring-damper with the commanded K and D.
    """
    from scipy.linalg import expm
    from scipy.optimize import minimize_scalar

    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    initial = np.array([x[0], x_dot[0]])
    dt = float(np.median(np.diff(t)))
    steps = np.rint(t / dt).astype(int)

    def response(mass):
        A = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
        step = expm(A * dt)
        out, state = np.empty(steps[-1] + 1), initial.copy()
        for k in range(steps[-1] + 1):
            out[k] = state[0]
            state = step @ state
        return out[steps]

    def cost(log_mass):
        return float(np.mean((response(np.exp(log_mass)) - x) ** 2))

    best = minimize_scalar(cost, bounds=(np.log(1.0), np.log(1000.0)), method="bounded")
    scale = max(float(np.abs(x).max()), 1e-12)
    return float(np.exp(best.x)), float(np.sqrt(best.fun) / scale)


def anymal_metrics(built, scenario: AnymalScenario, root_context) -> dict:
    """Tracking, push response, contact and slip metrics of an ANYmal run.

    Both scenarios:

    - ``min_normal_force`` [N] per foot (LF, RF, LH, RH) from the plant's contact results after
      ``metrics.contact_check_start``; ``all_feet_in_contact``: every one > 0 throughout.
    - ``max_friction_ratio`` per foot: max ‖f_t‖ / f_n of the measured contact force (only where
      f_n > 0); ``max_foot_slip`` [m] per foot: the sliding distance ∫ v_slip dt of the foot on
      its surface after ``contact_check_start`` (v_slip: the contact's tangential relative speed
      from the plant's contact results, so rolling of the foot sphere does not count) and
      ``max_slip_speed`` [m/s]; ``feet_slipped``: some foot slid more than
      ``metrics.slip_tolerance``; ``fell``: the torso dropped more than
      ``metrics.fall_height``; ``kept_contact``: all feet in contact, no slip, no fall.

    ``anymal_circle`` (reference kind ``circle``), e(t) = ‖(p_ref − p)_xy‖ of the torso:

    - ``tracking_error_max`` / ``_rms`` [m] between the end of the blend-in and the push;
    - ``push_peak_error`` [m]: max e after the push onset; ``recovery_time`` [s]: from the push
      onset until e stays below ``metrics.recovery_tolerance``; ``error_after_recovery_max``.

    ``anymal_ramp`` (reference kind ``hold``): ``deflection`` [m] (3): the mean torso
    displacement over the last 20 % of the push (the static response), ``expected_deflection``
    F/K per axis (the spring of eq. 5.17; NaN where K = 0 or for the PD law),
    ``deflection_ratio`` = deflection / (F/K) along the push axis (``push_axis``, the largest
    |F| component); ``max_stiff_axes_deviation`` [m]: max |Δy|, |Δz| over the run;
    ``overshoot`` [m]: the largest excursion past p0 against the push after the release (a damped
    spring returns without a large overshoot); ``spring_damper_mass`` [kg] and
    ``spring_damper_fit_error`` (relative rms): the free response after the release fitted by
    m ẍ + D ẋ + K x = 0 with the commanded K, D (:func:`fit_spring_damper_mass`);
    ``final_deviation`` [m] (3).
    """
    m = scenario.metrics
    p0 = built.info["p0"]
    normals = built.info["normals"]
    t, x = log_arrays(built, "state", root_context)
    _, p_des = log_arrays(built, "position_desired", root_context)
    t_f, F = log_arrays(built, "foot_forces", root_context)
    n = min(t.size, p_des.shape[1], t_f.size)
    t, x, p_des, F = t[:n], x[:, :n], p_des[:, :n], F[:, :n]
    p = x[4:7]  # base position (q = [quaternion, p_WB, legs]) [m]
    forces = F.reshape(len(LEGS), 3, n)  # (feet, xyz, samples) [N]
    f_n = np.einsum("ij,ijk->ik", normals, forces)
    f_t = np.linalg.norm(forces - f_n[:, None, :] * normals[:, :, None], axis=1)
    window = t >= m.contact_check_start
    needs = f"samples after metrics.contact_check_start = {m.contact_check_start:g} s"
    ratio = np.where(f_n > 1e-9, f_t / np.maximum(f_n, 1e-9), np.inf)
    t_s, speeds = log_arrays(built, "slip_speeds", root_context)
    checked = t_s >= m.contact_check_start
    fell = bool(np.any(p[2] < p0[2] - m.fall_height))
    metrics = Metrics(duration=float(t[-1]))
    metrics.window("min_normal_force", f_n[:, window], np.min, needs)
    metrics.window("max_friction_ratio", ratio[:, window], np.max, needs)
    if checked.sum() > 1:
        # Sliding distance ∫ slip speed dt (trapezoid on the logged samples) [m].
        metrics["max_foot_slip"] = np.trapezoid(speeds[:, checked], t_s[checked], axis=1).tolist()
    else:
        metrics.mark_missing("max_foot_slip", f"needs two {needs}")
    metrics.window("max_slip_speed", speeds[:, checked], np.max, needs)
    if metrics["min_normal_force"] is None or metrics["max_foot_slip"] is None:
        for key in ("all_feet_in_contact", "feet_slipped", "kept_contact"):
            metrics.mark_missing(key, f"needs two {needs}")
    else:
        all_in_contact = bool(np.all(np.asarray(metrics["min_normal_force"]) > 0.0))
        slipped = bool(np.any(np.asarray(metrics["max_foot_slip"]) > m.slip_tolerance))
        metrics["all_feet_in_contact"] = all_in_contact
        metrics["feet_slipped"] = slipped
        metrics["kept_contact"] = all_in_contact and not slipped and not fell
    metrics["fell"] = fell
    push_start, push_end = built.info["push_window"]
    pushed = push_end > push_start
    if scenario.reference.kind == "circle":
        error = np.linalg.norm((p_des - p)[:2], axis=0)
        tracking = (t >= scenario.reference.ramp_time) & (t < (push_start if pushed else np.inf))
        needs = f"samples after reference.ramp_time = {scenario.reference.ramp_time:g} s" + (
            f" and before the push at {push_start:g} s" if pushed else ""
        )
        metrics.window("tracking_error_max", error[tracking], np.max, needs)
        metrics.window("tracking_error_rms", error[tracking], rms, needs)
        metrics.window("torso_height_error_max", np.abs(p_des[2] - p[2])[tracking], np.max, needs)
        if pushed:
            after = t >= push_start
            needs = f"samples after the push onset at {push_start:g} s"
            metrics.window("push_peak_error", error[after], np.max, needs)
            recovered = first_time_staying_below(t[after], error[after], m.recovery_tolerance)
            if np.isfinite(recovered):
                metrics["recovery_time"] = recovered - push_start
                metrics.window("error_after_recovery_max", error[t >= recovered], np.max, needs)
            else:
                reason = (
                    f"the error did not stay below metrics.recovery_tolerance = "
                    f"{m.recovery_tolerance:g} m before the run ended"
                )
                metrics.mark_missing("recovery_time", reason)
                metrics.mark_missing("error_after_recovery_max", reason)
    else:
        deviation = p - p_des
        metrics["final_deviation"] = deviation[:, -1].tolist()
        metrics["max_stiff_axes_deviation"] = float(np.abs(deviation[1:3]).max())
        if pushed:
            force = built.info["push_force_W"]  # [N]
            kp = np.asarray(scenario.controller.kp, dtype=float).reshape(-1)
            kp = np.full(6, kp[0]) if kp.size == 1 else kp
            with np.errstate(divide="ignore", invalid="ignore"):
                expected = np.where(
                    (kp[:3] > 0) & (scenario.controller.law == "impedance"), force / kp[:3], np.nan
                )
            steady_start = push_end - 0.2 * (push_end - push_start)
            steady = (t >= steady_start) & (t < push_end)
            needs = f"samples in the last 20 % of the push, [{steady_start:g}, {push_end:g}) s"
            metrics.window("deflection", deviation[:, steady], np.mean, needs)
            metrics["expected_deflection"] = expected.tolist()
            axis = int(np.argmax(np.abs(force)))  # the push axis
            metrics["push_axis"] = "xyz"[axis]
            if metrics["deflection"] is None:
                metrics.mark_missing("deflection_ratio", needs)
            elif np.isfinite(expected[axis]) and expected[axis] != 0:
                metrics["deflection_ratio"] = float(metrics["deflection"][axis] / expected[axis])
            else:
                metrics.mark_missing(
                    "deflection_ratio", "no expected deflection F/K (K = 0 or the PD law)"
                )
            released = t >= push_end
            nq = built.plant.num_positions()
            velocity = x[nq + 3 + axis]  # v_WB along the push axis (v = [ω_WB, v_WB, legs])
            if released.sum() > 10 and kp[axis] > 0:
                mass, fit = fit_spring_damper_mass(
                    t[released] - t[released][0],
                    deviation[axis, released],
                    velocity[released],
                    kp[axis],
                    float(np.asarray(scenario.controller.kd, dtype=float).reshape(-1)[axis]),
                )
                metrics["spring_damper_mass"] = mass
                metrics["spring_damper_fit_error"] = fit
            else:
                why = "needs > 10 samples after the push ends" + (
                    "" if kp[axis] > 0 else " and K > 0 along the push axis"
                )
                metrics.mark_missing("spring_damper_mass", why)
                metrics.mark_missing("spring_damper_fit_error", why)
            direction = np.sign(force[axis]) if force[axis] != 0 else 1.0
            against = -(direction * deviation[axis, released])  # excursion past p0 [m]
            needs = f"samples after the push ends at {push_end:g} s"
            metrics.window("overshoot", np.maximum(against, 0.0), np.max, needs)
    return metrics


# ----------------------------------------------------------------------------------------------
# Plots
# ----------------------------------------------------------------------------------------------


def plot_anymal(built, scenario: AnymalScenario, root_context, out_dir: Path) -> list[Path]:
    """Fig. 5.11-style torso plot (desired red, measured blue) and the feet's contact forces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, x = log_arrays(built, "state", root_context)
    _, p_des = log_arrays(built, "position_desired", root_context)
    t_f, f_n = log_arrays(built, "normal_forces", root_context)
    n = min(t.size, p_des.shape[1])
    t, p, p_des = t[:n], x[4:7, :n], p_des[:, :n]
    push_start, push_end = built.info["push_window"]
    circle = scenario.reference.kind == "circle"
    name = built.diagram.get_name()
    paths = []

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for axis, label in enumerate("xyz"):
        ax = axes[axis]
        ax.plot(t, p_des[axis], color="red", label="desired")
        ax.plot(t, p[axis], color="blue", linewidth=0.9, label="measured")
        ax.set_ylabel(f"torso {label} [m]")
    if not circle and push_end > push_start and scenario.controller.law == "impedance":
        force = built.info["push_force_W"]  # [N]
        kp = np.asarray(scenario.controller.kp, dtype=float).reshape(-1)
        kp = np.full(6, kp[0]) if kp.size == 1 else kp
        for axis in range(3):
            if kp[axis] > 0 and force[axis] != 0:
                level = p_des[axis, 0] + force[axis] / kp[axis]  # the spring's static deflection
                axes[axis].hlines(
                    level, push_start, push_end, colors="gray", linestyles="--", label="F/K"
                )
    axes[0].legend(loc="upper right", fontsize=8)
    for k, leg in enumerate(LEGS):
        axes[3].plot(t_f, f_n[k], label=leg, linewidth=0.8)
    axes[3].axhline(0.0, color="k", linewidth=0.6)
    axes[3].set_ylabel("normal force [N]")
    axes[3].legend(ncol=4, fontsize=8)
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        if push_end > push_start:
            ax.axvspan(push_start, push_end, color="orange", alpha=0.3)
        ax.grid(True, alpha=0.3)
    title = (
        "torso tracks a horizontal circle (Fig. 5.11); push shaded"
        if circle
        else "torso impedance on the 45° ramp (sec. 5.5.3); push shaded"
    )
    fig.suptitle(f"{name}: {title}")
    fig.tight_layout()
    path = Path(out_dir) / f"{name}_torso.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    if circle:
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(p_des[0], p_des[1], color="red", label="desired")
        ax.plot(p[0], p[1], color="blue", linewidth=0.8, label="measured")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.legend()
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{name}: horizontal torso path")
        fig.tight_layout()
        path = Path(out_dir) / f"{name}_xy.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


#: How :func:`anymal_metrics` are compared (primo.diagrams.metric_spec). Times found by a threshold
#: crossing on the logged signal are compared to one logger period (5 ms): a last-bit change
#: of the error can move the crossing by one sample.
ANYMAL_METRIC_SPECS = (
    Exact("all_feet_in_contact", "bool", "lower", "every foot's normal force > 0 throughout"),
    Exact("feet_slipped", "bool", "higher", "a foot slid more than metrics.slip_tolerance"),
    Exact("fell", "bool", "higher", "the torso dropped more than metrics.fall_height"),
    Exact("kept_contact", "bool", "lower", "all feet in contact, no slip, no fall"),
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("tracking_error_*", "m", "higher", "horizontal torso error before the push"),
    MetricSpec("push_peak_error", "m", "higher", "max torso error after the push onset"),
    MetricSpec("recovery_time", "s", "higher", "push onset until the error stays low", atol=5e-3),
    MetricSpec("error_after_recovery_max", "m", "higher", "torso error once recovered"),
    MetricSpec("torso_height_error_max", "m", "higher", "|z_des − z| of the torso"),
    MetricSpec("max_stiff_axes_deviation", "m", "higher", "max |Δy|, |Δz| on the ramp"),
    MetricSpec("deflection_ratio", "1", "both", "static deflection / (F/K), eq. 5.17"),
    MetricSpec("overshoot", "m", "higher", "excursion past p0 after the release"),
    MetricSpec("spring_damper_mass", "kg", "both", "mass of the fitted m ẍ + D ẋ + K x = 0"),
    MetricSpec("spring_damper_fit_error", "1", "higher", "relative rms of that fit"),
)


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    common = dict(
        schema=AnymalScenario,
        build=MakeAnymalDiagram,
        metrics=anymal_metrics,
        plots=plot_anymal,
        metric_specs=ANYMAL_METRIC_SPECS,
    )
    return {
        "anymal_circle": ScenarioEntry(
            filename="anymal_circle.yaml",
            description="ANYmal torso tracks a horizontal circle, feet push down, push at 18 s "
            "(PIDC eq. 5.7, Fig. 5.11)",
            **common,
        ),
        "anymal_ramp": ScenarioEntry(
            filename="anymal_ramp.yaml",
            description="ANYmal on the 45° ramp: torso impedance compliant in x, stiff in y/z, "
            "pushed (PIDC eq. 5.7, sec. 5.5.3)",
            **common,
        ),
    }


SCENARIOS = _scenarios()
