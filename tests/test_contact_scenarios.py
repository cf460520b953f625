"""Tests of the ch. 5 experiments: short versions by default, the full YAML runs ``slow``."""

import numpy as np
import pytest

from primo.diagrams.contact.build import (
    MakeContactDiagram,
    MakeHandDiagram,
    SetFingertipObjectFriction,
)
from primo.diagrams.contact.build_wiping import TABLE_SIZE
from primo.diagrams.contact.control import hand_pidc_config, wiping_pidc_config
from primo.diagrams.contact.metrics import hand_metrics, wiping_metrics
from primo.diagrams.registry import get_scenario, load_scenario, scenario_names
from primo.diagrams.simulate import SimulateBuilt
from primo.systems.core.errors import ConfigError

HAND = ("hand_box_circle", "hand_cylinder_mass_change", "hand_gravity_assist")


def _run(name, overrides=()):
    scenario = load_scenario(name, ["logger.rerun=false", "logger.signal_period=0.002", *overrides])
    if scenario.kind == "wiping":
        scenario.logger.signal_period = 1e-3  # the force std is per plant step
    built = MakeContactDiagram(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    context = simulator.get_context()
    if scenario.kind == "wiping":
        return wiping_metrics(built, scenario, context)
    return hand_metrics(built, scenario, context)


def test_registered():
    """The four ch. 5 scenarios are in the registry and load from their YAML."""
    for name in ("lwr_wiping", *HAND):
        assert name in scenario_names()
        load_scenario(name)
        assert get_scenario(name).build is MakeContactDiagram


def test_hand_box_lift_and_circle_short():
    """Box (9.2 kg) held by friction: lift without drop, circle with a small RMS error.

    Lifted 0.1 m, then on a 0.1 m circle; predicted contact forces stay inside the friction cones.
    """
    m = _run(
        "hand_box_circle",
        [
            "duration=2.2",
            "motion.lift_start=0.1",
            "motion.lift_duration=0.8",
            "motion.circle_start=1.2",
        ],
    )
    assert m["object_drop_max"] < 1e-3  # [m] never below its start height
    assert abs(m["object_height_final"] - 0.1) < 0.02  # lifted (on the circle plane)
    assert m["circle_rms_error"] < 0.012  # [m]
    assert m["circle_rms_error_estimated"] < 0.012  # [m] w.r.t. the estimate
    assert m["friction_violation_fraction"] == 0.0
    assert m["contact_drift_max"] < 0.02  # [m] fingertip points relative to the object


def test_qp_force_distribution_holds_the_box_the_heuristic_drops():
    """20 N squeeze per finger (4 × 20 N × μ 1 < m g = 90 N): the heuristic drops the box.

    With ``controller.force_distribution=qp`` (predicted forces kept in the cones of the
    controller's μ = 0.5 with a 2 N margin) the squeeze rises as needed: the box is lifted
    and held, no predicted force leaves its cone.
    """
    common = [
        "duration=1.6",
        "motion.lift_start=0.1",
        "motion.lift_duration=0.8",
        "motion.circle_diameter=0.0",
        "motion.squeeze=20.0",
        "motion.squeeze_start=20.0",
        "controller.mu=0.5",
    ]
    heuristic = _run("hand_box_circle", common)
    qp = _run("hand_box_circle", [*common, "controller.force_distribution=qp"])
    assert heuristic["object_drop_max"] > 0.02  # [m] slipped out
    assert heuristic["friction_violation_fraction"] > 0.5
    assert qp["object_drop_max"] < 1e-3
    assert abs(qp["object_height_final"] - 0.1) < 0.01  # lifted
    assert qp["friction_violation_fraction"] == 0.0
    assert qp["friction_margin_min"] > 1.0  # [N] (2 N on the pyramid, up to solver tolerance)


def test_neglecting_object_dynamics_causes_steady_state_error():
    """With m_o = 0, I_o = 0 the held box sags by centimeters; with the model it does not."""
    common = [
        "duration=1.0",
        "motion.lift=0.0",
        "motion.circle_diameter=0.0",
        "motion.lift_start=0.0",
        "motion.lift_duration=0.1",
    ]
    with_model = _run("hand_box_circle", common)
    without = _run("hand_box_circle", [*common, "controller.neglect_object=true"])
    assert with_model["hold_error_mean"] < 2e-3
    assert without["hold_error_z_mean"] > 10 * max(with_model["hold_error_mean"], 1e-3)


def test_hand_box_hold_height_error_exact_model():
    """Exact object model, no disturbance: after the lift the box holds its height (< 0.5 mm).

    What remains is the SAP creep of the plates' feet down the box (≈ 74 µm/s at the 5 ms step
    under ≈ 7.5 N of tangential load per foot): the estimator follows the fingertips, so the
    true box sinks with them, ≈ 0.2 mm in the hold window [2.3, 2.5] s; with the true object
    state it is < 0.1 mm. A posture stiffness toward the pre-lift default_q (K = 5) pushed the
    box down by 8.6 N through the plates' moments: 2.3 mm (issue 17).
    """
    common = ["duration=2.5", "motion.circle_diameter=0.0"]
    estimated = _run("hand_box_circle", common)
    true = _run("hand_box_circle", [*common, 'controller.state_source="true"'])
    assert 0.0 < estimated["hold_error_z_mean"] < 0.5e-3  # [m]
    assert abs(true["hold_error_z_mean"]) < 0.1e-3  # [m]


def test_mass_change_short():
    """Cylinder +3 kg at t = 0.3 s: it sinks; after three 1 kg model updates it is back."""
    m = _run(
        "hand_cylinder_mass_change",
        ["duration=3.0", "mass_change.time=0.3", "mass_change.update_times=[0.9, 1.5, 2.1]"],
    )
    assert m["z_error_before_mass_change"] < 1e-3
    assert m["z_drop_after_mass_change"] > 0.01  # [m] (≈ 3 kg g / K = 2.9 cm)
    assert m["z_error_before_update_1"] < m["z_error_before_update_2"] < 0
    assert m["z_error_final"] < 2e-3  # [m] back at the target
    assert m["friction_violation_fraction"] == 0.0


def test_gravity_assist_short():
    """K = 0, damping only: a push moves the box, which then stays (drift < 5 mm/s), grasped."""
    m = _run(
        "hand_gravity_assist",
        [
            "duration=2.2",
            "push.start=0.2",
            "push.duration=0.4",
            "push.settle=0.6",
            "push.drift_window=0.8",
        ],
    )
    assert m["push_displacement"] > 0.01  # [m]
    assert m["drift_speed"] < 5e-3  # [m/s]
    assert m["object_drop_max"] < 0.02
    assert m["friction_violation_fraction"] == 0.0


def test_wiping_short_pidc_and_sot():
    """Wiping (2.5 s): the sampled normal force is the commanded 5 N and the circle is tracked.

    After the 1 s transient (force ramp, circle start): mean within ±0.25 N of 5 N, per-sample
    (1 ms) std < 0.5 N, x-y RMS error < 5 mm, orientation held to 0.05 rad. With the exact model
    PIDC and the SoT baseline give the same τ (primo.systems.controllers.pidc.controller docstring),
    so their runs agree.
    """
    m = _run("lwr_wiping", ["duration=2.5"])
    for scheme in ("pidc", "sot"):
        assert abs(m[f"{scheme}_contact_force_mean"] - 5.0) < 0.25  # [N]
        assert m[f"{scheme}_contact_force_std"] < 0.5  # [N] per 1 ms sample
        assert m[f"{scheme}_tracking_error_rms"] < 5e-3  # [m]
        assert m[f"{scheme}_orientation_error_max"] < 0.05  # [rad]
        assert m[f"{scheme}_torque_abs_mean"] > 0.1  # [N·m] (the arm is driven)
    for key in ("contact_force_mean", "contact_force_std", "tracking_error_rms", "torque_abs_mean"):
        assert m[f"pidc_{key}"] == pytest.approx(m[f"sot_{key}"], rel=1e-6, abs=1e-9)


def test_wiping_controller_constrains_only_the_normal():
    """The wiping contact is one normal row at tool_tip: ‖J_c q̇‖ = |v_z|, tangential slip free."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from primo import models
    from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController

    scenario = load_scenario("lwr_wiping")
    config = wiping_pidc_config(scenario)
    assert [(c.frame, c.kind, c.normal) for c in config.contacts] == [
        ("tool_tip", "normal", (0.0, 0.0, 1.0))
    ]
    model = models.load("lwr", tool_shape=scenario.wiping.tool)
    controller = ProjectedInverseDynamicsController(model, config)
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q = np.asarray(scenario.wiping.start_q) + 0.05 * rng.standard_normal(7)
    v = rng.standard_normal(7)
    controller.get_state_input_port().FixValue(context, np.r_[q, v])
    for name, value in (
        ("position_desired", [0.5, 0.0]),
        ("velocity_desired", [0.0, 0.0]),
        ("acceleration_desired", [0.0, 0.0]),
        ("orientation_desired", [0.0, 1.0, 0.0, 0.0]),
        ("contact_force_desired", [5.0]),
    ):
        controller.GetInputPort(name).FixValue(context, value)
    plant = model.plant
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    world = plant.world_frame()
    J_v = plant.CalcJacobianTranslationalVelocity(
        plant_context, JacobianWrtVariable.kV, model.frame("tool_tip"), np.zeros(3), world, world
    )
    v_tip = J_v @ v  # [m/s]
    assert np.linalg.norm(v_tip[:2]) > 0.1  # the tip also slides (a point row would see it)
    rate = controller.GetOutputPort("constraint_velocity").Eval(context)[0]
    assert rate == pytest.approx(abs(v_tip[2]), rel=1e-10)  # ‖J_c q̇‖ = |v_z| only


def test_wiping_ball_tool_tip_is_the_contact_point():
    """The ball tool is a sphere centered at ee; tool_tip is R along z_ee (its outermost point)."""
    from pydrake.geometry import Role, Sphere
    from pydrake.systems.framework import DiagramBuilder

    from primo import models
    from primo.models import lwr
    from primo.systems.core.errors import UnknownNameError

    model = models.load("lwr", builder=DiagramBuilder(), tool_shape="ball")
    plant, scene_graph = model.plant, model.scene_graph
    inspector = scene_graph.model_inspector()
    (tool,) = [
        g
        for g in inspector.GetAllGeometryIds(Role.kProximity)
        if inspector.GetName(g).endswith("tool_collision")
    ]
    shape = inspector.GetShape(tool)
    assert isinstance(shape, Sphere) and shape.radius() == lwr.TOOL_BALL_RADIUS
    context = plant.CreateDefaultContext()
    X_WG = plant.EvalBodyPoseInWorld(
        context, plant.GetBodyFromFrameId(inspector.GetFrameId(tool))
    ) @ inspector.GetPoseInFrame(tool)
    X_WE = model.frame("ee").CalcPoseInWorld(context)
    X_WT = model.frame("tool_tip").CalcPoseInWorld(context)
    np.testing.assert_allclose(X_WG.translation(), X_WE.translation(), atol=1e-12)
    expected = X_WE.translation() + lwr.TOOL_BALL_RADIUS * X_WE.rotation().matrix()[:, 2]
    np.testing.assert_allclose(X_WT.translation(), expected, atol=1e-12)
    disc = models.load("lwr")
    disc_context = disc.plant.CreateDefaultContext()
    np.testing.assert_allclose(  # the disc's tip is its face at ee
        disc.frame("tool_tip").CalcPoseInWorld(disc_context).translation(),
        disc.frame("ee").CalcPoseInWorld(disc_context).translation(),
        atol=1e-12,
    )
    with pytest.raises(UnknownNameError):
        models.load("lwr", tool_shape="cube")


def test_normal_force_command_ramp_and_integral():
    """NormalForceCommand: ramped f_ref; PI on f_ref − n·F_meas; clamped at 0 and at ±f_des."""
    from primo.systems.sources.normal_force_command import NormalForceCommand

    open_loop = NormalForceCommand(5.0, 0.2, 0.0, 0.0, 1e-3)
    context = open_loop.CreateDefaultContext()
    open_loop.GetInputPort("force_measured").FixValue(context, [0.0, 0.0, 3.0])
    for t, expected in ((0.0, 0.0), (0.1, 2.5), (0.2, 5.0), (1.0, 5.0)):
        context.SetTime(t)
        assert open_loop.GetOutputPort("force_command").Eval(context)[0] == pytest.approx(expected)
    pi = NormalForceCommand(5.0, 0.0, 0.5, 50.0, 1e-3)
    context = pi.CreateDefaultContext()
    pi.GetInputPort("force_measured").FixValue(context, [1.0, 2.0, 4.0])  # f_n = 4 N, e = 1 N
    assert pi.GetOutputPort("force_command").Eval(context)[0] == pytest.approx(5.5)
    updated = pi.EvalUniquePeriodicDiscreteUpdate(context)
    assert updated.get_vector().GetAtIndex(0) == pytest.approx(1e-3)  # z += dt e
    context.SetDiscreteState(0, [1.0])  # k_i z = 50 N → clamped to f_des / k_i
    updated = pi.EvalUniquePeriodicDiscreteUpdate(context)
    assert updated.get_vector().GetAtIndex(0) == pytest.approx(0.1)
    pi.GetInputPort("force_measured").FixValue(context, [0.0, 0.0, 100.0])
    context.SetDiscreteState(0, [0.0])
    assert pi.GetOutputPort("force_command").Eval(context)[0] == 0.0  # never pulls
    with pytest.raises(ConfigError):
        NormalForceCommand(-1.0, 0.0, 0.0, 0.0, 1e-3)


@pytest.mark.slow
def test_wiping_simulation_choices_are_needed():
    """Without the fixes the force is off: SAP impulsive, flat disc chatter, open loop ±0.5 N."""
    sap = _run(
        "lwr_wiping", ["duration=2.0", "contact_approximation=sap", "wiping.compare_sot=false"]
    )
    assert sap["pidc_contact_force_std"] > 5.0  # [N] SAP lifts the sliding contact off
    disc = _run("lwr_wiping", ["duration=2.0", "wiping.tool=disc", "wiping.compare_sot=false"])
    assert disc["pidc_contact_force_std"] > 0.5  # [N] the flat disc rocks on its rim
    open_loop = _run(
        "lwr_wiping", ["duration=4.0", "wiping.force_ki=0.0", "wiping.compare_sot=false"]
    )
    assert open_loop["pidc_contact_force_std"] > 0.5  # [N] friction-induced normal force
    assert abs(open_loop["pidc_contact_force_mean"] - 5.0) < 0.5


def test_hand_hold_linearization_is_stable():
    """The rigid-grasp closed loop at rest is stable with the expected poles.

    The poles are those of the object PD, s² + D s + K, and of the nullspace posture PD (exact
    model). The YAML's posture has no stiffness (K = 0: the point-contact model's plate
    rotations are neutral, a zero pole), so the test gives it one.
    """
    from primo.analysis.linearization import AnalyzeStability

    scenario = load_scenario("hand_box_circle", ["controller.posture_kp=5.0"])
    built = MakeHandDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context)
    assert report.stable
    c = scenario.controller
    expected = np.r_[np.roots([1.0, c.kd[0], c.kp[0]]), np.roots([1.0, c.posture_kd, c.posture_kp])]
    assert report.margin == pytest.approx(expected.real.max(), abs=1e-3)
    assert np.min(report.eigenvalues.real) == pytest.approx(expected.real.min(), abs=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["hand_box_circle", "hand_cylinder_mass_change", "hand_gravity_assist", "lwr_wiping"]
)
def test_full_experiments(name):
    """The full YAML experiments satisfy the thesis claims (see the short versions)."""
    m = _run(name)
    if name == "hand_box_circle":
        assert m["object_drop_max"] < 1e-3 and m["circle_rms_error"] < 0.012
        assert m["contact_drift_max"] < 0.03
    elif name == "hand_cylinder_mass_change":
        assert m["z_drop_after_mass_change"] > 0.01 and m["z_error_final"] < 2e-3
    elif name == "hand_gravity_assist":
        assert m["push_displacement"] > 0.01 and m["drift_speed"] < 5e-3
    else:
        for scheme in ("pidc", "sot"):
            assert abs(m[f"{scheme}_contact_force_mean"] - 5.0) < 0.25
            assert m[f"{scheme}_contact_force_std"] < 0.5
            assert m[f"{scheme}_tracking_error_rms"] < 5e-3


@pytest.mark.parametrize("fingertip, candidates", [("sphere", 15), ("plate", 79)])
def test_hand_collision_candidates_are_fingertips_object_and_table(fingertip, candidates):
    """After the filter only fingertip/object/table pairs are checked; the links are clear.

    At the grasp posture every filtered arm-link geometry is ≥ 2 cm from every other geometry
    (so the filter removes no contact the experiments could have). Candidates: sphere 6
    geometries → C(6, 2) = 15 pairs; plate 12 feet + object + table → C(14, 2) − 4·C(3, 2) = 79
    (the feet of one plate are one body).
    """
    from pydrake.systems.framework import DiagramBuilder

    from primo import models
    from primo.models.lwr_hand import filter_arm_link_collisions

    def kept(name: str) -> bool:
        return name in {"fingertip_collision", "object_collision", "top"} or (
            fingertip == "plate" and name.startswith("fingertip_foot")
        )

    builder = DiagramBuilder()
    model = models.load("lwr_hand", builder=builder, time_step=1e-3, fingertip=fingertip)
    inspector = model.scene_graph.model_inspector()
    unfiltered = inspector.GetCollisionCandidates()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = model.scene_graph.get_query_output_port().Eval(
        model.scene_graph.GetMyContextFromRoot(context)
    )
    distances = query.ComputeSignedDistancePairwiseClosestPoints(max_distance=0.05)
    for pair in distances:
        names = [inspector.GetName(g).split("::")[1] for g in (pair.id_A, pair.id_B)]
        if not all(kept(n) for n in names):
            assert pair.distance > 0.02, names
    assert len(unfiltered) > 600

    builder = DiagramBuilder()
    model = models.load("lwr_hand", builder=builder, time_step=1e-3, fingertip=fingertip)
    assert filter_arm_link_collisions(model.plant, model.scene_graph) == candidates
    inspector = model.scene_graph.model_inspector()
    for a, b in inspector.GetCollisionCandidates():
        assert all(kept(inspector.GetName(g).split("::")[1]) for g in (a, b))


def test_hand_plate_fingertips_do_not_roll_during_the_lift():
    """Plate fingertips (the YAML default): lifting the box 0.1 m, no fingertip turns > 3°.

    The YAML's lift (minimum jerk over 1.5 s), deterministic (no random input). Measured
    ≈ 1.2°; the estimated yaw stays within 1e-3 rad of the true yaw and the fingertip points
    drift < 2 mm on the faces. (The sphere pitches ≈ 35° in the full experiment; the plates do
    tip during faster lifts: ≈ 6° over 1.1 s, ≈ 12° over 0.8 s, the sphere ≈ 45° there.)
    """
    scenario = load_scenario("hand_box_circle")
    assert scenario.fingertip == "plate"
    m = _run(
        "hand_box_circle",
        ["duration=1.8", "motion.lift_start=0.1", "motion.circle_diameter=0.0"],
    )
    assert abs(m["object_height_final"] - 0.1) < 0.01  # [m] lifted
    assert m["fingertip_rotation_max"] < np.radians(3.0)  # [rad]
    assert m["yaw_error_max"] < 1e-3  # [rad]
    assert m["contact_drift_max"] < 2e-3  # [m]


def test_hand_control_period_hold_starts_at_the_initial_torque():
    """controller.period > 0: a zero-order hold whose initial state is the controller's torque."""
    scenario = load_scenario("hand_box_circle", ["logger.rerun=false", "controller.period=0.005"])
    built = MakeHandDiagram(scenario)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    tau = built.controller.get_torque_output_port().Eval(
        built.controller.GetMyContextFromRoot(context)
    )
    held = built.hold.GetMyContextFromRoot(context).get_discrete_state_vector().value()
    np.testing.assert_array_equal(held, tau)
    assert np.abs(tau).max() > 1.0  # [N·m] a real (non-zero) torque
    applied = built.plant.get_actuation_input_port().Eval(built.plant.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(applied, tau)
    with pytest.raises(ConfigError):
        MakeHandDiagram(load_scenario("hand_box_circle", ["controller.period=-0.001"]))


# ----------------------------------------------------------------------------------------------
# Fault-study keys: push.magnitude, contact_mu, wiping.surface_height_error, force-error metric
# ----------------------------------------------------------------------------------------------


def _hand_push(overrides=()):
    return load_scenario(
        "hand_box_circle",
        [
            "logger.rerun=false",
            "duration=0.5",
            "push.enabled=true",
            "push.start=0.1",
            "push.duration=0.2",
            *overrides,
        ],
    )


def test_hand_push_magnitude_sets_the_applied_force_norm_and_direction():
    """push.magnitude > 0: F_W = magnitude · force/‖force‖ on the object; 0: force as given."""
    built = MakeHandDiagram(_hand_push(["push.force=[1.0, -2.0, 2.0]", "push.magnitude=60.0"]))
    source = built.force
    expected = np.array([20.0, -40.0, 40.0])  # 60 N · [1, −2, 2] / 3
    np.testing.assert_allclose(source.force_at(0.15), expected, rtol=0, atol=1e-12)
    assert np.linalg.norm(source.force_at(0.15)) == pytest.approx(60.0, abs=1e-12)  # [N]
    np.testing.assert_array_equal(built.push_force_W, source.force_at(0.15))
    for t in (0.0, 0.0999, 0.31, 0.4):  # outside [start, start + duration)
        np.testing.assert_array_equal(source.force_at(t), np.zeros(3))
    # The ports the plant reads: the logged force and the spatial force on the object's origin.
    context = built.diagram.CreateDefaultContext()
    context.SetTime(0.15)
    source_context = source.GetMyContextFromRoot(context)
    np.testing.assert_allclose(
        source.GetOutputPort("force").Eval(source_context), expected, rtol=0, atol=1e-12
    )
    (applied,) = source.GetOutputPort("spatial_forces").Eval(source_context)
    assert applied.body_index == built.plant.GetBodyByName("object").index()
    np.testing.assert_allclose(applied.F_Bq_W.translational(), expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(applied.F_Bq_W.rotational(), np.zeros(3))
    given = MakeHandDiagram(_hand_push(["push.force=[1.0, -2.0, 2.0]"]))  # magnitude 0
    np.testing.assert_array_equal(given.force.force_at(0.15), [1.0, -2.0, 2.0])


def test_hand_push_bad_magnitude_raises_config_error_naming_the_key():
    """A negative or non-finite push.magnitude, or a zero direction, is a ConfigError."""
    for value in ("-1.0", ".nan"):
        with pytest.raises(ConfigError) as error:
            _hand_push([f"push.magnitude={value}"])
        assert error.value.key == "push.magnitude"
    scenario = _hand_push()
    scenario.push.magnitude = -5.0  # past the loader's checks: the builder refuses it too
    with pytest.raises(ConfigError) as error:
        MakeHandDiagram(scenario)
    assert error.value.key == "push.magnitude"
    with pytest.raises(ConfigError) as error:
        MakeHandDiagram(_hand_push(["push.force=[0.0, 0.0, 0.0]", "push.magnitude=30.0"]))
    assert error.value.key == "push.force"


def _friction_of(built, context, names=("object", "fingertip")):
    """{geometry name: CoulombFriction} of the collision geometries of the bodies ``names``.

    Read from the geometry state of the diagram context (what the plant reads every step).
    """
    from pydrake.multibody.tree import BodyIndex

    scene_graph, plant = built.scene_graph, built.plant
    inspector = (
        scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    ).inspector()
    out = {}
    for index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        if body.name() in names:
            for geometry in plant.GetCollisionGeometriesForBody(body):
                properties = inspector.GetProximityProperties(geometry)
                out[inspector.GetName(geometry)] = properties.GetProperty(
                    "material", "coulomb_friction"
                )
    return out


def test_hand_contact_mu_reaches_the_plant_and_not_the_controller():
    """contact_mu sets the simulated fingertip/object friction; controller.mu keeps its belief.

    Every object and fingertip geometry (12 plate feet + the object) carries (μ, μ) exactly, the
    combined fingertip–object μ of Drake's rule is μ, the table keeps its 0.5; the default is the
    model's own 1.0. The plant reads it: μ = 0.2 lets the box slide out where μ = 1 holds it.
    """
    from pydrake.multibody.plant import CalcContactFrictionFromSurfaceProperties

    common = ["duration=0.3", "motion.lift=0.0", "motion.circle_diameter=0.0"]
    scenario = load_scenario("hand_box_circle", ["logger.rerun=false", *common, "contact_mu=0.6"])
    built = MakeHandDiagram(scenario)
    context = built.diagram.CreateDefaultContext()
    friction = _friction_of(built, context)
    assert len(friction) == 13
    for value in friction.values():
        assert (value.static_friction(), value.dynamic_friction()) == (0.6, 0.6)
    foot = next(v for k, v in friction.items() if "fingertip_foot" in k)
    obj = next(v for k, v in friction.items() if "object_collision" in k)
    combined = CalcContactFrictionFromSurfaceProperties(foot, obj)
    assert combined.static_friction() == pytest.approx(0.6, rel=1e-15)
    (table,) = _friction_of(built, context, names=("table",)).values()
    assert table.static_friction() == 0.5  # primo.models.lwr_hand TABLE_MU, unchanged
    assert hand_pidc_config(scenario).mu == 1.0 == scenario.controller.mu  # the belief stays
    default = MakeHandDiagram(load_scenario("hand_box_circle", ["logger.rerun=false"]))
    for value in _friction_of(default, default.diagram.CreateDefaultContext()).values():
        assert (value.static_friction(), value.dynamic_friction()) == (1.0, 1.0)
    held, slipping = (_run("hand_box_circle", [*common, f"contact_mu={mu}"]) for mu in (1.0, 0.2))
    assert held["object_drop_max"] < 1e-4  # [m]
    assert slipping["object_drop_max"] > 0.05  # [m] 4 × 100 N × 0.2 < m g = 90 N
    with pytest.raises(ConfigError) as error:
        load_scenario("hand_box_circle", ["contact_mu=-0.1"])
    assert error.value.key == "contact_mu"
    with pytest.raises(ConfigError) as error:
        SetFingertipObjectFriction(built.plant, built.scene_graph, float("nan"))
    assert error.value.key == "contact_mu"


def _wiping(overrides=()):
    return load_scenario(
        "lwr_wiping", ["logger.rerun=false", "duration=0.6", "wiping.compare_sot=false", *overrides]
    )


def _table_top(built) -> float:
    """Height of the simulated table's top face [m] from its collision box in the SceneGraph."""
    from pydrake.geometry import Role

    inspector = built.scene_graph.model_inspector()
    (top,) = [
        g
        for g in inspector.GetAllGeometryIds(Role.kProximity)
        if inspector.GetName(g) == "table::top"
    ]
    assert inspector.GetShape(top).height() == TABLE_SIZE[2]
    # The table is static (welded to the world): its geometry pose is in the world frame.
    return inspector.GetPoseInFrame(top).translation()[2] + TABLE_SIZE[2] / 2


def test_wiping_surface_height_error_moves_the_simulated_table_not_the_controller():
    """A 4 mm height error raises the simulated table top by 4 mm; the controller's side stays.

    The controllers' nominal surface is the start tool tip (their own model at start_q, read
    back from the controller): the same in both builds and at the nominal table top; the
    controller's model has no table; q0 and the torque at t = 0 are identical.
    """
    nominal, raised = (
        MakeContactDiagram(_wiping([f"wiping.surface_height_error={e}"])) for e in (0.0, 0.004)
    )
    assert _table_top(nominal) == pytest.approx(nominal.p_tool[2], abs=1e-15)  # [m]
    assert _table_top(raised) - _table_top(nominal) == pytest.approx(0.004, abs=1e-15)
    np.testing.assert_allclose(
        raised.p_table_top - nominal.p_table_top, [0.0, 0.0, 0.004], atol=1e-15
    )
    torques, tool_tips = [], []
    for built in (nominal, raised):
        model = built.controller.model()  # the controller's own RobotModel
        assert not model.plant.geometry_source_is_registered()  # no table in its model
        model_context = model.plant.CreateDefaultContext()
        model.plant.SetPositions(model_context, built.initial_q)
        tool_tips.append(model.frame("tool_tip").CalcPoseInWorld(model_context).translation())
        context = built.diagram.CreateDefaultContext()
        built.set_initial_state(context)
        controller_context = built.controller.GetMyContextFromRoot(context)
        torques.append(built.controller.get_torque_output_port().Eval(controller_context).copy())
    np.testing.assert_array_equal(raised.initial_q, nominal.initial_q)
    np.testing.assert_array_equal(tool_tips[0], tool_tips[1])
    np.testing.assert_array_equal(tool_tips[0], nominal.p_tool)
    np.testing.assert_array_equal(torques[0], torques[1])
    with pytest.raises(ConfigError) as error:
        _wiping(["wiping.surface_height_error=.inf"])
    assert error.value.key == "wiping.surface_height_error"
    scenario = _wiping()
    scenario.wiping.surface_height_error = float("nan")  # past the loader: the builder refuses
    with pytest.raises(ConfigError) as error:
        MakeContactDiagram(scenario)
    assert error.value.key == "wiping.surface_height_error"


def test_wiping_force_error_metric_is_the_max_deviation_from_the_reference():
    """pidc_contact_force_error_max[_50ms] = max |f_z − f_ref(t)| after skip, from the log.

    skip = 0.1 s lies inside the 0.2 s force ramp, so the reference's ramp counts; the 50 ms
    running mean is recomputed with a cumulative sum (1 ms samples, 50 per window).
    """
    scenario = _wiping(["wiping.skip=0.1", "logger.signal_period=0.001"])
    built = MakeContactDiagram(scenario)
    simulator, _ = SimulateBuilt(built, scenario.duration)
    context = simulator.get_context()
    m = wiping_metrics(built, scenario, context)
    log = built.loggers["contact_force_sim"].FindLog(context)
    t, f_z = log.sample_times(), log.data()[2]
    keep = t >= 0.1
    w = scenario.wiping
    error = f_z[keep] - w.force * np.minimum(1.0, t[keep] / w.force_ramp)  # [N]
    assert m["pidc_contact_force_error_max"] == pytest.approx(np.abs(error).max(), abs=1e-12)
    c = np.r_[0.0, np.cumsum(error)]
    mean_50ms = (c[50:] - c[:-50]) / 50
    assert m["pidc_contact_force_error_max_50ms"] == pytest.approx(
        np.abs(mean_50ms).max(), abs=1e-12
    )
    assert m["pidc_contact_force_error_max"] >= m["pidc_contact_force_error_max_50ms"] > 0
