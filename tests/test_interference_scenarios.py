"""The ch. 4 experiments (planar2 shaping, planar4 GHC vs DynGHC, LWR swap, lwr11 SoT) and maps."""

import json

import numpy as np
import pytest

from primo.analysis.linearization import AnalyzeStability, RunLinearize
from primo.analysis.stability_map import closed_form_A, run_stability_map
from primo.diagrams.interference.equilibria import planar4_target_equilibrium
from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.simulate import RunSimulation, SimulateBuilt
from primo.diagrams.validation import ValidateScenario
from primo.systems.core.errors import ConfigError


def _run(name, overrides=(), duration=None):
    entry = get_scenario(name)
    scenario = load_scenario(name, overrides)
    if duration is not None:
        scenario.duration = duration
    built = entry.build(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    return entry.metrics(built, scenario, simulator.get_context()), built, scenario, simulator


def test_planar2_shaping_reproduces_fig_4_1(tmp_path):
    """Sec. 4.2: J_x, J_y as printed; eqs. 4.18-4.23 hold; β = −0.17 ≈ the oblique projector."""
    metrics = RunSimulation("planar2_shaping", out=tmp_path, progress=False, quiet=True)
    np.testing.assert_allclose(metrics["J_x"], [-1.22, -0.97], atol=6e-3)
    np.testing.assert_allclose(metrics["J_y"], [1.22, 0.26], atol=6e-3)
    for key in (
        "alpha1_is_identity",
        "alpha0_perp_vs_orthogonal",
        "alpha0_obl_keeps_Jx",
        "alpha0_obl_kills_Jy",
        "eq4_22_vs_eq4_3",
        "perp_asymmetry",
        "idempotence_defect_ends",
        "beta1_vs_perp",
        "beta_star_vs_obl",
    ):
        assert metrics[key] < 1e-12, key
    assert metrics["idempotence_defect_mid"] > 1e-2  # shaped, not a projector, for 0 < α < 1
    assert metrics["obl_asymmetry_mid"] > 1e-2  # oblique interpolation is not symmetric
    # exact: β* = −J_x2 J_y2 / (J_x1 J_y1) = −(−0.9659 · 0.2588) / (−1.2247²) = −1/6; the
    # thesis' rounded Jacobian gives −0.169, printed as −0.17
    assert metrics["beta_star"] == pytest.approx(-1.0 / 6.0, abs=1e-12)
    assert metrics["beta_last_vs_obl"] < 2e-2  # the printed β = −0.17 (0.013 from −1/6)
    # α = 0, oblique (eq. 4.22): τ = a J_xᵀ + b J_yᵀ (a 2 × 2 solve, independent of the
    # projector code); H keeps a J_xᵀ and N the J_y part b J_yᵀ, not the orthogonal complement.
    tau = np.array([0.1, -0.6])
    J_x, J_y = np.asarray(metrics["J_x"]), np.asarray(metrics["J_y"])
    a, b = np.linalg.solve(np.column_stack([J_x, J_y]), tau)
    np.testing.assert_allclose(metrics["H_obl_alpha0_tau"], a * J_x, atol=1e-12)
    np.testing.assert_allclose(metrics["N_obl_alpha0_tau"], b * J_y, atol=1e-12)
    assert (tmp_path / "projection_shaping.png").exists()
    assert (tmp_path / "recording.rrd").exists()


def test_planar4_short_run_coupling_claims():
    """Fig. 4.7 at the start: DynGHC strict coupling ≈ 0, GHC's is large (0.3 s, α_AB ∈ {0, 1})."""
    metrics, *_ = _run("planar4_ghc", ["alphas=[0.0, 1.0]"], duration=0.3)
    assert metrics["dynghc.strict_lower_to_higher_coupling_max"] < 1e-9
    assert metrics["ghc_a100.coupling_A_to_B_start"] > 1000.0  # thesis: > 1000 m/s²
    assert metrics["ghc_a000.coupling_B_to_A_start"] > 100.0  # thesis: > 300 m/s² (ours: 104)
    # the allowed direction (higher → lower) is coupled for both weightings
    assert metrics["dynghc_a000.coupling_A_to_B_max"] > 10.0
    for label in ("dynghc_a000", "dynghc_a100", "ghc_a000", "ghc_a100"):
        assert not metrics[f"{label}.torque_clamped"], label  # ~1500 N·m < the 1e4 N·m limit


@pytest.mark.slow
def test_planar4_full_fig_4_7(tmp_path):
    """Full 3 s, six runs: strict DynGHC ≈ 0 throughout; DynGHC settles faster in every case."""
    metrics = RunSimulation("planar4_ghc", out=tmp_path, progress=False, quiet=True)
    assert metrics["dynghc.strict_lower_to_higher_coupling_max"] < 1e-9
    for alpha in ("000", "050", "100"):
        assert metrics[f"dynghc_a{alpha}.settle_time"] < metrics[f"ghc_a{alpha}.settle_time"]
        assert metrics[f"dynghc_a{alpha}.final_error_A"] < 1e-6
        hits = metrics[f"ghc_a{alpha}.hits_joint_limits"]
        assert hits == (metrics[f"ghc_a{alpha}.max_abs_q"] >= np.pi - 1e-3)
        for weighting in ("dynghc", "ghc"):
            assert not metrics[f"{weighting}_a{alpha}.torque_clamped"]  # no saturated start
    assert (tmp_path / "ghc_vs_dynghc.png").exists()
    assert (tmp_path / "recording.rrd").exists()


@pytest.mark.parametrize(("weighting", "alpha"), [("dynghc", 0.0), ("ghc", 0.5), ("dynghc", 0.7)])
def test_planar4_linearize_matches_closed_form(weighting, alpha):
    """Drake's Linearize at the target equilibrium equals the closed-form A (1e-6 relative)."""
    scenario = load_scenario(
        "planar4_ghc", [f"linearize_weighting={weighting}", f"linearize_alpha={alpha}"]
    )
    built = get_scenario("planar4_ghc").build(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context)
    A = closed_form_A(scenario, weighting, alpha)
    np.testing.assert_allclose(report.A, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    assert report.max_derivative_at_equilibrium < 1e-9


def test_strict_dynghc_higher_task_poles_are_the_pd_poles():
    """DynGHC, A ▷ B: A's error dynamics ë + D ė + K e = 0 give λ = −10 ± 10i in the spectrum."""
    scenario = load_scenario("planar4_ghc")
    eigenvalues = np.linalg.eigvals(closed_form_A(scenario, "dynghc", 0.0))
    for target in (-10 + 10j, -10 - 10j):
        assert np.min(np.abs(eigenvalues - target)) < 1e-6


def test_stability_map_writes_sweep(tmp_path):
    """`primo analyze stability-map planar4`: both curves negative, files written."""
    result = run_stability_map("planar4", out=tmp_path, alphas=3, quiet=True)
    assert result["alphas"] == [0.0, 0.5, 1.0]
    assert max(result["dynghc"]) < 0 and max(result["ghc"]) < 0
    assert min(result["dynghc"]) < min(result["ghc"])  # DynGHC converges faster
    data = json.loads((tmp_path / "stability_map.json").read_text())
    assert len(data["eigenvalues"]["ghc"]) == 3
    assert (tmp_path / "stability_map.png").exists()
    with pytest.raises(ConfigError):
        run_stability_map("lwr", out=tmp_path, quiet=True)


@pytest.mark.parametrize("weighting", ["dynghc", "ghc"])
def test_lwr_linearize_at_equilibrium(tmp_path, weighting):
    """`primo linearize lwr_priority_swap` works for DynGHC and GHC: stable, ẋ = 0 there."""
    report = RunLinearize(
        "lwr_priority_swap",
        overrides=[f"linearize_weighting={weighting}"],
        out=tmp_path,
        quiet=True,
    )
    assert report.stable
    assert report.max_derivative_at_equilibrium < 1e-9
    assert report.margin == pytest.approx(-5.0, abs=1e-4)  # the posture's −D/2 (K = 25, D = 10)


def test_lwr_short_swap():
    """A 0.1 s swap: before it A is reached, after it B is reached and A has given way."""
    metrics, built, *_ = _run(
        "lwr_priority_swap",
        ["transition_durations=[0.1]", "settle_duration=0.2", "transition_start=0.2"],
        duration=1.2,
    )
    for weighting in ("dynghc", "ghc"):
        label = f"{weighting}_T0100ms"
        assert metrics[f"{label}.A.error_before"] < 1e-3
        assert metrics[f"{label}.B.error_before"] > 0.1
        assert metrics[f"{label}.B.error_final"] < 0.02
        assert metrics[f"{label}.A.error_final"] > 0.1
        assert np.isfinite(metrics[f"{label}.peak_torque_rate"])


@pytest.mark.slow
def test_lwr_full_fig_4_8(tmp_path):
    """Full 5.5 s: the swap is done in every run and DynGHC moves less than GHC (1 s, 4 s)."""
    metrics = RunSimulation("lwr_priority_swap", out=tmp_path, progress=False, quiet=True)
    for duration in ("0100", "1000", "4000"):
        for weighting in ("dynghc", "ghc"):
            assert metrics[f"{weighting}_T{duration}ms.B.error_final"] < 1e-3
    for duration in ("1000", "4000"):
        assert (
            metrics[f"dynghc_T{duration}ms.peak_joint_speed"]
            < metrics[f"ghc_T{duration}ms.peak_joint_speed"]
        )
    assert (tmp_path / "priority_swap.png").exists()


def test_lwr11_compressed_handover_and_continuous_torque():
    """Compressed Fig. 4.3 (×0.1): ee x, y go to the elbow; torque within the effort limits."""
    metrics, *_ = _run("lwr11_extended_sot", ["time_scale=0.1"], duration=2.6)
    assert metrics["handover.ee_x_to_elbow_x"] < 0.8  # the elbow's x error drops (0.60)
    assert metrics["handover.ee_y_to_elbow_y"] < 0.8  # and its y error (0.53)
    assert metrics["handover.ee_x_own_after_over_before"] > 2.0  # the end-effector gives x up
    # no torque jump from the activation ramps: not steeper than during plain tracking
    assert metrics["torque_rate_max_in_ramps"] <= 1.5 * metrics["torque_rate_max_outside"]
    # bounded: |τ_k| within 1.2 × effort limit k (0.94; undamped: 1.9), rate (3.6e4 N·m/s)
    assert metrics["peak_torque_over_effort_limit"] < 1.2
    assert metrics["torque_rate_max"] < 5e4


@pytest.mark.slow
def test_lwr11_full_fig_4_4(tmp_path):
    """Full 70 s: deactivations hand their dimension to the next task; τ stays bounded."""
    metrics = RunSimulation("lwr11_extended_sot", out=tmp_path, progress=False, quiet=True)
    assert metrics["handover.ee_x_to_elbow_x"] < 0.8  # measured 0.67
    assert metrics["handover.ee_y_to_elbow_y"] < 0.5  # 0.11
    assert metrics["handover.elbow_y_to_shoulder_y"] < 0.5  # 0.003
    assert metrics["torque_rate_max_in_ramps"] <= 1.5 * metrics["torque_rate_max_outside"]
    # bounded over all 70 s (undamped: 5e10 N·m): |τ_k| ≤ 1.2 × its effort limit (1.08, the
    # first instants from the home pose), rate after 0.5 s < 2e4 N·m/s (6.9e3)
    assert metrics["peak_torque_over_effort_limit"] < 1.2
    assert metrics["torque_rate_max"] < 2e4
    assert (tmp_path / "extended_sot_xy.png").exists()


def test_static_scenarios_have_no_linearization():
    """planar2_shaping and lwr11_extended_sot refuse a linearization build with ConfigError."""
    for name in ("planar2_shaping", "lwr11_extended_sot"):
        with pytest.raises(ConfigError, match="linearization"):
            get_scenario(name).build(load_scenario(name), linearization=True)


# -- planar4_ghc: a mass error in the controller's model ------------------------------------

_PLANAR4_ONE_RUN = ["alphas=[0.0]", "weightings=[dynghc]", "logger.rerun=false"]
_LINK = 0.5  # planar4 link length [m]
_SPHERE_RADIUS = 0.01  # planar4 point-mass sphere radius [m]
_G = 9.81  # [m/s²]


def _planar4_com_jacobians(q: np.ndarray) -> np.ndarray:
    """∂p_i/∂q (y, z rows) of the 4 link midpoints, closed form (module primo.models.planar) [m]."""
    phi = np.cumsum(q)
    d_dphi = np.stack([-np.cos(phi), -np.sin(phi)])  # d/dφ of the direction (−sin φ, cos φ)
    J = np.zeros((4, 2, 4))
    for i in range(4):
        for j in range(i + 1):
            J[i, :, j] = _LINK * (d_dphi[:, j:i].sum(axis=1) + 0.5 * d_dphi[:, i])
    return J


def _planar4_mass_matrix(q: np.ndarray, masses) -> np.ndarray:
    """M(q) of point masses m_i at the link midpoints plus their spheres' 2/5 m r² [kg·m²]."""
    J = _planar4_com_jacobians(q)
    M = np.zeros((4, 4))
    for i, m in enumerate(masses):
        a = (np.arange(4) <= i).astype(float)  # link i turns at q̇_1 + … + q̇_i
        M += m * J[i].T @ J[i] + 0.4 * m * _SPHERE_RADIUS**2 * np.outer(a, a)
    return M


def _planar4_gravity_compensation(q: np.ndarray, masses) -> np.ndarray:
    """−τ_g(q) = Σ_i m_i g ∂z_i/∂q, the torque that holds the point masses [N·m]."""
    J = _planar4_com_jacobians(q)
    return sum(m * _G * J[i, 1] for i, m in enumerate(masses))


def _planar4_built(errors):
    scenario = load_scenario("planar4_ghc", [*_PLANAR4_ONE_RUN, f"controller_mass_error={errors}"])
    return get_scenario("planar4_ghc").build(scenario), scenario


def test_planar4_controller_mass_error_scales_only_the_controller_model():
    """m_ctrl,i = (1 + e_i) m_i in the controller's model; the simulated plant keeps m_i = 3 kg."""
    errors = [0.2, -0.2, 0.1, -0.05]
    built, _ = _planar4_built(errors)
    (controller,) = built.controllers.values()
    ctrl_plant = controller.float_plant()
    ctrl_context = ctrl_plant.CreateDefaultContext()  # as the controller makes its own
    root = built.diagram.CreateDefaultContext()
    plant_context = built.plant.GetMyContextFromRoot(root)
    (instance,) = built.instances.values()
    for i, e in enumerate(errors):
        body = ctrl_plant.GetBodyByName(f"link{i + 1}")
        assert body.default_mass() == pytest.approx((1 + e) * 3.0, abs=1e-12)
        assert body.get_mass(ctrl_context) == pytest.approx((1 + e) * 3.0, abs=1e-12)
        true_body = built.plant.GetBodyByName(f"link{i + 1}", instance)
        assert true_body.get_mass(plant_context) == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_allclose(built.controller_masses, 3.0 * (1 + np.array(errors)), atol=1e-12)
    # one value: every link
    built, _ = _planar4_built([0.2])
    (controller,) = built.controllers.values()
    masses = [
        controller.float_plant().GetBodyByName(f"link{i}").default_mass() for i in (1, 2, 3, 4)
    ]
    np.testing.assert_allclose(masses, [3.6] * 4, atol=1e-12)


def test_planar4_controller_mass_matrix_with_and_without_error():
    """The controller's M(q): the plant's at e = 0, the point-mass M(q) of (1 + e) m at e ≠ 0."""
    q = np.array([0.3, -0.7, 1.1, 0.4])  # [rad]
    for errors in ([], [0.0], [0.2, -0.2, 0.2, -0.2]):
        built, _ = _planar4_built(errors)
        (controller,) = built.controllers.values()
        (instance,) = built.instances.values()
        ctrl_plant = controller.float_plant()
        ctrl_context = ctrl_plant.CreateDefaultContext()
        ctrl_plant.SetPositions(ctrl_context, q)
        M_ctrl = ctrl_plant.CalcMassMatrix(ctrl_context)
        plant_context = built.plant.CreateDefaultContext()
        built.plant.SetPositions(plant_context, instance, q)
        M_true = built.plant.CalcMassMatrix(plant_context)[:4, :4]
        masses = 3.0 * (1 + np.broadcast_to(np.asarray(errors or [0.0]), (4,)))
        np.testing.assert_allclose(M_ctrl, _planar4_mass_matrix(q, masses), rtol=0, atol=1e-12)
        if not any(errors):
            np.testing.assert_allclose(M_ctrl, M_true, rtol=0, atol=1e-12)
        else:
            assert np.abs(M_ctrl - M_true).max() > 0.1


def test_planar4_controller_holds_its_model_gravity_at_the_target():
    """At rest on both targets the commanded torque is the erroneous model's g(q) (1e-12 rel.)."""
    errors = [0.2, -0.2, 0.2, -0.2]
    built, scenario = _planar4_built(errors)
    q_star = planar4_target_equilibrium(scenario)
    (controller,) = built.controllers.values()
    (instance,) = built.instances.values()
    root = built.diagram.CreateDefaultContext()
    built.plant.SetPositions(built.plant.GetMyContextFromRoot(root), instance, q_star)
    tau = controller.get_torque_output_port().Eval(controller.GetMyContextFromRoot(root))
    expected = _planar4_gravity_compensation(q_star, 3.0 * (1 + np.array(errors)))
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    true = _planar4_gravity_compensation(q_star, [3.0] * 4)
    assert np.abs(tau - true).max() > 1.0  # [N·m]: the error reaches the torque


def test_planar4_controller_mass_error_changes_the_final_error():
    """A +20 % controller mass error leaves a different final task error than the true model."""
    finals = {}
    for errors in ([], [0.2]):
        metrics, *_ = _run(
            "planar4_ghc", [*_PLANAR4_ONE_RUN, f"controller_mass_error={errors}"], duration=0.5
        )
        finals[str(errors)] = (
            metrics["dynghc_a000.final_error_A"],
            metrics["dynghc_a000.final_error_B"],
        )
    nominal, perturbed = finals["[]"], finals["[0.2]"]
    assert np.all(np.isfinite(perturbed))
    assert max(abs(a - b) for a, b in zip(nominal, perturbed)) > 1e-3  # [m] (measured 1e-2)


@pytest.mark.parametrize(
    "errors", [[-1.0], [0.1, -1.5, 0.0, 0.0], [0.1, 0.2], [0.1] * 5, [float("nan")], [float("inf")]]
)
def test_planar4_bad_controller_mass_error_raises(errors):
    """Values ≤ −1, non-finite values or a length other than 1 or 4 raise ConfigError naming it."""
    scenario = load_scenario("planar4_ghc", _PLANAR4_ONE_RUN)
    scenario.controller_mass_error = errors
    with pytest.raises(ConfigError, match="controller_mass_error") as raised:
        get_scenario("planar4_ghc").build(scenario)
    assert raised.value.key == "controller_mass_error"
    if not np.all(np.isfinite(errors)):  # the scenario check refuses it before any build
        with pytest.raises(ConfigError, match="controller_mass_error"):
            ValidateScenario(scenario)


def test_planar4_controller_mass_error_has_no_linearization():
    """A non-zero mass error refuses the linearization build (the target is no equilibrium)."""
    scenario = load_scenario("planar4_ghc", ["controller_mass_error=[0.2]"])
    with pytest.raises(ConfigError, match="controller_mass_error"):
        get_scenario("planar4_ghc").build(scenario, linearization=True)
