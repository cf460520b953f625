"""The chapter-3 scenarios: goal sets, goal simulations, switching, CLI runs (short versions)."""

import json

import numpy as np
import pytest

from primo.diagrams.registry import load_scenario, scenario_names
from primo.diagrams.soft_priority import build as spb
from primo.diagrams.soft_priority import goal_simulation as spgs
from primo.diagrams.soft_priority import goals as spg
from primo.diagrams.soft_priority import run as spr
from primo.diagrams.soft_priority import schema as spschema
from primo.diagrams.soft_priority import scores as sps
from primo.diagrams.soft_priority import switching as spw
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.monitors.stop_rules import StopOutcome

SCENARIOS = ("planar3_reaching", "coman_force", "coman_tracking", "coman_switching")


def test_scenarios_are_registered_and_load():
    """Every chapter-3 scenario is registered and its YAML loads with K priorities."""
    for name in SCENARIOS:
        assert name in scenario_names()
        scenario = load_scenario(name)
        assert len(scenario.controller.priorities) == len(scenario.controller.objectives)
    assert load_scenario("coman_force").controller.objectives == [
        "ME",
        "JM",
        "JALP",
        "JALD",
        "JVLP",
        "JVLD",
    ]


def test_goal_sets_sizes_targets_and_configurations():
    """32 training / 48 test goals: targets in the disc, 2³ displacements, disjoint sets."""
    scenario = load_scenario("planar3_reaching")
    train, test = spg.planar3_training_goals(scenario), spg.planar3_test_goals(scenario)
    assert len(train) == 32 and len(test) == 48
    for goals, n_targets in ((train, 4), (test, 6)):
        targets = {tuple(np.round(g["target"], 12)) for g in goals}
        assert len(targets) == n_targets
        for target in targets:
            assert np.linalg.norm(target) < scenario.reaching.target_radius and target[0] >= 0
        configs = {tuple(np.round(g["initial_q"], 12)) for g in goals}
        assert len(configs) == 8
    assert not ({tuple(g["target"]) for g in train} & {tuple(g["target"]) for g in test})
    # Equal-area cells: the two rings' target radii are R √(1/4) and R √(3/4).
    radii = sorted({round(float(np.linalg.norm(g["target"])), 9) for g in train})
    np.testing.assert_allclose(radii, 0.9 * np.sqrt([0.25, 0.75]), atol=1e-9)


def test_planar3_goal_simulation_returns_components():
    """A short planar3 goal simulation returns finite d_end, t_end, b and the eq. 3.4 score."""
    scenario = load_scenario("planar3_reaching", ["duration=0.4"])
    goal = spg.planar3_training_goals(scenario)[5]
    result = spgs.simulate_planar3_goal(
        spschema.scenario_to_dict(scenario), scenario.controller.priorities, goal
    )
    assert not result["failed"], result["reason"]
    assert result["t_end"] == pytest.approx(0.4)
    assert np.isfinite(result["d_end"]) and result["b"] > 0
    # Not converged by the end: the score uses d_max (eq. 3.4's special case).
    s = scenario.score
    assert result["score"] == pytest.approx(
        -(s.alpha_distance * s.d_max + s.beta_duration * 0.4 + s.gamma_energy * result["b"])
    )


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_goal_simulation_reports_failures_without_raising():
    """Limit violations and non-finite torques end the run as failed with a reason."""
    scenario = load_scenario("planar3_reaching", ["duration=0.5", "time_step=0.001"])
    lam = np.array(scenario.controller.priorities)
    lam[-2] = 3000.0  # a very stiff EE spring: the velocity limit is violated at once
    result = spgs.simulate_goal(scenario, lam, spg.planar3_training_goals(scenario)[0])
    assert result["failed"] and "velocity limit" in result["reason"]
    assert result["score"] == pytest.approx(-(15 * 2.0 + 4.0 + 0.005 * 80.0))
    # stopped at the first step (one sample): the components are the worst values, not NaN
    assert (result["d_end"], result["b"], result["t_end"]) == (2.0, 0.0, 0.0)
    assert not result["converged"] and not result["at_rest"]
    lam[:] = 1e308  # the weighted sum overflows: a non-finite torque (limits not checked)
    scenario.stop_on_limits = False
    result = spgs.simulate_goal(scenario, lam, spg.planar3_training_goals(scenario)[0])
    assert result["failed"] and "non-finite" in result["reason"].lower()


def test_stop_rules_keep_their_verdict_in_the_context():
    """One built diagram, two contexts: the failed run's verdict stays in its own context."""
    scenario = load_scenario("planar3_reaching", ["duration=0.5", "time_step=0.001"])
    lam = np.array(scenario.controller.priorities)
    lam[-2] = 3000.0  # a very stiff EE spring: the velocity limit is violated at once
    scenario = spg.with_goal(scenario, lam, spg.planar3_training_goals(scenario)[0])
    built = spb.MakeSoftPriorityDiagram(scenario, log_signals=("state", "torque"))
    simulator, error = spr.run_built(built, scenario)
    monitor = built.stop_rules
    verdict = monitor.outcome(monitor.GetMyContextFromRoot(simulator.get_context()))
    assert not error and verdict.failed and "velocity limit" in verdict.reason
    port = monitor.get_outcome_output_port()
    assert port.Eval(monitor.GetMyContextFromRoot(simulator.get_context())) == verdict
    fresh = monitor.GetMyContextFromRoot(built.diagram.CreateDefaultContext())
    assert monitor.outcome(fresh) == StopOutcome()  # nothing kept on the system object


def test_invalid_configuration_raises_before_simulating():
    """A negative λ, an unknown objective or goal key raises before any simulation."""
    scenario = load_scenario("planar3_reaching")
    with pytest.raises(ConfigError):
        spgs.simulate_goal(scenario, scenario.controller.priorities, {"bogus": 1})
    lam = list(scenario.controller.priorities)
    lam[0] = -1.0
    from primo.systems.controllers.soft.mixer import NegativePriorityError

    with pytest.raises(NegativePriorityError):
        spgs.simulate_goal(scenario, lam, {})
    bad = load_scenario("coman_force", ["controller.objectives=[ME, XX, JALP, JALD, JVLP, JVLD]"])
    with pytest.raises(UnknownNameError, match="objective 'XX'"):
        spb.MakeSoftPriorityDiagram(bad)


def test_coman_force_short_run_cost_eq_3_5():
    """A 0.5 s coman_force run: eq. 3.5 cost = ee + q + γ reg terms, all positive, no failure."""
    scenario = load_scenario("coman_force", ["duration=0.5"])
    result = spgs.simulate_goal(scenario, scenario.controller.priorities, {"seed": 3})
    assert not result["failed"], result["reason"]
    assert min(result["ee_term"], result["q_term"], result["reg_term"]) > 0
    assert result["cost"] == pytest.approx(
        result["ee_term"] + result["q_term"] + result["reg_term"]
    )


def test_coman_tracking_short_run_cost_eq_3_6():
    """1 s of coman_tracking: eq. 3.6 cost terms; the learned λ_A tracks better than λ_init."""
    scenario = load_scenario("coman_tracking", ["duration=1.0"])
    result = spgs.simulate_goal(scenario, scenario.controller.priorities, {})
    assert not result["failed"], result["reason"]
    learned = load_scenario("coman_switching").controller.priorities  # Table 3.3, with R.
    tuned = spgs.simulate_goal(scenario, learned, {})
    assert tuned["tracking_error_max"] < 0.02 < result["tracking_error_max"]
    assert result["cost"] == pytest.approx(
        result["tracking_term"] + result["jerk_term"] + result["reg_term"]
    )


def test_tracking_trajectory_is_feasible_by_inverse_kinematics():
    """IK at 140 points in time reaches the reference within limits and below 2 rad/s."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    scenario = load_scenario("coman_tracking")
    built = spb.MakeSoftPriorityDiagram(scenario)
    root = built.diagram.CreateDefaultContext()
    port = built.ee_reference_ports["position"]
    ctrl_model = built.ctrl_model
    plant = ctrl_model.plant
    times = np.linspace(0.0, scenario.duration, 140)
    q_guess = np.asarray(scenario.initial_q)
    solutions = []
    for t in times:
        root.SetTime(t)
        p = port.Eval(port.get_system().GetMyContextFromRoot(root))
        ik = InverseKinematics(plant)
        ik.AddPositionConstraint(
            ctrl_model.frame("ee"), np.zeros(3), plant.world_frame(), p - 1e-4, p + 1e-4
        )
        ik.prog().AddQuadraticErrorCost(np.eye(plant.num_positions()), q_guess, ik.q())
        ik.prog().SetInitialGuess(ik.q(), q_guess)
        result = Solve(ik.prog())
        assert result.is_success(), f"IK failed at t = {t:.3f} s"
        q_guess = result.GetSolution(ik.q())
        solutions.append(q_guess)
    q = np.array(solutions)
    assert np.all(q >= plant.GetPositionLowerLimits() - 1e-9)
    assert np.all(q <= plant.GetPositionUpperLimits() + 1e-9)
    speeds = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
    assert speeds.max() < 2.0


def test_switching_sigmoid_has_lower_peak_torque_rate_than_hard_switch():
    """Sec. 3.5 short: with the disturbance in [0.3, 0.5) s the sigmoid's peak |dτ/dt| is lower."""
    scenario = load_scenario(
        "coman_switching",
        [
            "duration=0.7",
            "disturbance.t_start=0.3",
            "disturbance.t_end=0.5",
            "switching.window_margin=0.15",
        ],
    )
    hard = spw.run_switching(scenario, "hard")
    soft = spw.run_switching(scenario, "sigmoid")
    assert not hard["components"]["failed"] and not soft["components"]["failed"]
    assert soft["peak_torque_rate"] < 0.5 * hard["peak_torque_rate"]
    assert hard["blend"] == "hard" and soft["blend"] == "sigmoid"


def test_primo_simulate_planar3_writes_metrics_plots_recording(tmp_path):
    """RunSimulation of a 0.3 s planar3_reaching writes metrics.json, the figure and the .rrd."""
    from primo.diagrams.simulate import RunSimulation

    metrics = RunSimulation(
        "planar3_reaching", duration=0.3, out=tmp_path, progress=False, quiet=True
    )
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["objectives"] == load_scenario("planar3_reaching").controller.objectives
    assert np.isfinite(metrics["d_end"]) and (tmp_path / "reaching.png").exists()
    assert (tmp_path / "recording.rrd").stat().st_size > 0


def test_linearize_planar3_reaching_at_its_rest_configuration():
    """`primo linearize` at a true rest (|ẋ| < 1e-8): A = central FD (1e-5), asymptotically stable.

    The finite differences run the float torque mix, Linearize the AutoDiffXd one: a sign or
    weight error in either path breaks the 1e-5 match (relative to max |A|).
    """
    from primo.analysis.linearization import AnalyzeStability, FiniteDifferenceA

    scenario = load_scenario("planar3_reaching")
    built = spb.MakeSoftPriorityDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context)
    assert report.max_derivative_at_equilibrium < 1e-8
    assert report.eigenvalues.size == 6
    A_fd = FiniteDifferenceA(built.diagram, context)
    np.testing.assert_allclose(report.A, A_fd, rtol=1e-5, atol=1e-5 * np.abs(A_fd).max())
    assert report.stable and report.margin < 0


def test_linearize_coman_force_in_its_flat_rest_valley():
    """COMAN's flat ME rest valley: refused by default (naming the option), else A = FD (1e-5).

    With a larger tolerance, Linearize's A at the near-rest state equals central finite
    differences to 1e-5 relative, and the slowest pole is the valley's (almost) zero stiffness.
    """
    from primo.analysis.linearization import (
        AnalyzeStability,
        FiniteDifferenceA,
        NotAnEquilibriumError,
    )

    scenario = load_scenario("coman_force")
    built = spb.MakeSoftPriorityDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    with pytest.raises(NotAnEquilibriumError, match="--equilibrium-tolerance"):
        AnalyzeStability(built.diagram, context)
    report = AnalyzeStability(built.diagram, context, equilibrium_tolerance=1e-3)
    assert 1e-6 < report.max_derivative_at_equilibrium < 1e-3
    A_fd = FiniteDifferenceA(built.diagram, context)
    np.testing.assert_allclose(report.A, A_fd, rtol=1e-5, atol=1e-5 * np.abs(A_fd).max())
    slowest = np.sort(report.eigenvalues.real)[-1]
    assert -1e-4 < slowest < 0.0  # the valley direction: (almost) no restoring stiffness


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_full_length_scenarios_run(name, tmp_path):
    """The full-length scenarios run through `primo simulate` and write their outputs."""
    from primo.diagrams.simulate import RunSimulation

    metrics = RunSimulation(name, out=tmp_path, progress=False, quiet=True)
    assert (tmp_path / "metrics.json").exists()
    if name == "coman_switching":
        assert metrics["peak_torque_rate_sigmoid"] < metrics["peak_torque_rate_hard"]


def test_planar3_initial_policy_on_training_goals():
    """λ_init of Table 3.1a on all 32 training goals (Fig. 3.1b): each score is eq. 3.4.

    λ_init is the thesis' hand-tuned start of the learning (sec. 3.2.1): no run may violate a
    joint limit (a violation scores the worst value and would make λ_init useless as a start).
    Each goal score is recomputed here from its components with the thesis' literal factors
    α = 15, β = 1, γ = 0.005 and its two special cases (not converged: d_end = d_max;
    violation: the worst score), to 1e-12 relative. Converged runs end within the scenario's
    converged distance. 22 of 32 converge within t_max = 4 s on this model (measured); the test
    asserts ≥ 20, so a policy that stops reaching (a sign or gain error) fails.
    """
    scenario = load_scenario("planar3_reaching")
    config = spschema.scenario_to_dict(scenario)
    goals = spg.planar3_training_goals(scenario)
    assert len(goals) == 32  # 2³ initial postures × 4 targets
    results = [spgs.simulate_goal(config, scenario.controller.priorities, g) for g in goals]
    d_max, t_max, b_max = scenario.score.d_max, scenario.score.t_max, scenario.score.b_max
    assert not any(r["failed"] for r in results), [r["reason"] for r in results if r["failed"]]
    for r in results:
        d = r["d_end"] if r["converged"] else d_max
        expected = -(15.0 * d + 1.0 * r["t_end"] + 0.005 * r["b"])
        assert r["score"] == pytest.approx(expected, rel=1e-12)
        assert 0.0 < r["t_end"] <= t_max + 1e-9 and 0.0 < r["b"] < b_max
        if r["converged"]:
            assert r["d_end"] <= scenario.reaching.converged_distance
    assert sum(r["converged"] for r in results) >= 20


def _drake_ee(built, q, v=None, vdot=None, frame_key="ee"):
    """EE position (and ẍ = J q̈ + J̇ q̇) over samples from Drake's own frame kinematics.

    Independent of primo.diagrams.soft_priority.scores' ``ee_series``/``full_ee_series`` (which
    go through the kinematic forest, primo.systems.dynamics.forest_series): CalcPointsPositions and
    CalcJacobianTranslationalVelocity / CalcBiasTranslationalAcceleration on a separate context.
    """
    from pydrake.multibody.tree import JacobianWrtVariable

    model = built.ctrl_model
    plant, frame = model.plant, model.frame(frame_key)
    context, world = plant.CreateDefaultContext(), plant.world_frame()
    xs, xdds = [], []
    for k in range(q.shape[1]):
        plant.SetPositions(context, q[:, k])
        xs.append(plant.CalcPointsPositions(context, frame, np.zeros(3), world)[:, 0])
        if vdot is not None:
            plant.SetVelocities(context, v[:, k])
            J = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
            )
            bias = plant.CalcBiasTranslationalAcceleration(
                context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
            )[:, 0]
            xdds.append(J @ vdot[:, k] + bias)
    return np.array(xs).T, (np.array(xdds).T if vdot is not None else None)


def test_eq_3_4_reaching_goal_components_from_the_logs_by_hand():
    """planar3, a training goal: d_end, b, t_end and the convergence flag from the logs (1e-9).

    d_end = ‖x_tip(t_end) − target‖ with Drake's own tip position (y, z) at the last sample;
    b = Σ_k Σ_j |τ_j| Δt / D from the torque log; t_end the last sample time; converged = at
    rest and d_end ≤ the converged distance. A sign or offset error in d_end or a D instead of
    1/D in b moves them far beyond 1e-9.
    """
    base = load_scenario("planar3_reaching", ["logger.rerun=false"])
    goal = spg.planar3_training_goals(base)[1]  # one that converges (at rest near the target)
    scenario = spg.with_goal(base, base.controller.priorities, goal)
    built = spb.MakeSoftPriorityDiagram(scenario)
    simulator, error = spr.run_built(built, scenario)
    context = simulator.get_context()
    result = sps.goal_components(built, scenario, context, error)
    assert not result["failed"], result["reason"]
    state = built.loggers["state"].FindLog(context)
    t, x = state.sample_times(), state.data()
    u = built.loggers["torque"].FindLog(context).data()
    nq, D = built.nq, built.plant.num_velocities()
    dt = float(np.median(np.diff(t)))
    x_tip, _ = _drake_ee(built, x[:nq, -1:], frame_key="tip")
    d_end = float(np.linalg.norm(x_tip[1:, 0] - np.asarray(goal["target"])))
    b = float(np.sum(np.abs(u[:, : t.size])) * dt / D)
    assert result["d_end"] == pytest.approx(d_end, rel=1e-9) and d_end > 0
    assert result["b"] == pytest.approx(b, rel=1e-9) and b > 0
    assert result["t_end"] == pytest.approx(float(t[-1]), rel=1e-12)
    converged = result["at_rest"] and d_end <= scenario.reaching.converged_distance
    assert result["converged"] == converged and converged
    # At rest but farther than a (tighter) converged distance: not converged.
    tight = spg.with_goal(
        load_scenario(
            "planar3_reaching", ["logger.rerun=false", f"reaching.converged_distance={0.5 * d_end}"]
        ),
        base.controller.priorities,
        goal,
    )
    built = spb.MakeSoftPriorityDiagram(tight)
    simulator, error = spr.run_built(built, tight)
    result = sps.goal_components(built, tight, simulator.get_context(), error)
    assert result["at_rest"] and not result["converged"]


def test_eq_3_5_cost_terms_from_the_logs_by_hand():
    """coman_force 0.3 s: ee and q terms = α Σ‖Δx‖Δt, β/D Σ‖Δq‖Δt from the logs (1e-9 rel).

    x from Drake's own frame kinematics; α = 5000, β = 8000 as the scenario says. A 10 % error
    in α or β (or a doubled weight) moves a term by ≥ 10 %, far above 1e-9.
    """
    scenario = load_scenario("coman_force", ["duration=0.3", "logger.rerun=false"])
    built = spb.MakeSoftPriorityDiagram(scenario)
    simulator, error = spr.run_built(built, scenario)
    result = sps.goal_components(built, scenario, simulator.get_context(), error)
    assert not result["failed"], result["reason"]
    log = built.loggers["state"].FindLog(simulator.get_context())
    t, data = log.sample_times(), log.data()
    nq, D = built.nq, built.plant.num_velocities()
    q = data[:nq]
    dt = float(np.median(np.diff(t)))
    x, _ = _drake_ee(built, q)
    ee = 5000.0 * np.sum(np.linalg.norm(np.diff(x, axis=1), axis=0)) * dt
    joints = 8000.0 / D * np.sum(np.linalg.norm(np.diff(q, axis=1), axis=0)) * dt
    assert (scenario.score.alpha_ee, scenario.score.beta_q) == (5000.0, 8000.0)
    assert result["ee_term"] == pytest.approx(ee, rel=1e-9) and ee > 0
    assert result["q_term"] == pytest.approx(joints, rel=1e-9) and joints > 0
    assert result["t_end"] == pytest.approx(float(t[-1]), rel=1e-12) and t[-1] > 0.29
    regularization = built.loggers["regularization"].FindLog(simulator.get_context()).data()
    reg = float(np.sum(regularization[0]) * dt / D)  # γ Σ_k Σ_i λ_i ‖τ_i‖ Δt / D, γ = 1
    assert result["reg_term"] == pytest.approx(reg, rel=1e-9) and reg > 0
    assert result["cost"] == pytest.approx(ee + joints + reg, rel=1e-9)


def test_eq_3_6_cost_terms_from_the_logs_by_hand():
    """coman_tracking 0.5 s: tracking and jerk terms = α Σ‖x_des − x‖Δt, β/D Σ‖Δẍ‖Δt (1e-9).

    x, ẍ = J q̈ + J̇ q̇ from Drake's own kinematics and the logged q̈; α = 25, β = 0.06.
    """
    scenario = load_scenario("coman_tracking", ["duration=0.5", "logger.rerun=false"])
    built = spb.MakeSoftPriorityDiagram(scenario)
    simulator, error = spr.run_built(built, scenario)
    context = simulator.get_context()
    result = sps.goal_components(built, scenario, context, error)
    assert not result["failed"], result["reason"]
    t = built.loggers["state"].FindLog(context).sample_times()
    data = built.loggers["state"].FindLog(context).data()
    vdot = built.loggers["acceleration"].FindLog(context).data()
    x_des = built.loggers["ee_position_desired"].FindLog(context).data()
    nq, D = built.nq, built.plant.num_velocities()
    dt = float(np.median(np.diff(t)))
    rows = built.ee_parameters
    x, xdd = _drake_ee(built, data[:nq], data[nq:], vdot, frame_key=rows.ee_frame)
    axes = ["xyz".index(a) for a in rows.ee_axes]
    x, xdd = x[axes], xdd[axes]
    n = min(x.shape[1], x_des.shape[1])
    tracking = 25.0 * np.sum(np.linalg.norm(x_des[:, :n] - x[:, :n], axis=0)) * dt
    jerk = 0.06 / D * np.sum(np.linalg.norm(np.diff(xdd, axis=1), axis=0)) * dt
    assert (scenario.score.alpha_tracking, scenario.score.beta_jerk) == (25.0, 0.06)
    assert result["tracking_term"] == pytest.approx(tracking, rel=1e-9) and tracking > 0
    assert result["jerk_term"] == pytest.approx(jerk, rel=1e-9) and jerk > 0
    error = np.linalg.norm(x_des[:, :n] - x[:, :n], axis=0)  # the reported error metrics
    assert result["tracking_error_max"] == pytest.approx(error.max(), rel=1e-9)
    assert result["tracking_error_rms"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-9)
