"""Scenarios of thesis ch. 4 (managing interference between tasks): the four experiments.

- ``planar2_shaping`` (sec. 4.2, Fig. 4.1): projection shaping on the 2-DOF arm, a static
  analysis. Its "simulation" holds the arm at rest at q = (π/12, π/3) (horizontal plane, no
  actuation) for a short time so the run writes a rerun recording of the pose; the metrics and
  the figure are computed from the plant's Jacobian at the recorded state: H_α,⊥ (eq. 4.21),
  H_α,∠ (eq. 4.22) and H^{W_β} (eq. 4.23) applied to τ = (0.1, −0.6).
- ``planar4_ghc`` (secs. 4.4.3–4.4.4, Fig. 4.7): GHC vs DynGHC on the 4-DOF arm, α_AB ∈ {0, 0.5,
  1}, α_BA = 1 − α_AB: six closed loops side by side in one plant (one model instance per run,
  each with its own DynGhcController), so one simulation and one recording hold all six runs.
- ``lwr_priority_swap`` (sec. 4.4.5, Fig. 4.8): the LWR swaps the strict priorities of the
  end-effector (A) and elbow (B) tasks (posture C lowest) with transitions of 0.1, 1 and 4 s,
  DynGHC and GHC: six loops side by side, each from its own rest equilibrium of Ψ_{A▷B▷C}.
- ``lwr11_extended_sot`` (sec. 4.3, Figs. 4.3–4.4): the 11-DOF arm under the extended SoT with
  the activation schedule of Fig. 4.3 (a reconstruction: the thesis gives the sequence, not
  the times; see the YAML).

Diagram of one loop (the multi-run scenarios repeat it per model instance)::

    PrioritySchedule ──priorities/activations──► controller ──torque──► plant[instance]
    (CircleSource / constants) ──<task>.*_desired──►  ▲                        │
                                                     └──────── state ◄─────────┘

Linearization builds (``linearization=True``, ``primo linearize``): one loop, continuous plant,
constant Ψ (a ``ConstantVectorSource`` whose value is a context parameter, so a sweep can change
it without rebuilding) and constant targets, at an equilibrium:

- ``planar4_ghc``: the target equilibrium (both targets reached, at rest), found by inverse
  kinematics from q0 — the state the DynGHC runs converge to. At e = 0 every task torque is
  zero, so it is an equilibrium for every Ψ and both weightings.
- ``lwr_priority_swap``: q = the posture C with the A and B targets moved to the posture's own
  end-effector and elbow positions (all tasks satisfied: an equilibrium for any Ψ and both
  weightings). The experiment's own initial state is no use here: with conflicting targets the
  elbow's optimum under A ▷ B is the stretched-forearm singularity (q6 = 0), where Alg. 2's
  ε-rank decision switches, so Σ N'_i τ_i is not differentiable there. The simulation starts
  from that state as reached by a settle run (``settle_rest_state``).
- the other two scenarios have no linearization build (ConfigError).
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.scenario import LoggerConfig
from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.signals import Metrics
from primo.systems.controllers.dynghc.controller import (
    DynGhcController,
    ExtendedStackOfTasks,
    TaskSpec,
)
from primo.systems.controllers.dynghc.priority_schedule import (
    ActivationRamp,
    PrioritySchedule,
    PriorityTransition,
)
from primo.systems.core.errors import ConfigError, PrimoError
from primo.systems.core.ports import Connect

# Run labels → the controllers' weighting.
WEIGHTING_OF_LABEL = {"dynghc": "inverse_inertia", "ghc": "identity"}
_COLORS = {"dynghc": "tab:green", "ghc": "tab:red"}


class EquilibriumError(PrimoError, RuntimeError):
    """No rest equilibrium was found where one was expected (names the scenario, residual)."""


def _weighting(label: str, key: str) -> str:
    if label not in WEIGHTING_OF_LABEL:
        raise ConfigError(
            f"{key}: must be one of {sorted(WEIGHTING_OF_LABEL)}, got {label!r}",
            key=key,
            value=label,
        )
    return WEIGHTING_OF_LABEL[label]


def _vector(value, size: int, key: str) -> np.ndarray:
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{key} must be {size} finite numbers, got {value}", key=key, value=value)
    return array


def _plant_with_instances(builder, time_step: float):
    config = MultibodyPlantConfig(time_step=time_step)
    if time_step > 0:
        config.discrete_contact_approximation = "sap"
    return AddMultibodyPlant(config, builder)


def _full_positions(plant, per_instance: dict) -> np.ndarray:
    """The plant's q from per-instance positions ``{instance: q}``."""
    context = plant.CreateDefaultContext()
    for instance, q in per_instance.items():
        plant.SetPositions(context, instance, q)
    return plant.GetPositions(context)


def _log(built, name: str, root_context) -> tuple[np.ndarray, np.ndarray]:
    log = built.loggers[name].FindLog(root_context)
    return np.asarray(log.sample_times()), np.asarray(log.data())


def _add_run_loggers(builder, controller, run: str, period: float, loggers: dict) -> None:
    """Logs the interference outputs of one controller under ``<run>.<port>``."""
    ports = ["torque", "coupling", "coupling_norms", "task_torques"]
    for task in controller.task_names():
        ports += [f"{task}.error", f"{task}.acceleration"]
    for port in ports:
        loggers[f"{run}.{port}"] = LogVectorOutput(controller.GetOutputPort(port), builder, period)


def _settle_time(t: np.ndarray, error_norm: np.ndarray, tolerance: float) -> float:
    """The first time after which ‖e‖ stays below ``tolerance`` (inf if it never does) [s]."""
    above = np.flatnonzero(error_norm >= tolerance)
    if above.size == 0:
        return float(t[0])
    if above[-1] == t.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# =============================================================================================
# Experiment 1: planar2 projection shaping (sec. 4.2, Fig. 4.1)


@dataclass
class Planar2ShapingScenario:
    """Scenario schema of ``planar2_shaping`` (a static analysis; see the module docstring)."""

    FIELD_RULES: ClassVar[dict] = {"alpha_steps": ((2, 1000), "values of α in [0, 1]")}

    model: str = "planar2"  # the 2-DOF unit-link arm
    duration: float = 0.1  # the arm is held at rest this long for the recording [s]
    time_step: float = 0.0  # plant step [s]; 0 = continuous
    q: list[float] = field(default_factory=lambda: [np.pi / 12, np.pi / 3])  # [rad]
    tau: list[float] = field(default_factory=lambda: [0.1, -0.6])  # the projected torque [N·m]
    alpha_steps: int = 6  # α from 1 to 0 in this many values (eqs. 4.21, 4.22)
    betas: list[float] = field(default_factory=lambda: [1.0, 0.6, 0.3, 0.0, -0.17])  # eq. 4.23
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def MakePlanar2ShapingDiagram(
    scenario: Planar2ShapingScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """The planar2 arm at rest at ``scenario.q`` (zero actuation), for the static analysis.

    ``controller`` of the result is the zero-torque source (there is no controller).

    Raises:
        ConfigError: ``linearization=True`` (nothing to linearize) or bad values.
    """
    if linearization:
        raise ConfigError("planar2_shaping is a static analysis; it has no linearization build")
    builder = DiagramBuilder()
    sim = models.load(scenario.model, builder=builder, time_step=scenario.time_step)
    plant = sim.plant
    q = _vector(scenario.q, plant.num_positions(), "q")
    _vector(scenario.tau, plant.num_velocities(), "tau")
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    zero.set_name("zero_torque")
    Connect(builder, zero.get_output_port(), plant.get_actuation_input_port())
    loggers = {
        "state": LogVectorOutput(
            plant.get_state_output_port(), builder, scenario.logger.signal_period
        )
    }
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        loggers["rerun"] = AddRerunLogger(
            builder,
            plant,
            sim.scene_graph,
            path=rerun_path,
            **scenario.logger.rerun_options(),
        )
    diagram = builder.Build()
    diagram.set_name("planar2_shaping")
    return BuiltDiagram(diagram=diagram, plant=plant, controller=zero, loggers=loggers, initial_q=q)


def projection_shaping(J_xy: np.ndarray, tau: np.ndarray, alphas, betas) -> dict:
    """The projections of sec. 4.2 for the task Jacobian J_xy = [J_x; J_y] and a torque τ.

    - H_α,⊥ = Q diag(1, α) Qᵀ (eq. 4.21) with Q from Alg. 2 on J_xyᵀ (unpivoted: q₁ ∥ J_xᵀ);
    - H_α,∠ = Q R diag(1, α) R⁻¹ Qᵀ (eq. 4.22), = J_xyᵀ diag(1, α) (J_xy⁺)ᵀ (eq. 4.3 iii);
    - H^{W_β}_x = J_xᵀ (J_x W_β J_xᵀ)⁻¹ J_x W_β, W_β = diag(β, 1) (eq. 4.23; W_β need not be
      positive definite, only the scalar J_x W_β J_xᵀ must be positive);
    - N = I − H for each, and β* = −J_x2 J_y2 / (J_x1 J_y1), the β with H^{W_β} = H_x,∠ exactly.

    Returns:
        dict of float arrays: ``H_perp``/``H_obl`` (n_α × 2 × 2), ``H_beta`` (n_β × 2 × 2), the
        projected torques and the checks reported as metrics.
    """
    from primo.systems.controllers.dynghc.projectors import (
        modified_qr,
        range_projector,
        shaped_projector,
        shaped_range_projector,
        task_shaping_direction,
    )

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


def _planar2_analysis(built, scenario: Planar2ShapingScenario, root_context) -> dict:
    from primo.systems.dynamics.model_terms import ModelTerms

    plant = built.plant
    plant_context = plant.GetMyContextFromRoot(root_context)
    terms = ModelTerms(plant, plant_context)
    frame = plant.GetFrameByName("tip")
    J_xy = terms.jacobian_translational(frame)[:2]  # world x, y rows (eq. 2.1)
    alphas = np.linspace(1.0, 0.0, max(2, scenario.alpha_steps))
    return projection_shaping(J_xy, np.asarray(scenario.tau, dtype=float), alphas, scenario.betas)


def planar2_metrics(built, scenario: Planar2ShapingScenario, root_context) -> dict:
    """Fig. 4.1's numbers: J_x, J_y, the α = 0 and β = −0.17 projections of τ and the checks."""
    result = _planar2_analysis(built, scenario, root_context)
    tau = result["tau"]
    metrics = {
        "J_x": result["J_xy"][0].tolist(),
        "J_y": result["J_xy"][1].tolist(),
        "beta_star": result["beta_star"],
        "H_perp_alpha0_tau": (result["H_perp"][-1] @ tau).tolist(),
        "N_perp_alpha0_tau": (tau - result["H_perp"][-1] @ tau).tolist(),
        "H_obl_alpha0_tau": (result["H_obl"][-1] @ tau).tolist(),
        "N_obl_alpha0_tau": (tau - result["H_obl"][-1] @ tau).tolist(),
        "H_beta_last_tau": (result["H_beta"][-1] @ tau).tolist(),
    }
    metrics.update(result["checks"])
    return metrics


def _arrow(ax, vector, color, width=0.006, alpha=1.0, label=None):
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


def planar2_plots(built, scenario: Planar2ShapingScenario, root_context, out_dir: Path):
    """Fig. 4.1: shaped range (top) and nullspace (bottom) projections of τ; a) ⊥, b) ∠, c) W_β."""
    plt = _pyplot()
    result = _planar2_analysis(built, scenario, root_context)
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


# =============================================================================================
# Experiment 2: planar4 GHC vs DynGHC (secs. 4.4.3–4.4.4, Fig. 4.7)


@dataclass
class Planar4GhcScenario:
    """Scenario schema of ``planar4_ghc`` (thesis sec. 4.4.3)."""

    model: str = "planar4"  # the 4-DOF point-mass arm in the y-z plane
    duration: float = 3.0  # [s]
    time_step: float = 1e-3  # plant step [s] (SAP: joint limits enforced); 0 = continuous
    initial_q: list[float] = field(default_factory=lambda: [1.15, 0.85, 0.5, 0.6])  # [rad]
    kp: float = 200.0  # K of both PD tasks [1/s²]
    kd: float = 20.0  # D of both PD tasks [1/s]
    target_a: list[float] = field(default_factory=lambda: [-1.6, 0.0])  # tip (y, z) [m]
    target_b: list[float] = field(default_factory=lambda: [-0.8, 0.0])  # link-2 end (y, z) [m]
    alphas: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])  # α_AB; α_BA = 1 − α_AB
    weightings: list[str] = field(default_factory=lambda: ["dynghc", "ghc"])
    arm_spacing: float = 0.6  # the runs' arms stand this far apart along x in the plant [m]
    effort_limit: float = 1e4  # planar4's effort limit in the simulated plant [N·m] (no clamping)
    settle_tolerance: float = 1e-3  # a task has settled once ‖e‖ stays below this [m]
    # e_i of the controller's model masses m_ctrl,i = (1 + e_i) m_i, one per link or one for
    # all links; the simulated plant keeps the true m_i; [] = no error [-]
    controller_mass_error: list[float] = field(default_factory=list)
    linearize_weighting: str = "dynghc"  # the loop `primo linearize` builds
    linearize_alpha: float = 0.0  # its α_AB
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def planar4_tasks(scenario: Planar4GhcScenario) -> list[TaskSpec]:
    """Task A (tip, y-z) and task B (end of link 2, y-z), PD with K, D (sec. 4.4.3)."""
    return [
        TaskSpec(
            "A",
            frame="tip",
            axes="yz",
            kp=scenario.kp,
            kd=scenario.kd,
            target=tuple(_vector(scenario.target_a, 2, "target_a")),
        ),
        TaskSpec(
            "B",
            frame="link2_end",
            axes="yz",
            kp=scenario.kp,
            kd=scenario.kd,
            target=tuple(_vector(scenario.target_b, 2, "target_b")),
        ),
    ]


def planar4_priorities(alpha_ab: float) -> np.ndarray:
    """Ψ = [[α_AA, α_AB], [α_BA, α_BB]] = [[0, α], [1 − α, 0]] (both tasks fully active)."""
    if not 0.0 <= alpha_ab <= 1.0:
        raise ConfigError(f"alpha_AB must lie in [0, 1], got {alpha_ab}", key="alphas")
    return np.array([[0.0, alpha_ab], [1.0 - alpha_ab, 0.0]])


def run_label(weighting: str, alpha: float) -> str:
    """The run / model-instance name, e.g. ``dynghc_a050`` for α_AB = 0.5."""
    return f"{weighting}_a{int(round(alpha * 100)):03d}"


def planar4_target_equilibrium(scenario: Planar4GhcScenario) -> np.ndarray:
    """q* with both tasks at their targets (inverse kinematics from q0, least squares)."""
    from scipy.optimize import least_squares

    model = models.load(scenario.model)
    plant = model.plant
    context = plant.CreateDefaultContext()
    tip, link2 = model.frame("tip"), model.frame("link2_end")
    target = np.r_[
        _vector(scenario.target_a, 2, "target_a"), _vector(scenario.target_b, 2, "target_b")
    ]

    def residual(q):
        plant.SetPositions(context, q)
        p_a = tip.CalcPoseInWorld(context).translation()[1:]
        p_b = link2.CalcPoseInWorld(context).translation()[1:]
        return np.r_[p_a, p_b] - target

    q0 = _vector(scenario.initial_q, plant.num_positions(), "initial_q")
    result = least_squares(residual, q0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    if np.max(np.abs(result.fun)) > 1e-10:
        raise EquilibriumError(
            f"planar4_ghc: the targets are not reachable (residual {np.max(np.abs(result.fun))})"
        )
    return result.x


def planar4_controller_masses(
    scenario: Planar4GhcScenario, true_masses: np.ndarray
) -> np.ndarray | None:
    """The controller model's link masses m_ctrl,i = (1 + e_i) m_i [kg], None without an error.

    ``e = controller_mass_error``: one value per link, or one value for every link.

    Raises:
        ConfigError: (naming ``controller_mass_error``) a wrong number of values, or a value
            that is not finite or is ≤ −1 (a mass ≤ 0).
    """
    key = "controller_mass_error"
    errors = np.asarray(scenario.controller_mass_error, dtype=float).reshape(-1)
    if errors.size == 0:
        return None
    n = true_masses.size
    if errors.size not in (1, n):
        raise ConfigError(
            f"{key} must hold 1 or {n} relative errors (one per link) [-], got {errors.size}",
            key=key,
            value=scenario.controller_mass_error,
        )
    if not np.all(np.isfinite(errors) & (errors > -1.0)):
        raise ConfigError(
            f"{key} values must be finite and > −1 (m_ctrl = (1 + e) m > 0) [-], "
            f"got {scenario.controller_mass_error}",
            key=key,
            value=scenario.controller_mass_error,
        )
    return (1.0 + np.broadcast_to(errors, (n,))) * true_masses


def _link_masses(plant, instance) -> np.ndarray:
    """The default masses of ``link1`` … ``link<nv>`` of one planar arm instance [kg]."""
    return np.array(
        [
            plant.GetBodyByName(f"link{i + 1}", instance).default_mass()
            for i in range(plant.num_velocities(instance))
        ]
    )


def MakePlanar4GhcDiagram(
    scenario: Planar4GhcScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """Six (``alphas`` × ``weightings``) planar4 loops in one plant, or one loop to linearize.

    With ``controller_mass_error`` the controllers' own model (one plant shared by all runs) is
    built with the masses of planar4_controller_masses, so every M, h, g they evaluate is the
    erroneous one; the simulated plant keeps the true masses. The task errors are unaffected
    (kinematics do not depend on the masses).

    Raises:
        ConfigError: bad values (weighting labels, α outside [0, 1], sizes, mass errors); a
            non-zero mass error in the linearization build (the target is then no equilibrium:
            the controller's gravity compensation is off).
    """
    from primo.models.planar import add_planar4

    tasks = planar4_tasks(scenario)
    builder = DiagramBuilder()
    if linearization:
        runs = [(scenario.linearize_weighting, float(scenario.linearize_alpha))]
        time_step = 0.0
    else:
        runs = [(w, float(a)) for w in scenario.weightings for a in scenario.alphas]
        time_step = scenario.time_step
    if not runs:
        raise ConfigError("planar4_ghc needs at least one weighting and one alpha", key="alphas")
    plant, scene_graph = _plant_with_instances(builder, time_step)
    instances = {}
    for k, (weighting, alpha) in enumerate(runs):
        _weighting(weighting, "weightings")
        label = run_label(weighting, alpha)
        if label in instances:
            raise ConfigError(f"duplicate run {label!r}", key="alphas")
        parts = add_planar4(
            plant,
            instance_name=label,
            X_WB=RigidTransform([k * scenario.arm_spacing, 0.0, 0.0]),
            effort_limit=scenario.effort_limit,
        )
        instances[label] = parts.instances[label]
    plant.Finalize()
    ctrl_masses = planar4_controller_masses(scenario, _link_masses(plant, instances[label]))
    if ctrl_masses is None:
        ctrl_model = models.load(scenario.model)
    else:
        if linearization and np.any(np.asarray(scenario.controller_mass_error) != 0.0):
            raise ConfigError(
                "controller_mass_error: the linearization build needs the target equilibrium, "
                "which a controller mass error moves (its gravity compensation is off)",
                key="controller_mass_error",
                value=scenario.controller_mass_error,
            )
        # The controllers evaluate their model in their own default contexts (and Linearize in
        # converted copies of the plant), so the error goes into the model's default masses.
        ctrl_model = models.load(scenario.model, link_masses=tuple(ctrl_masses))
    q0 = _vector(scenario.initial_q, plant.num_positions(instances[label]), "initial_q")
    loggers, controllers, psi_sources = {}, {}, {}
    for weighting, alpha in runs:
        label = run_label(weighting, alpha)
        instance = instances[label]
        controller = builder.AddSystem(
            DynGhcController(
                ctrl_model.plant, tasks, planar4_priorities(alpha), _weighting(weighting, "w")
            )
        )
        controller.set_name(f"{label}.controller")
        psi = builder.AddSystem(ConstantVectorSource(planar4_priorities(alpha).reshape(-1)))
        psi.set_name(f"{label}.priorities")
        Connect(builder, psi.get_output_port(), controller.get_priorities_input_port())
        Connect(builder, plant.get_state_output_port(instance), controller.get_state_input_port())
        Connect(
            builder, controller.get_torque_output_port(), plant.get_actuation_input_port(instance)
        )
        controllers[label], psi_sources[label] = controller, psi
        if not linearization:
            _add_run_loggers(builder, controller, label, scenario.logger.signal_period, loggers)
            loggers[f"{label}.state"] = LogVectorOutput(
                plant.get_state_output_port(instance), builder, scenario.logger.signal_period
            )
    if rerun_path is not None and scenario.logger.rerun and not linearization:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        extra = {f"{label}_coupling_norms": 4 for label in controllers}
        rerun = AddRerunLogger(
            builder,
            plant,
            scene_graph,
            path=rerun_path,
            extra_ports=extra,
            **scenario.logger.rerun_options(),
        )
        for label, controller in controllers.items():
            Connect(
                builder,
                controller.get_coupling_norms_output_port(),
                rerun.GetInputPort(f"{label}_coupling_norms"),
            )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("planar4_ghc")
    equilibrium = None
    initial_q = None
    if linearization:
        q_star = planar4_target_equilibrium(scenario)
        equilibrium = np.r_[q_star, np.zeros(plant.num_velocities())]
    else:
        initial_q = _full_positions(plant, {instances[label]: q0 for label in instances})
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controllers[run_label(*runs[0])],
        loggers=loggers,
        initial_q=initial_q,
        equilibrium=equilibrium,
        info={
            "runs": [(w, a, run_label(w, a)) for w, a in runs],
            "instances": instances,
            "controllers": controllers,
            "priority_sources": psi_sources,
            "task_dims": (2, 2),
            "controller_masses": ctrl_masses,  # [kg]; None: the true masses
        },
    )


def _coupling_norm_series(built, label: str, root_context):
    """(t, ‖ẍ_{i→j}‖ as an array (K, K, samples)) of one run."""
    t, norms = _log(built, f"{label}.coupling_norms", root_context)
    return t, norms.reshape(2, 2, -1)


def planar4_run_metrics(built, scenario: Planar4GhcScenario, root_context, label: str) -> dict:
    """Coupling, settling and joint-limit numbers of one planar4 run."""
    t, norms = _coupling_norm_series(built, label, root_context)
    _, e_a = _log(built, f"{label}.A.error", root_context)
    _, e_b = _log(built, f"{label}.B.error", root_context)
    _, x = _log(built, f"{label}.state", root_context)
    _, u = _log(built, f"{label}.torque", root_context)
    err_a, err_b = np.linalg.norm(e_a, axis=0), np.linalg.norm(e_b, axis=0)
    instance = built.info["instances"][label]
    plant = built.plant
    nq = plant.num_positions(instance)
    limit = float(plant.GetPositionUpperLimits()[0])  # planar4: ±π on every joint
    effort_limit = float(plant.GetEffortUpperLimits()[0])  # [N·m], the same on every joint
    q = x[:nq]
    start = t <= 0.1
    settle_a = _settle_time(t, err_a, scenario.settle_tolerance)
    settle_b = _settle_time(t, err_b, scenario.settle_tolerance)
    return {
        "coupling_A_to_B_max": float(norms[0, 1].max()),  # ‖J_B M⁻¹ N'_A τ_A‖ [m/s²]
        "coupling_B_to_A_max": float(norms[1, 0].max()),  # ‖J_A M⁻¹ N'_B τ_B‖ [m/s²]
        "coupling_A_to_B_start": float(norms[0, 1][start].max()),  # max over t ≤ 0.1 s
        "coupling_B_to_A_start": float(norms[1, 0][start].max()),
        "own_A_max": float(norms[0, 0].max()),
        "own_B_max": float(norms[1, 1].max()),
        "settle_time_A": settle_a,
        "settle_time_B": settle_b,
        "settle_time": max(settle_a, settle_b),
        "final_error_A": float(err_a[-1]),
        "final_error_B": float(err_b[-1]),
        "max_abs_q": float(np.abs(q).max()),
        "joint_limit_margin": float(limit - np.abs(q).max()),  # < ~0: at/over the ±π limit
        "hits_joint_limits": bool(np.abs(q).max() >= limit - 1e-3),
        "peak_joint_speed": float(np.linalg.norm(x[nq:], axis=0).max()),
        "peak_torque": float(np.abs(u).max()),  # commanded [N·m]
        "torque_clamped": bool(np.abs(u).max() > effort_limit),  # the plant clamped it
    }


def planar4_metrics(built, scenario: Planar4GhcScenario, root_context) -> dict:
    """Per run ``<label>.<metric>`` (see planar4_run_metrics) and the Fig. 4.7 claims."""
    metrics: dict = {}
    per_run = {}
    for weighting, alpha, label in built.info["runs"]:
        per_run[label] = planar4_run_metrics(built, scenario, root_context, label)
        for key, value in per_run[label].items():
            metrics[f"{label}.{key}"] = value
    # The strict-priority decoupling of DynGHC (eq. 4.30): the lower task's acceleration in the
    # higher task's space, B→A for α_AB = 0 (A ▷ B) and A→B for α_AB = 1 (B ▷ A).
    for weighting in ("dynghc", "ghc"):
        values = []
        for w, alpha, label in built.info["runs"]:
            if w == weighting and alpha in (0.0, 1.0):
                key = "coupling_B_to_A_max" if alpha == 0.0 else "coupling_A_to_B_max"
                values.append(per_run[label][key])
        if values:
            metrics[f"{weighting}.strict_lower_to_higher_coupling_max"] = float(max(values))
    return metrics


def planar4_plots(built, scenario: Planar4GhcScenario, root_context, out_dir: Path):
    """Fig. 4.7: five rows (ẍ_{A→B}, ẍ_{B→A}, ẍ_{A→A}, ẍ_{B→B}, ‖e‖) × one column per α_AB."""
    plt = _pyplot()
    alphas = sorted({alpha for _, alpha, _ in built.info["runs"]})
    fig, axes = plt.subplots(
        5, len(alphas), figsize=(4.2 * len(alphas), 12), sharex=True, squeeze=False
    )
    rows = [
        ((0, 1), "‖ẍ_A→B‖ [m/s²]"),
        ((1, 0), "‖ẍ_B→A‖ [m/s²]"),
        ((0, 0), "‖ẍ_A→A‖ [m/s²]"),
        ((1, 1), "‖ẍ_B→B‖ [m/s²]"),
    ]
    for weighting, alpha, label in built.info["runs"]:
        column = alphas.index(alpha)
        t, norms = _coupling_norm_series(built, label, root_context)
        color = _COLORS[weighting]
        name = "DynGHC" if weighting == "dynghc" else "GHC"
        for row, ((i, j), ylabel) in enumerate(rows):
            axes[row, column].plot(t, norms[i, j], color=color, label=name)
            axes[row, 0].set_ylabel(ylabel)
        _, e_a = _log(built, f"{label}.A.error", root_context)
        _, e_b = _log(built, f"{label}.B.error", root_context)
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


# =============================================================================================
# Experiment 3: LWR priority swap (sec. 4.4.5, Fig. 4.8)

PSI_A_B_C = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])  # eq. 4.34


@dataclass
class LwrPrioritySwapScenario:
    """Scenario schema of ``lwr_priority_swap`` (thesis sec. 4.4.3, second experiment)."""

    # primo.diagrams.validation: the settle run is simulated before the experiment, whatever
    # duration
    FIELD_RULES: ClassVar[dict] = {"settle_duration": ((0.0, 60.0), "the settling run [s]")}

    model: str = "lwr"  # KUKA LWR IV+
    duration: float = 5.5  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    transition_durations: list[float] = field(default_factory=lambda: [0.1, 1.0, 4.0])  # [s]
    transition_start: float = 0.5  # t₁ of every swap (eq. 4.35) [s]
    weightings: list[str] = field(default_factory=lambda: ["dynghc", "ghc"])
    ee_target: list[float] = field(default_factory=lambda: [-0.55, -0.25, 0.45])  # A [m]
    elbow_target: list[float] = field(default_factory=lambda: [-0.2, 0.2, 0.593])  # B [m]
    posture: list[float] = field(
        default_factory=lambda: [0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0]
    )  # C [rad]
    kp_cartesian: float = 100.0  # K of A and B [1/s²]
    kd_cartesian: float = 20.0  # D of A and B [1/s]
    kp_posture: float = 25.0  # K of C [1/s²]
    kd_posture: float = 10.0  # D of C [1/s]
    start_q: list[float] = field(default_factory=list)  # settle run start [rad]; [] = posture
    settle_duration: float = 3.0  # settle run under Ψ_{A▷B▷C} before the polish [s]
    arm_spacing: float = 2.0  # the runs' arms stand this far apart along y [m]
    linearize_weighting: str = "dynghc"  # the loop `primo linearize` builds
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def lwr_tasks(scenario: LwrPrioritySwapScenario) -> list[TaskSpec]:
    """A: end-effector position, B: elbow position, C: joint posture (all PD, eq. 2.13)."""
    kc, dc = scenario.kp_cartesian, scenario.kd_cartesian
    return [
        TaskSpec(
            "A", frame="ee", kp=kc, kd=dc, target=tuple(_vector(scenario.ee_target, 3, "ee_target"))
        ),
        TaskSpec(
            "B",
            frame="elbow",
            kp=kc,
            kd=dc,
            target=tuple(_vector(scenario.elbow_target, 3, "elbow_target")),
        ),
        TaskSpec(
            "C",
            kind="posture",
            kp=scenario.kp_posture,
            kd=scenario.kd_posture,
            target=tuple(_vector(scenario.posture, 7, "posture")),
        ),
    ]


def settle_rest_state(
    model_name: str,
    tasks,
    priorities: np.ndarray,
    weighting: str,
    start_q: np.ndarray,
    settle_duration: float,
) -> tuple[np.ndarray, float]:
    """The rest state the (Dyn)GHC loop settles to from ``start_q`` under constant Ψ.

    A settle simulation (discrete 1 ms plant) of ``settle_duration``; returns (q, ‖q̇‖ at the
    end [rad/s]). No Newton polish: with conflicting Cartesian targets the lower task's optimum
    is a kinematic singularity (the LWR's forearm stretched towards the elbow target, q6 = 0),
    where Alg. 2's ε-rank decision switches and Σ N'_i τ_i is not smooth.
    """
    from primo.diagrams.simulate import SimulateBuilt

    ctrl_model = models.load(model_name)
    q = np.asarray(start_q, dtype=float)
    if settle_duration <= 0:
        return q, 0.0
    builder = DiagramBuilder()
    sim = models.load(model_name, builder=builder, time_step=1e-3)
    controller = builder.AddSystem(DynGhcController(ctrl_model.plant, tasks, priorities, weighting))
    Connect(builder, sim.plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), sim.plant.get_actuation_input_port())
    built = BuiltDiagram(
        diagram=builder.Build(), plant=sim.plant, controller=controller, initial_q=q
    )
    simulator, _ = SimulateBuilt(built, settle_duration)
    plant_context = sim.plant.GetMyContextFromRoot(simulator.get_context())
    return sim.plant.GetPositions(plant_context), float(
        np.linalg.norm(sim.plant.GetVelocities(plant_context))
    )


def lwr_initial_state(
    scenario: LwrPrioritySwapScenario, weighting: str
) -> tuple[np.ndarray, float]:
    """The experiment's initial (settled) state under Ψ_{A▷B▷C} for one weighting label."""
    start = (
        _vector(scenario.start_q, 7, "start_q")
        if scenario.start_q
        else _vector(scenario.posture, 7, "posture")
    )
    return settle_rest_state(
        scenario.model,
        lwr_tasks(scenario),
        PSI_A_B_C,
        _weighting(weighting, "weightings"),
        start,
        scenario.settle_duration,
    )


def lwr_consistent_tasks(scenario: LwrPrioritySwapScenario) -> tuple[list, np.ndarray]:
    """The tasks with the A and B targets moved to the posture's own ee/elbow positions.

    At q = posture, v = 0 every task error is zero, so it is an equilibrium for any Ψ and both
    weightings (the linearization point of ``primo linearize lwr_priority_swap``).
    """
    model = models.load(scenario.model)
    context = model.plant.CreateDefaultContext()
    q_star = _vector(scenario.posture, 7, "posture")
    model.plant.SetPositions(context, q_star)
    p_ee = model.frame("ee").CalcPoseInWorld(context).translation()
    p_elbow = model.frame("elbow").CalcPoseInWorld(context).translation()
    tasks = lwr_tasks(scenario)
    from dataclasses import replace

    tasks[0] = replace(tasks[0], target=tuple(p_ee))
    tasks[1] = replace(tasks[1], target=tuple(p_elbow))
    return tasks, q_star


def swap_label(weighting: str, duration: float) -> str:
    """Run name, e.g. ``dynghc_T1000ms`` for a 1 s transition."""
    return f"{weighting}_T{int(round(duration * 1000)):04d}ms"


def MakeLwrPrioritySwapDiagram(
    scenario: LwrPrioritySwapScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """Six LWR loops (transition durations × weightings) in one plant, or one loop to linearize.

    Raises:
        ConfigError: bad values. EquilibriumError: no initial rest equilibrium found.
    """
    from primo.models.lwr import add_lwr_arm

    if linearization:
        tasks, q_star = lwr_consistent_tasks(scenario)
    else:
        tasks = lwr_tasks(scenario)
    builder = DiagramBuilder()
    if linearization:
        runs = [(scenario.linearize_weighting, None)]
    else:
        runs = [(w, float(T)) for w in scenario.weightings for T in scenario.transition_durations]
    if not runs:
        raise ConfigError("lwr_priority_swap needs weightings and transition_durations")
    time_step = 0.0 if linearization else scenario.time_step
    plant, scene_graph = _plant_with_instances(builder, time_step)
    instances = {}
    for k, (weighting, duration) in enumerate(runs):
        _weighting(weighting, "weightings")
        label = weighting if duration is None else swap_label(weighting, duration)
        if label in instances:
            raise ConfigError(f"duplicate run {label!r}", key="transition_durations")
        instances[label] = add_lwr_arm(
            plant, label, RigidTransform([0.0, k * scenario.arm_spacing, 0.0])
        )
    plant.Finalize()
    ctrl_model = models.load(scenario.model)
    if linearization:
        equilibria, residual_speed = {scenario.linearize_weighting: q_star}, {}
    else:
        settled = {w: lwr_initial_state(scenario, w) for w in dict.fromkeys(w for w, _ in runs)}
        equilibria = {w: q for w, (q, _) in settled.items()}
        residual_speed = {w: speed for w, (_, speed) in settled.items()}
    schedules, loggers, controllers = {}, {}, {}
    period = scenario.logger.signal_period
    for weighting, duration in runs:
        label = weighting if duration is None else swap_label(weighting, duration)
        controller = builder.AddSystem(
            DynGhcController(ctrl_model.plant, tasks, PSI_A_B_C, _weighting(weighting, "w"))
        )
        controller.set_name(f"{label}.controller")
        if duration is None:
            source = builder.AddSystem(ConstantVectorSource(PSI_A_B_C.reshape(-1)))
            source.set_name("priorities")
            psi_port = source.get_output_port()
        else:
            if duration not in schedules:
                t1 = float(scenario.transition_start)
                schedules[duration] = builder.AddSystem(
                    PrioritySchedule(
                        PSI_A_B_C, [PriorityTransition(0, 1, t1, t1 + duration, 1.0, pair=True)]
                    )
                )
                schedules[duration].set_name(f"schedule_T{int(round(duration * 1000)):04d}ms")
                loggers[f"schedule_{duration:g}"] = LogVectorOutput(
                    schedules[duration].get_priorities_output_port(), builder, period
                )
            psi_port = schedules[duration].get_priorities_output_port()
        Connect(builder, psi_port, controller.get_priorities_input_port())
        instance = instances[label]
        Connect(builder, plant.get_state_output_port(instance), controller.get_state_input_port())
        Connect(
            builder, controller.get_torque_output_port(), plant.get_actuation_input_port(instance)
        )
        controllers[label] = controller
        if not linearization:
            _add_run_loggers(builder, controller, label, period, loggers)
            loggers[f"{label}.state"] = LogVectorOutput(
                plant.get_state_output_port(instance), builder, period
            )
    if rerun_path is not None and scenario.logger.rerun and not linearization:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        extra = {f"{label}_{task}_error": 3 for label in controllers for task in "AB"}
        rerun = AddRerunLogger(
            builder,
            plant,
            scene_graph,
            path=rerun_path,
            extra_ports=extra,
            **scenario.logger.rerun_options(),
        )
        for label, controller in controllers.items():
            for task in "AB":
                Connect(
                    builder,
                    controller.get_error_output_port(task),
                    rerun.GetInputPort(f"{label}_{task}_error"),
                )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("lwr_priority_swap")
    per_instance = {instances[w if d is None else swap_label(w, d)]: equilibria[w] for w, d in runs}
    q_all = _full_positions(plant, per_instance)
    first = next(iter(controllers))
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controllers[first],
        loggers=loggers,
        initial_q=None if linearization else q_all,
        equilibrium=np.r_[q_all, np.zeros(plant.num_velocities())] if linearization else None,
        info={
            "runs": [(w, d, w if d is None else swap_label(w, d)) for w, d in runs],
            "instances": instances,
            "controllers": controllers,
            "equilibria": equilibria,
            "initial_speed": residual_speed,  # ‖q̇‖ at the end of the settle run [rad/s]
        },
    )


def _torque_rate(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """max_k |Δu_k / Δt| per sample interval [N·m/s]."""
    return np.max(np.abs(np.diff(u, axis=1)), axis=0) / np.diff(t)


def lwr_metrics(built, scenario: LwrPrioritySwapScenario, root_context) -> dict:
    """Per run: peak ‖q̇‖, peak torque rate, task errors before the swap and at the end."""
    metrics: dict = {}
    t1 = scenario.transition_start
    for weighting, duration, label in built.info["runs"]:
        t, x = _log(built, f"{label}.state", root_context)
        _, u = _log(built, f"{label}.torque", root_context)
        nq = built.plant.num_positions(built.info["instances"][label])
        speed = np.linalg.norm(x[nq:], axis=0)
        rate = _torque_rate(t, u)
        metrics[f"{label}.peak_joint_speed"] = float(speed.max())  # [rad/s]
        metrics[f"{label}.peak_torque_rate"] = float(rate.max())  # [N·m/s]
        metrics[f"{label}.final_joint_speed"] = float(speed[-1])
        for task in ("A", "B", "C"):
            _, e = _log(built, f"{label}.{task}.error", root_context)
            norm = np.linalg.norm(e, axis=0)
            metrics[f"{label}.{task}.error_before"] = float(norm[np.searchsorted(t, t1) - 1])
            metrics[f"{label}.{task}.error_final"] = float(norm[-1])
    return metrics


def lwr_plots(built, scenario: LwrPrioritySwapScenario, root_context, out_dir: Path):
    """Fig. 4.8: α_AB(t)/α_BA(t); DynGHC errors; GHC errors; ‖q̇‖ — one column per duration."""
    plt = _pyplot()
    durations = list(dict.fromkeys(d for _, d, _ in built.info["runs"]))
    fig, axes = plt.subplots(
        4, len(durations), figsize=(4.5 * len(durations), 11), sharex=True, squeeze=False
    )
    t1 = scenario.transition_start
    task_colors = {"A": "m", "B": "g", "C": "c"}
    for column, duration in enumerate(durations):
        t, psi = _log(built, f"schedule_{duration:g}", root_context)
        axes[0, column].plot(t, psi[1], "k-", label="α_AB")
        axes[0, column].plot(t, psi[3], "k--", label="α_BA")
        axes[0, column].set_title(f"Transition: {duration:g} s")
        for row in range(4):
            axes[row, column].axvspan(t1, t1 + duration, color="0.85")
    for weighting, duration, label in built.info["runs"]:
        column = durations.index(duration)
        row = 1 if weighting == "dynghc" else 2
        for task in ("A", "B", "C"):
            t, e = _log(built, f"{label}.{task}.error", root_context)
            axes[row, column].plot(
                t,
                np.linalg.norm(e, axis=0),
                color=task_colors[task],
                label={"A": "end-effector", "B": "elbow", "C": "posture"}[task],
            )
        t, x = _log(built, f"{label}.state", root_context)
        nq = built.plant.num_positions(built.info["instances"][label])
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


# =============================================================================================
# Experiment 4: lwr11 extended SoT (sec. 4.3, Figs. 4.3–4.4)


@dataclass
class CircleConfig:
    """A horizontal circle p(t) = c + r (cos θ x̂ + sin θ ŷ), θ = 2π f t + φ."""

    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])  # c [m]
    radius: float = 0.1  # r [m]
    frequency: float = 0.1  # f [Hz] (at time_scale 1)
    phase: float = 0.0  # φ [rad]


@dataclass
class RampConfig:
    """A linear activation ramp of one task dimension (Fig. 4.3)."""

    task: str = "ee"  # ee | elbow | shoulder
    axis: str = "x"  # x | y | z
    t1: float = 0.0  # start [s] (at time_scale 1)
    t2: float = 1.0  # end [s] (at time_scale 1)
    target: float = 0.0  # activation reached at t2, in [0, 1]


@dataclass
class Lwr11ExtendedSotScenario:
    """Scenario schema of ``lwr11_extended_sot`` (thesis sec. 4.3.1)."""

    model: str = "lwr11"  # the 11-joint LWR-like arm
    duration: float = 70.0  # [s]
    time_step: float = 1e-3  # plant step [s]; 0 = continuous
    time_scale: float = 1.0  # every schedule time × this, circle frequencies ÷ this
    initial_q: list[float] = field(default_factory=list)  # [rad]; [] = model default
    kp: float = 100.0  # K of the three tasks [1/s²]
    kd: float = 20.0  # D [1/s]
    weighting: str = "dynghc"  # dynghc: W = M⁻¹ (sec. 4.3.1); ghc: W = I
    shaping: str = "acceleration"  # acceleration (eq. 4.17 in eq. 4.24) | wrench (as printed)
    damping: float = 0.0  # z of the damped task inertias (J M⁻¹ Jᵀ + z² I)⁻¹ (eq. 2.31) [1/√kg]
    null_damping: float = 0.0  # D of a joint-damping level below the three tasks [1/s]; 0 = none
    ee_circle: CircleConfig = field(default_factory=CircleConfig)
    elbow_circle: CircleConfig = field(default_factory=CircleConfig)
    shoulder_target: list[float] = field(default_factory=lambda: [0.25, -0.2, 0.55])  # [m]
    ramps: list[RampConfig] = field(default_factory=list)
    phase_skip: float = 3.0  # ignored start of each constant phase in the phase RMS [s] (×scale)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


LWR11_TASKS = ("ee", "elbow", "shoulder")
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def lwr11_ramps(scenario: Lwr11ExtendedSotScenario) -> list[ActivationRamp]:
    """The activation ramps (index into the 9 stacked dimensions), times scaled."""
    ramps = []
    for k, ramp in enumerate(scenario.ramps):
        if ramp.task not in LWR11_TASKS or ramp.axis not in _AXIS_INDEX:
            raise ConfigError(
                f"ramps[{k}]: task must be one of {LWR11_TASKS} and axis x|y|z, got "
                f"{ramp.task!r}/{ramp.axis!r}",
                key=f"ramps[{k}]",
            )
        index = 3 * LWR11_TASKS.index(ramp.task) + _AXIS_INDEX[ramp.axis]
        s = scenario.time_scale
        ramps.append(ActivationRamp(index, ramp.t1 * s, ramp.t2 * s, ramp.target))
    return ramps


def MakeLwr11ExtendedSotDiagram(
    scenario: Lwr11ExtendedSotScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> BuiltDiagram:
    """The lwr11 arm tracking two circles and a static target under the extended SoT.

    Raises:
        ConfigError: ``linearization=True`` (a tracking experiment, no equilibrium) or bad values.
    """
    from primo.systems.sources.trajectories import CircleSource

    if linearization:
        raise ConfigError("lwr11_extended_sot tracks moving targets; it has no linearization build")
    if not scenario.time_scale > 0:
        raise ConfigError("time_scale must be > 0", key="time_scale", value=scenario.time_scale)
    builder = DiagramBuilder()
    sim = models.load(scenario.model, builder=builder, time_step=scenario.time_step)
    plant = sim.plant
    ctrl_model = models.load(scenario.model)
    tasks = [TaskSpec(name, frame=name, kp=scenario.kp, kd=scenario.kd) for name in LWR11_TASKS]
    if scenario.null_damping > 0:
        # Joint damping τ = −M D q̇ in the nullspace of all three tasks (a posture task with
        # K = 0): it damps the self-motion of the 11-joint arm, which no task observes.
        tasks.append(TaskSpec("joint_damping", kind="posture", kp=0.0, kd=scenario.null_damping))
    dims = tuple(3 if k < len(LWR11_TASKS) else plant.num_velocities() for k in range(len(tasks)))
    controller = builder.AddSystem(
        ExtendedStackOfTasks(
            ctrl_model.plant,
            tasks,
            None,
            _weighting(scenario.weighting, "weighting"),
            shaping=scenario.shaping,
            damping=scenario.damping,
        )
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    schedule = builder.AddSystem(
        PrioritySchedule(
            np.zeros((len(dims), len(dims))), (), activation_dims=dims, ramps=lwr11_ramps(scenario)
        )
    )
    schedule.set_name("activation_schedule")
    Connect(
        builder, schedule.get_activations_output_port(), controller.get_activations_input_port()
    )
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "activations": LogVectorOutput(schedule.get_activations_output_port(), builder, period),
    }
    _add_run_loggers(builder, controller, "sot", period, loggers)
    references = {}
    for name, circle in (("ee", scenario.ee_circle), ("elbow", scenario.elbow_circle)):
        source = builder.AddSystem(
            CircleSource(
                _vector(circle.center, 3, f"{name}_circle.center"),
                circle.radius,
                frequency=circle.frequency / scenario.time_scale,
                phase=circle.phase,
            )
        )
        source.set_name(f"{name}_circle")
        for kind in ("position", "velocity", "acceleration"):
            Connect(
                builder, source.GetOutputPort(kind), controller.get_reference_input_port(name, kind)
            )
        loggers[f"{name}.desired"] = LogVectorOutput(
            source.GetOutputPort("position"), builder, period
        )
        references[name] = source
    shoulder = builder.AddSystem(
        ConstantVectorSource(_vector(scenario.shoulder_target, 3, "shoulder_target"))
    )
    shoulder.set_name("shoulder_target")
    Connect(builder, shoulder.get_output_port(), controller.get_reference_input_port("shoulder"))
    loggers["shoulder.desired"] = LogVectorOutput(shoulder.get_output_port(), builder, period)
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger

        extra = {"activations": sum(dims), **{f"{n}_error": 3 for n in LWR11_TASKS}}
        rerun = AddRerunLogger(
            builder,
            plant,
            sim.scene_graph,
            path=rerun_path,
            extra_ports=extra,
            **scenario.logger.rerun_options(),
        )
        Connect(builder, controller.get_torque_output_port(), rerun.get_torque_input_port())
        Connect(builder, schedule.get_activations_output_port(), rerun.GetInputPort("activations"))
        for name in LWR11_TASKS:
            Connect(
                builder, controller.get_error_output_port(name), rerun.GetInputPort(f"{name}_error")
            )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("lwr11_extended_sot")
    q0 = (
        _vector(scenario.initial_q, plant.num_positions(), "initial_q")
        if scenario.initial_q
        else sim.default_q
    )
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0,
        info={"ramps": lwr11_ramps(scenario)},
    )


def lwr11_phases(scenario: Lwr11ExtendedSotScenario, duration: float) -> list[tuple[float, float]]:
    """The constant-activation phases [t_a, t_b] between ramps (times scaled)."""
    ramps = lwr11_ramps(scenario)
    edges = sorted({0.0, duration, *(t for r in ramps for t in (r.t1, r.t2) if t < duration)})
    active = [(r.t1, r.t2) for r in ramps]
    phases = []
    for a, b in zip(edges[:-1], edges[1:]):
        if not any(t1 < b and a < t2 for t1, t2 in active):  # no ramp running inside
            phases.append((a, b))
    return phases


def lwr11_metrics(built, scenario: Lwr11ExtendedSotScenario, root_context) -> dict:
    """Per constant phase: RMS error per task and axis; torque continuity; hand-over ratios.

    ``phase<k>.<task>.<axis>_rms`` is the RMS of the error over the phase without its first
    ``phase_skip`` seconds (the transient after a ramp). ``handover.*`` is the ratio of an
    error RMS after a deactivation to before it (< 1: the dimension went to the next task).
    Torque continuity: the peak |Δu|/Δt inside ramps and outside them (after 0.5 s).
    """
    t, _ = _log(built, "state", root_context)
    duration = float(t[-1])
    phases = lwr11_phases(scenario, duration)
    errors = {name: _log(built, f"sot.{name}.error", root_context)[1] for name in LWR11_TASKS}
    skip = scenario.phase_skip * scenario.time_scale
    metrics = Metrics(phases=[list(p) for p in phases])
    rms = {}
    for k, (a, b) in enumerate(phases):
        window = (t >= min(a + skip, 0.5 * (a + b))) & (t <= b)
        for name in LWR11_TASKS:
            for axis, i in _AXIS_INDEX.items():
                value = float(np.sqrt(np.mean(errors[name][i, window] ** 2)))
                rms[(k, name, axis)] = value
                metrics[f"phase{k}.{name}.{axis}_rms"] = value
    # Hand-over: for each ramp to 0, the next task's same-axis error before vs after.
    for ramp in built.info["ramps"]:
        if ramp.target != 0.0:
            continue
        task_index, axis_index = divmod(ramp.index, 3)
        if task_index + 1 >= len(LWR11_TASKS):
            continue
        axis = "xyz"[axis_index]
        before = max((k for k, (a, b) in enumerate(phases) if b <= ramp.t1 + 1e-9), default=None)
        after = min((k for k, (a, b) in enumerate(phases) if a >= ramp.t2 - 1e-9), default=None)
        if before is None or after is None:
            continue
        own, nxt = LWR11_TASKS[task_index], LWR11_TASKS[task_index + 1]
        ratio = rms[(after, nxt, axis)] / max(rms[(before, nxt, axis)], 1e-12)
        metrics[f"handover.{own}_{axis}_to_{nxt}_{axis}"] = ratio
        metrics[f"handover.{own}_{axis}_own_after_over_before"] = rms[(after, own, axis)] / max(
            rms[(before, own, axis)], 1e-12
        )
    _, u = _log(built, "sot.torque", root_context)
    rate = _torque_rate(t, u)
    mid = 0.5 * (t[1:] + t[:-1])
    in_ramp = np.zeros(mid.size, dtype=bool)
    for ramp in built.info["ramps"]:
        in_ramp |= (mid >= ramp.t1) & (mid <= ramp.t2)
    settled = mid > 0.5
    needs = "samples inside an activation ramp"
    metrics.window("torque_rate_max_in_ramps", rate[in_ramp], np.max, needs)
    needs = "samples after 0.5 s outside the activation ramps"
    metrics.window("torque_rate_max_outside", rate[settled & ~in_ramp], np.max, needs)
    step = np.abs(np.diff(u, axis=1))[:, settled].ravel()
    metrics.window("torque_step_max", step, np.max, "samples after 0.5 s")
    # Boundedness: the commanded torque against the plant's effort limits (which a discrete
    # plant clamps to), and the peak rate after the initial transient [N·m], [N·m/s].
    limits = built.plant.GetEffortUpperLimits()
    metrics["peak_torque"] = float(np.abs(u).max())
    metrics["peak_torque_over_effort_limit"] = float(np.max(np.abs(u).max(axis=1) / limits))
    metrics.window("torque_rate_max", rate[settled], np.max, "samples after 0.5 s")
    metrics["time_of_peak_torque"] = float(t[np.argmax(np.max(np.abs(u) / limits[:, None], 0))])
    return metrics


def lwr11_plots(built, scenario: Lwr11ExtendedSotScenario, root_context, out_dir: Path):
    """Fig. 4.4 (desired red, actual blue, x-y plane) and a Fig. 4.3-style schedule/error plot."""
    plt = _pyplot()
    paths = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
    for ax, name in zip(axes, LWR11_TASKS):
        t, desired = _log(built, f"{name}.desired", root_context)
        _, error = _log(built, f"sot.{name}.error", root_context)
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
    t, a = _log(built, "activations", root_context)
    for k, (name, style) in enumerate((("ee", "-"), ("elbow", "--"))):
        axes[0].plot(t, a[3 * k], "r" + style, label=f"{name} x")
        axes[0].plot(t, a[3 * k + 1], "b" + style, label=f"{name} y")
    axes[0].set_ylabel("activation (Fig. 4.3)")
    axes[0].legend(fontsize=7, ncol=4)
    for row, name in enumerate(LWR11_TASKS, start=1):
        t, e = _log(built, f"sot.{name}.error", root_context)
        axes[row].plot(t, e[0], "r-", lw=0.8, label="x")
        axes[row].plot(t, e[1], "b-", lw=0.8, label="y")
        axes[row].plot(t, e[2], "k-", lw=0.5, label="z")
        axes[row].set_ylabel(f"{name} error [m]")
        axes[row].legend(fontsize=7, ncol=3)
    t, u = _log(built, "sot.torque", root_context)
    axes[4].plot(t, u.T, lw=0.6)
    axes[4].set_ylabel("τ [N·m]")
    axes[4].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        for ramp in built.info["ramps"]:
            ax.axvspan(ramp.t1, ramp.t2, color="0.9")
    fig.tight_layout()
    path = Path(out_dir) / "extended_sot_schedule.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    paths.append(path)
    return paths


# =============================================================================================


#: How the chapter-4 metrics are compared (primo.diagrams.metric_spec). Projector residuals (≈
# 1e-16)
#: are covered by the absolute 1e-9; settle times are threshold crossings on the 1 ms log,
#: compared to one logger sample.
PLANAR2_METRIC_SPECS = (
    MetricSpec("beta_star", "1", "both", "β of W_β nearest the oblique projector (eq. 4.23)"),
    MetricSpec("idempotence_defect_mid", "1", "both", "max |H H − H| for 0 < α < 1 (expected ≠ 0)"),
    MetricSpec("obl_asymmetry_mid", "1", "both", "max |H − Hᵀ| of H_α,∠, 0 < α < 1 (≠ 0)"),
    MetricSpec("*", "1", "higher", "a residual of eqs. 4.18–4.23 (≈ 0)"),
)
PLANAR4_METRIC_SPECS = (
    Exact("*.hits_joint_limits", "bool", "higher", "some |q| reached the ±π limit"),
    Exact("*.torque_clamped", "bool", "higher", "the plant clamped a torque"),
    MetricSpec("*coupling*", "m/s²", "higher", "‖J_j M⁻¹ N'_i τ_i‖ of one task on another"),
    MetricSpec("*.own_*_max", "m/s²", "both", "a task's own acceleration peak"),
    MetricSpec("*.settle_time*", "s", "higher", "‖e‖ stays below settle_tolerance", atol=1e-3),
    MetricSpec("*.final_error_*", "m", "higher", "‖e‖ at the end"),
    MetricSpec("*.max_abs_q", "rad", "both", "max |q|"),
    MetricSpec("*.joint_limit_margin", "rad", "lower", "π − max |q|"),
    MetricSpec("*.peak_joint_speed", "rad/s", "higher", "max ‖q̇‖"),
    MetricSpec("*.peak_torque", "N·m", "higher", "max |τ| commanded"),
)
LWR_SWAP_METRIC_SPECS = (
    MetricSpec("*.C.error_*", "rad", "higher", "posture task error ‖e_C‖"),
    MetricSpec("*.error_*", "m", "higher", "end-effector (A) or elbow (B) error ‖e‖"),
    MetricSpec("*joint_speed", "rad/s", "higher", "‖q̇‖ (peak, final)"),
    MetricSpec("*.peak_torque_rate", "N·m/s", "higher", "max |τ̇| through the swap"),
)
LWR11_METRIC_SPECS = (
    MetricSpec("phase*_rms", "m", "higher", "a task axis' RMS error over a constant phase"),
    MetricSpec("handover.*", "1", "both", "error RMS after / before a deactivation"),
    MetricSpec("peak_torque", "N·m", "higher", "max |τ|"),
    MetricSpec("peak_torque_over_effort_limit", "1", "higher", "max |τ_j| / τ_max,j"),
    MetricSpec("time_of_peak_torque", "s", "both", "when the peak |τ|/τ_max occurs", atol=1e-3),
    MetricSpec("torque_rate_max*", "N·m/s", "higher", "peak |Δu|/Δt (in / outside ramps)"),
    MetricSpec("torque_step_max", "N·m", "higher", "peak |Δu| between samples"),
)


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    return {
        "planar2_shaping": ScenarioEntry(
            schema=Planar2ShapingScenario,
            filename="planar2_shaping.yaml",
            build=MakePlanar2ShapingDiagram,
            metrics=planar2_metrics,
            metric_specs=PLANAR2_METRIC_SPECS,
            plots=planar2_plots,
            description="projection shaping H_α,⊥, H_α,∠, H^W_β on planar2 (sec. 4.2, Fig. 4.1)",
        ),
        "planar4_ghc": ScenarioEntry(
            schema=Planar4GhcScenario,
            filename="planar4_ghc.yaml",
            build=MakePlanar4GhcDiagram,
            metrics=planar4_metrics,
            metric_specs=PLANAR4_METRIC_SPECS,
            plots=planar4_plots,
            description="GHC vs DynGHC, α_AB ∈ {0, 0.5, 1}, planar4 (sec. 4.4.4, Fig. 4.7)",
        ),
        "lwr_priority_swap": ScenarioEntry(
            schema=LwrPrioritySwapScenario,
            filename="lwr_priority_swap.yaml",
            build=MakeLwrPrioritySwapDiagram,
            metrics=lwr_metrics,
            metric_specs=LWR_SWAP_METRIC_SPECS,
            plots=lwr_plots,
            description="LWR swaps A ▷ B → B ▷ A in 0.1/1/4 s, DynGHC vs GHC (Fig. 4.8)",
        ),
        "lwr11_extended_sot": ScenarioEntry(
            schema=Lwr11ExtendedSotScenario,
            filename="lwr11_extended_sot.yaml",
            build=MakeLwr11ExtendedSotDiagram,
            metrics=lwr11_metrics,
            metric_specs=LWR11_METRIC_SPECS,
            plots=lwr11_plots,
            description="extended SoT with per-dimension deactivation on lwr11 (Figs. 4.3-4.4)",
        ),
    }


SCENARIOS = _scenarios()
