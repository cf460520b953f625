"""Typed schema of ``lwr_joint_motion`` and the configs other families share.

``LoggerConfig`` (recording) and ``SensorNoiseConfig`` (encoder noise) are used by every
scenario family; ``JointPdConfig`` also by ``lwr_toppra_motion``.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field


@dataclass
class JointPdConfig:
    """Gains of eq. 2.12 (diagonal, the same on every joint unless vectors are given)."""

    kp: list[float] = field(default_factory=lambda: [400.0])  # K [1/s²]
    kd: list[float] = field(default_factory=lambda: [40.0])  # D [1/s]


@dataclass
class RuckigMotionConfig:
    """Online jerk-limited joint motion through posture targets (ruckig)."""

    targets: list[list[float]] = field(default_factory=list)  # posture targets [rad]
    segment_duration: float = 3.0  # time each target is commanded before the next [s]
    velocity_scale: float = 0.5  # fraction of the model's joint velocity limits
    max_acceleration: float = 2.0  # [rad/s²]
    max_jerk: float = 10.0  # [rad/s³]
    period: float = 1e-3  # ruckig control period [s]


@dataclass
class LoggerConfig:
    """Recording of the run."""

    rerun: bool = True  # write a .rrd recording (when an output folder is given)
    rerun_period: float = 1.0 / 30.0  # [s]
    rerun_mode: str = "file"  # "file": write recording.rrd; "viewer": stream to a rerun viewer
    rerun_viewer_url: str = ""  # gRPC url of a running viewer ("" = spawn one), viewer mode only
    signal_period: float = 1e-3  # sampling of the logged signals for metrics/plots [s]

    def rerun_options(self) -> dict:
        """The ``period``/``mode``/``viewer_url`` keyword arguments of ``AddRerunLogger``."""
        return {
            "period": self.rerun_period,
            "mode": self.rerun_mode,
            "viewer_url": self.rerun_viewer_url or None,
        }


@dataclass
class SensorNoiseConfig:
    """Gaussian noise on the joint encoders the controller/estimator reads (seeded)."""

    position_std: float = 0.0  # σ of each joint position [rad]; 0 = exact
    velocity_std: float = 0.0  # σ of each joint velocity [rad/s]; 0 = exact
    period: float = 0.0  # sensor sampling period [s]; 0 = the plant step
    seed: int = 0  # noise seed (same seed, same noise)


@dataclass
class JointMotionScenario:
    """Scenario schema of ``lwr_joint_motion`` (and any fixed-base model's joint motion)."""

    model: str = "lwr"  # a registered model name
    duration: float = 12.0  # [s]
    time_step: float = 1e-3  # plant time step [s]; 0 = continuous
    initial_q: list[float] = field(default_factory=list)  # [rad]; empty = model default
    controller: JointPdConfig = field(default_factory=JointPdConfig)
    motion: RuckigMotionConfig = field(default_factory=RuckigMotionConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    linearize_target: int = -1  # which posture target is the equilibrium for `primo linearize`
    seed: int = 0  # random seed (unused by this deterministic scenario, kept for batch runs)
