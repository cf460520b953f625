"""Projection shaping of thesis sec. 4.2: the static analysis behind ``planar2_shaping``.

The metrics and the figure of Fig. 4.1 are computed from the plant's Jacobian at the recorded
state: H_α,⊥ (eq. 4.21), H_α,∠ (eq. 4.22) and H^{W_β} (eq. 4.23) applied to τ.
"""

from __future__ import annotations

import numpy as np

from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.schema import Planar2ShapingScenario
from primo.systems.controllers.dynghc.projectors import modified_qr, range_projector
from primo.systems.controllers.dynghc.shaped_projectors import (
    shaped_projector,
    shaped_range_projector,
    task_shaping_direction,
)
from primo.systems.core.errors import ConfigError
from primo.systems.dynamics.model_terms import ModelTerms


def projection_shaping(J_xy: np.ndarray, tau: np.ndarray, alphas, betas) -> dict:
    """The projections of sec. 4.2 for the task Jacobian J_xy = [J_x; J_y] and a torque τ.

    - H_α,⊥ = Q diag(1, α) Qᵀ (eq. 4.21) with Q from Alg. 2 on J_xyᵀ (unpivoted: q₁ ∥ J_xᵀ);
    - H_α,∠ = Q R diag(1, α) R⁻¹ Qᵀ (eq. 4.22), = J_xyᵀ diag(1, α) (J_xy⁺)ᵀ (eq. 4.3 iii);
    - H^{W_β}_x = J_xᵀ (J_x W_β J_xᵀ)⁻¹ J_x W_β, W_β = diag(β, 1) (eq. 4.23; W_β need not be
      positive definite, only the scalar J_x W_β J_xᵀ must be positive);
    - N = I − H for each, and β* = −J_x2 J_y2 / (J_x1 J_y1), the β with H^{W_β} = H_x,∠ exactly.

    Args:
        J_xy: the 2 × 2 task Jacobian, rows J_x and J_y (world x, y of the tip).
        tau: the projected torque τ [N·m] (2).
        alphas: the α values of eqs. 4.21 and 4.22, from 1 to 0.
        betas: the β values of W_β (eq. 4.23).

    Returns:
        dict of float arrays: ``H_perp``/``H_obl`` (n_α × 2 × 2), ``H_beta`` (n_β × 2 × 2), the
        projected torques and the checks reported as metrics.
    """
    J_xy = np.asarray(J_xy, dtype=float)
    J_x, J_y = J_xy[:1], J_xy[1:]
    Q, R, p, r = modified_qr(J_xy.T)
    if r != 2 or list(p) != [0, 1]:
        raise ConfigError(f"planar2_shaping: J_xy must have full rank 2 (rank {r})", key="q")
    H_perp, H_obl, H_obl_kernel = [], [], []
    for alpha in alphas:
        A = task_shaping_direction(np.array([1.0, alpha]))
        H_perp.append(shaped_projector(Q, A))  # eq. 4.21
        H_obl.append(Q @ R @ A @ np.linalg.inv(R) @ Q.T)  # eq. 4.22 as printed
        H_obl_kernel.append(shaped_range_projector(J_xy, A))  # eq. 4.3 iii (the same operator)
    H_beta = []
    for beta in betas:
        W = np.diag([beta, 1.0])
        H_beta.append(shaped_range_projector(J_x, np.eye(1), W, shaping="acceleration"))
    H_perp, H_obl, H_beta = np.array(H_perp), np.array(H_obl), np.array(H_beta)
    beta_star = float(-J_x[0, 1] * J_y[0, 1] / (J_x[0, 0] * J_y[0, 0]))
    W_star = np.diag([beta_star, 1.0])
    H_star = shaped_range_projector(J_x, np.eye(1), W_star, shaping="acceleration")
    I2 = np.eye(2)
    H_x_perp = range_projector(J_x)  # eq. 4.19, the orthogonal projector (independent kernel)
    return {
        "alphas": np.asarray(alphas, dtype=float),
        "betas": np.asarray(betas, dtype=float),
        "J_xy": J_xy,
        "tau": np.asarray(tau, dtype=float),
        "H_perp": H_perp,
        "H_obl": H_obl,
        "H_beta": H_beta,
        "beta_star": beta_star,
        "checks": {
            # eq. 4.18: H_xy = I at α = 1 (both families)
            "alpha1_is_identity": float(
                max(np.abs(H_perp[0] - I2).max(), np.abs(H_obl[0] - I2).max())
            ),
            # eq. 4.19: H_{α=0,⊥} = q₁q₁ᵀ = the orthogonal projector onto range(J_xᵀ)
            "alpha0_perp_vs_orthogonal": float(np.abs(H_perp[-1] - H_x_perp).max()),
            # eq. 4.20: H_{α=0,∠} projects onto J_xᵀ along J_yᵀ
            "alpha0_obl_keeps_Jx": float(np.abs(H_obl[-1] @ J_x.T - J_x.T).max()),
            "alpha0_obl_kills_Jy": float(np.abs(H_obl[-1] @ J_y.T).max()),
            "eq4_22_vs_eq4_3": float(np.abs(H_obl - np.array(H_obl_kernel)).max()),
            # symmetric H_α,⊥ for every α, idempotent only at α ∈ {0, 1}
            "perp_asymmetry": float(np.abs(H_perp - H_perp.transpose(0, 2, 1)).max()),
            "obl_asymmetry_mid": float(
                np.abs(H_obl[1:-1] - H_obl[1:-1].transpose(0, 2, 1)).max(initial=0.0)
            ),
            "idempotence_defect_mid": float(
                max(
                    (np.abs(H @ H - H).max() for H in H_perp[1:-1]),
                    default=0.0,
                )
            ),
            "idempotence_defect_ends": float(
                max(np.abs(H @ H - H).max() for H in (H_perp[0], H_perp[-1], H_obl[-1]))
            ),
            # eq. 4.23: β = 1 is the orthogonal projector, β = −0.17 ≈ the oblique one
            "beta1_vs_perp": float(
                np.abs(H_beta[list(betas).index(1.0)] - H_x_perp).max()
                if 1.0 in list(betas)
                else np.nan
            ),
            "beta_star_vs_obl": float(np.abs(H_star - H_obl[-1]).max()),
            "beta_last_vs_obl": float(np.abs(H_beta[-1] - H_obl[-1]).max()),
        },
    }


def planar2_analysis(built: BuiltDiagram, scenario: Planar2ShapingScenario, root_context) -> dict:
    """projection_shaping of the tip's world x-y Jacobian at the recorded state (Fig. 4.1).

    Args:
        built: the planar2_shaping build.
        scenario: its scenario (τ, the α steps and the β values).
        root_context: the diagram context after the run.
    """
    plant = built.plant
    plant_context = plant.GetMyContextFromRoot(root_context)
    terms = ModelTerms(plant, plant_context)
    frame = plant.GetFrameByName("tip")
    J_xy = terms.jacobian_translational(frame)[:2]  # world x, y rows (eq. 2.1)
    alphas = np.linspace(1.0, 0.0, max(2, scenario.alpha_steps))
    return projection_shaping(J_xy, np.asarray(scenario.tau, dtype=float), alphas, scenario.betas)
