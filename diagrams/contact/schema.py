"""The typed schemas of the ch. 5 PIDC experiments: wiping (sec. 5.1) and the hand (sec. 5.4).

One schema per experiment, both with the common keys of :class:`ContactScenarioBase`:

- :class:`WipingScenario` (``lwr_wiping``): the keys of ``wiping`` (:class:`WipingConfig`);
- :class:`HandScenario` (``hand_box_circle``, ``hand_cylinder_mass_change``,
  ``hand_gravity_assist``): ``obj``, ``fingertip``, ``contact_mu``, ``motion``, ``controller``,
  ``mass_change``, ``sensor_noise`` and ``push``;
- :class:`HandRegraspScenario` (``hand_regrasp``): the hand's keys and ``regrasp``
  (:class:`RegraspConfig`).

The registry gives each scenario its own schema, so a key of the other experiment is an
unknown key (``--set wiping.force=3`` on a hand scenario names the valid keys). The YAMLs'
``kind`` ("wiping" / "hand") stays a key of both, checked against the schema by the builder
(:func:`primo.diagrams.contact.build.MakeContactDiagram`): a tagged ``Union`` field that
``yaml_load_typed`` reads (``experiment: !HandScenario {...}``) would have changed the YAML
the user writes and every ``--set`` key.

Fault-study keys (for Monte-Carlo batches; their defaults change no number):

- ``push.magnitude`` [N] (hand): > 0 makes the push F_W = magnitude · force/‖force‖
  (:func:`primo.systems.sources.disturbances.PushForce`), so a batch can draw ``push.force``
  from an isotropic Gaussian (a uniform direction) and the magnitude on its own; 0 applies
  ``push.force`` as given.
- ``contact_mu`` [-] (hand): the *simulated* fingertip–object Coulomb friction (static =
  dynamic). The plant's proximity properties of the object and of every fingertip geometry
  (sphere or the plate's feet) are replaced by μ (SceneGraph ``RoleAssign.kReplace``, before a
  context exists), so Drake's combined coefficient of a pair, 2 μ₁μ₂/(μ₁ + μ₂), is μ (the
  model's own values are 1.0 and 1.0, the default). The object's μ also enters its friction
  with the table (0.5 there; the held object never touches it). ``controller.mu`` is the
  controller's *belief* and does not follow: a study of the real friction asks how the nominal
  controller (μ = 1, the thesis' value) copes when the real contact is more slippery, and its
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
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from typing import ClassVar

from primo.diagrams.joint_motion.schema import LoggerConfig, SensorNoiseConfig
from primo.diagrams.validation import DISCRETE_CONTACT_STEP

KINDS = ("wiping", "hand")  # the values of ``kind``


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
class ContactScenarioBase:
    """The keys common to the ch. 5 experiments."""

    # primo.diagrams.validation: the plant must be discrete (time_step = 0 would hang in stiff
    # contact).
    FIELD_RULES: ClassVar[dict] = {"time_step": DISCRETE_CONTACT_STEP}

    kind: str = "hand"  # "wiping" or "hand": the schema's own (module docstring)
    duration: float = 10.0  # [s]
    time_step: float = 1e-3  # plant step [s]
    contact_approximation: str = "sap"  # Drake discrete contact approximation (sap, lagged, ...)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0  # unused (deterministic scenarios), kept for batch runs


@dataclass
class WipingScenario(ContactScenarioBase):
    """Scenario schema of ``lwr_wiping`` (sec. 5.1)."""

    kind: str = "wiping"
    wiping: WipingConfig = field(default_factory=WipingConfig)


@dataclass
class HandScenario(ContactScenarioBase):
    """Scenario schema of the four-arm hand experiments (secs. 5.4.2–5.4.4)."""

    kind: str = "hand"
    obj: str = "box"  # hand object: "box" or "cylinder"
    fingertip: str = "plate"  # fingertips: "plate" (3 feet, primo.models.lwr_hand) or "sphere"
    # The simulated fingertip–object Coulomb friction [-] (plant geometry, static = dynamic);
    # controller.mu, the controller's belief, does not follow (module docstring).
    contact_mu: float = 1.0
    motion: HandMotionConfig = field(default_factory=HandMotionConfig)
    controller: HandControllerConfig = field(default_factory=HandControllerConfig)
    mass_change: MassChangeConfig = field(default_factory=MassChangeConfig)
    sensor_noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    push: PushConfig = field(default_factory=PushConfig)


@dataclass
class RegraspConfig:
    """Issue 16: one finger releases the object, moves away and re-places (4 → 3 → 4 contacts).

    The schedule of :mod:`primo.systems.sources.grasp_schedule` ((GS.1)–(GS.5)); the force sets
    of :mod:`primo.diagrams.contact.regrasp` (module docstring). Times [s], forces [N].
    """

    mode: str = "faded"  # "faded": eq. 4.35 force fades; "hard": contact set + forces in one tick
    finger: str = "arm0"  # the released finger (arm0 … arm3)
    fade_start: float = 0.5  # t₀: the squeeze starts to fade (faded mode) [s]
    release: float = 1.0  # t₁ > t₀: the finger leaves the contact set [s]
    touch: float = 2.0  # t₃ > t₁: back on the surface, the contact re-enters the set [s]
    fade_in: float = 0.5  # t₄ − t₃: the squeeze fades back in (faded mode) [s]
    away_distance: float = 0.025  # the fingertip moves this far along the contact normal [m]
    away_duration: float = 0.4  # T: each way (quintic), 2T ≤ touch − release [s]
    pair_squeeze: float = 100.0  # the two neighbours of the released finger [N]
    third_squeeze: float = 50.0  # the finger opposite the released one, 3-finger hold [N]
    release_squeeze: float = 50.0  # the released finger, 4-finger hold [N]
    # The released finger's predicted normal force when it leaves / re-enters the set [N]: ≥ its
    # share of the weight / μ (PIDC's prediction gives it m g/4), so it stays in its cone.
    release_force: float = 10.0
    compare_modes: bool = True  # metrics also simulate the other mode
    linearize_hold: str = "three"  # `primo linearize`: "four" or "three"-finger hold


@dataclass
class HandRegraspScenario(HandScenario):
    """Scenario schema of ``hand_regrasp`` (issue 16: a finger re-grasps, faded vs hard)."""

    regrasp: RegraspConfig = field(default_factory=RegraspConfig)


#: Either experiment's schema.
ContactScenario = WipingScenario | HandScenario
