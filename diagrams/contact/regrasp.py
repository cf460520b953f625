"""The hand re-grasps (issue 16 item 2): one finger releases, moves away and re-places.

:func:`MakeHandRegraspDiagram` builds ``hand_regrasp``: the four-arm hand of sec. 5.4 holds the
3 kg cylinder at rest under the unchanged PIDC of eq. 5.7 (the object pose task, PD law); finger
r (``regrasp.finger``) leaves the contact set at t₁, its fingertip moves ``away_distance`` along
the contact normal and back (:class:`primo.systems.sources.grasp_schedule.ReleasedFingerMotion`,
(GS.4)–(GS.5)), and at t₃ the contact re-enters the set; meanwhile the three others hold the
object by friction. ``mode`` "faded" fades the desired squeeze with eq. 4.35 before the release
and after the touch, "hard" switches the contact set and the force distribution in one tick
(:class:`primo.systems.sources.grasp_schedule.GraspSchedule`, (GS.1)–(GS.3)).

**Object and grasp.** The arms stand at 45° + i·90° (:mod:`primo.models.lwr_hand`), so three
fingers form a T: a pair (r ± 1, antipodal) and the finger o opposite r. A T holds by friction
only if the pair's friction balances o's push: with the pair squeeze F along d_k = cos θ n_k −
sin θ n_o (n the inward radial normals, 2F sin θ = f_o), the three forces sum to zero
(a balanced internal force) and each pair finger also carries half the weight (PIDC's predicted
forces put the weight on the pair), so the pair stays in its cone if

    √((F sin θ)² + (m g/2)²) ≤ μ F cos θ  ⇔  F ≥ (m g/2)/√(μ² cos²θ − sin²θ)             (RG.1)

For the cylinder (m = 3 kg, μ = 1, F = 100 N, f_o = 50 N: θ = 14.5°) F ≥ 15.7 N, a safety
factor 6.4 (the simpler m g/(3μ) per finger, 9.8 N, with a margin 2 is 20 N). The box
(9.2 kg) would need 48 N and carries 22.6 N per finger in the four-finger hold, the weight
share that PIDC moves between the fingers in one tick when the contact set changes (below), so
the lighter cylinder is the object. The force directions are constant world directions at the
grasp (``force_direction = "normal"`` with the d_k as given normals; the object is held at rest):
the radial directions for r and o, d_k for the pair, in both the four- and the three-finger hold.

**Force sets** (PIDC's magnitudes, contact order arm0…arm3): F⁴ = (f_r, F, f_o + f_r, F)
rotated so that r is the released finger (f_r = ``release_squeeze``, f_o = ``third_squeeze``,
F = ``pair_squeeze``), F³ = (0, F, f_o, F), both balanced; F^rel = (f₀ + f_ε, F, f_o + f₀ +
f_ε, F) with f₀ the squeeze at which PIDC's *predicted* normal force of r is zero and f_ε =
``release_force`` the normal force r keeps at the switch: eq. 5.7's motion part, the
minimum-norm actuated torque (N_c S)⁺N_c τ_u, adds an internal pull of its own to the predicted
forces (≈ 13.7 N per finger in the four-finger hold; the simulated plate forces agree: 50 N
desired, 36.3 N measured), which f₀ cancels. r still carries its share of the weight in PIDC's
prediction (m g/4 = 7.4 N), so f_ε ≥ 7.4 N/μ keeps it in its cone until the switch (with f_ε =
0 it slips before t₁ and chatters at the touch: the object was dropped). Neither the weight
share nor the others' internal pull, which changes with the set, can be faded through
``contact_force_desired`` (the contact set of eq. 5.7 is binary), so the faded release and
touch keep a jump, measured (``*_torque_rate_{release,touch}_max``). In the shipped run the
simulated normal forces step at t₁ in both modes: the pair's by −13.7 N (the pull of the motion
part is 27.4 N on each of them in the three-finger set), o's by −f_ε; hard adds r's and o's
36 N / 36 N (F⁴ → F³ in one tick). Peak |Δτ/Δt| at the release: faded 1137, hard 2407 N·m/s
(0.47); at the touch 1133 / 2405 (0.47). A release without any jump needs a controller that
weights the contact constraint continuously (the Ψ-shaped PIDC of issue 16 item 1).

**Object state.** The estimator (sec. 5.3.1) uses the three holding fingertips only (the
released one is not on the object for half of the run).

Diagram::

    grasp_schedule ──contact_force_desired, contact_active──► PIDC ──► Σ ──► plant ──state──┐
    object_reference, object_model ─────────────────────────►  ▲       ▲                    │
                         estimator (3 holders) ── state ───────┘       │                    │
                         released_finger_motion (GS.5) ── torque ──────┘ ◄── state ─────────┤
                         plant τ_contact of each arm (the fingertip forces, metrics) ◄───────┘

``primo linearize hand_regrasp`` linearizes the four-finger (``regrasp.linearize_hold: four``)
or the three-finger hold (``three``: the released arm free at q* under PIDC's posture PD) on
the rigid-grasp chart (:func:`primo.diagrams.contact.linearization.MakeHandLinearizationDiagram`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.contact.build import AddHandLoggers, AddHandPlant, AddHandReferences
from primo.diagrams.contact.control import (
    FINGERTIP_POINT,
    FINGERTIPS,
    controller_object_model,
    hand_pidc_config,
    object_model_vector_from_body,
)
from primo.diagrams.contact.linearization import MakeHandLinearizationDiagram, RigidGraspBuilt
from primo.diagrams.contact.schema import HandRegraspScenario
from primo.models.lwr_hand import (
    BASE_RADIUS,
    FINGERTIP,
    SQUEEZE,
    hand_object,
    object_default_height,
    plate_grasp,
    reach_posture,
)
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.monitors.estimators import ObjectStateEstimator
from primo.systems.sources.grasp_schedule import (
    MODES,
    GraspSchedule,
    ReleasedFingerMotion,
    check_times,
)

FINGERS = tuple(f"arm{i}" for i in range(len(FINGERTIPS)))  # the values of regrasp.finger
HOLDS = ("four", "three")  # the values of regrasp.linearize_hold
ARM_DOFS = 7


@dataclass(frozen=True)
class RegraspGeometry:
    """The grasp the re-grasp is planned on (world frame, at the default posture).

    Attributes:
        finger: index r of the released finger; opposite: o; pair: the two others.
        inward_W: the inward horizontal contact normals n_i (4 × 3) [-].
        directions_W: the desired force directions (4 × 3): n_r, n_o, the pair's d_k (RG.1).
        F4, F_release, F3: the force sets (4) [N] (module docstring).
        theta: the pair's tilt θ [rad].
    """

    finger: int
    opposite: int
    pair: tuple
    inward_W: np.ndarray
    directions_W: np.ndarray
    F4: np.ndarray
    F_release: np.ndarray
    F3: np.ndarray
    theta: float


@dataclass(kw_only=True)
class HandRegraspBuilt(BuiltDiagram):
    """A re-grasp loop and what its metrics need.

    Attributes:
        p0: the object's initial position, world [m] (3).
        geometry: the :class:`RegraspGeometry`.
        schedule: the :class:`GraspSchedule`; finger_motion: the :class:`ReleasedFingerMotion`.
        mode: "faded" or "hard".
        other_run: (built, simulator) of the other mode (metrics with ``compare_modes``).
    """

    p0: np.ndarray
    geometry: RegraspGeometry
    schedule: GraspSchedule
    finger_motion: ReleasedFingerMotion
    mode: str
    other_run: tuple | None = None


def finger_index(scenario: HandRegraspScenario) -> int:
    """The released finger's index (ConfigError for an unknown ``regrasp.finger``)."""
    finger = scenario.regrasp.finger
    if finger not in FINGERS:
        raise ConfigError(
            f"regrasp.finger must be one of {FINGERS}, got {finger!r}",
            key="regrasp.finger",
            value=finger,
        )
    return FINGERS.index(finger)


def arm_posture(scenario: HandRegraspScenario, retract: float) -> np.ndarray:
    """An arm's joint angles [rad] (7) with the fingertip ``retract`` [m] back along its normal.

    The closed-form IK of :func:`primo.models.lwr_hand.reach_posture` in the arm's base frame
    (every arm the same), as :func:`primo.models.lwr_hand.add_lwr_hand` places the default grasp
    (``retract`` = 0: its default arm posture; SQUEEZE: the contact point on the surface); the
    plate moves along its own normal (pitched on the cylinder), keeping its pitch.
    """
    spec = hand_object(scenario.obj)
    z = object_default_height()
    if scenario.fingertip == "sphere":
        reach = BASE_RADIUS - (spec.face_distance + FINGERTIP_POINT[2] - SQUEEZE)
        return reach_posture(reach - retract, z, FINGERTIP.radius)
    u, dz, pitch = plate_grasp(spec)
    x = BASE_RADIUS - (u + retract * math.cos(pitch))
    return reach_posture(x, z + dz - retract * math.sin(pitch), FINGERTIP.radius, pitch)


def _pidc_config(scenario: HandRegraspScenario, directions_W: np.ndarray) -> PidcConfig:
    """The hand's PIDC with constant force directions: F_i = f_i d_i (outward normal −d_i)."""
    contacts = tuple(
        Contact(frame, "point", offset=FINGERTIP_POINT, normal=tuple(-directions_W[i]))
        for i, frame in enumerate(FINGERTIPS)
    )
    return dataclasses.replace(
        hand_pidc_config(scenario), contacts=contacts, force_direction="normal"
    )


def _check_regrasp(scenario: HandRegraspScenario) -> None:
    g = scenario.regrasp
    if g.mode not in MODES:
        raise ConfigError(
            f"regrasp.mode must be one of {MODES}, got {g.mode!r}", key="regrasp.mode", value=g.mode
        )
    if g.linearize_hold not in HOLDS:
        raise ConfigError(
            f"regrasp.linearize_hold must be one of {HOLDS}, got {g.linearize_hold!r}",
            key="regrasp.linearize_hold",
            value=g.linearize_hold,
        )
    finger_index(scenario)
    for key in ("pair_squeeze", "third_squeeze", "release_squeeze", "release_force"):
        value = getattr(g, key)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(
                f"regrasp.{key} must be finite and ≥ 0, got {value}", key=f"regrasp.{key}"
            )
    if not (math.isfinite(g.away_distance) and g.away_distance > 0):
        raise ConfigError(
            f"regrasp.away_distance must be > 0 [m], got {g.away_distance}",
            key="regrasp.away_distance",
            value=g.away_distance,
        )
    check_times((g.fade_start, g.release, g.touch, g.touch + g.fade_in), "regrasp.")
    if not (math.isfinite(g.away_duration) and 0 < 2 * g.away_duration <= g.touch - g.release):
        raise ConfigError(
            f"regrasp.away_duration must be > 0 and ≤ (touch − release)/2 = "
            f"{0.5 * (g.touch - g.release):g} s, got {g.away_duration}",
            key="regrasp.away_duration",
            value=g.away_duration,
        )
    if not (g.pair_squeeze > 0 and g.third_squeeze <= 2 * g.pair_squeeze):
        raise ConfigError(
            "regrasp: the pair's friction balances the third finger only for 0 < third_squeeze "
            f"≤ 2·pair_squeeze, got {g.third_squeeze} and {g.pair_squeeze} N",
            key="regrasp.third_squeeze",
            value=g.third_squeeze,
        )
    unsupported = (
        ("mass_change.enabled", scenario.mass_change.enabled),
        ("push.enabled", scenario.push.enabled),
        ("motion.lift", scenario.motion.lift != 0),
        ("motion.circle_diameter", scenario.motion.circle_diameter != 0),
        ("sensor_noise.position_std", scenario.sensor_noise.position_std != 0),
        ("sensor_noise.velocity_std", scenario.sensor_noise.velocity_std != 0),
    )
    for key, used in unsupported:
        if used:  # the re-grasp holds the object at rest without these (no silent ignoring)
            raise ConfigError(f"hand_regrasp does not support {key}", key=key)
    if scenario.kind != "hand":
        raise ConfigError(f"kind must be 'hand', got {scenario.kind!r}", key="kind")
    if scenario.controller.period != 0:
        raise ConfigError(
            "hand_regrasp runs the controller at every plant step (controller.period = 0), got "
            f"{scenario.controller.period}",
            key="controller.period",
            value=scenario.controller.period,
        )


def zero_force_squeeze(controller, x, constants: dict, F, r: int, o: int, inward_W) -> float:
    """f₀ [N]: the squeeze added to r and o at which PIDC's predicted normal force of r is zero.

    All contacts active. The prediction (output ``contact_force``) is affine in the magnitudes
    and passes a balanced (internal) set through unchanged (F_c enters τ_c = J_cᵀF_c + …,
    eq. 2.48; an unbalanced part is replaced by what the object's motion needs), so two
    evaluations of the balanced sets F + f (e_r + e_o) give f₀; a negative f₀ (the motion
    part pushes) is clipped to 0.
    """
    context = controller.CreateDefaultContext()
    controller.get_state_input_port().FixValue(context, x)
    for name, value in constants.items():
        controller.GetInputPort(name).FixValue(context, value)
    normal = []
    for f_r in (0.0, 1.0):
        trial = np.array(F, dtype=float)
        trial[r] = f_r
        trial[o] += f_r  # balanced: r and o are opposite, their radial forces cancel
        controller.GetInputPort("contact_force_desired").FixValue(context, trial)
        lam = controller.GetOutputPort("contact_force").Eval(context).reshape(-1, 3)
        normal.append(float(lam[r] @ inward_W[r]))
    slope = normal[1] - normal[0]
    return max(0.0, -normal[0] / slope)


def RegraspPlan(scenario: HandRegraspScenario, ctrl_model) -> RegraspGeometry:
    """The contact normals, force directions and force sets at the default grasp (RG.1)."""
    g = scenario.regrasp
    r = finger_index(scenario)
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    p_WO = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("object")).translation()
    inward = []
    for frame in FINGERTIPS:
        p_WC = ctrl_model.frame(frame).CalcPoseInWorld(context).multiply(np.array(FINGERTIP_POINT))
        d = (p_WO - p_WC) * np.array([1.0, 1.0, 0.0])
        inward.append(d / np.linalg.norm(d))
    inward = np.array(inward)
    o = (r + 2) % 4
    pair = ((r + 1) % 4, (r + 3) % 4)
    theta = math.asin(g.third_squeeze / (2 * g.pair_squeeze))
    directions = inward.copy()
    for k in pair:
        directions[k] = math.cos(theta) * inward[k] - math.sin(theta) * inward[o]
    F3 = np.zeros(4)
    F3[list(pair)] = g.pair_squeeze
    F3[o] = g.third_squeeze
    F4 = F3.copy()
    F4[r] = g.release_squeeze
    F4[o] += g.release_squeeze
    return RegraspGeometry(r, o, pair, inward, directions, F4, F3.copy(), F3, theta)


def _with_release_set(geometry: RegraspGeometry, f0: float) -> RegraspGeometry:
    F_release = geometry.F3.copy()
    F_release[geometry.finger] = f0
    F_release[geometry.opposite] += f0
    return dataclasses.replace(geometry, F_release=F_release)


def MakeHandRegraspDiagram(
    scenario: HandRegraspScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    mode: str | None = None,
) -> HandRegraspBuilt | RigidGraspBuilt:
    """Builds ``hand_regrasp`` (module docstring).

    Args:
        scenario: the typed scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: the rigid-grasp loop of the ``regrasp.linearize_hold`` hold instead.
        mode: "faded" / "hard" instead of ``regrasp.mode`` (the metrics' other run).

    Raises:
        ConfigError: an unknown finger, mode or hold, bad times or squeezes, a controller period.
    """
    _check_regrasp(scenario)
    g = scenario.regrasp
    mode = mode or g.mode
    ctrl_model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    geometry = RegraspPlan(scenario, ctrl_model)
    config = _pidc_config(scenario, geometry.directions_W)
    object_body = ctrl_model.plant.GetBodyByName("object")
    p0 = ctrl_model.plant.EvalBodyPoseInWorld(
        ctrl_model.plant.CreateDefaultContext(), object_body
    ).translation()
    model_vector = controller_object_model(scenario, object_model_vector_from_body(object_body))
    if linearization:
        three = g.linearize_hold == "three"
        holders = tuple(f for i, f in enumerate(FINGERTIPS) if not (three and i == geometry.finger))
        return MakeHandLinearizationDiagram(
            scenario,
            fingertips=holders,
            config=config,
            contact_force=geometry.F3 if three else geometry.F4,
        )
    times = (g.fade_start, g.release, g.touch, g.touch + g.fade_in)
    controller_probe = ProjectedInverseDynamicsController(ctrl_model, config)
    x_star = np.r_[ctrl_model.default_q, np.zeros(ctrl_model.plant.num_velocities())]
    constants = {
        "position_desired": p0,
        "velocity_desired": np.zeros(3),
        "acceleration_desired": np.zeros(3),
        "orientation_desired": np.array([1.0, 0.0, 0.0, 0.0]),
        "object_model": model_vector,
    }
    f0 = zero_force_squeeze(
        controller_probe,
        x_star,
        constants,
        geometry.F3,
        geometry.finger,
        geometry.opposite,
        geometry.inward_W,
    )
    geometry = _with_release_set(geometry, f0 + g.release_force)

    builder = DiagramBuilder()
    sim = AddHandPlant(builder, scenario)
    plant = sim.plant
    holders = [f for i, f in enumerate(FINGERTIPS) if i != geometry.finger]
    estimator = builder.AddSystem(
        ObjectStateEstimator(
            ctrl_model,
            holders,
            "object",
            source=scenario.controller.state_source,
            offsets=[FINGERTIP_POINT] * len(holders),
        )
    )
    controller = builder.AddSystem(ProjectedInverseDynamicsController(ctrl_model, config))
    Connect(builder, plant.get_state_output_port(), estimator.get_plant_state_input_port())
    Connect(builder, estimator.get_state_output_port(), controller.get_state_input_port())
    schedule = builder.AddSystem(
        GraspSchedule(
            mode,
            geometry.finger,
            times,
            geometry.F4,
            geometry.F_release,
            geometry.F3,
            key_prefix="regrasp.",
        )
    )
    for name in ("contact_force_desired", "contact_active"):
        Connect(builder, schedule.GetOutputPort(name), controller.GetInputPort(name))
    arm = ctrl_model.plant.GetModelInstanceByName(FINGERS[geometry.finger])
    joints = [ctrl_model.plant.get_joint(j) for j in ctrl_model.plant.GetJointIndices(arm)]
    indices = [j.velocity_start() for j in joints if j.num_velocities() == 1]
    if len(indices) != ARM_DOFS:
        raise ConfigError(
            f"regrasp.finger: {FINGERS[geometry.finger]} has {len(indices)} joints, not 7",
            key="regrasp.finger",
        )
    finger_motion = builder.AddSystem(
        ReleasedFingerMotion(
            ctrl_model,
            indices,
            ctrl_model.default_q[indices],
            arm_posture(scenario, g.away_distance),
            arm_posture(scenario, SQUEEZE),
            release=g.release,
            touch=g.touch,
            duration=g.away_duration,
            posture_kp=scenario.controller.posture_kp,
            posture_kd=scenario.controller.posture_kd,
            key_prefix="regrasp.",
        )
    )
    Connect(builder, estimator.get_state_output_port(), finger_motion.get_state_input_port())
    adder = builder.AddSystem(Adder(2, plant.num_actuated_dofs()))
    adder.set_name("applied_torque")
    Connect(builder, controller.get_torque_output_port(), adder.get_input_port(0))
    Connect(builder, finger_motion.GetOutputPort("torque"), adder.get_input_port(1))
    torque_port = adder.get_output_port()
    Connect(builder, torque_port, plant.get_actuation_input_port())

    reference = AddHandReferences(builder, scenario, p0, controller)
    model_source = builder.AddSystem(ConstantVectorSource(model_vector))
    model_source.set_name("object_model")
    Connect(builder, model_source.get_output_port(), controller.GetInputPort("object_model"))

    signals = {
        "object_true": estimator.GetOutputPort("object_pose_true"),
        "finger_desired": finger_motion.GetOutputPort("position_desired"),
    }
    for name in ("contact_force_desired", "contact_active"):
        signals[name] = schedule.GetOutputPort(name)
    for name in FINGERS:  # τ_contact of each arm: its fingertip's contact wrench (metrics)
        signals[f"{name}.contact_torque"] = plant.get_generalized_contact_forces_output_port(
            plant.GetModelInstanceByName(name)
        )
    rerun_signals = {
        "contact_force_desired": (4, schedule.GetOutputPort("contact_force_desired")),
        "contact_active": (4, schedule.GetOutputPort("contact_active")),
        "object_pose_true": (7, estimator.GetOutputPort("object_pose_true")),
    }
    loggers = AddHandLoggers(
        builder, scenario, sim, torque_port, reference, signals, rerun_path, rerun_signals
    )
    diagram = builder.Build()
    diagram.set_name(f"hand_regrasp_{mode}")
    return HandRegraspBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=sim.default_q.copy(),
        p0=p0,
        geometry=geometry,
        schedule=schedule,
        finger_motion=finger_motion,
        mode=mode,
    )
