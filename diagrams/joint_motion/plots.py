"""Figures of ``lwr_joint_motion``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.joint_motion.build import JointMotionBuilt
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.diagrams.signals import log_arrays


def plot_joint_motion(
    built: JointMotionBuilt, scenario: JointMotionScenario, root_context, out_dir: Path
) -> list[Path]:
    """Joint positions vs ruckig references, tracking error and torques of a joint-motion run."""
    nq = built.plant.num_positions()
    t, x = log_arrays(built, "state", root_context)
    t_ref, q_des = log_arrays(built, "position_desired", root_context)
    _, u = log_arrays(built, "torque", root_context)
    n = min(x.shape[1], q_des.shape[1])
    import matplotlib  # lazy: matplotlib's import (≈ 0.9 s) only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for j in range(nq):
        (line,) = axes[0].plot(t, x[j], label=f"q{j + 1}")
        axes[0].plot(t_ref, q_des[j], "--", color=line.get_color(), linewidth=0.8)
    axes[0].set_ylabel("q [rad] (dashed: ruckig)")
    axes[0].legend(ncol=nq, fontsize=7)
    error = np.max(np.abs(q_des[:, :n] - x[:nq, :n]), axis=0)
    axes[1].semilogy(t[:n], np.maximum(error, 1e-12))
    axes[1].set_ylabel("‖q_des − q‖∞ [rad]")
    for j in range(u.shape[0]):
        axes[2].plot(t[: u.shape[1]], u[j], label=f"τ{j + 1}")
    axes[2].set_ylabel("τ [N·m]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"{built.diagram.get_name()}: inverse-dynamics PD (eq. 2.12)")
    fig.tight_layout()
    path = Path(out_dir) / "joint_motion.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
