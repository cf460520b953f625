"""Figures of ``lwr_toppra_motion``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.signals import log_arrays
from primo.diagrams.toppra.build import ToppraBuilt
from primo.diagrams.toppra.metrics import reference_of, run_arrays
from primo.diagrams.toppra.schema import ToppraMotionScenario


def _pyplot():
    import matplotlib  # lazy: matplotlib's import (≈ 0.9 s) only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def toppra_plots(
    built: ToppraBuilt, scenario: ToppraMotionScenario, root_context, out_dir: Path
) -> list:
    """``toppra_motion.png``: limit ratios over time (q̇, q̈, τ) of the runs, tracking errors."""
    plt = _pyplot()
    limits = built.plans["limits"]
    styles = {
        "toppra_pd": ("tab:blue", "toppra + eq. 2.12"),
        "toppra_dynghc": ("tab:green", "toppra + DynGHC"),
        "ruckig_pd": ("tab:red", "ruckig + eq. 2.12"),
    }
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for run, (color, label) in styles.items():
        t, q, v, u = run_arrays(built, run, root_context)
        line = {"color": color, "ls": "--" if run == "toppra_dynghc" else "-"}
        axes[0].plot(t, np.max(np.abs(v) / limits["v_max"][:, None], axis=0), label=label, **line)
        if t.size > 1:
            a = np.abs(np.diff(v, axis=1)) / np.diff(t)[None, :]
            axes[1].plot(t[1:], np.max(a / limits["a_max"][:, None], axis=0), lw=0.8, **line)
        axes[2].plot(t, np.max(np.abs(u) / limits["tau_max"][:, None], axis=0), **line)
        _, q_ref = log_arrays(built, f"{reference_of(run)}.position", root_context)
        n = min(t.size, q_ref.shape[1])
        error = np.max(np.abs(q_ref[:, :n] - q[:, :n]), axis=0)
        axes[3].semilogy(t[:n], np.maximum(error, 1e-9), label=label, **line)
    t, e = log_arrays(built, "toppra_dynghc.ee.error", root_context)
    axes[3].semilogy(
        t, np.maximum(np.linalg.norm(e, axis=0), 1e-9), "g:", label="DynGHC ‖x̃_ee‖ [m]"
    )
    for ax in axes[:3]:
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("max_j |q̇_j| / v_max,j")
    axes[1].set_ylabel("max_j |q̈_j| / a_max,j")
    axes[2].set_ylabel("max_j |τ_j| / τ_max,j")
    axes[3].set_ylabel("‖q_ref − q‖∞ [rad]")
    axes[3].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[3].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    plans = built.plans
    fig.suptitle(
        f"LWR through {len(plans['source'].waypoints())} waypoints: toppra "
        f"{plans['duration']:.3f} s (time-optimal, torque ≤ {scenario.limits.torque_scale:g} × "
        f"effort) vs ruckig {plans['ruckig']['duration']:.3f} s (stops at each waypoint)",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(out_dir) / "toppra_motion.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]
