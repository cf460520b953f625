"""The figures of the ch. 5 experiments (thesis Figs. 5.3, 5.7 and 5.9) and the re-grasp."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.contact.build import HandBuilt
from primo.diagrams.contact.build_wiping import WipingBuilt
from primo.diagrams.contact.metrics import regrasp_forces
from primo.diagrams.contact.regrasp import FINGERS, HandRegraspBuilt
from primo.diagrams.contact.schema import (
    ContactScenario,
    HandRegraspScenario,
    HandScenario,
    WipingScenario,
)
from primo.diagrams.signals import log_arrays


def plot_wiping(built: WipingBuilt, scenario: WipingScenario, root_context, out_dir: Path) -> list:
    """Fig. 5.3-like: contact force of both schemes and the mean |τ| per joint."""
    # Lazy: matplotlib loads only when figures are asked for (start-up speed).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(built.scheme, built, root_context)]
    if built.other_run is not None:
        other, simulator = built.other_run
        runs.append((other.scheme, other, simulator.get_context()))
    fig, axes = plt.subplots(3, 1, figsize=(9, 9))
    for name, b, ctx in runs:
        t, force = log_arrays(b, "contact_force_sim", ctx)
        window = max(1, min(50, t.size))  # 50 samples (50 ms), fewer in a shorter run
        smooth = np.convolve(force[2], np.ones(window) / window, mode="same")
        axes[0].plot(t, smooth, label=f"{name} (50 ms mean)")
        _, error = log_arrays(b, "task_error", ctx)
        axes[1].plot(t, np.linalg.norm(error[:2], axis=0) * 1e3, label=name)
        _, u = log_arrays(b, "torque", ctx)
        keep = t >= scenario.wiping.skip
        if not keep.any():  # the run ended before wiping.skip: no mean |τ| to show
            continue
        axes[2].bar(
            np.arange(u.shape[0]) + (0.2 if name == "sot" else -0.2),
            np.abs(u[:, keep]).mean(axis=1),
            width=0.4,
            label=name,
        )
    axes[0].axhline(scenario.wiping.force, color="k", linestyle="--", linewidth=0.8)
    axes[0].set_ylabel("contact force f_z [N]")
    axes[1].set_ylabel("x-y tracking error [mm]")
    axes[1].set_xlabel("t [s]")
    axes[2].set_ylabel("mean |τ| [N·m]")
    axes[2].set_xlabel("joint")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:  # a run shorter than wiping.skip has no bars
            ax.legend(fontsize=8)
    fig.suptitle("lwr_wiping: PIDC vs Stack-of-Tasks (thesis Fig. 5.3)")
    fig.tight_layout()
    path = Path(out_dir) / "wiping.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def plot_hand(built: HandBuilt, scenario: HandScenario, root_context, out_dir: Path) -> list:
    """Fig. 5.7 (x-y circle, desired vs estimated vs true) and Fig. 5.9-like height plot."""
    # Lazy: matplotlib loads only when figures are asked for (start-up speed).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, ref = log_arrays(built, "reference", root_context)
    _, true = log_arrays(built, "object_true", root_context)
    _, est = log_arrays(built, "object_estimated", root_context)
    _, model = log_arrays(built, "object_model", root_context)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    ax.plot(ref[0], ref[1], "r", label="desired")
    ax.plot(est[0], est[1], "b", label="estimated")
    ax.plot(true[0], true[1], "c--", linewidth=0.8, label="true")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8)
    ax.set_title("object x-y (Fig. 5.7)")
    ax = axes[0, 1]
    ax.plot(t, ref[2], "r", label="desired")
    ax.plot(t, est[2], "b", label="estimated")
    ax.plot(t, true[2], "c--", linewidth=0.8, label="true")
    ax.set_ylabel("z [m]")
    ax.set_title("object height (Fig. 5.9)")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.semilogy(t, np.maximum(np.linalg.norm(ref - true[:3], axis=0), 1e-9), label="‖error‖")
    ax.set_ylabel("position error [m]")
    ax.set_xlabel("t [s]")
    ax = axes[1, 1]
    ax.plot(t, model[0], label="controller m_o")
    ax.set_ylabel("object model mass [kg]")
    ax.set_xlabel("t [s]")
    fig.suptitle(f"{built.diagram.get_name()}: underactuated PIDC (eq. 5.7)")
    fig.tight_layout()
    path = Path(out_dir) / "hand.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def contact_plots(built, scenario: ContactScenario, root_context, out_dir: Path) -> list:
    """The figures of ``scenario``'s experiment (:func:`plot_wiping` / :func:`plot_hand`)."""
    if isinstance(scenario, WipingScenario):
        return plot_wiping(built, scenario, root_context, out_dir)
    return plot_hand(built, scenario, root_context, out_dir)


def regrasp_plots(
    built: HandRegraspBuilt, scenario: HandRegraspScenario, root_context, out_dir: Path
) -> list:
    """The re-grasp: normal forces of every finger, object error and |Δτ/Δt|, both modes."""
    # Lazy: matplotlib loads only when figures are asked for (start-up speed).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(built.mode, built, root_context)]
    if built.other_run is not None:
        other, simulator = built.other_run
        runs.append((other.mode, other, simulator.get_context()))
    fig, axes = plt.subplots(3, len(runs), figsize=(6 * len(runs), 9), squeeze=False)
    for column, (mode, b, context) in enumerate(runs):
        t, f_n, _, _, _, _ = regrasp_forces(b, context)
        _, true = log_arrays(b, "object_true", context)
        _, u = log_arrays(b, "torque", context)
        ax = axes[0, column]
        for i, name in enumerate(FINGERS):
            ax.plot(t, f_n[i], label=name)
        ax.set_ylabel("plant normal force f_n [N]")
        ax.set_title(f"{mode}")
        ax.legend(fontsize=8)
        ax = axes[1, column]
        ax.plot(t, np.linalg.norm(true[:3] - b.p0[:, None], axis=0) * 1e3)
        ax.set_ylabel("object position error [mm]")
        ax = axes[2, column]
        ax.semilogy(t[1:], np.maximum(np.abs(np.diff(u, axis=1)).max(axis=0) / np.diff(t), 1e-3))
        ax.set_ylabel("max |Δτ/Δt| [N·m/s]")
        ax.set_xlabel("t [s]")
        g = scenario.regrasp
        for a in axes[:, column]:
            for tk in (g.release, g.touch):
                a.axvline(tk, color="k", linestyle="--", linewidth=0.6)
    fig.suptitle("hand_regrasp: one finger releases and re-places (PIDC, eq. 5.7)")
    fig.tight_layout()
    path = Path(out_dir) / "regrasp.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
