"""Scenario ``lwr_toppra_motion``: toppra's time-optimal LWR motion under v, a and τ limits.

The shipped scenario (3.4 s) is the default-suite run: one simulation of the three arms (toppra +
eq. 2.12, toppra + DynGHC, ruckig + eq. 2.12) shared by the tests through a module fixture; the
other tests time paths with toppra only (no simulation) or build without simulating.
"""

import numpy as np
import pytest

from primo import models
from primo.diagrams.registry import get_scenario, load_scenario, scenario_names
from primo.diagrams.signals import log_arrays
from primo.diagrams.simulate import SimulateBuilt
from primo.diagrams.toppra import build as tb
from primo.diagrams.toppra import metrics as tm
from primo.diagrams.toppra import planning as tp
from primo.diagrams.toppra import schema as tschema
from primo.models.lwr import dh_forward_kinematics
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import ConfigError

NAME = "lwr_toppra_motion"


@pytest.fixture(scope="module")
def lwr_model():
    """The controller's own LWR model (plant and named frames)."""
    return models.load("lwr")


@pytest.fixture(scope="module")
def lwr_plant(lwr_model):
    """The controller's own LWR model plant."""
    return lwr_model.plant


@pytest.fixture(scope="module")
def run():
    """The shipped scenario, simulated to its end (3.4 s), without the rerun recording."""
    scenario = load_scenario(NAME, ["logger.rerun=false"])
    entry = get_scenario(NAME)
    built = entry.build(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    context = simulator.get_context()
    return built, scenario, context, entry.metrics(built, scenario, context)


# -- registry, configuration, bad input ------------------------------------------------------


def test_scenario_is_registered_and_its_yaml_loads_typed():
    """The scenario is listed; its YAML loads into the schema and overrides are typed."""
    assert NAME in scenario_names()
    scenario = load_scenario(NAME, ["limits.torque_scale=0.35", "limits.max_acceleration=15"])
    assert isinstance(scenario, tschema.ToppraMotionScenario)
    assert np.asarray(scenario.path.waypoints).shape == (6, 7)
    assert scenario.limits.torque_scale == 0.35 and scenario.limits.max_acceleration == [15.0]


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["path.waypoints=[[0, 0.3, 0, -1.6, 0, 0.8, 0]]"], "path.waypoints"),
        (["path.waypoints=[[0, 0, 0, 0, 0, 0, 0], [0.5, 0.5, 0.5]]"], "path.waypoints[1]"),
        (["path.waypoints=[[0, 0, 0, 0, 0, 0, 0], [0, 2.5, 0, 0, 0, 0, 0]]"], "path.waypoints[1]"),
        (["path.waypoints=[[0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]]"], "path.waypoints[1]"),
        # Each waypoint is within the limits, but the spline overshoots A1's +2.97 rad between
        # waypoints 1 and 2.
        (
            [
                "path.waypoints=[[0, 0, 0, 0, 0, 0, 0], [2.9, 0, 0, 0, 0, 0, 0], "
                "[2.0, 0, 0, 0, 0, 0, 0]]"
            ],
            "path.waypoints",
        ),
        (["limits.max_acceleration=[1, 2, 3]"], "limits.max_acceleration"),
        (["limits.gridpoints=1"], "limits.gridpoints"),
        (["limits.gridpoints=100000"], "limits.gridpoints"),
        (["linearize_controller=ghc"], "linearize_controller"),
        (["linearize_waypoint=6"], "linearize_waypoint"),
    ],
)
def test_bad_configs_raise_config_error_naming_the_key(overrides, key):
    """Waypoints outside the limits, of the wrong length or count, bad limits: ConfigError(key)."""
    scenario = load_scenario(NAME, overrides)
    with pytest.raises(ConfigError) as error:
        tb.MakeToppraMotionDiagram(scenario)
    assert error.value.key == key, str(error.value)


@pytest.mark.parametrize(
    "override, key",
    [
        ("limits.velocity_scale=0", "limits.velocity_scale"),
        ("limits.max_acceleration=[-20.0]", "limits.max_acceleration[0]"),
        ("limits.torque_scale=-0.4", "limits.torque_scale"),
        ("ruckig.period=0", "ruckig.period"),
        ("settle_tolerance=0", "settle_tolerance"),
    ],
)
def test_non_positive_limits_are_refused_at_load(override, key):
    """Scales, limits and periods ≤ 0 are refused by the scenario check, naming the key."""
    with pytest.raises(ConfigError) as error:
        load_scenario(NAME, [override])
    assert error.value.key == key


def test_a_torque_scale_below_gravity_names_the_key_and_the_bound(lwr_plant):
    """τ_max below the static torque on the path: ConfigError with the smallest feasible scale."""
    scenario = load_scenario(NAME, ["limits.torque_scale=0.2"])
    with pytest.raises(ConfigError, match=r"needs torque_scale > 0\.2[0-9]") as error:
        tp.MakeToppraSource(scenario, lwr_plant)
    assert error.value.key == "limits.torque_scale"
    # The bound is the gravity torque: with a scale 1 % above it toppra finds a motion.
    bound = float(str(error.value).rsplit("> ", 1)[1])
    feasible = load_scenario(NAME, [f"limits.torque_scale={1.01 * bound}"])
    assert tp.MakeToppraSource(feasible, lwr_plant).duration() > 0.0


# -- the plan: inverse dynamics, time-optimality, the torque constraint ---------------------


def test_inverse_dynamics_equals_the_eq_2_12_command_at_zero_error(lwr_plant):
    """ID(q, q̇, q̈) (CalcInverseDynamics + gravity) = eq. 2.12's M q̈ + h at q_des = q (1e-9)."""
    inverse_dynamics = tp.plant_inverse_dynamics(lwr_plant)
    controller = InverseDynamicsPdController(lwr_plant, kp=400.0, kd=40.0)
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, v, a = rng.uniform(-1.5, 1.5, 7), rng.normal(size=7), 10.0 * rng.normal(size=7)
        controller.get_state_input_port().FixValue(context, np.concatenate([q, v]))
        for port, value in (("position", q), ("velocity", v), ("acceleration", a)):
            controller.GetInputPort(f"{port}_desired").FixValue(context, value)
        expected = controller.get_torque_output_port().Eval(context)
        tau = inverse_dynamics(q, v, a)
        assert np.allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


def test_toppra_reference_is_time_optimal_some_limit_active_at_almost_every_instant(run):
    """The toppra motion keeps its limits (+2 %), saturates one, rides one ≥ 90 % of the time."""
    built, scenario, _, metrics = run
    plans = built.plans
    assert 0.9 <= metrics["toppra.saturation"] <= 1.0 + tm.SATURATION_MARGIN
    for kind in ("velocity", "acceleration", "torque"):
        assert metrics[f"toppra.peak_{kind}_ratio"] <= 1.0 + tm.SATURATION_MARGIN, kind
    # A time-optimal parameterization rides a constraint at (almost) every instant: ṡ on the
    # maximum-velocity curve or s̈ at its bound. Measured: 96.9 % of the samples have some
    # ratio ≥ 0.95 (the rest: the switches between velocity and acceleration limits).
    source, limits = plans["source"], plans["limits"]
    inverse_dynamics = tp.plant_inverse_dynamics(models.load("lwr").plant)
    times = source.start_time + np.linspace(0.0, source.duration(), 2001)[1:-1]
    q, v, a = (np.array([source.evaluate(t, k) for t in times]) for k in range(3))
    tau = np.array([inverse_dynamics(*sample) for sample in zip(q, v, a)])
    ratios = np.hstack(
        [np.abs(v) / limits["v_max"], np.abs(a) / limits["a_max"], np.abs(tau) / limits["tau_max"]]
    )
    assert np.mean(np.max(ratios, axis=1) >= 0.95) >= 0.9


def test_the_torque_constraint_binds(run, lwr_plant):
    """Without it toppra would exceed τ_max; with it τ reaches τ_max and the motion is slower."""
    _, scenario, _, metrics = run
    # Shipped scale 0.4: A2's torque rides its limit and the motion takes 2.6 % longer.
    assert metrics["toppra.peak_torque_ratio_per_joint"][1] >= 0.99
    assert metrics["toppra.torque_limit_slowdown"] >= 1.01
    free = tp.MakeToppraSource(scenario, lwr_plant, torque_limit=False)
    limits = tp.limits_of(scenario, lwr_plant)
    times = free.start_time + np.linspace(0.0, free.duration(), 1001)
    q, v, a = (np.array([free.evaluate(t, k) for t in times]) for k in range(3))
    peaks = tp.peak_ratios(q, v, a, limits, tp.plant_inverse_dynamics(lwr_plant))
    assert peaks["torque"].max() >= 1.2  # measured 1.27 (A2) without the constraint
    # A tighter scale slows the motion further (measured 2.48 s at 0.35 vs 2.39 s at 0.4).
    tight = load_scenario(NAME, ["limits.torque_scale=0.35"])
    assert tp.MakeToppraSource(tight, lwr_plant).duration() >= 1.03 * metrics["toppra.duration"]


def test_toppra_source_torque_arguments_come_together(lwr_plant):
    """Only one of inverse_dynamics / max_torque is a ConfigError; the limits read back."""
    from primo.systems.sources.toppra_source import ToppraTrajectorySource

    waypoints = np.array([[0.0] * 7, [0.5] * 7])
    with pytest.raises(ConfigError, match="together"):
        ToppraTrajectorySource(
            waypoints, max_velocity=1.0, max_acceleration=5.0, max_torque=[50.0] * 7
        )
    with pytest.raises(ConfigError, match="together"):
        ToppraTrajectorySource(
            waypoints,
            max_velocity=1.0,
            max_acceleration=5.0,
            inverse_dynamics=tp.plant_inverse_dynamics(lwr_plant),
        )
    source = ToppraTrajectorySource(
        waypoints,
        max_velocity=1.0,
        max_acceleration=5.0,
        inverse_dynamics=tp.plant_inverse_dynamics(lwr_plant),
        max_torque=100.0,
    )
    assert np.all(source.max_torque() == 100.0) and np.all(source.max_velocity() == 1.0)


def test_end_effector_reference_is_the_forward_kinematics_of_toppra(run, lwr_model):
    """x_des = DH forward kinematics of q_des (1e-9 m); ẋ_des, ẍ_des = FD of x_des, ẋ_des."""
    built, _, _, _ = run
    source = built.plans["source"]
    rng = np.random.default_rng(5)
    times = source.start_time + rng.uniform(0.05, source.duration() - 0.05, 8)
    h = 1e-6  # [s]; toppra's q̈ jumps at its grid points, ≈ 10 ms apart
    reference = tp.frame_reference(
        lwr_model.plant,
        lwr_model.frame("ee"),
        source,
        np.concatenate([times - h, times, times + h]),
    )
    x_minus, x, x_plus = np.split(reference["position"], 3, axis=1)
    v_minus, v, v_plus = np.split(reference["velocity"], 3, axis=1)
    _, a, _ = np.split(reference["acceleration"], 3, axis=1)
    for k, t in enumerate(times):
        assert np.allclose(dh_forward_kinematics(source.evaluate(t, 0))[:3, 3], x[:, k], atol=1e-9)
    # Central differences: O(h² x⃛) ≈ 1e-11 plus rounding O(ε ‖x‖ / h) ≈ 1e-9; 1e-6 leaves room.
    assert np.allclose((x_plus - x_minus) / (2 * h), v, atol=1e-6)
    assert np.allclose((v_plus - v_minus) / (2 * h), a, atol=1e-6)


def test_ruckig_online_motion_is_the_planned_one_stopping_at_every_waypoint(run):
    """The online ruckig source reproduces the planned samples (1e-9 rad) and rests at waypoints."""
    built, scenario, context, _ = run

    plan = built.plans["ruckig"]
    t_plan, q_plan, v_plan, _ = plan["samples"]
    t_log, q_log = log_arrays(built, "ruckig.position", context)
    index = np.rint(t_plan / scenario.logger.signal_period).astype(int)
    assert np.allclose(t_log[index], t_plan, atol=1e-9)
    assert np.allclose(q_log[:, index].T, q_plan, atol=1e-9)
    # At rest at each waypoint at the segment boundaries.
    boundaries = scenario.path.start_time + np.cumsum(
        np.ceil(np.array(plan["segments"]) / scenario.ruckig.period - 1e-9) * scenario.ruckig.period
    )
    waypoints = np.asarray(scenario.path.waypoints)
    for k, t in enumerate(boundaries):
        j = np.argmin(np.abs(t_plan - t))
        assert np.allclose(q_plan[j], waypoints[k + 1], atol=1e-9)
        assert np.allclose(v_plan[j], 0.0, atol=1e-9)


# -- the executed motions -------------------------------------------------------------------


def test_executed_motions_keep_the_limits(run):
    """|q̇|, |τ| ≤ (1 + 2 %) limit and |q̈| ≤ (1 + 6 %) a_max along all three executed motions."""
    _, scenario, _, metrics = run
    for prefix in tb.RUNS:
        assert metrics[f"{prefix}.peak_velocity_ratio"] <= 1.0 + tm.LIMIT_TOLERANCE, prefix
        assert metrics[f"{prefix}.peak_acceleration_ratio"] <= 1.0 + tm.ACCELERATION_TOLERANCE
    for prefix in ("toppra_pd", "toppra_dynghc"):
        assert metrics[f"{prefix}.peak_torque_ratio"] <= 1.0 + tm.LIMIT_TOLERANCE, prefix
    # The acceleration excess of the eq. 2.12 runs is the PD feedback K e + D ė on top of the
    # reference's q̈ (same model: no model error), bounded by the measured errors.
    K, D = scenario.pd.kp[0], scenario.pd.kd[0]
    a_max = np.min(np.asarray(scenario.limits.max_acceleration))
    for prefix, reference in (("toppra_pd", "toppra"), ("ruckig_pd", "ruckig")):
        feedback = K * metrics[f"{prefix}.tracking_error_max"]
        feedback += D * metrics[f"{prefix}.velocity_error_max"]
        bound = metrics[f"{reference}.peak_acceleration_ratio"] + feedback / a_max
        assert metrics[f"{prefix}.peak_acceleration_ratio"] <= bound, prefix


def test_executed_durations_are_the_planned_ones(run):
    """Each executed motion takes its plan's duration to within 2 %: toppra's is time-optimal."""
    _, _, _, metrics = run
    for prefix in tb.RUNS:
        assert abs(metrics[f"{prefix}.duration_ratio"] - 1.0) <= tm.DURATION_MARGIN, prefix


def test_toppra_is_faster_than_ruckig_and_keeps_the_torque_ruckig_exceeds(run):
    """Through the same waypoints toppra is faster (ruckig stops at each) and keeps τ ≤ τ_max."""
    _, _, _, metrics = run
    # Planned 2.389 s vs 2.717 s; executed ratio measured 1.13.
    assert metrics["toppra.duration"] < metrics["ruckig.duration"]
    assert metrics["duration_ratio_ruckig_over_toppra"] >= 1.05
    assert metrics["executed_duration_ratio_ruckig_over_toppra"] >= 1.05
    # ruckig knows no torque limit: its motion needs 1.41 τ_max on A2 (measured).
    assert metrics["ruckig.peak_torque_ratio"] > 1.0 + tm.LIMIT_TOLERANCE
    assert metrics["ruckig_pd.peak_torque_ratio"] > 1.0 + tm.LIMIT_TOLERANCE


def test_tracking_errors_are_small_and_the_arms_settle(run):
    """Errors ≤ 1.5 mrad (eq. 2.12), 1.5 mm / 5 mrad (DynGHC); the arms rest at the end."""
    built, scenario, context, metrics = run
    # The error is the 1 ms plant's lag D h q̈_des / (2 K) = 1e-3 rad at a_max (it halves with
    # h: 0.43 mrad at 0.5 ms); measured 0.85 mrad (both eq. 2.12 runs), DynGHC 0.82 mm at the
    # end-effector and 2.95 mrad in the posture (its lower-priority task).
    assert metrics["toppra_pd.tracking_error_max"] <= 1.5e-3
    assert metrics["ruckig_pd.tracking_error_max"] <= 1.5e-3
    assert metrics["toppra_dynghc.ee_error_max"] <= 1.5e-3
    assert metrics["toppra_dynghc.posture_error_max"] <= 5e-3
    last = np.asarray(scenario.path.waypoints[-1])
    for prefix in tb.RUNS:
        t, q, v, _ = tm.run_arrays(built, prefix, context)
        # 0.5 s after the motion (e^{−20·0.5} ≈ 5e-5 of the ≤ 1e-3 rad lag): ≤ 1e-6 rad.
        assert np.max(np.abs(q[:, -1] - last)) <= 1e-6, prefix
        assert np.max(np.abs(v[:, -1])) <= 1e-4, prefix


def test_a_short_run_reports_the_duration_metrics_missing(lwr_plant):
    """A 0.5 s run: executed durations are None with the reason; the peaks are numbers."""
    scenario = load_scenario(NAME, ["logger.rerun=false", "duration=0.5"])
    entry = get_scenario(NAME)
    built = entry.build(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    metrics = entry.metrics(built, scenario, simulator.get_context())
    assert metrics["toppra_pd.executed_duration"] is None
    assert "needs samples after t = 2.689 s" in metrics.missing["toppra_pd.executed_duration"]
    assert metrics["executed_duration_ratio_ruckig_over_toppra"] is None
    assert isinstance(metrics["toppra_pd.peak_velocity_ratio"], float)


# -- linearization ---------------------------------------------------------------------------


@pytest.mark.parametrize("controller, waypoint", [("pd", 0), ("dynghc", 2)])
def test_linearized_loops_have_the_double_pole_of_their_gains(controller, waypoint):
    """Both loops at rest at a waypoint: every pole at −√K = −D/2 = −20 (K = 400, D = 40)."""
    from primo.analysis.linearization import AnalyzeStability

    scenario = load_scenario(
        NAME, [f"linearize_controller={controller}", f"linearize_waypoint={waypoint}"]
    )
    built = tb.MakeToppraMotionDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context)
    # A double pole splits by O(√ε_Linearize): 1e-4 relative covers it.
    assert report.stable
    assert np.allclose(report.eigenvalues, -20.0, rtol=1e-4, atol=0.0)
