"""Thesis-style figures of the chapter-3 runs: Fig. 3.3 (reaching), COMAN runs, Fig. 3.8."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.signals import log_arrays
from primo.diagrams.soft_priority.build import SoftPriorityBuilt
from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.soft_priority.scores import full_ee_series
from primo.diagrams.soft_priority.switching import switching_summary


def plot_reaching(
    built: SoftPriorityBuilt, scenario: SoftPriorityScenario, root_context, out_dir: Path, plt
) -> Path:
    """``reaching.png`` (cf. thesis Fig. 3.3): snapshots, λ_i τ_i per joint, mean |λ_i τ_i|.

    Args:
        built: the built reaching loop.
        scenario: its scenario.
        root_context: the root context after the run.
        out_dir: the folder of the figure.
        plt: ``matplotlib.pyplot`` (imported by the caller, Agg backend).
    """
    t, x = log_arrays(built, "state", root_context)
    _, w = log_arrays(built, "weighted_torques", root_context)
    nq = built.nq
    names = built.objective_names
    nv = built.plant.num_velocities()
    ctrl_model = built.ctrl_model
    plant = ctrl_model.plant
    context = plant.CreateDefaultContext()
    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(3, nv)
    ax = fig.add_subplot(grid[0, :])
    snapshots = np.linspace(0, t.size - 1, 8).astype(int)
    frames = [ctrl_model.frame(f"link{i + 1}") for i in range(nv)] + [ctrl_model.frame("tip")]
    cmap = plt.get_cmap("viridis")
    for n, k in enumerate(snapshots):
        plant.SetPositions(context, x[:nq, k])
        points = np.array([f.CalcPoseInWorld(context).translation() for f in frames])
        ax.plot(points[:, 1] + 2.2 * n, points[:, 2], "-o", color=cmap(n / 8), markersize=3)
        ax.plot(built.ee_target[0] + 2.2 * n, built.ee_target[1], "rx")
        ax.text(2.2 * n, 1.05, f"t={t[k]:.2f}s", fontsize=7, ha="center")
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_ylabel("z [m]")
    ax.set_title("snapshots (red x: target)")
    for j in range(nv):
        axj = fig.add_subplot(grid[1, j])
        for i, name in enumerate(names):
            axj.plot(t, w[i * nv + j], label=name, linewidth=0.9)
        axj.set_title(f"joint {j + 1}: λ_i τ_i [N·m]", fontsize=9)
        axj.set_xlabel("t [s]")
        if j == 0:
            axj.legend(fontsize=6, ncol=2)
    ax_bar = fig.add_subplot(grid[2, :])
    means = np.array(
        [[np.mean(np.abs(w[i * nv + j])) for j in range(nv)] for i in range(len(names))]
    )
    width = 0.8 / nv
    for j in range(nv):
        ax_bar.bar(np.arange(len(names)) + j * width, means[:, j], width, label=f"joint {j + 1}")
    ax_bar.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names)
    ax_bar.set_ylabel("mean |λ_i τ_i| [N·m]")
    ax_bar.legend(fontsize=7)
    fig.suptitle("planar3 reaching with soft priorities (cf. thesis Fig. 3.3)")
    fig.tight_layout()
    path = Path(out_dir) / "reaching.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_coman(built, scenario, root_context, out_dir: Path, plt) -> Path:
    t, x = log_arrays(built, "state", root_context)
    _, w = log_arrays(built, "weighted_torques", root_context)
    nq = built.nq
    names = built.objective_names
    nv = built.plant.num_velocities()
    x_ee = full_ee_series(built, x[:nq])
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    for a, label in enumerate("xyz"):
        (line,) = axes[0].plot(t, x_ee[a], label=f"ee {label}")
        if "ee_position_desired" in built.loggers:
            t_ref, x_ref = log_arrays(built, "ee_position_desired", root_context)
            axes[0].plot(t_ref, x_ref[a], "--", color=line.get_color(), linewidth=0.8)
    axes[0].set_ylabel("ee position [m] (dashed: desired)")
    axes[0].legend(fontsize=7, ncol=3)
    if "force" in built.loggers:
        t_f, f = log_arrays(built, "force", root_context)
        for a, label in enumerate("xyz"):
            axes[1].plot(t_f, f[a], label=f"F{label}")
        axes[1].plot(t_f, np.linalg.norm(f, axis=0), "k", linewidth=0.8, label="|F|")
        axes[1].legend(fontsize=7, ncol=4)
    axes[1].set_ylabel("disturbance [N]")
    for j in range(nq):
        axes[2].plot(t, x[j], linewidth=0.8)
    axes[2].set_ylabel("q [rad]")
    for i, name in enumerate(names):
        norms = np.linalg.norm(w[i * nv : (i + 1) * nv], axis=0)
        axes[3].plot(t, norms, label=name, linewidth=0.9)
    axes[3].set_ylabel("‖λ_i τ_i‖ [N·m]")
    axes[3].set_xlabel("t [s]")
    axes[3].legend(fontsize=7, ncol=5)
    fig.suptitle(f"COMAN {scenario.kind} with soft priorities (thesis sec. 3.3/3.4)")
    fig.tight_layout()
    path = Path(out_dir) / f"coman_{scenario.kind}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_switching(built, scenario, root_context, out_dir: Path, plt) -> Path:
    runs = built.switching_runs
    if runs is None:
        this = switching_summary(built, scenario, root_context, built.error)
        runs = {scenario.switching.blend: this}
    blends = [b for b in ("hard", "sigmoid") if b in runs]
    fig, axes = plt.subplots(3, len(blends), figsize=(6 * len(blends), 9), squeeze=False)
    t0, t1 = scenario.disturbance.t_start, scenario.disturbance.t_end
    lo, hi = t0 - scenario.switching.window_margin, t1 + scenario.switching.window_margin
    for c, blend in enumerate(blends):
        run = runs[blend]
        joint = run["velocity_names"].index("RShLat")
        nv = len(run["velocity_names"])
        t, a = run["logs"]["acceleration"]
        _, w = run["logs"]["weighted_torques"]
        t_p, lam = run["logs"]["priorities"]
        mask = (t >= lo) & (t <= hi)
        axes[0, c].plot(t[mask], a[joint, mask])
        axes[0, c].set_ylabel("RShLat q̈ [rad/s²]")
        eq = "eq. 3.8" if blend == "hard" else f"eq. 3.9, k = {scenario.switching.k:g}/s"
        axes[0, c].set_title(
            f"{blend} ({eq}); peak |dτ/dt| = {run['peak_torque_rate']:.3g} N·m/s", fontsize=9
        )
        for i, name in enumerate(run["objective_names"]):
            axes[1, c].plot(t[mask], w[i * nv + joint, mask], label=name, linewidth=0.9)
        axes[1, c].set_ylabel("RShLat λ_i τ_i [N·m]")
        axes[1, c].legend(fontsize=6, ncol=3)
        mask_p = (t_p >= lo) & (t_p <= hi)
        for i, name in enumerate(run["objective_names"][1:]):
            axes[2, c].semilogy(t_p[mask_p], np.maximum(lam[i, mask_p], 1e-3), label=name)
        axes[2, c].set_ylabel("λ_i (floored at 1e-3)")
        axes[2, c].set_xlabel("t [s]")
        axes[2, c].legend(fontsize=6, ncol=3)
        for r in range(3):
            axes[r, c].axvspan(t0, t1, color="0.85", zorder=0)
    fig.suptitle("priority rearrangement (cf. thesis Fig. 3.8; shaded: disturbance)")
    fig.tight_layout()
    path = Path(out_dir) / "switching.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def soft_priority_plots(
    built: SoftPriorityBuilt, scenario: SoftPriorityScenario, root_context, out_dir: Path
) -> list[Path]:
    """Thesis-style figures: Fig. 3.3 (reaching), ee/force/torques (COMAN), Fig. 3.8 (switching)."""
    import matplotlib  # lazy: matplotlib's import (≈ 0.9 s) only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if scenario.kind == "reaching":
        return [plot_reaching(built, scenario, root_context, out_dir, plt)]
    paths = [_plot_coman(built, scenario, root_context, out_dir, plt)]
    if scenario.kind == "switching":
        paths.append(_plot_switching(built, scenario, root_context, out_dir, plt))
    return paths
