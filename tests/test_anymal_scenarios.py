"""ANYmal scenarios (thesis sec. 5.5): circle tracking with a push, the ramp impedance, helpers.

The default suite runs short versions (a few simulated seconds, the push early); the full-length
experiments of the scenario YAMLs are marked ``slow``.
"""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.diagrams.anymal.build import LEGS, MakeAnymalDiagram, foot_normals
from primo.diagrams.anymal.metrics import first_time_staying_below
from primo.diagrams.registry import get_scenario, load_scenario, scenario_names
from primo.diagrams.signals import log_arrays
from primo.diagrams.simulate import RunSimulation, SimulateBuilt
from primo.models import anymal
from primo.systems.core.errors import ConfigError
from primo.systems.sources.blend_from_rest import BlendFromRest, smoothstep5
from primo.systems.sources.scheduled_force import ScheduledForceSource

GRAVITY = 9.81  # [m/s²]

CIRCLE_SHORT = [
    "duration=3.0",
    "reference.ramp_time=1.0",
    "push.start=2.0",
    "push.duration=0.2",
    "logger.rerun=false",
]
RAMP_SHORT = ["duration=3.0", "push.start=0.3", "push.duration=1.7"]


def _run(name, overrides):
    scenario = load_scenario(name, overrides)
    entry = get_scenario(name)
    built = entry.build(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    context = simulator.get_context()
    return built, scenario, context, entry.metrics(built, scenario, context)


@pytest.fixture(scope="module")
def circle_short():
    """A 3 s anymal_circle run: 1 s blend-in, a 40 N lateral push at 2.0–2.2 s."""
    return _run("anymal_circle", CIRCLE_SHORT)


@pytest.fixture(scope="module")
def ramp_short(tmp_path_factory):
    """The short anymal_ramp run through RunSimulation (files written), 150 N per foot."""
    out = tmp_path_factory.mktemp("anymal_ramp")
    metrics = RunSimulation(
        "anymal_ramp", overrides=RAMP_SHORT, out=out, progress=False, quiet=True
    )
    return out, metrics


# -- registry and configuration -------------------------------------------------------------


def test_scenarios_are_registered_and_load_typed():
    """Both scenarios are listed and their YAMLs load into the typed schema with overrides."""
    names = scenario_names()
    assert "anymal_circle" in names and "anymal_ramp" in names
    circle = load_scenario("anymal_circle", ["push.start=5.0"])
    ramp = load_scenario("anymal_ramp")
    assert circle.model == "anymal" and circle.push.start == 5.0
    assert ramp.model == "anymal_ramp" and ramp.reference.kind == "hold"
    assert (
        ramp.controller.kp[0] < ramp.controller.kp[1]
        and ramp.controller.kp[0] < ramp.controller.kp[2]
    )


def test_bad_scenario_values_raise_config_error():
    """An unknown reference kind, a negative contact force or linearization raise ConfigError."""
    entry = get_scenario("anymal_ramp")
    with pytest.raises(ConfigError, match="reference.kind"):
        entry.build(load_scenario("anymal_ramp", ["reference.kind=spiral"]))
    with pytest.raises(ConfigError, match="contact_force"):
        entry.build(load_scenario("anymal_ramp", ["controller.contact_force=-1.0"]))
    with pytest.raises(ConfigError, match="linearized"):
        entry.build(load_scenario("anymal_ramp"), linearization=True)


def test_foot_normals_match_the_model_surface_frames():
    """The per-foot normals equal the z axes of the model's contact surface frames."""
    ramp = models.load("anymal_ramp")
    context = ramp.plant.CreateDefaultContext()
    normals = foot_normals("anymal_ramp")
    for i, leg in enumerate(LEGS):
        surface = "ramp_left" if leg in ("LF", "LH") else "ramp_right"
        z_W = ramp.frame(surface).CalcPoseInWorld(context).rotation().matrix()[:, 2]
        np.testing.assert_allclose(normals[i], z_W, atol=1e-12)
    np.testing.assert_allclose(foot_normals("anymal"), np.tile([0.0, 0.0, 1.0], (4, 1)))
    with pytest.raises(ConfigError, match="model"):
        foot_normals("lwr")


# -- helper systems ----------------------------------------------------------------------------


def test_push_force_source_applies_force_only_in_its_window():
    """F_W on the base origin inside [start, start + duration), zero outside."""
    builder = DiagramBuilder()
    model = models.load("anymal", builder=builder, time_step=1e-3)
    frame = model.frame("base")
    push = ScheduledForceSource(frame, [(0.5, 0.5 + 0.25, [1.0, -2.0, 3.0])], name="push")
    context = push.CreateDefaultContext()
    for t, expected in ((0.49, 0.0), (0.5, 1.0), (0.74, 1.0), (0.75, 0.0)):
        context.SetTime(t)
        np.testing.assert_array_equal(
            push.get_force_output_port().Eval(context), expected * np.array([1.0, -2.0, 3.0])
        )
        (applied,) = push.get_spatial_forces_output_port().Eval(context)
        assert applied.body_index == frame.body().index()
        np.testing.assert_array_equal(applied.F_Bq_W.rotational(), np.zeros(3))
        np.testing.assert_array_equal(applied.F_Bq_W.translational(), push.force_at(t))
    with pytest.raises(ConfigError):
        ScheduledForceSource(frame, [(0.0, 1.0, [1.0, 0.0])])
    with pytest.raises(ConfigError):
        ScheduledForceSource(frame, [(-1.0, 0.0, [1.0, 0.0, 0.0])])


def test_smoothstep5_derivatives_match_finite_differences():
    """σ', σ'' of the quintic blend equal central differences of σ, σ' (tol 1e-6)."""
    rng = np.random.default_rng(7)
    h = 1e-5
    for s in rng.uniform(0.01, 0.99, size=20):
        sigma_p = [smoothstep5(s + h), smoothstep5(s - h)]
        assert smoothstep5(s)[1] == pytest.approx(
            (sigma_p[0][0] - sigma_p[1][0]) / (2 * h), abs=1e-6
        )
        assert smoothstep5(s)[2] == pytest.approx(
            (sigma_p[0][1] - sigma_p[1][1]) / (2 * h), abs=1e-5
        )
    assert smoothstep5(0.0) == (0.0, 0.0, 0.0) and smoothstep5(1.0) == (1.0, 0.0, 0.0)


def test_blend_from_rest_is_consistent_and_starts_at_rest():
    """ṗ, p̈ of BlendFromRest match finite differences of p, ṗ; ṗ(0) = 0; p = c after T."""
    p0 = np.array([0.1, -0.2, 0.5])
    omega = 1.3  # [rad/s]

    def circle(t):  # an input c(t) that starts at p0 with a nonzero velocity
        c = p0 + 0.05 * np.array([np.cos(omega * t) - 1.0, np.sin(omega * t), 0.0])
        c_dot = 0.05 * omega * np.array([-np.sin(omega * t), np.cos(omega * t), 0.0])
        c_ddot = -0.05 * omega**2 * np.array([np.cos(omega * t), np.sin(omega * t), 0.0])
        return c, c_dot, c_ddot

    blend = BlendFromRest(p0, ramp_time=0.8)
    context = blend.CreateDefaultContext()

    def outputs(t):
        context.SetTime(t)
        for port, value in zip(("position_in", "velocity_in", "acceleration_in"), circle(t)):
            blend.GetInputPort(port).FixValue(context, value)
        return [
            blend.GetOutputPort(n).Eval(context).copy()
            for n in ("position", "velocity", "acceleration")
        ]

    h = 1e-6
    rng = np.random.default_rng(3)
    for t in np.r_[rng.uniform(0.01, 1.5, size=10), 0.4, 0.79]:
        p_plus, v_plus, _ = outputs(t + h)
        p_minus, v_minus, _ = outputs(t - h)
        _, v, a = outputs(t)
        np.testing.assert_allclose(v, (p_plus - p_minus) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(a, (v_plus - v_minus) / (2 * h), atol=1e-6)
    p, v, a = outputs(0.0)
    np.testing.assert_allclose(p, p0, atol=1e-15)
    np.testing.assert_allclose(v, np.zeros(3), atol=1e-15)
    np.testing.assert_allclose(outputs(1.0)[0], circle(1.0)[0], atol=1e-15)
    with pytest.raises(ConfigError):
        BlendFromRest(p0, ramp_time=0.0)


def test_first_time_staying_below():
    """The recovery time is the first sample after the last one at/above the tolerance."""
    t = np.arange(6) * 0.1
    assert first_time_staying_below(t, np.array([0, 2, 3, 1, 0.5, 0.2]), 1.0) == pytest.approx(0.4)
    assert first_time_staying_below(t, np.zeros(6), 1.0) == 0.0
    assert first_time_staying_below(t, np.array([0, 0, 0, 0, 0, 2.0]), 1.0) == np.inf


# -- anymal_circle (sec. 5.5.2, Fig. 5.11), short ----------------------------------------------


def test_circle_short_tracks_precisely(circle_short):
    """The torso tracks the horizontal circle within 2 mm (thesis: 'tracked precisely')."""
    _, _, _, metrics = circle_short
    assert metrics["tracking_error_max"] < 2e-3
    assert metrics["torso_height_error_max"] < 5e-3


def test_circle_short_recovers_from_the_push_with_all_feet_in_contact(circle_short):
    """The push deflects the torso > tolerance, it recovers within 1 s; no foot loses contact."""
    _, scenario, _, metrics = circle_short
    assert metrics["push_peak_error"] > 2 * scenario.metrics.recovery_tolerance
    assert 0.0 < metrics["recovery_time"] < 1.0
    assert metrics["error_after_recovery_max"] < scenario.metrics.recovery_tolerance
    assert metrics["all_feet_in_contact"] and min(metrics["min_normal_force"]) > 0.0
    assert not metrics["feet_slipped"] and not metrics["fell"]


def test_foot_contact_forces_carry_the_robot_weight(circle_short):
    """Before the push, Σ f_z of the measured foot forces equals m g within 2 % (Newton)."""
    built, scenario, context, _ = circle_short

    t, F = log_arrays(built, "foot_forces", context)
    plant = built.plant
    robot = plant.GetBodyByName("base").model_instance()  # not the static ground link's mass
    mass = plant.CalcTotalMass(plant.CreateDefaultContext(), [robot])  # [kg]
    quiet = (t > 0.5) & (t < scenario.push.start)
    vertical = F.reshape(len(LEGS), 3, -1)[:, 2, quiet].sum(axis=0)
    np.testing.assert_allclose(vertical, mass * GRAVITY, rtol=0.02)


# -- fault-study keys: push.magnitude, controller.base_mass_error -------------------------------

STANDING_SHORT = [
    "duration=1.5",
    "reference.kind=hold",
    "push.duration=0.0",
    "logger.rerun=false",
]


def _torso_mass(plant, context) -> float:
    """The torso's mass [kg]: the welded links base and base_inertia."""
    return sum(plant.GetBodyByName(name).get_mass(context) for name in anymal.TORSO_LINKS)


def _urdf_torso_mass() -> float:
    """The torso mass [kg] the installed URDF publishes (base + base_inertia <mass>)."""
    robot = ET.parse(anymal.urdf_path()).getroot()
    links = {link.get("name"): link for link in robot.findall("link")}
    return sum(float(links[name].find("inertial/mass").get("value")) for name in anymal.TORSO_LINKS)


@pytest.mark.parametrize(
    "magnitude, expected",
    [(100.0, [60.0, 80.0, 0.0]), (0.0, [3.0, 4.0, 0.0])],
)
def test_push_magnitude_scales_the_push_along_its_direction(magnitude, expected):
    """A push.magnitude > 0 logs a push of that norm along push.force (1e-12 N); 0 keeps it."""
    overrides = [
        "duration=0.2",
        "push.start=0.05",
        "push.duration=0.1",
        "push.force=[3.0, 4.0, 0.0]",
        f"push.magnitude={magnitude}",
        "logger.rerun=false",
        "logger.signal_period=0.0025",
    ]
    built, _, context, _ = _run("anymal_circle", overrides)
    t, F = log_arrays(built, "push_force", context)
    inside = (t >= 0.05 + 1e-9) & (t < 0.15 - 1e-9)
    assert inside.sum() > 10
    np.testing.assert_allclose(F[:, inside], np.tile(np.c_[expected], inside.sum()), atol=1e-12)
    np.testing.assert_array_equal(F[:, (t < 0.05 - 1e-9) | (t >= 0.15 + 1e-9)], 0.0)
    push = built.diagram.GetSubsystemByName("push")
    np.testing.assert_allclose(push.force_at(0.1), expected, atol=1e-12)
    if magnitude > 0:
        assert np.linalg.norm(F[:, inside], axis=0) == pytest.approx(magnitude, abs=1e-12)


@pytest.fixture(scope="module")
def standing_runs():
    """1.5 s standing runs (hold reference, no push) with base_mass_error 0 and 0.2."""
    return {
        error: _run("anymal_circle", STANDING_SHORT + [f"controller.base_mass_error={error}"])
        for error in (0.0, 0.2)
    }


def test_base_mass_error_scales_only_the_controllers_torso_mass(standing_runs):
    """With e = 0.2 the controller's torso model is 1.2 × the URDF's (1e-12 kg), the sim's is not.

    Read from the contexts the systems compute with: the simulated plant's in the diagram's
    context, and the controller's model plant's default context (the one the controller makes for
    itself and builds its kinematic forest from); the whole spatial inertia scales, the CoM stays.
    """
    published = _urdf_torso_mass()  # [kg]
    for error, (built, _, root_context, _) in standing_runs.items():
        plant = built.plant
        sim_context = plant.GetMyContextFromRoot(root_context)
        model = built.controller.float_plant()
        assert model is not plant
        model_context = model.CreateDefaultContext()
        assert _torso_mass(plant, sim_context) == pytest.approx(published, abs=1e-12)
        assert _torso_mass(model, model_context) == pytest.approx(
            (1.0 + error) * published, abs=1e-12
        )
        body = "base_inertia"
        true = plant.GetBodyByName(body).CalcSpatialInertiaInBodyFrame(sim_context)
        wrong = model.GetBodyByName(body).CalcSpatialInertiaInBodyFrame(model_context)
        np.testing.assert_allclose(wrong.get_com(), true.get_com(), atol=1e-15)
        np.testing.assert_allclose(
            wrong.CalcRotationalInertia().CopyToFullMatrix3(),
            (1.0 + error) * true.CalcRotationalInertia().CopyToFullMatrix3(),
            atol=1e-12,
        )


def test_base_mass_error_lifts_the_standing_torso_by_the_weight_error_over_k(standing_runs):
    """A 20 % too heavy torso model over-compensates gravity: the torso rises by Δm g / K_z (±10 %).

    The extra model weight Δm g = e m_torso g is pushed up through the contacts and only the
    torso spring K_z holds it (the model's leg masses are right). Measured: the mean height over
    the last 0.2 s of a 1.5 s stand minus the error-free run's (≈ 1.3 mm of its own).
    """

    def settled_height_error(run):
        built, _, context, _ = run
        t, x = log_arrays(built, "state", context)
        return float(np.mean(x[6, t >= 1.3] - built.p0[2]))  # [m]

    exact, wrong = (settled_height_error(standing_runs[error]) for error in (0.0, 0.2))
    _, scenario, _, metrics = standing_runs[0.2]
    expected = 0.2 * _urdf_torso_mass() * GRAVITY / scenario.controller.kp[2]  # [m]
    assert abs(wrong) > abs(exact) + 0.02
    assert wrong - exact == pytest.approx(expected, rel=0.10)
    assert not metrics["fell"] and metrics["all_feet_in_contact"]


@pytest.mark.parametrize(
    "override, key",
    [
        ("controller.base_mass_error=-1.0", "controller.base_mass_error"),
        ("controller.base_mass_error=-2.5", "controller.base_mass_error"),
        ("controller.base_mass_error=.nan", "controller.base_mass_error"),
        ("controller.base_mass_error=.inf", "controller.base_mass_error"),
        ("push.magnitude=-5.0", "push.magnitude"),
        ("push.magnitude=.inf", "push.magnitude"),
    ],
)
def test_bad_fault_study_values_raise_config_error_naming_the_key(override, key):
    """base_mass_error ≤ −1 or non-finite, a negative or infinite push.magnitude: ConfigError."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as raised:
        get_scenario("anymal_circle").build(load_scenario("anymal_circle", [override]))
    assert raised.value.key == key


def test_push_magnitude_without_a_direction_raises_config_error():
    """push.magnitude > 0 with a zero push.force has no direction: ConfigError naming push.force."""
    scenario = load_scenario("anymal_circle", ["push.magnitude=50.0", "push.force=[0, 0, 0]"])
    with pytest.raises(ConfigError, match=r"push\.force"):
        get_scenario("anymal_circle").build(scenario)


# -- anymal_ramp (sec. 5.5.3), short -----------------------------------------------------------


def test_ramp_short_push_gives_spring_deflection_and_keeps_contact(ramp_short):
    """A sustained x-push deflects the torso by F/K_x (±5 %), y and z stay within 2 mm."""
    _, metrics = ramp_short
    assert metrics["push_axis"] == "x"
    assert metrics["deflection_ratio"] == pytest.approx(1.0, abs=0.05)
    assert metrics["max_stiff_axes_deviation"] < 2e-3
    assert metrics["kept_contact"], metrics


def test_ramp_short_returns_like_a_damped_spring(ramp_short):
    """After the release x(t) is m ẍ + D ẋ + K x = 0 with the commanded K, D (fit error < 5 %).

    The fitted mass must be the robot's (31.5 kg total; the torso-space inertia Λ_c lies between
    the torso and the total mass); the damped return does not overshoot by more than 1 cm.
    """
    _, metrics = ramp_short
    assert metrics["spring_damper_fit_error"] < 0.05
    assert 15.0 < metrics["spring_damper_mass"] < 40.0
    assert metrics["overshoot"] < 0.01


def test_ramp_short_writes_figures_recording_and_metrics(ramp_short):
    """RunSimulation leaves the torso figure, the .rrd recording and metrics.json."""
    out, metrics = ramp_short
    assert (out / "recording.rrd").stat().st_size > 10_000
    assert all(p.endswith(".png") for p in metrics["files"]["figures"])
    assert (out / "anymal_ramp_torso.png").stat().st_size > 10_000
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["deflection_ratio"] == pytest.approx(metrics["deflection_ratio"])


def test_ramp_short_without_contact_forces_slips_or_loses_contact():
    """With zero commanded contact forces the same push makes the feet slip or lose contact."""
    _, _, _, metrics = _run(
        "anymal_ramp", RAMP_SHORT + ["controller.contact_force=0.0", "logger.rerun=false"]
    )
    assert not metrics["kept_contact"]
    assert metrics["feet_slipped"] or not metrics["all_feet_in_contact"]


def test_bench_anymal_realtime_reports_a_factor():
    """The benchmark's real-time factor is its simulated over its wall time; a tick time comes too.

    (A timing itself is never asserted: only that the reported numbers are consistent.)
    """
    from primo.analysis.bench.anymal import bench_anymal_realtime

    result = bench_anymal_realtime(duration=0.3)
    assert result["sim_time_s"] == 0.3 and result["wall_time_s"] > 0
    assert result["realtime_factor"] == pytest.approx(0.3 / result["wall_time_s"], rel=1e-12)
    assert result["meets_target"] == (result["realtime_factor"] >= result["target"])
    assert result["controller_tick"]["median_us"] > 0
    assert result["target"] == 3.0


# -- full experiments ----------------------------------------------------------------------------


@pytest.mark.slow
def test_circle_full_fig_5_11():
    """Fig. 5.11: 24 s circle, push at 18 s: precise tracking, recovery < 1.5 s, all feet hold."""
    _, scenario, _, metrics = _run("anymal_circle", ["logger.rerun=false"])
    assert metrics["tracking_error_max"] < 2e-3
    assert metrics["push_peak_error"] > 2 * scenario.metrics.recovery_tolerance
    assert 0.0 < metrics["recovery_time"] < 1.5
    assert metrics["kept_contact"], metrics


@pytest.mark.slow
def test_circle_full_pushing_feet_reduce_friction_use():
    """Commanding the feet to push (50 N) lowers the friction ratio ‖f_t‖/f_n vs zero forces."""
    overrides = ["duration=6.0", "push.duration=0.0", "logger.rerun=false"]
    _, _, _, pushing = _run("anymal_circle", overrides)
    _, _, _, zero = _run("anymal_circle", overrides + ["controller.contact_force=0.0"])
    assert max(pushing["max_friction_ratio"]) < max(zero["max_friction_ratio"])


@pytest.mark.slow
@pytest.mark.parametrize("contact_force, holds", [(150.0, True), (0.0, False)])
def test_ramp_full_with_and_without_contact_forces(contact_force, holds):
    """Sec. 5.5.3: with 150 N per foot the 60 N push is a spring response; with 0 N it fails."""
    _, _, _, metrics = _run(
        "anymal_ramp", [f"controller.contact_force={contact_force}", "logger.rerun=false"]
    )
    assert metrics["kept_contact"] is holds
    if holds:
        assert metrics["deflection_ratio"] == pytest.approx(1.0, abs=0.05)
        assert metrics["max_stiff_axes_deviation"] < 2e-3


@pytest.mark.parametrize(
    "direction, magnitude, expected",
    [([0.6, -0.8], 50.0, [30.0, -40.0, 0.0]), ([-2.0, 0.0], 20.0, [-20.0, 0.0, 0.0])],
)
def test_push_horizontal_direction_sets_a_horizontal_push(direction, magnitude, expected):
    """push.horizontal_direction (d_x, d_y) with a magnitude: F_W = m (d_x, d_y, 0)/‖d‖ (1e-12).

    push.force's own direction (here vertical) no longer counts.
    """
    from primo.diagrams.registry import load_scenario

    scenario = load_scenario(
        "anymal_circle",
        [
            "logger.rerun=false",
            "push.force=[0.0, 0.0, 1.0]",
            f"push.horizontal_direction={direction}",
            f"push.magnitude={magnitude}",
        ],
    )
    built = MakeAnymalDiagram(scenario)
    push = built.diagram.GetSubsystemByName("push")
    np.testing.assert_allclose(push.force_at(scenario.push.start + 0.1), expected, atol=1e-12)
    np.testing.assert_allclose(built.push_force_W, expected, atol=1e-12)


@pytest.mark.parametrize(
    "overrides",
    [
        ["push.horizontal_direction=[1.0, 0.0]"],  # no magnitude
        ["push.horizontal_direction=[1.0, 0.0, 0.0]", "push.magnitude=10.0"],
        ["push.horizontal_direction=[0.0, 0.0]", "push.magnitude=10.0"],  # no direction
    ],
)
def test_bad_push_horizontal_direction_raises_naming_the_key(overrides):
    """A direction without a magnitude, of the wrong length, or zero: ConfigError."""
    from primo.diagrams.registry import load_scenario

    scenario = load_scenario("anymal_circle", ["logger.rerun=false", *overrides])
    with pytest.raises(ConfigError, match="push") as error:
        MakeAnymalDiagram(scenario)
    assert error.value.key in ("push.horizontal_direction", "push.force")
