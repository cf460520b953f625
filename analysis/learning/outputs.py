"""The files a learning run writes beside its results: summary, Tables 3.1a/b, Fig. 3.2.

:func:`write_outputs` writes ``summary.json``, ``improvement.csv``/``.md`` (Table 3.1b: the
improvement c_init / c* of sec. 3.1.4 per trial), ``priorities.csv``/``.md`` (Table 3.1a:
λ_init and each trial's best λ) and ``learning_curves.png`` (Fig. 3.2/3.5 style,
:func:`plot_learning_curves`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _write_table(out: Path, stem: str, header: list[str], rows: list[list[str]]) -> list[str]:
    import csv

    with open(out / f"{stem}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    (out / f"{stem}.md").write_text(_markdown_table(header, rows))
    return [str(out / f"{stem}.csv"), str(out / f"{stem}.md")]


def write_outputs(result: dict, out: Path) -> dict[str, str]:
    """Writes the summary, Table 3.1a/b-style tables and the Fig. 3.2-style plot."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"results": str(out / "results.jsonl")}
    per_trial = result["trials_results"]
    rows = [
        [
            str(t["trial"] + 1),
            str(t["seed"]),
            f"{t['c_init']:.4g}",
            f"{t['c_best']:.4g}",
            f"{t['improvement']:.2f}",
        ]
        for t in per_trial
    ]
    rows.append(["median", "", "", "", f"{result['improvement']:.2f}"])
    files["improvement"] = _write_table(
        out, "improvement", ["trial", "seed", "c_init", "c_best", "improvement"], rows
    )
    best = np.array([t["best_lam"] for t in per_trial])
    rows = [
        [name, f"{result['lam_init'][i]:.3g}", f"{np.median(best[:, i]):.3g}"]
        + [f"{b:.3g}" for b in best[:, i]]
        for i, name in enumerate(result["objective_names"])
    ]
    header = ["objective", "initial", "best (median)"] + [
        f"trial {t + 1}" for t in range(len(best))
    ]
    files["priorities"] = _write_table(out, "priorities", header, rows)
    files["plot"] = str(plot_learning_curves(result, out / "learning_curves.png"))
    files["summary"] = str(out / "summary.json")
    with open(out / "summary.json", "w") as handle:
        json.dump({**result, "files": files}, handle, indent=2)
    return files


def plot_learning_curves(result: dict, path: Path) -> Path:
    """Fig. 3.2/3.5-style plot: the best roll-out per episode, mean ± std over trials.

    One panel for the cost (best per episode, and best so far) and one per score component
    (mean over the goals of the episode's best roll-out).
    """
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [t["curves"] for t in result["trials_results"]]
    keys = [key for key in curves[0] if key not in ("cost", "best_so_far")]
    figure, axes = plt.subplots(1 + len(keys), 1, figsize=(6, 2.2 * (1 + len(keys))), sharex=True)
    axes = np.atleast_1d(axes)
    episodes = np.arange(1, len(curves[0]["cost"]) + 1)

    def band(axis, key, color, label):
        values = np.array([c[key] for c in curves])
        mean, std = values.mean(axis=0), values.std(axis=0)
        axis.plot(episodes, mean, color=color, label=label)
        axis.fill_between(episodes, mean - std, mean + std, color=color, alpha=0.25)

    band(axes[0], "cost", "tab:red", "best roll-out per episode")
    band(axes[0], "best_so_far", "tab:blue", "overall best roll-out")
    axes[0].set_ylabel("cost")
    axes[0].legend(fontsize=8)
    for axis, key in zip(axes[1:], keys, strict=True):
        band(axis, key, "tab:red", key)
        axis.set_ylabel(key)
    axes[-1].set_xlabel("episode")
    axes[-1].xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    figure.suptitle(f"{result['experiment']}: mean ± std over {len(curves)} trials", fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
