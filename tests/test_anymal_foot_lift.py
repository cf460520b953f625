"""ANYmal lifts one foot and puts it back (issue 16 item 2): the schedule and the closed loop.

The schedule (:mod:`primo.systems.sources.contact_schedule`) against independent formulas (eq.
4.35 written out, static balance solved here, finite differences); the closed loop
(:mod:`primo.diagrams.anymal.foot_lift`) on a shortened schedule, faded against the hard
switch; bad schedule input.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from primo.analysis.linearization import AnalyzeStability, FiniteDifferenceA, RunLinearize
from primo.diagrams.anymal.foot_lift import (
    MakeAnymalFootLiftDiagram,
    MakeAnymalFootLiftLinearizationDiagram,
)
from primo.diagrams.anymal.metrics import foot_lift_metrics
from primo.diagrams.anymal.shaped_linearization import stance_forces
from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.signals import log_arrays
from primo.systems.core.errors import ConfigError
from primo.systems.sources.contact_schedule import (
    ContactSchedule,
    FootLiftSchedule,
    StanceGeometry,
    lift_bump,
)

FEET = np.array([[0.37, 0.2, 0.03], [0.37, -0.2, 0.03], [-0.37, 0.2, 0.03], [-0.37, -0.2, 0.03]])
WEIGHT = 300.0  # [N]


def _geometry(fraction: float = 0.6) -> StanceGeometry:
    c1 = fraction * FEET[1:, :2].mean(axis=0)  # toward the centroid of RF, LH, RH [m]
    return StanceGeometry(
        foot_names=("LF", "RF", "LH", "RH"),
        p_feet_W=FEET,
        com_W=np.zeros(2),
        com_shifted_W=c1,
        weight=WEIGHT,
        p_torso_W=np.array([0.0, 0.0, 0.49]),
        torso_shift_W=np.append(1.2 * c1, 0.0),
        p_swing_W=FEET[0] + [0.0, 0.0, 0.05],
        com_height=0.45,
        gravity=9.81,
    )


def _schedule(mode: str = "faded", **changes) -> ContactSchedule:
    return ContactSchedule(FootLiftSchedule(mode=mode, **changes), _geometry())


def test_swap_follows_eq_4_35_and_eq_4_36():
    """α_{0,1}(t) = 0.5 − 0.5 cos(π (t − t1)/(t2 − t1)) after t1 and mirrored before t_td."""
    system = _schedule()
    s = system.schedule
    for u in (0.0, 0.1, 0.25, 0.5, 0.8, 1.0):
        t = s.release + u * s.swap_duration
        expected = 0.5 - 0.5 * np.cos(np.pi * u)  # eq. 4.35 written out
        Psi = system.values(t).priorities
        assert Psi[0, 1] == pytest.approx(expected, abs=1e-12)
        assert Psi[1, 0] == pytest.approx(1.0 - expected, abs=1e-12)  # eq. 4.36
        t_down = s.touchdown - s.swap_duration + u * s.swap_duration
        Psi = system.values(t_down - 1e-12 if u == 1.0 else t_down).priorities
        assert Psi[0, 1] == pytest.approx(1.0 - expected, abs=1e-9)
    Psi = system.values(0.5 * (s.release + s.touchdown)).priorities
    np.testing.assert_array_equal(Psi, [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    hard = _schedule("hard").values(s.release + 0.5 * s.swap_duration).priorities
    np.testing.assert_array_equal(hard, [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])


def test_psi_in_unit_interval_and_continuous_but_for_the_insertion():
    """Ψ ∈ [0, 1]; α_{0,1} is continuous; α_{·,0} steps only at t1 and t_td (insertion/removal)."""
    system = _schedule()
    s = system.schedule
    t = np.arange(0.0, s.end + 0.1, 5e-4)
    Psi = np.array([system.values(tk).priorities for tk in t])
    assert Psi.min() >= 0.0 and Psi.max() <= 1.0
    step = np.abs(np.diff(Psi, axis=0))
    assert step[:, 0, 1].max() < 1e-2  # max slope π/(2 T_s) · 5e-4 s ≈ 5.2e-3
    assert step[:, 1, 0].max() == pytest.approx(1.0)  # the torso goes below the inserted task
    jumps = t[1:][step.max(axis=(1, 2)) > 1e-2]
    np.testing.assert_allclose(jumps, [s.release, s.touchdown], atol=5e-4)


def test_forces_balance_the_planned_motion_and_fade_continuously():
    """Σ f = m g, Σ f (p − z) = 0 about z = c − (z_c/g) c̈ (finite differences), f ≥ 0.

    Faded: the lifting foot's force falls to λ_r f⁽⁴⁾ at t1 (0 for λ_r = 0); hard: f⁽⁴⁾ steps to 0.
    """
    geometry = _geometry()
    system = _schedule()
    s = system.schedule
    rng = np.random.default_rng(7)
    for t in rng.uniform(0.0, s.end, 40):
        f = system.values(t).contact_force_desired
        h = 1e-4
        c = [
            geometry.com_W
            + (system.values(tk).torso[0][:2] - geometry.p_torso_W[:2])
            / geometry.torso_shift_W[:2]
            * (geometry.com_shifted_W - geometry.com_W)
            for tk in (t - h, t, t + h)
        ]
        z = c[1] - geometry.com_height / geometry.gravity * (c[0] - 2 * c[1] + c[2]) / h**2
        assert f.min() >= 0.0
        assert f.sum() == pytest.approx(WEIGHT, rel=1e-12)
        np.testing.assert_allclose(f @ (FEET[:, :2] - z), 0.0, atol=1e-3)  # [N·m]
    # At t1 the CoM is at rest on c1: f⁽⁴⁾ is the min-norm solution of the 3 balance equations.
    A = np.vstack([np.ones(4), (FEET[:, :2] - geometry.com_shifted_W).T])
    f4 = np.linalg.pinv(A) @ [WEIGHT, 0.0, 0.0]
    before = system.values(s.release - 1e-6).contact_force_desired
    assert before[0] == pytest.approx(s.release_share * f4[0], abs=1e-4)  # c̈(t1 − 1 µs) ≠ 0
    to_zero = _schedule(release_share=0.0).values(s.release - 1e-6).contact_force_desired
    assert to_zero[0] < 1e-6 * WEIGHT
    hard = _schedule("hard")
    assert hard.values(s.release - 1e-6).contact_force_desired[0] == pytest.approx(f4[0], abs=1e-3)
    assert hard.values(s.release).contact_force_desired[0] == 0.0


def test_swing_reference_is_consistent():
    """b(u) = 64u³(1−u)³ peaks at 1; the swing p, v, a agree by central differences (1e-6)."""
    assert lift_bump(0.5)[0] == pytest.approx(1.0)
    system = _schedule()
    s = system.schedule
    rng = np.random.default_rng(3)
    h = 1e-5
    for t in rng.uniform(s.release, s.touchdown, 20):
        p, v, a = system.values(t).swing
        p_minus, v_minus, _ = system.values(t - h).swing
        p_plus, v_plus, _ = system.values(t + h).swing
        np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-6)
        np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, atol=1e-4)
    p_td, v_td, _ = system.values(s.touchdown).swing
    np.testing.assert_allclose(p_td, _geometry().p_swing_W - [0.0, 0.0, s.touchdown_depth])
    np.testing.assert_allclose(v_td, 0.0, atol=1e-12)
    peak = system.values(s.release + 0.5 * s.swing_duration).swing[0][2]
    assert peak - _geometry().p_swing_W[2] == pytest.approx(s.apex - 0.5 * s.touchdown_depth)


@pytest.mark.parametrize(
    "change, key",
    [
        ({"release": 0.2, "shift_start": 0.3}, "schedule.release"),
        ({"foot": "XX"}, "schedule.foot"),
        ({"apex": 0.0}, "schedule.apex"),
        ({"apex": -0.01}, "schedule.apex"),
        ({"swap_duration": 0.5}, "schedule.swap_duration"),
        ({"mode": "soft"}, "schedule.mode"),
    ],
)
def test_bad_schedule_raises_config_error_naming_the_key(change, key):
    """t1 < t0, an unknown foot, apex ≤ 0, a swap longer than half the swing, a bad mode."""
    with pytest.raises(ConfigError) as error:
        ContactSchedule(FootLiftSchedule(**change), _geometry(), key_prefix="schedule.")
    assert error.value.key == key


def test_bad_scenario_values_raise_through_the_builder():
    """The builder names the scenario key (unknown foot, P on the contact point, CoM outside)."""
    for override, key in (
        ("schedule.foot=LX", "schedule.foot"),
        ("swing_point_offset=0.0", "swing_point_offset"),
        ("com_shift_fraction=0.0", "com_shift_fraction"),
        ("schedule.release=0.2", "schedule.release"),
    ):
        scenario = load_scenario("anymal_foot_lift", [override])
        with pytest.raises(ConfigError) as error:
            MakeAnymalFootLiftDiagram(scenario)
        assert error.value.key == key
    with pytest.raises(ConfigError) as error:
        ContactSchedule(FootLiftSchedule(), _geometry(fraction=-2.0), geometry_key="com_shift")
    assert error.value.key == "com_shift"


def test_plan_puts_the_com_on_its_target_with_the_feet_in_place():
    """plan_stance: c₁ = c₀ + fraction (centroid of RF, LH, RH − c₀) to 5e-4 m, weight = m g.

    Two fixed-point corrections of the torso shift leave 1.1e-4 m (measured).
    """
    scenario = load_scenario("anymal_foot_lift", ["logger.rerun=false"])
    built = MakeAnymalFootLiftDiagram(scenario)
    g = built.geometry
    plant = built.plant
    context = plant.CreateDefaultContext()
    robot = [plant.GetModelInstanceByName("anymal")]
    assert g.weight == pytest.approx(plant.CalcTotalMass(context, robot) * 9.81, rel=1e-12)
    target = g.com_W + scenario.com_shift_fraction * (g.p_feet_W[1:, :2].mean(axis=0) - g.com_W)
    np.testing.assert_allclose(g.com_shifted_W, target, atol=5e-4)  # [m]
    assert np.linalg.norm(g.torso_shift_W[:2]) > np.linalg.norm(target - g.com_W)


# A shortened lift (0.9 s): a smaller CoM shift over 0.5 s, a 0.3 s swing, 0.05 s after touchdown.
SHORT = [
    "duration=0.9",
    "com_shift_fraction=0.4",
    "schedule.shift_start=0.05",
    "schedule.release=0.55",
    "schedule.swing_duration=0.3",
    "schedule.swap_duration=0.075",
    "schedule.load_duration=0.1",
    "schedule.return_duration=0.6",
    "schedule.apex=0.04",
    "logger.rerun=false",
]


def _run(mode: str):
    scenario = load_scenario("anymal_foot_lift", [*SHORT, f"schedule.mode={mode}"])
    built = MakeAnymalFootLiftDiagram(scenario)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    built.plant.SetPositions(built.plant.GetMyMutableContextFromRoot(context), built.initial_q)
    simulator.AdvanceTo(scenario.duration)
    return built, scenario, context, foot_lift_metrics(built, scenario, context)


@pytest.fixture(scope="module")
def runs():
    """The short lift, faded and hard (one simulation each for the module)."""
    return {mode: _run(mode) for mode in ("faded", "hard")}


def test_faded_release_and_touchdown_jump_far_less_than_the_hard_switch(runs):
    """Short lift: max |Δτ| of the switch's tick, faded far below hard at t1 and t_td.

    Measured 2.6 vs 11.3 N·m at t1 and 1.03 vs 11.1 N·m at t_td (≈ 4× and ≈ 11× smaller).
    Bounds: faded ≤ 0.5 × hard at the release and ≤ 0.25 × hard at the touchdown.
    """
    faded, hard = runs["faded"][3], runs["hard"][3]
    assert faded["torque_jump_release"] <= 0.5 * hard["torque_jump_release"]
    assert faded["torque_rate_peak_release"] <= 0.5 * hard["torque_rate_peak_release"]
    assert faded["torque_jump_touchdown"] <= 0.25 * hard["torque_jump_touchdown"]


def test_faded_lift_keeps_torso_stance_and_lifts_the_foot(runs):
    """Faded: torso error ≤ 5 mm / 0.01 rad in the swing, stance slip ≤ 1 mm, the foot lifted.

    Measured (short lift): 0.28 mm, 0.0014 rad, 0.04 mm sliding, 4.5 mm sole-centre drift
    (rolling), swing-foot error 3.3 mm (max), sole ≥ 14.6 mm up mid-swing.
    """
    metrics = runs["faded"][3]
    assert metrics["torso_position_error_max"] < 5e-3  # [m]
    assert metrics["torso_orientation_error_max"] < 1e-2  # [rad]
    assert metrics["stance_slip_max"] < 1e-3  # [m] sliding (contact results)
    assert metrics["stance_contact_displacement_max"] < 1e-2  # [m] rolling + sliding
    assert metrics["stance_normal_force_min"] > 0.0  # [N] the stance feet kept contact
    # The reference is ≥ 1.6 cm up in the central half; the sole centre stays ≥ 5 mm up.
    assert metrics["swing_foot_left_ground"] and metrics["swing_foot_min_height"] > 5e-3
    assert metrics["swing_foot_error_max"] < 0.02  # [m]
    assert not metrics["fell"]


def test_swing_reference_starts_at_the_measured_foot_point(runs):
    """The latched p_F0 = X_WF p_FP of the state the controller acts on at t1 (1e-9 m), held after.

    Logged at t1, the swing reference is P of the logged state at t1; later samples are that
    point plus (CS.3)'s lift (the foot's own motion no longer enters).
    """
    built, scenario, context, _ = runs["faded"]
    t, x = log_arrays(built, "state", context)
    _, p_des = log_arrays(built, "swing_position_desired", context)
    k = int(np.searchsorted(t, scenario.schedule.release - 1e-9))
    plant_context = built.plant.CreateDefaultContext()
    built.plant.SetPositions(plant_context, x[: built.plant.num_positions(), k])
    frame = built.foot_frames[built.schedule.foot_index]
    p_P = frame.CalcPoseInWorld(plant_context) @ built.swing_point
    np.testing.assert_allclose(p_des[:, k], p_P, atol=1e-9)
    for j in (k + 1, k + 20, k + 60):
        expected = built.schedule.values(t[j], p_P).swing[0]
        np.testing.assert_allclose(p_des[:, j], expected, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["faded", "hard"])
def test_full_foot_lift_scenario(mode):
    """The shipped 3.2 s scenario: no fall, no stance slip, the foot lifted."""
    scenario = load_scenario("anymal_foot_lift", [f"schedule.mode={mode}", "logger.rerun=false"])
    built = MakeAnymalFootLiftDiagram(scenario)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    built.plant.SetPositions(built.plant.GetMyMutableContextFromRoot(context), built.initial_q)
    simulator.AdvanceTo(scenario.duration)
    metrics = foot_lift_metrics(built, scenario, context)
    assert not metrics["fell"] and not metrics["feet_slipped"]
    assert metrics["swing_foot_left_ground"]
    assert metrics["torso_position_error_max"] < 5e-3


# The frozen instants of the linearization: stance feet, Ψ written out from (CS.5)–(CS.6), the
# swing point's rise above its standing height (CS.3) as a function of the schedule.
LINEARIZATION_CASES = {
    "mid_swing": (
        ("RF", "LH", "RH"),
        [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
        lambda s: s.apex - 0.5 * s.touchdown_depth,  # b(½) = 1, S(½) = ½
    ),
    "release": (
        ("LF", "RF", "LH", "RH"),
        [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        lambda s: 0.0,
    ),
}


@pytest.mark.parametrize("instant", sorted(LINEARIZATION_CASES))
def test_foot_lift_linearizes_as_finite_differences_and_is_stable(instant):
    """The stance-chart loop at mid-swing / t₁−: an equilibrium, A = FiniteDifferenceA, stable.

    The instant is the schedule's (stance set, Ψ, the swing point's rise to 1e-12 m, planned
    torso shift); max |ż(0)| < 1e-10 (measured ≈ 1e-13); |A − A_fd| ≤ 1e-6 · max |A| (measured
    1.5e-7 on 424 at mid-swing, 3.2e-7 on 309 at t₁−); spectral abscissa −4.060 (mid-swing, 18
    states) and −4.086 (t₁−, 12 states); the welded feet's KKT forces push inside μ (mid-swing
    119 / 120 / 61 N; t₁−: LF 4.5 N = its λ_r share, the others > 60 N).
    """
    stance, Psi, rise = LINEARIZATION_CASES[instant]
    scenario = load_scenario("anymal_foot_lift", ["logger.rerun=false"])
    built = MakeAnymalFootLiftLinearizationDiagram(scenario, instant=instant)
    assert built.stance_feet == stance
    np.testing.assert_array_equal(built.priorities, Psi)
    model, plant = built.model, built.model.plant
    standing, star = plant.CreateDefaultContext(), plant.CreateDefaultContext()
    plant.SetPositions(standing, model.default_q)
    plant.SetPositions(star, built.equilibrium[: plant.num_positions()])
    # mid-swing: the swing task's point P rises; t₁−: LF's sole centre stays (a stance foot)
    p_FP = [0.0, 0.0, scenario.swing_point_offset if instant == "mid_swing" else 0.0]
    p_P = [model.frame("LF_FOOT").CalcPoseInWorld(c) @ p_FP for c in (standing, star)]
    np.testing.assert_allclose(p_P[1] - p_P[0], [0, 0, rise(scenario.schedule)], atol=1e-12)
    shift = model.frame("base").CalcPoseInWorld(star).translation()
    shift = shift - model.frame("base").CalcPoseInWorld(standing).translation()
    assert np.linalg.norm(shift[:2]) > 0.05  # the planned weight shift [m]
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context, equilibrium_tolerance=1e-10)
    assert report.A.shape == (2 * (18 - 3 * len(stance)),) * 2
    A_fd = FiniteDifferenceA(built.diagram, context)
    np.testing.assert_allclose(report.A, A_fd, rtol=0.0, atol=1e-6 * np.abs(A_fd).max())
    assert report.stable and report.margin < -1.0, report.verdict()
    u = built.controller.get_torque_output_port().Eval(
        built.controller.GetMyContextFromRoot(context)
    )
    forces = stance_forces(model, built.equilibrium, stance, u)
    normal = -forces[:, 2]  # [N] (eq. 2.9's sign: the ground pushes up)
    loaded = normal if instant == "mid_swing" else normal[1:]  # LF at λ_r f⁽⁴⁾ before t₁
    assert np.all(loaded > 10.0) and np.all(normal > 0.0), forces
    assert np.all(np.linalg.norm(forces[:, :2], axis=1) < scenario.mu * normal), forces


def test_primo_linearize_foot_lift_is_the_mid_swing_instant(tmp_path):
    """``primo linearize anymal_foot_lift`` (RunLinearize): stable, the builder's mid-swing A."""
    report = RunLinearize(
        "anymal_foot_lift", overrides=["logger.rerun=false"], out=tmp_path, quiet=True
    )
    assert report.stable and (tmp_path / "eigenvalues.json").is_file()
    scenario = load_scenario("anymal_foot_lift", ["logger.rerun=false"])
    built = get_scenario("anymal_foot_lift").build(scenario, linearization=True)
    assert built.stance_feet == LINEARIZATION_CASES["mid_swing"][0]
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    A = AnalyzeStability(built.diagram, context).A
    np.testing.assert_allclose(report.A, A, rtol=0.0, atol=1e-12 * np.abs(A).max())
    with pytest.raises(ConfigError) as error:
        MakeAnymalFootLiftLinearizationDiagram(scenario, instant="touchdown")
    assert error.value.key == "instant"


def test_cli_linearizes_at_the_instant_the_scenario_names(tmp_path):
    """``--set linearize_instant=release`` gives the builder's 4-feet t₁− loop; a bad name fails."""
    overrides = ["logger.rerun=false", "linearize_instant=release"]
    report = RunLinearize("anymal_foot_lift", overrides=overrides, out=tmp_path, quiet=True)
    scenario = load_scenario("anymal_foot_lift", ["logger.rerun=false"])
    built = MakeAnymalFootLiftLinearizationDiagram(scenario, instant="release")
    assert built.stance_feet == LINEARIZATION_CASES["release"][0]
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    A = AnalyzeStability(built.diagram, context).A
    assert report.stable and report.A.shape == A.shape == (12, 12)
    np.testing.assert_allclose(report.A, A, rtol=0.0, atol=1e-12 * np.abs(A).max())
    bad = load_scenario("anymal_foot_lift", ["logger.rerun=false", "linearize_instant=apex"])
    with pytest.raises(ConfigError) as error:
        get_scenario("anymal_foot_lift").build(bad, linearization=True)
    assert error.value.key == "linearize_instant" and error.value.value == "apex"
