"""Figures of the interference scenarios (thesis Figs. 4.1, 4.3–4.4, 4.7, 4.8).

Each ``*_plots(built, scenario, root_context, out_dir)`` writes PNG files from the recorded
signals of a run and returns their paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.build import (
    Lwr11ExtendedSotBuilt,
    LwrPrioritySwapBuilt,
    Planar4GhcBuilt,
)
from primo.diagrams.interference.metrics import coupling_norm_series, recorded
from primo.diagrams.interference.schema import (
    Lwr11ExtendedSotScenario,
    LwrPrioritySwapScenario,
    Planar2ShapingScenario,
    Planar4GhcScenario,
)
from primo.diagrams.interference.shaping import planar2_analysis
from primo.diagrams.interference.tasks import LWR11_TASKS

_COLORS = {"dynghc": "tab:green", "ghc": "tab:red"}


def _pyplot():
    """matplotlib.pyplot on the Agg backend (lazy: only plotting runs import matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _arrow(ax, vector, color, width=0.006, alpha=1.0, label=None):
    """A 2-D vector from the origin, in data units."""
    ax.quiver(
        0,
        0,
        vector[0],
        vector[1],
        angles="xy",
        scale_units="xy",
        scale=1,
        color=color,
        width=width,
        alpha=alpha,
        label=label,
    )


def planar2_plots(
    built: BuiltDiagram, scenario: Planar2ShapingScenario, root_context, out_dir: Path
) -> list[Path]:
    """Fig. 4.1: shaped range (top) and nullspace (bottom) projections of τ; a) ⊥, b) ∠, c) W_β."""
    plt = _pyplot()
    result = planar2_analysis(built, scenario, root_context)
    tau, J_x, J_y = result["tau"], result["J_xy"][0], result["J_xy"][1]
    fig, axes = plt.subplots(2, 3, figsize=(12, 8))
    families = [
        ("a) H_α,⊥ (eq. 4.21)", result["H_perp"], result["alphas"], "α"),
        ("b) H_α,∠ (eq. 4.22)", result["H_obl"], result["alphas"], "α"),
        ("c) H^{W_β}_x (eq. 4.23)", result["H_beta"], result["betas"], "β"),
    ]
    cmap = plt.get_cmap("coolwarm")
    for column, (title, Hs, params, symbol) in enumerate(families):
        n = len(Hs)
        for row in range(2):
            ax = axes[row, column]
            for k, H in enumerate(Hs):
                projected = H @ tau if row == 0 else tau - H @ tau
                color = cmap(1.0 - k / max(n - 1, 1))  # red (first) → blue (last)
                _arrow(ax, projected, color, label=f"{symbol}={params[k]:.2g}")
            # range of J_xᵀ (black) and the nullspace of the last projector (green)
            direction = J_x / np.linalg.norm(J_x)
            ax.plot([-direction[0], direction[0]], [-direction[1], direction[1]], "k-", lw=1.0)
            N_last = np.eye(2) - Hs[-1]
            w, vecs = np.linalg.eig(N_last)
            null_dir = np.real(vecs[:, np.argmax(np.abs(w))])
            ax.plot([-null_dir[0], null_dir[0]], [-null_dir[1], null_dir[1]], "g-", lw=1.0)
            _arrow(ax, tau, "0.6", width=0.004, alpha=0.6)
            ax.set_xlim(-1.0, 1.0)
            ax.set_ylim(-1.0, 1.0)
            ax.set_aspect("equal")
            ax.grid(True, alpha=0.3)
            ax.set_title(f"{title}: {'H τ' if row == 0 else 'N τ'}", fontsize=9)
            if row == 1 and column == 0:
                ax.legend(fontsize=6, loc="lower left")
            if row == 1 and column == 2:
                ax.legend(fontsize=6, loc="lower left")
    fig.suptitle(
        f"Fig. 4.1: projection shaping, planar2 at q = ({scenario.q[0]:.3f}, {scenario.q[1]:.3f}) "
        f"rad, τ = ({tau[0]}, {tau[1]}); J_x = ({J_x[0]:.2f}, {J_x[1]:.2f}), "
        f"J_y = ({J_y[0]:.2f}, {J_y[1]:.2f}); β* = {result['beta_star']:.4f}",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(out_dir) / "projection_shaping.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def planar4_plots(
    built: Planar4GhcBuilt, scenario: Planar4GhcScenario, root_context, out_dir: Path
) -> list[Path]:
    """Fig. 4.7: five rows (ẍ_{A→B}, ẍ_{B→A}, ẍ_{A→A}, ẍ_{B→B}, ‖e‖) × one column per α_AB."""
    plt = _pyplot()
    alphas = sorted({alpha for _, alpha, _ in built.runs})
    fig, axes = plt.subplots(
        5, len(alphas), figsize=(4.2 * len(alphas), 12), sharex=True, squeeze=False
    )
    rows = [
        ((0, 1), "‖ẍ_A→B‖ [m/s²]"),
        ((1, 0), "‖ẍ_B→A‖ [m/s²]"),
        ((0, 0), "‖ẍ_A→A‖ [m/s²]"),
        ((1, 1), "‖ẍ_B→B‖ [m/s²]"),
    ]
    for weighting, alpha, label in built.runs:
        column = alphas.index(alpha)
        t, norms = coupling_norm_series(built, label, root_context)
        color = _COLORS[weighting]
        name = "DynGHC" if weighting == "dynghc" else "GHC"
        for row, ((i, j), ylabel) in enumerate(rows):
            axes[row, column].plot(t, norms[i, j], color=color, label=name)
            axes[row, 0].set_ylabel(ylabel)
        _, e_a = recorded(built, f"{label}.A.error", root_context)
        _, e_b = recorded(built, f"{label}.B.error", root_context)
        axes[4, column].plot(t, np.linalg.norm(e_a, axis=0), color=color, label=f"{name} A")
        axes[4, column].plot(t, np.linalg.norm(e_b, axis=0), "--", color=color, label=f"{name} B")
        axes[0, column].set_title(f"α_AB = {alpha:g}, α_BA = {1 - alpha:g}")
    axes[4, 0].set_ylabel("‖e‖ [m] (solid A, dashed B)")
    for ax in axes[4]:
        ax.set_xlabel("t [s]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[4, 0].legend(fontsize=7)
    fig.suptitle("Fig. 4.7: GHC (red) vs DynGHC (green) on planar4 (K = 200, D = 20)")
    fig.tight_layout()
    path = Path(out_dir) / "ghc_vs_dynghc.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]


def lwr_plots(
    built: LwrPrioritySwapBuilt, scenario: LwrPrioritySwapScenario, root_context, out_dir: Path
) -> list[Path]:
    """Fig. 4.8: α_AB(t)/α_BA(t); DynGHC errors; GHC errors; ‖q̇‖ — one column per duration."""
    plt = _pyplot()
    durations = list(dict.fromkeys(d for _, d, _ in built.runs))
    fig, axes = plt.subplots(
        4, len(durations), figsize=(4.5 * len(durations), 11), sharex=True, squeeze=False
    )
    t1 = scenario.transition_start
    task_colors = {"A": "m", "B": "g", "C": "c"}
    for column, duration in enumerate(durations):
        t, psi = recorded(built, f"schedule_{duration:g}", root_context)
        axes[0, column].plot(t, psi[1], "k-", label="α_AB")
        axes[0, column].plot(t, psi[3], "k--", label="α_BA")
        axes[0, column].set_title(f"Transition: {duration:g} s")
        for row in range(4):
            axes[row, column].axvspan(t1, t1 + duration, color="0.85")
    for weighting, duration, label in built.runs:
        column = durations.index(duration)
        row = 1 if weighting == "dynghc" else 2
        for task in ("A", "B", "C"):
            t, e = recorded(built, f"{label}.{task}.error", root_context)
            axes[row, column].plot(
                t,
                np.linalg.norm(e, axis=0),
                color=task_colors[task],
                label={"A": "end-effector", "B": "elbow", "C": "posture"}[task],
            )
        t, x = recorded(built, f"{label}.state", root_context)
        nq = built.plant.num_positions(built.instances[label])
        axes[3, column].plot(
            t,
            np.linalg.norm(x[nq:], axis=0),
            color="r" if weighting == "dynghc" else "b",
            label="DynGHC" if weighting == "dynghc" else "GHC",
        )
    axes[0, 0].set_ylabel("priority")
    axes[1, 0].set_ylabel("DynGHC ‖e‖ [m, rad]")
    axes[2, 0].set_ylabel("GHC ‖e‖ [m, rad]")
    axes[3, 0].set_ylabel("‖q̇‖ [rad/s]")
    for ax in axes[3]:
        ax.set_xlabel("t [s]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    for row in (0, 1, 3):
        axes[row, 0].legend(fontsize=7)
    fig.suptitle("Fig. 4.8: priority swap A ▷ B → B ▷ A on the KUKA LWR (posture C lowest)")
    fig.tight_layout()
    path = Path(out_dir) / "priority_swap.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]


def lwr11_plots(
    built: Lwr11ExtendedSotBuilt, scenario: Lwr11ExtendedSotScenario, root_context, out_dir: Path
) -> list[Path]:
    """Fig. 4.4 (desired red, actual blue, x-y plane) and a Fig. 4.3-style schedule/error plot."""
    plt = _pyplot()
    paths = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
    for ax, name in zip(axes, LWR11_TASKS):
        t, desired = recorded(built, f"{name}.desired", root_context)
        _, error = recorded(built, f"sot.{name}.error", root_context)
        n = min(desired.shape[1], error.shape[1])
        actual = desired[:, :n] - error[:, :n]
        ax.plot(desired[0], desired[1], "r-", lw=1.0, label="desired")
        ax.plot(actual[0], actual[1], "b-", lw=0.6, label="actual")
        ax.plot(desired[0, :1], desired[1, :1], "ro", ms=4)
        ax.set_title({"ee": "end-effector", "elbow": "“elbow”", "shoulder": "“shoulder”"}[name])
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Fig. 4.4: extended SoT on lwr11, {scenario.duration:g} s (horizontal plane)")
    fig.tight_layout()
    path = Path(out_dir) / "extended_sot_xy.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    paths.append(path)

    fig, axes = plt.subplots(5, 1, figsize=(11, 12), sharex=True)
    t, a = recorded(built, "activations", root_context)
    for k, (name, style) in enumerate((("ee", "-"), ("elbow", "--"))):
        axes[0].plot(t, a[3 * k], "r" + style, label=f"{name} x")
        axes[0].plot(t, a[3 * k + 1], "b" + style, label=f"{name} y")
    axes[0].set_ylabel("activation (Fig. 4.3)")
    axes[0].legend(fontsize=7, ncol=4)
    for row, name in enumerate(LWR11_TASKS, start=1):
        t, e = recorded(built, f"sot.{name}.error", root_context)
        axes[row].plot(t, e[0], "r-", lw=0.8, label="x")
        axes[row].plot(t, e[1], "b-", lw=0.8, label="y")
        axes[row].plot(t, e[2], "k-", lw=0.5, label="z")
        axes[row].set_ylabel(f"{name} error [m]")
        axes[row].legend(fontsize=7, ncol=3)
    t, u = recorded(built, "sot.torque", root_context)
    axes[4].plot(t, u.T, lw=0.6)
    axes[4].set_ylabel("τ [N·m]")
    axes[4].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        for ramp in built.ramps:
            ax.axvspan(ramp.t1, ramp.t2, color="0.9")
    fig.tight_layout()
    path = Path(out_dir) / "extended_sot_schedule.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    paths.append(path)
    return paths
