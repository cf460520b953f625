"""The figures of ``anymal_circle`` / ``anymal_ramp`` (thesis Fig. 5.11 and sec. 5.5.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from primo.diagrams.anymal.build import LEGS, AnymalBuilt
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.signals import log_arrays


def plot_anymal(
    built: AnymalBuilt, scenario: AnymalScenario, root_context, out_dir: Path
) -> list[Path]:
    """Fig. 5.11-style torso plot (desired red, measured blue) and the feet's contact forces."""
    # Lazy: matplotlib loads only when figures are asked for (start-up speed).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, x = log_arrays(built, "state", root_context)
    _, p_des = log_arrays(built, "position_desired", root_context)
    t_f, f_n = log_arrays(built, "normal_forces", root_context)
    n = min(t.size, p_des.shape[1])
    t, p, p_des = t[:n], x[4:7, :n], p_des[:, :n]
    push_start, push_end = built.push_window
    circle = scenario.reference.kind == "circle"
    name = built.diagram.get_name()
    paths = []

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for axis, label in enumerate("xyz"):
        ax = axes[axis]
        ax.plot(t, p_des[axis], color="red", label="desired")
        ax.plot(t, p[axis], color="blue", linewidth=0.9, label="measured")
        ax.set_ylabel(f"torso {label} [m]")
    if not circle and push_end > push_start and scenario.controller.law == "impedance":
        force = built.push_force_W  # [N]
        kp = np.asarray(scenario.controller.kp, dtype=float).reshape(-1)
        kp = np.full(6, kp[0]) if kp.size == 1 else kp
        for axis in range(3):
            if kp[axis] > 0 and force[axis] != 0:
                level = p_des[axis, 0] + force[axis] / kp[axis]  # the spring's static deflection
                axes[axis].hlines(
                    level, push_start, push_end, colors="gray", linestyles="--", label="F/K"
                )
    axes[0].legend(loc="upper right", fontsize=8)
    for k, leg in enumerate(LEGS):
        axes[3].plot(t_f, f_n[k], label=leg, linewidth=0.8)
    axes[3].axhline(0.0, color="k", linewidth=0.6)
    axes[3].set_ylabel("normal force [N]")
    axes[3].legend(ncol=4, fontsize=8)
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        if push_end > push_start:
            ax.axvspan(push_start, push_end, color="orange", alpha=0.3)
        ax.grid(True, alpha=0.3)
    title = (
        "torso tracks a horizontal circle (Fig. 5.11); push shaded"
        if circle
        else "torso impedance on the 45° ramp (sec. 5.5.3); push shaded"
    )
    fig.suptitle(f"{name}: {title}")
    fig.tight_layout()
    path = Path(out_dir) / f"{name}_torso.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    if circle:
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(p_des[0], p_des[1], color="red", label="desired")
        ax.plot(p[0], p[1], color="blue", linewidth=0.8, label="measured")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.legend()
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{name}: horizontal torso path")
        fig.tight_layout()
        path = Path(out_dir) / f"{name}_xy.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _foot_lift_panels(axes, built, scenario, root_context, label: str, style: dict) -> None:
    """Draws one run's torques, forces, torso error and swing height on the four ``axes``."""
    s = scenario.schedule
    t, x = log_arrays(built, "state", root_context)
    t_tau, tau = log_arrays(built, "torque", root_context)
    _, p_des = log_arrays(built, "torso_position_desired", root_context)
    t_f, f_n = log_arrays(built, "normal_forces", root_context)
    _, f_des = log_arrays(built, "contact_force_desired", root_context)
    n = min(t.size, p_des.shape[1])
    error = np.linalg.norm(p_des[:, :n] - x[4:7, :n], axis=0)  # [m]
    foot = built.schedule.foot_index
    rate = np.abs(np.diff(tau, axis=1)).max(axis=0) / np.diff(t_tau)  # [N·m/s]
    axes[0].plot(t_tau, tau.T, linewidth=0.6, **style)
    axes[1].semilogy(t_tau[1:], np.maximum(rate, 1e-3), label=label, linewidth=0.8, **style)
    axes[2].plot(t_f, f_n[foot], label=f"{label}: {LEGS[foot]} measured", linewidth=0.9, **style)
    axes[2].plot(t_f, f_des[foot, : t_f.size], linestyle="--", linewidth=0.8, **style)
    axes[3].plot(t[:n], 1e3 * error, label=label, linewidth=0.9, **style)
    for ax in axes:
        ax.axvspan(s.release, s.touchdown, color="orange", alpha=0.12)


def plot_foot_lift(built, scenario, root_context, out_dir: Path, runs=()) -> list[Path]:
    """Joint torques, peak torque rate, the lifting foot's normal force and the torso error.

    ``runs``: more ``(label, built, scenario, root_context)`` drawn on the same axes (the
    faded-vs-hard comparison); the swing [t₁, t_td) is shaded.
    """
    # Lazy: matplotlib loads only when figures are asked for (start-up speed).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    colors = ("blue", "red", "green")
    all_runs = [(scenario.schedule.mode, built, scenario, root_context), *runs]
    for k, (label, run, run_scenario, context) in enumerate(all_runs):
        _foot_lift_panels(axes, run, run_scenario, context, label, {"color": colors[k % 3]})
    axes[0].set_ylabel("joint torques [N·m]")
    axes[1].set_ylabel("max |Δτ/Δt| [N·m/s]")
    axes[2].set_ylabel("normal force [N]\n(dashed: desired)")
    axes[3].set_ylabel("torso error [mm]")
    axes[3].set_xlabel("t [s]")
    for ax in axes[1:]:
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    name = "anymal_foot_lift" + ("" if runs else f"_{scenario.schedule.mode}")
    fig.suptitle(f"{name}: 4 → 3 → 4 contacts (swing shaded)")
    fig.tight_layout()
    path = Path(out_dir) / f"{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
