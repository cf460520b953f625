"""The task stacks, priority matrices and run labels of the interference experiments (ch. 4).

What the controllers of each experiment are given, from the typed scenario: the TaskSpecs
(PD tasks, eq. 2.13), the priority matrices Ψ (eq. 4.29), the activation ramps of the extended
SoT (Fig. 4.3) and the names of the runs that share one plant. The builders
(primo.diagrams.interference.build), the equilibrium searches and the stability map use them.
"""

from __future__ import annotations

import numpy as np

from primo.diagrams.interference.schema import (
    Lwr11ExtendedSotScenario,
    LwrPrioritySwapScenario,
    Planar4GhcScenario,
)
from primo.systems.controllers.dynghc.priority_schedule import ActivationRamp
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.core.errors import ConfigError

# Run labels → the controllers' weighting.
WEIGHTING_OF_LABEL = {"dynghc": "inverse_inertia", "ghc": "identity"}

PSI_A_B_C = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])  # eq. 4.34

LWR11_TASKS = ("ee", "elbow", "shoulder")
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def weighting_of(label: str, key: str) -> str:
    """The controller weighting of a run label (``dynghc`` → W = M⁻¹, ``ghc`` → W = I).

    Args:
        label: ``dynghc`` or ``ghc``.
        key: the scenario key named by the error.

    Raises:
        ConfigError: an unknown label.
    """
    if label not in WEIGHTING_OF_LABEL:
        raise ConfigError(
            f"{key}: must be one of {sorted(WEIGHTING_OF_LABEL)}, got {label!r}",
            key=key,
            value=label,
        )
    return WEIGHTING_OF_LABEL[label]


def checked_vector(value, size: int, key: str) -> np.ndarray:
    """``value`` as a float vector of ``size`` finite numbers.

    Args:
        value: the scenario value (a list of numbers).
        size: the required number of entries.
        key: the scenario key named by the error.

    Raises:
        ConfigError: a wrong size or a number that is not finite.
    """
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{key} must be {size} finite numbers, got {value}", key=key, value=value)
    return array


# ---------------------------------------------------------------------------------------------
# planar4_ghc (secs. 4.4.3–4.4.4)


def planar4_tasks(scenario: Planar4GhcScenario) -> list[TaskSpec]:
    """Task A (tip, y-z) and task B (end of link 2, y-z), PD with K, D (sec. 4.4.3)."""
    return [
        TaskSpec(
            "A",
            frame="tip",
            axes="yz",
            kp=scenario.kp,
            kd=scenario.kd,
            target=tuple(checked_vector(scenario.target_a, 2, "target_a")),
        ),
        TaskSpec(
            "B",
            frame="link2_end",
            axes="yz",
            kp=scenario.kp,
            kd=scenario.kd,
            target=tuple(checked_vector(scenario.target_b, 2, "target_b")),
        ),
    ]


def planar4_priorities(alpha_ab: float) -> np.ndarray:
    """Ψ = [[α_AA, α_AB], [α_BA, α_BB]] = [[0, α], [1 − α, 0]] (both tasks fully active)."""
    if not 0.0 <= alpha_ab <= 1.0:
        raise ConfigError(f"alpha_AB must lie in [0, 1], got {alpha_ab}", key="alphas")
    return np.array([[0.0, alpha_ab], [1.0 - alpha_ab, 0.0]])


def run_label(weighting: str, alpha: float) -> str:
    """The run / model-instance name, e.g. ``dynghc_a050`` for α_AB = 0.5."""
    return f"{weighting}_a{int(round(alpha * 100)):03d}"


def planar4_controller_masses(
    scenario: Planar4GhcScenario, true_masses: np.ndarray
) -> np.ndarray | None:
    """The controller model's link masses m_ctrl,i = (1 + e_i) m_i [kg], None without an error.

    ``e = controller_mass_error``: one value per link, or one value for every link.

    Args:
        scenario: the planar4_ghc scenario.
        true_masses: the simulated plant's link masses m_i [kg].

    Raises:
        ConfigError: (naming ``controller_mass_error``) a wrong number of values, or a value
            that is not finite or is ≤ −1 (a mass ≤ 0).
    """
    key = "controller_mass_error"
    errors = np.asarray(scenario.controller_mass_error, dtype=float).reshape(-1)
    if errors.size == 0:
        return None
    n = true_masses.size
    if errors.size not in (1, n):
        raise ConfigError(
            f"{key} must hold 1 or {n} relative errors (one per link) [-], got {errors.size}",
            key=key,
            value=scenario.controller_mass_error,
        )
    if not np.all(np.isfinite(errors) & (errors > -1.0)):
        raise ConfigError(
            f"{key} values must be finite and > −1 (m_ctrl = (1 + e) m > 0) [-], "
            f"got {scenario.controller_mass_error}",
            key=key,
            value=scenario.controller_mass_error,
        )
    return (1.0 + np.broadcast_to(errors, (n,))) * true_masses


# ---------------------------------------------------------------------------------------------
# lwr_priority_swap (sec. 4.4.5)


def lwr_tasks(scenario: LwrPrioritySwapScenario) -> list[TaskSpec]:
    """A: end-effector position, B: elbow position, C: joint posture (all PD, eq. 2.13)."""
    kc, dc = scenario.kp_cartesian, scenario.kd_cartesian
    return [
        TaskSpec(
            "A",
            frame="ee",
            kp=kc,
            kd=dc,
            target=tuple(checked_vector(scenario.ee_target, 3, "ee_target")),
        ),
        TaskSpec(
            "B",
            frame="elbow",
            kp=kc,
            kd=dc,
            target=tuple(checked_vector(scenario.elbow_target, 3, "elbow_target")),
        ),
        TaskSpec(
            "C",
            kind="posture",
            kp=scenario.kp_posture,
            kd=scenario.kd_posture,
            target=tuple(checked_vector(scenario.posture, 7, "posture")),
        ),
    ]


def swap_label(weighting: str, duration: float) -> str:
    """Run name, e.g. ``dynghc_T1000ms`` for a 1 s transition."""
    return f"{weighting}_T{int(round(duration * 1000)):04d}ms"


# ---------------------------------------------------------------------------------------------
# lwr11_extended_sot (sec. 4.3)


def lwr11_ramps(scenario: Lwr11ExtendedSotScenario) -> list[ActivationRamp]:
    """The activation ramps (index into the 9 stacked dimensions), times scaled."""
    ramps = []
    for k, ramp in enumerate(scenario.ramps):
        if ramp.task not in LWR11_TASKS or ramp.axis not in AXIS_INDEX:
            raise ConfigError(
                f"ramps[{k}]: task must be one of {LWR11_TASKS} and axis x|y|z, got "
                f"{ramp.task!r}/{ramp.axis!r}",
                key=f"ramps[{k}]",
            )
        index = 3 * LWR11_TASKS.index(ramp.task) + AXIS_INDEX[ramp.axis]
        s = scenario.time_scale
        ramps.append(ActivationRamp(index, ramp.t1 * s, ramp.t2 * s, ramp.target))
    return ramps
