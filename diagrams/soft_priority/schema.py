"""Typed schema of the chapter-3 soft-priority scenarios (one schema, ``kind`` selects).

``kind`` stays a string choice ("reaching", "force", "tracking", "switching"): the experiment
sections (``reaching``, ``disturbance``, ``trajectory``, ``switching``) are separate keys that
several kinds share (switching uses ``disturbance`` and ``trajectory``), and the shipped YAML
and the ``--set reaching.target=…`` overrides name them directly.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

import yaml

from primo.diagrams.config import load_config
from primo.diagrams.joint_motion.schema import LoggerConfig
from primo.systems.controllers.soft.objectives import ObjectiveParameters
from primo.systems.core.errors import ConfigError

KINDS = ("reaching", "force", "tracking", "switching")


@dataclass
class ControllerConfig:
    """The soft-priority controller: objectives (GC implicit), default λ, parameters."""

    objectives: list[str] = field(default_factory=list)  # learned objectives, in λ order
    priorities: list[float] = field(default_factory=list)  # λ (same order), ≥ 0
    parameters: ObjectiveParameters = field(default_factory=ObjectiveParameters)


@dataclass
class ReachingConfig:
    """Sec. 3.2: one reaching goal, the stop rule and the training/test goal sets."""

    FIELD_RULES: ClassVar[dict] = {  # primo.diagrams.validation
        "train_sectors": ((1, 1000), "angular sectors of the goal set"),
        "test_sectors": ((1, 1000), "angular sectors of the goal set"),
    }

    target: list[float] = field(default_factory=lambda: [0.45, 0.3])  # EE target (ee_axes) [m]
    rest_velocity: float = 0.01  # at rest: max |q̇_i| below this [rad/s] ...
    rest_hold: float = 0.05  # ... for this long [s]
    min_time: float = 0.2  # no rest test before this time (the arm starts at rest) [s]
    converged_distance: float = 0.05  # d_end below this counts as reached [m]
    nominal_q: list[float] = field(default_factory=lambda: [-1.5707963267948966, 0.0, 0.0])
    train_displacements: list[float] = field(default_factory=lambda: [-0.5, 0.5])  # [rad]
    test_displacements: list[float] = field(default_factory=lambda: [-0.25, 0.75])  # [rad]
    target_radius: float = 0.9  # targets lie in the disc of this radius [m] (reach 1 m)
    train_sectors: int = 2  # angular sectors of the right half disc (× 2 rings = 4 targets)
    test_sectors: int = 3  # (× 2 rings = 6 targets; × 8 initial configurations = 48 goals)


@dataclass
class DisturbanceConfig:
    """Sec. 3.3: the DMP force on a frame during a window."""

    # primo.diagrams.validation: a DMP with more basis functions than this is a typo, not a study.
    FIELD_RULES: ClassVar[dict] = {"n_basis": ((1, 1000), "DMP basis functions per axis")}

    enabled: bool = False
    frame: str = "r_forearm_com"  # model frame key of the point of application
    mean_force: float = 10.0  # time-averaged amplitude [N]
    t_start: float = 0.0  # [s]
    t_end: float = 5.0  # [s]
    seed: int = 0  # DMP parameter seed (a goal of coman_force)
    n_basis: int = 10
    weight_std: float = 150.0


@dataclass
class TrajectoryConfig:
    """Sec. 3.4: minimum-jerk segments through waypoints relative to the initial EE position."""

    offsets: list[list[float]] = field(default_factory=list)  # waypoints − x_ee(q0) [m]
    segment_durations: list[float] = field(default_factory=list)  # one per segment [s]
    start_time: float = 0.5  # [s]


@dataclass
class SwitchingConfig:
    """Sec. 3.5: policy selector switching to ``disturbed_priorities`` during the disturbance."""

    disturbed_priorities: list[float] = field(default_factory=list)  # λ_B
    blend: str = "sigmoid"  # "hard" (eq. 3.8) or "sigmoid" (eq. 3.9)
    k: float = 60.0  # sigmoid slope [1/s] (thesis k = 0.06 per 1 ms step)
    compare_blends: bool = True  # metrics/plots also simulate the other blend
    window_margin: float = 0.5  # peak |dτ/dt| is taken in [t_start − m, t_end + m] [s]


@dataclass
class ScoreConfig:
    """Score and cost factors (eqs. 3.4–3.6) and the worst values for failed runs."""

    alpha_distance: float = 15.0  # eq. 3.4 α
    beta_duration: float = 1.0  # eq. 3.4 β
    gamma_energy: float = 0.005  # eq. 3.4 γ
    d_max: float = 2.0  # largest tip–target distance in the 1 m disc [m]
    t_max: float = 4.0  # [s]
    b_max: float = 80.0  # effort limit 20 N·m × t_max [N·m·s]
    alpha_ee: float = 5000.0  # eq. 3.5 α
    beta_q: float = 8000.0  # eq. 3.5 β
    alpha_tracking: float = 25.0  # eq. 3.6 α
    beta_jerk: float = 0.06  # eq. 3.6 β
    gamma_regularization: float = 1.0  # eqs. 3.5/3.6 γ (0 or 1)
    cost_max: float = 1.0e4  # cost of a failed COMAN run


@dataclass
class SoftPriorityScenario:
    """Scenario schema of the chapter-3 experiments."""

    kind: str = "reaching"  # "reaching", "force", "tracking" or "switching"
    model: str = "planar3"  # a registered model name
    duration: float = 4.0  # [s]
    time_step: float = 1e-3  # plant time step [s]; 0 = continuous
    # Continuous plants only: Drake integrator name ("" = Drake's default, error-controlled
    # RK3) and its step: the fixed step of a fixed-step integrator such as
    # "semi_explicit_euler" (the control period of a sampled controller), else the max step.
    integrator: str = ""
    integrator_step: float = 1e-3  # [s]
    initial_q: list[float] = field(default_factory=list)  # [rad]; empty = model default
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reaching: ReachingConfig = field(default_factory=ReachingConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    switching: SwitchingConfig = field(default_factory=SwitchingConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    stop_on_limits: bool = True  # stop at once on a joint angle/velocity limit violation
    seed: int = 0  # random seed (goal sets use no randomness; the DMP seed is its own)


def as_scenario(config) -> SoftPriorityScenario:
    """A SoftPriorityScenario from itself or from a plain dict (e.g. in a worker process)."""
    if isinstance(config, SoftPriorityScenario):
        return config
    if isinstance(config, dict):
        return load_config(SoftPriorityScenario, text=yaml.safe_dump(config))
    raise ConfigError(f"expected a SoftPriorityScenario or a dict, got {type(config).__name__}")


def scenario_to_dict(scenario: SoftPriorityScenario) -> dict:
    """The scenario as plain data (picklable, YAML-able) for ``simulate_goal``.

    (:func:`primo.diagrams.soft_priority.goal_simulation.simulate_goal`, in worker processes.)
    """
    return dataclasses.asdict(scenario)
