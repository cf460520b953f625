"""Figures of primo runs (matplotlib, written as PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_poles(eigenvalues: np.ndarray, *, discrete: bool, title: str, path: Path) -> Path:
    """Pole plot of a linearization (unit circle for discrete time, imaginary axis otherwise)."""
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(eigenvalues.real, eigenvalues.imag, "x", markersize=8)
    if discrete:
        theta = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(theta), np.sin(theta), "k--", linewidth=0.8)
    else:
        ax.axvline(0.0, color="k", linestyle="--", linewidth=0.8)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
