"""Stability map of a (Dyn)GHC scenario: spectral abscissa of the closed loop vs α_AB.

``primo analyze stability-map planar4`` linearizes the planar4 loop (``planar4_ghc``'s
linearization build: continuous plant, constant Ψ, the target equilibrium with both tasks at
their targets) with Drake's ``Linearize`` for every α_AB of a sweep (α_BA = 1 − α_AB), for
DynGHC and GHC, and plots the spectral abscissa max Re λ(A). The diagram is built once per
weighting; Ψ is the value parameter of its ``ConstantVectorSource``, changed per α.

At e = 0 every task torque vanishes, so with the exact model (h cancels) the linearization is

    A = [[0, I], [−M⁻¹ Σ_i N'_i J_iᵀ Λ_i K J_i, −M⁻¹ Σ_i N'_i J_iᵀ Λ_i D J_i]]

(:func:`closed_form_A`, the independent check of the tests). For DynGHC with a strict Ψ each
task's error obeys ë + D ė + K e = 0, i.e. λ = −D/2 ± i √(K − D²/4).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from primo import models
from primo.analysis.linearization import AnalyzeStability
from primo.diagrams.interference.build import MakePlanar4GhcDiagram, Planar4GhcBuilt
from primo.diagrams.interference.equilibria import planar4_target_equilibrium
from primo.diagrams.interference.schema import Planar4GhcScenario
from primo.diagrams.interference.tasks import (
    WEIGHTING_OF_LABEL,
    planar4_priorities,
    planar4_tasks,
    run_label,
)
from primo.diagrams.registry import load_scenario
from primo.systems.controllers.dynghc.priority_projector import dynghc_projector
from primo.systems.controllers.dynghc.task_spec import make_task
from primo.systems.core.errors import ConfigError
from primo.systems.dynamics.model_terms import ModelTerms

SCENARIO_OF = {"planar4": "planar4_ghc", "planar4_ghc": "planar4_ghc"}


def _built_for(scenario: Planar4GhcScenario, weighting: str) -> Planar4GhcBuilt:
    """The linearization build of ``planar4_ghc`` for one weighting label (at α_AB = 0)."""
    scenario.linearize_weighting = weighting
    scenario.linearize_alpha = 0.0
    return MakePlanar4GhcDiagram(scenario, linearization=True)


def spectral_abscissa_sweep(
    scenario: Planar4GhcScenario, weighting: str, alphas: Sequence[float]
) -> dict:
    """Linearize the loop of ``weighting`` at each α_AB: max Re λ and the eigenvalues."""
    built = _built_for(scenario, weighting)
    label = run_label(weighting, 0.0)
    source = built.priority_sources[label]
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    source_context = source.GetMyMutableContextFromRoot(context)
    margins, eigenvalues = [], []
    for alpha in alphas:
        source.get_mutable_source_value(source_context).SetFromVector(
            planar4_priorities(float(alpha)).reshape(-1)
        )
        report = AnalyzeStability(built.diagram, context)
        margins.append(report.margin)
        eigenvalues.append(report.eigenvalues)
    return {"alphas": list(map(float, alphas)), "margin": margins, "eigenvalues": eigenvalues}


def closed_form_A(scenario: Planar4GhcScenario, weighting: str, alpha: float) -> np.ndarray:
    """The linearization at the target equilibrium from the model (see the module docstring)."""
    model = models.load(scenario.model)
    plant = model.plant
    context = plant.CreateDefaultContext()
    q_star = planar4_target_equilibrium(scenario)
    nv = plant.num_velocities()
    plant.SetPositions(context, q_star)
    terms = ModelTerms(plant, context)
    M = terms.mass_matrix()
    M_inv = np.linalg.inv(M)
    specs = planar4_tasks(scenario)
    jacobians = []
    for spec in specs:
        task = make_task(plant, spec)
        state = task.Evaluate(terms, spec.target, np.zeros(task.dim), np.zeros(task.dim))
        jacobians.append(state.J)
    J_aug = np.vstack(jacobians)
    W = M_inv if WEIGHTING_OF_LABEL[weighting] == "inverse_inertia" else None
    Psi = planar4_priorities(alpha)
    stiffness, damping = np.zeros((nv, nv)), np.zeros((nv, nv))
    for i, (spec, J) in enumerate(zip(specs, jacobians)):
        N = dynghc_projector(W, Psi[i], J_aug, [2, 2])
        # Λ = (J M⁻¹ Jᵀ)⁻¹ of a 2-D task at a regular equilibrium, by a plain inverse: this
        # closed form checks Linearize of the controller, so it must not reuse the controller's
        # own Λ kernel (primo.systems.controllers.dynghc.task_inertia.task_inertia_pinv).
        Lambda = np.linalg.inv(J @ M_inv @ J.T)
        stiffness += N @ J.T @ Lambda @ np.diag(np.broadcast_to(spec.kp, (2,))) @ J
        damping += N @ J.T @ Lambda @ np.diag(np.broadcast_to(spec.kd, (2,))) @ J
    return np.block([[np.zeros((nv, nv)), np.eye(nv)], [-M_inv @ stiffness, -M_inv @ damping]])


def run_stability_map(
    scenario_name: str,
    *,
    out: str | Path | None = None,
    alphas: Sequence[float] | int = 21,
    overrides: Sequence[str] = (),
    quiet: bool = False,
) -> dict:
    """Spectral abscissa vs α_AB for DynGHC and GHC; writes ``stability_map.json``/``.png``.

    Args:
        scenario_name: ``planar4`` (or ``planar4_ghc``).
        out: output folder (default ``out/stability_map_<scenario>``).
        alphas: the α_AB values, or their number on [0, 1] (linspace).
        overrides: ``key=value`` scenario overrides (e.g. ``kp=100``).
        quiet: no printout.

    Returns:
        ``{"alphas", "dynghc": [max Re λ], "ghc": [...], "files": {...}}``.

    Raises:
        UnknownNameError-like ConfigError: an unsupported scenario; ConfigError: bad alphas.
    """
    if scenario_name not in SCENARIO_OF:
        raise ConfigError(
            f"stability-map supports {sorted(SCENARIO_OF)}, got {scenario_name!r}",
            key="scenario",
            value=scenario_name,
        )
    if isinstance(alphas, (int, np.integer)):
        if alphas < 2:
            raise ConfigError("alphas: need at least 2 values", key="alphas", value=alphas)
        alphas = np.linspace(0.0, 1.0, int(alphas))
    alphas = [float(a) for a in alphas]
    if not alphas or not all(0.0 <= a <= 1.0 for a in alphas):
        raise ConfigError(f"alphas must lie in [0, 1], got {alphas}", key="alphas", value=alphas)
    name = SCENARIO_OF[scenario_name]
    result: dict = {"scenario": name, "alphas": alphas}
    eigen = {}
    for weighting in ("dynghc", "ghc"):
        scenario = load_scenario(name, overrides)
        sweep = spectral_abscissa_sweep(scenario, weighting, alphas)
        result[weighting] = sweep["margin"]
        eigen[weighting] = sweep["eigenvalues"]
    out_dir = Path(out) if out is not None else Path("out") / f"stability_map_{scenario_name}"
    out_dir.mkdir(parents=True, exist_ok=True)
    data = dict(result)
    data["eigenvalues"] = {
        w: [{"real": e.real.tolist(), "imag": e.imag.tolist()} for e in eigen[w]] for w in eigen
    }
    (out_dir / "stability_map.json").write_text(json.dumps(data, indent=2))
    path = _plot(result, out_dir / "stability_map.png")
    result["files"] = {"json": str(out_dir / "stability_map.json"), "figure": str(path)}
    if not quiet:
        for weighting in ("dynghc", "ghc"):
            worst = max(result[weighting])
            print(
                f"{weighting}: spectral abscissa in [{min(result[weighting]):.4g}, {worst:.4g}] "
                f"over α_AB ∈ [{alphas[0]:g}, {alphas[-1]:g}] "
                f"({'stable' if worst < 0 else 'NOT stable'} everywhere)"
            )
        print(f"  wrote {result['files']['json']}, {result['files']['figure']}")
    return result


def _plot(result: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(result["alphas"], result["dynghc"], "o-", color="tab:green", label="DynGHC (W = M⁻¹)")
    ax.plot(result["alphas"], result["ghc"], "s-", color="tab:red", label="GHC (W = I)")
    ax.axhline(0.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("α_AB (α_BA = 1 − α_AB)")
    ax.set_ylabel("spectral abscissa max Re λ [1/s]")
    ax.set_title(f"{result['scenario']}: closed loop at the target equilibrium (Linearize)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
