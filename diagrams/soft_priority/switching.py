"""Sec. 3.5: the switching scenario under both blends and its peak torque rates.

The policy selector switches the priorities from the tracking λ_A to the force-compensation
λ_B during the disturbance, with a hard switch (eq. 3.8) or a sigmoid blend (eq. 3.9); the
peak |dτ/dt| around the switch compares them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from primo.diagrams.signals import log_arrays
from primo.diagrams.soft_priority.build import MakeSoftPriorityDiagram, SoftPriorityBuilt
from primo.diagrams.soft_priority.run import run_built
from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.soft_priority.scores import goal_components


def peak_torque_rate(t: np.ndarray, u: np.ndarray, window: tuple[float, float]) -> float:
    """max_{t_k ∈ window, j} |τ_j(t_k) − τ_j(t_{k−1})| / (t_k − t_{k−1}) [N·m/s]."""
    rates = np.abs(np.diff(u, axis=1)) / np.diff(t)[None, :]
    mask = (t[1:] >= window[0]) & (t[1:] <= window[1])
    return float(rates[:, mask].max()) if np.any(mask) else float("nan")


def run_switching(scenario: SoftPriorityScenario, blend: str) -> dict:
    """Simulates the switching scenario with ``blend``; returns logs and the peak |dτ/dt|."""
    scenario = dataclasses.replace(
        scenario,
        switching=dataclasses.replace(scenario.switching, blend=blend),
        logger=dataclasses.replace(scenario.logger, rerun=False),
    )
    built = MakeSoftPriorityDiagram(scenario)
    simulator, error = run_built(built, scenario)
    return switching_summary(built, scenario, simulator.get_context(), error)


def switching_summary(
    built: SoftPriorityBuilt, scenario: SoftPriorityScenario, root_context, error: str
) -> dict:
    """Peak |dτ/dt| in the switching window, the goal components and the logs of one run."""
    t, u = log_arrays(built, "torque", root_context)
    margin = scenario.switching.window_margin
    t0, t1 = scenario.disturbance.t_start, scenario.disturbance.t_end
    logs = {
        name: log_arrays(built, name, root_context) for name in built.loggers if name != "rerun"
    }
    components = goal_components(built, scenario, root_context, error)
    return {
        "blend": scenario.switching.blend,
        "peak_torque_rate": peak_torque_rate(t, u, (t0 - margin, t1 + margin)),
        "components": components,
        "logs": logs,
        "objective_names": built.objective_names,
        "velocity_names": _velocity_names(built.plant),
    }


def _velocity_names(plant) -> list[str]:
    names = [""] * plant.num_velocities()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        for k in range(joint.num_velocities()):
            names[joint.velocity_start() + k] = joint.name()
    return names
