"""Typed schema of ``lwr_toppra_motion`` (the scenario: :mod:`primo.diagrams.toppra.build`)."""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from typing import ClassVar

from primo.diagrams.joint_motion.schema import JointPdConfig, LoggerConfig


@dataclass
class WaypointPathConfig:
    """The joint-space path: waypoints of the LWR in path order."""

    waypoints: list[list[float]] = field(default_factory=list)  # [rad], 7 each, within limits
    start_time: float = 0.2  # the motions start here, at rest at waypoints[0] before [s]

    FIELD_RULES: ClassVar[dict] = {"start_time": ("non_negative", "a time [s]")}


@dataclass
class ToppraLimitsConfig:
    """toppra's constraints (the ruckig comparison shares the velocity/acceleration limits)."""

    velocity_scale: float = 1.0  # v_max = velocity_scale × the model's joint velocity limits
    max_acceleration: list[float] = field(default_factory=lambda: [20.0])  # a_max [rad/s²]
    torque_limit: bool = True  # add toppra's joint-torque constraint
    torque_scale: float = 0.4  # τ_max = torque_scale × the model's effort limits
    gridpoints: int = 0  # TOPP-RA grid points; 0 = toppra's automatic choice

    FIELD_RULES: ClassVar[dict] = {
        "velocity_scale": ("positive", "a fraction of the velocity limits"),
        "max_acceleration": ("positive", "an acceleration limit [rad/s²]"),
        "torque_scale": ("positive", "a fraction of the effort limits"),
        "gridpoints": ("non_negative", "0 = automatic"),
    }


@dataclass
class DynGhcTrackingConfig:
    """Gains of the DynGHC run's tasks (PD, eq. 2.13)."""

    kp_ee: float = 400.0  # K of the end-effector position task [1/s²]
    kd_ee: float = 40.0  # D [1/s]
    kp_posture: float = 400.0  # K of the joint posture task [1/s²]
    kd_posture: float = 40.0  # D [1/s]


@dataclass
class RuckigComparisonConfig:
    """The ruckig motion through the same waypoints (stopping at each)."""

    max_jerk: float = 500.0  # [rad/s³] (toppra has no jerk limit: a high one)
    period: float = 1e-3  # ruckig's control period [s]

    FIELD_RULES: ClassVar[dict] = {
        "max_jerk": ("positive", "a jerk limit [rad/s³]"),
        "period": ("positive", "ruckig's control period [s]"),
    }


@dataclass
class ToppraMotionScenario:
    """Scenario schema of ``lwr_toppra_motion``."""

    duration: float = 3.6  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    path: WaypointPathConfig = field(default_factory=WaypointPathConfig)
    limits: ToppraLimitsConfig = field(default_factory=ToppraLimitsConfig)
    pd: JointPdConfig = field(default_factory=JointPdConfig)  # eq. 2.12 gains (both PD runs)
    dynghc: DynGhcTrackingConfig = field(default_factory=DynGhcTrackingConfig)
    ruckig: RuckigComparisonConfig = field(default_factory=RuckigComparisonConfig)
    reference_period: float = 1e-3  # knots of the tabulated end-effector reference [s]
    settle_tolerance: float = 1e-3  # ‖q − waypoint‖∞ band for the executed durations [rad]
    linearize_controller: str = "pd"  # the loop `primo linearize` builds: "pd" or "dynghc"
    linearize_waypoint: int = 0  # its equilibrium: this waypoint, at rest
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    FIELD_RULES: ClassVar[dict] = {"settle_tolerance": ("positive", "a band [rad]")}
