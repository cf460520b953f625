"""The hand re-grasp (issue 16 item 2): schedule, free-finger law, faded vs hard, linearization."""

import math

import numpy as np
import pytest
from pydrake.multibody.tree import MultibodyForces

from primo import models
from primo.analysis.linearization import AnalyzeStability, FiniteDifferenceA, LinearizeClosedLoop
from primo.diagrams.contact.metrics import regrasp_signals
from primo.diagrams.contact.regrasp import (
    MakeHandRegraspDiagram,
    RegraspPlan,
    arm_posture,
    finger_index,
)
from primo.diagrams.contact.schema import HandRegraspScenario
from primo.diagrams.registry import load_scenario
from primo.diagrams.simulate import SimulateBuilt
from primo.systems.core.errors import ConfigError
from primo.systems.sources.grasp_schedule import GraspSchedule

# A short re-grasp (1.6 s instead of 3 s) for the default suite: the same phases, faster.
SHORT = [
    "duration=1.6",
    "regrasp.fade_start=0.2",
    "regrasp.release=0.5",
    "regrasp.touch=1.1",
    "regrasp.fade_in=0.3",
    "regrasp.away_duration=0.25",
    "regrasp.compare_modes=false",
]
F4 = np.array([50.0, 100.0, 100.0, 100.0])
F_REL = np.array([13.7, 100.0, 63.7, 100.0])
F3 = np.array([0.0, 100.0, 50.0, 100.0])
TIMES = (0.5, 1.0, 2.0, 2.5)


def _cosine(t, a, b):
    """Eq. 4.35 written out here: 0.5 − 0.5 cos(π (t − a)/(b − a)) on [a, b]."""
    return 0.5 - 0.5 * math.cos(math.pi * (t - a) / (b - a))


def test_schedule_follows_eq_4_35_and_switches_in_one_tick_when_hard():
    """Faded forces are eq. 4.35 blends at sampled instants; hard ones step at t₁, t₃."""
    faded = GraspSchedule("faded", 0, TIMES, F4, F_REL, F3)
    hard = GraspSchedule("hard", 0, TIMES, F4, F_REL, F3)
    for t in (0.2, 0.5, 0.6, 0.75, 0.99):
        a = _cosine(t, 0.5, 1.0) if t > 0.5 else 0.0
        F, active = faded.values(t)
        np.testing.assert_allclose(F, (1 - a) * F4 + a * F_REL, rtol=1e-12)
        assert active.tolist() == [1, 1, 1, 1]
        np.testing.assert_array_equal(hard.values(t)[0], F4)
    for t in (1.0, 1.5, 1.995):
        for schedule in (faded, hard):
            F, active = schedule.values(t)
            np.testing.assert_array_equal(F, F3)
            assert active.tolist() == [0, 1, 1, 1]
    for t in (2.0, 2.1, 2.25, 2.6):
        a = _cosine(min(t, 2.5), 2.0, 2.5)
        F, active = faded.values(t)
        np.testing.assert_allclose(F, (1 - a) * F_REL + a * F4, rtol=1e-12)
        assert active.tolist() == [1, 1, 1, 1]
        np.testing.assert_array_equal(hard.values(t)[0], F4)
    # at the quarter point of the fade, eq. 4.35 gives 0.5 − 0.5 cos(π/4) = 0.1464…
    assert faded.values(0.625)[0][0] == pytest.approx(50.0 - 0.1464466094 * (50.0 - 13.7))


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("regrasp.finger=arm7", "regrasp.finger"),
        ("regrasp.release=0.4", "regrasp.release"),  # t₁ ≤ t₀ = 0.5
        ("regrasp.release=0.5", "regrasp.release"),
        ("regrasp.touch=0.9", "regrasp.touch"),
        ("regrasp.mode=soft", "regrasp.mode"),
        ("regrasp.away_duration=0.6", "regrasp.away_duration"),  # 2T > t₃ − t₁
        ("regrasp.third_squeeze=250.0", "regrasp.third_squeeze"),
        ("push.enabled=true", "push.enabled"),  # not silently ignored
    ],
)
def test_bad_regrasp_input_raises_config_error_naming_the_key(override, key):
    """An unknown finger, t₁ ≤ t₀, a bad mode, motion or unused key: ConfigError naming it."""
    scenario = load_scenario("hand_regrasp", [override])
    with pytest.raises(ConfigError) as error:
        MakeHandRegraspDiagram(scenario)
    assert error.value.key == key


def test_schedule_rejects_bad_times_and_a_loaded_released_finger():
    """GraspSchedule: t₁ ≤ t₀, a finger out of range and F3[r] ≠ 0 are ConfigErrors."""
    with pytest.raises(ConfigError, match="release"):
        GraspSchedule("faded", 0, (1.0, 1.0, 2.0, 2.5), F4, F_REL, F3)
    with pytest.raises(ConfigError, match="finger"):
        GraspSchedule("faded", 4, TIMES, F4, F_REL, F3)
    with pytest.raises(ConfigError, match="F3"):
        GraspSchedule("faded", 1, TIMES, F4, F_REL, F3)


def test_plan_balances_the_three_finger_grasp_and_its_postures_match_the_model():
    """F³ and F⁴ along the planned directions sum to zero; IK at retract 0 is default_q."""
    scenario = load_scenario("hand_regrasp")
    model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    plan = RegraspPlan(scenario, model)
    for F in (plan.F3, plan.F4):
        np.testing.assert_allclose((F[:, None] * plan.directions_W).sum(axis=0), 0, atol=1e-9)
    r = finger_index(scenario)
    np.testing.assert_allclose(arm_posture(scenario, 0.0), model.default_q[7 * r : 7 * r + 7])
    # (RG.1) the pair's cone holds the half weight with the tilt: F ≥ (m g/2)/√(cos²θ − sin²θ)
    need = 0.5 * 3.0 * 9.81 / math.sqrt(math.cos(plan.theta) ** 2 - math.sin(plan.theta) ** 2)
    assert need == pytest.approx(15.7, abs=0.1) and scenario.regrasp.pair_squeeze > 6 * need


def test_released_arm_torque_is_the_eq_2_12_law_toward_the_moving_target():
    """PIDC (contact r off) + the shift (GS.5) = Drake's inverse dynamics of q_d's PD, 1e-9."""
    scenario = load_scenario("hand_regrasp", SHORT)
    built = MakeHandRegraspDiagram(scenario)
    controller, motion = built.controller, built.finger_motion
    model = controller.model()
    plant = model.plant
    rng = np.random.default_rng(16)
    t = 0.6  # released, moving out
    x = np.r_[model.default_q, np.zeros(plant.num_velocities())]
    i = np.arange(7)  # arm0
    x[i] += rng.normal(0, 0.02, 7)
    x[plant.num_positions() + i] = rng.normal(0, 0.1, 7)
    context = built.diagram.CreateDefaultContext()
    context.SetTime(t)
    c_ctx = controller.GetMyMutableContextFromRoot(context)
    # the controller's inputs as the diagram feeds them, with the state fixed to x
    inputs = {
        name: controller.GetInputPort(name).Eval(c_ctx)
        for name in controller.reference_port_names()
        + ["contact_force_desired", "contact_active", "object_model"]
    }
    fresh = controller.CreateDefaultContext()
    fresh.SetTime(t)
    controller.get_state_input_port().FixValue(fresh, x)
    for name, value in inputs.items():
        controller.GetInputPort(name).FixValue(fresh, value)
    assert inputs["contact_active"].tolist() == [0, 1, 1, 1]
    m_fresh = motion.CreateDefaultContext()
    m_fresh.SetTime(t)
    motion.get_state_input_port().FixValue(m_fresh, x)
    u = controller.get_torque_output_port().Eval(fresh) + motion.GetOutputPort("torque").Eval(
        m_fresh
    )
    q_d, v_d, a_d, released = motion.reference(t)
    assert released
    c = scenario.controller
    vdot = np.zeros(plant.num_velocities())
    v = x[plant.num_positions() :]
    vdot[i] = a_d + c.posture_kp * (q_d - x[i]) + c.posture_kd * (v_d - v[i])
    p_ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(p_ctx, x)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(p_ctx, forces)  # gravity
    tau_id = plant.CalcInverseDynamics(p_ctx, vdot, forces)  # M v̇ + C v − τ_g
    B = plant.MakeActuationMatrix()
    expected = (B.T @ tau_id)[i]
    np.testing.assert_allclose(u[i], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


@pytest.fixture(scope="module")
def short_runs():
    """The short re-grasp in both modes: (scenario, {mode: signals})."""
    scenario = load_scenario("hand_regrasp", SHORT)
    runs = {}
    for mode in ("faded", "hard"):
        built = MakeHandRegraspDiagram(scenario, mode=mode)
        simulator, _ = SimulateBuilt(built, scenario.duration)
        runs[mode] = regrasp_signals(built, scenario, simulator.get_context())
    return scenario, runs


def test_faded_release_and_touch_have_lower_torque_rate_than_hard(short_runs):
    """Faded peaks |Δτ/Δt| at release and touch ≤ 0.7 × hard (measured ≈ 0.5, see report)."""
    _, runs = short_runs
    for key in ("torque_rate_release_max", "torque_rate_touch_max"):
        assert runs["faded"][key] <= 0.7 * runs["hard"][key]
    # faded, the released finger leaves with the planned residual normal force (the plant's
    # force agrees with PIDC's prediction, f₀ cancels its motion part), hard with 36 N
    scenario, _ = short_runs
    assert runs["faded"]["release_normal_force"] == pytest.approx(
        scenario.regrasp.release_force, abs=1.5
    )
    assert runs["faded"]["release_normal_force"] < 0.4 * runs["hard"]["release_normal_force"]


def test_three_fingers_hold_the_object_within_friction_and_without_slip(short_runs):
    """Both modes: holders inside their cones, object within 1 mm / 5 mrad, slip < 1 mm."""
    _, runs = short_runs
    for signals in runs.values():
        assert signals["holder_friction_ratio_max"] < 1.0
        assert signals["object_position_error_max"] < 1e-3
        assert signals["object_orientation_error_max"] < 5e-3
        assert signals["holder_slip_max"] < 1e-3
        assert signals["finger_away_max"] > 0.02  # the free finger moved ~25 mm away
        assert signals["holder_normal_force_min"] > 10.0


@pytest.mark.parametrize("hold", ["four", "three"])
def test_regrasp_hold_linearization_matches_finite_differences_and_is_stable(hold):
    """Linearize's A at the hold equals central differences (1e-5 relative); stable."""
    scenario = load_scenario("hand_regrasp", [f"regrasp.linearize_hold={hold}"])
    built = MakeHandRegraspDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    linear, _ = LinearizeClosedLoop(built.diagram, context)
    A = np.asarray(linear.A())
    A_fd = FiniteDifferenceA(built.diagram, context, step=1e-6)
    assert np.linalg.norm(A - A_fd) <= 1e-5 * np.linalg.norm(A_fd)
    report = AnalyzeStability(built.diagram, context)
    assert report.stable
    c = scenario.controller
    # the object PD's and the posture PD's poles are the slowest: max Re = −D/2 or its root
    poles = np.r_[np.roots([1.0, c.kd[0], c.kp[0]]), np.roots([1.0, c.posture_kd, c.posture_kp])]
    assert report.margin == pytest.approx(poles.real.max(), abs=1e-3)
    states = 2 * (34 - (12 if hold == "four" else 9))  # z = [a; b] in null(J_c), nv = 34
    assert report.A.shape == (states, states)


def test_scenario_schema_is_the_regrasp_one():
    """The registry loads hand_regrasp into its own schema (the regrasp keys exist)."""
    scenario = load_scenario("hand_regrasp")
    assert isinstance(scenario, HandRegraspScenario)
    assert scenario.regrasp.mode == "faded" and scenario.obj == "cylinder"
