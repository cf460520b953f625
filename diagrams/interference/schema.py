"""Typed scenario schemas of the interference family (thesis ch. 4), loaded from the YAML.

One dataclass per scenario (``planar2_shaping``, ``planar4_ghc``, ``lwr_priority_swap``,
``lwr11_extended_sot``) and the nested configs of the extended SoT (circles, activation ramps).
:func:`primo.diagrams.config.load_config` fills them with pydrake's ``yaml_load_typed``; the
field comments give units and the thesis equation each value enters.

No variant here chooses between field sets: ``weighting`` (``dynghc`` | ``ghc``) and
``shaping`` only pick the value of one controller argument, so they stay plain strings, checked
by the builders (primo.diagrams.interference.tasks.weighting_of).
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from primo.diagrams.joint_motion.schema import LoggerConfig


@dataclass
class Planar2ShapingScenario:
    """Scenario schema of ``planar2_shaping`` (sec. 4.2, a static analysis of Fig. 4.1).

    The arm is held at rest at ``q`` (horizontal plane, no actuation) for ``duration`` so the
    run writes a recording of the pose; the metrics come from the Jacobian at that state.
    """

    FIELD_RULES: ClassVar[dict] = {"alpha_steps": ((2, 1000), "values of α in [0, 1]")}

    model: str = "planar2"  # the 2-DOF unit-link arm
    duration: float = 0.1  # the arm is held at rest this long for the recording [s]
    time_step: float = 0.0  # plant step [s]; 0 = continuous
    q: list[float] = field(default_factory=lambda: [np.pi / 12, np.pi / 3])  # [rad]
    tau: list[float] = field(default_factory=lambda: [0.1, -0.6])  # the projected torque [N·m]
    alpha_steps: int = 6  # α from 1 to 0 in this many values (eqs. 4.21, 4.22)
    betas: list[float] = field(default_factory=lambda: [1.0, 0.6, 0.3, 0.0, -0.17])  # eq. 4.23
    logger: LoggerConfig = field(default_factory=LoggerConfig)


@dataclass
class Planar4GhcScenario:
    """Scenario schema of ``planar4_ghc`` (secs. 4.4.3–4.4.4, Fig. 4.7)."""

    model: str = "planar4"  # the 4-DOF point-mass arm in the y-z plane
    duration: float = 3.0  # [s]
    time_step: float = 1e-3  # plant step [s] (SAP: joint limits enforced); 0 = continuous
    initial_q: list[float] = field(default_factory=lambda: [1.15, 0.85, 0.5, 0.6])  # [rad]
    kp: float = 200.0  # K of both PD tasks [1/s²]
    kd: float = 20.0  # D of both PD tasks [1/s]
    target_a: list[float] = field(default_factory=lambda: [-1.6, 0.0])  # tip (y, z) [m]
    target_b: list[float] = field(default_factory=lambda: [-0.8, 0.0])  # link-2 end (y, z) [m]
    alphas: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])  # α_AB; α_BA = 1 − α_AB
    weightings: list[str] = field(default_factory=lambda: ["dynghc", "ghc"])
    arm_spacing: float = 0.6  # the runs' arms stand this far apart along x in the plant [m]
    effort_limit: float = 1e4  # planar4's effort limit in the simulated plant [N·m] (no clamping)
    settle_tolerance: float = 1e-3  # a task has settled once ‖e‖ stays below this [m]
    # e_i of the controller's model masses m_ctrl,i = (1 + e_i) m_i, one per link or one for
    # all links; the simulated plant keeps the true m_i; [] = no error [-]
    controller_mass_error: list[float] = field(default_factory=list)
    linearize_weighting: str = "dynghc"  # the loop `primo linearize` builds
    linearize_alpha: float = 0.0  # its α_AB
    logger: LoggerConfig = field(default_factory=LoggerConfig)


@dataclass
class LwrPrioritySwapScenario:
    """Scenario schema of ``lwr_priority_swap`` (sec. 4.4.5, Fig. 4.8)."""

    # primo.diagrams.validation bounds settle_duration: the settle run is simulated before
    # the experiment, whatever its duration
    FIELD_RULES: ClassVar[dict] = {"settle_duration": ((0.0, 60.0), "the settling run [s]")}

    model: str = "lwr"  # KUKA LWR IV+
    duration: float = 5.5  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    transition_durations: list[float] = field(default_factory=lambda: [0.1, 1.0, 4.0])  # [s]
    transition_start: float = 0.5  # t₁ of every swap (eq. 4.35) [s]
    weightings: list[str] = field(default_factory=lambda: ["dynghc", "ghc"])
    ee_target: list[float] = field(default_factory=lambda: [-0.55, -0.25, 0.45])  # A [m]
    elbow_target: list[float] = field(default_factory=lambda: [-0.2, 0.2, 0.593])  # B [m]
    posture: list[float] = field(
        default_factory=lambda: [0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0]
    )  # C [rad]
    kp_cartesian: float = 100.0  # K of A and B [1/s²]
    kd_cartesian: float = 20.0  # D of A and B [1/s]
    kp_posture: float = 25.0  # K of C [1/s²]
    kd_posture: float = 10.0  # D of C [1/s]
    start_q: list[float] = field(default_factory=list)  # settle run start [rad]; [] = posture
    settle_duration: float = 3.0  # settle run under Ψ_{A▷B▷C} before the polish [s]
    arm_spacing: float = 2.0  # the runs' arms stand this far apart along y [m]
    linearize_weighting: str = "dynghc"  # the loop `primo linearize` builds
    logger: LoggerConfig = field(default_factory=LoggerConfig)


@dataclass
class CircleConfig:
    """A horizontal circle p(t) = c + r (cos θ x̂ + sin θ ŷ), θ = 2π f t + φ."""

    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])  # c [m]
    radius: float = 0.1  # r [m]
    frequency: float = 0.1  # f [Hz] (at time_scale 1)
    phase: float = 0.0  # φ [rad]


@dataclass
class RampConfig:
    """A linear activation ramp of one task dimension (Fig. 4.3)."""

    task: str = "ee"  # ee | elbow | shoulder
    axis: str = "x"  # x | y | z
    t1: float = 0.0  # start [s] (at time_scale 1)
    t2: float = 1.0  # end [s] (at time_scale 1)
    target: float = 0.0  # activation reached at t2, in [0, 1]


@dataclass
class Lwr11ExtendedSotScenario:
    """Scenario schema of ``lwr11_extended_sot`` (sec. 4.3.1, Figs. 4.3–4.4)."""

    model: str = "lwr11"  # the 11-joint LWR-like arm
    duration: float = 70.0  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    time_scale: float = 1.0  # every schedule time × this, circle frequencies ÷ this
    initial_q: list[float] = field(default_factory=list)  # [rad]; [] = model default
    kp: float = 100.0  # K of the three tasks [1/s²]
    kd: float = 20.0  # D [1/s]
    weighting: str = "dynghc"  # dynghc: W = M⁻¹ (sec. 4.3.1); ghc: W = I
    shaping: str = "acceleration"  # acceleration (eq. 4.17 in eq. 4.24) | wrench (as printed)
    damping: float = 0.0  # z of the damped task inertias (J M⁻¹ Jᵀ + z² I)⁻¹ (eq. 2.31) [1/√kg]
    null_damping: float = 0.0  # D of a joint-damping level below the three tasks [1/s]; 0 = none
    ee_circle: CircleConfig = field(default_factory=CircleConfig)
    elbow_circle: CircleConfig = field(default_factory=CircleConfig)
    shoulder_target: list[float] = field(default_factory=lambda: [0.25, -0.2, 0.55])  # [m]
    ramps: list[RampConfig] = field(default_factory=list)
    phase_skip: float = 3.0  # ignored start of each constant phase in the phase RMS [s] (×scale)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
