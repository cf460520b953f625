"""Tests of the peer benchmark (``analysis/bench/peers.py``) and the LWR URDF (``lwr_urdf``).

The tests that need pinocchio/TSID are skipped when the optional ``peers`` extra is missing.
"""

from __future__ import annotations

import builtins
import re

import numpy as np
import pytest

from primo import models
from primo.analysis.bench import peers as bench_peers
from primo.models.lwr_urdf import lwr_urdf


@pytest.fixture
def pin():
    """Pinocchio (skips the test when the ``peers`` extra is not installed)."""
    pytest.importorskip("tsid")
    return pytest.importorskip("pinocchio")


def _drake_dynamics(plant, context, q, v):
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    return plant.CalcMassMatrix(context), h


@pytest.mark.parametrize("options", [{}, {"tool_shape": "ball"}, {"tool": False}])
def test_lwr_urdf_mass_matrix_and_bias_equal_the_drake_model(pin, options):
    """Pinocchio's M(q) (crba) and h(q, v) (rnea) of the URDF equal the Drake lwr's to 1e-10."""
    model = pin.buildModelFromXML(lwr_urdf(**options))
    data = model.createData()
    lwr = models.load("lwr", **options)
    plant = lwr.plant
    context = plant.CreateDefaultContext()
    assert (model.nq, model.nv) == (plant.num_positions(), plant.num_velocities())
    for i in range(1, model.njoints):  # the same joint order: q_pin = q_drake
        joint = plant.GetJointByName(model.names[i])
        assert joint.position_start() == model.idx_qs[i] == joint.velocity_start()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, v = rng.uniform(-2.0, 2.0, 7), rng.normal(scale=2.0, size=7)
        M, h = _drake_dynamics(plant, context, q, v)
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # crba fills the upper triangle
        h_pin = pin.rnea(model, data, q, v, np.zeros(7))  # C v + g (= Drake's Cv − τ_g)
        np.testing.assert_allclose(M_pin, M, rtol=0, atol=1e-10)
        np.testing.assert_allclose(h_pin, h, rtol=0, atol=1e-10)


def test_lwr_urdf_task_frames_match_the_drake_model(pin):
    """The URDF's ee, tool_tip, shoulder and elbow frames are where the Drake model has them."""
    model = pin.buildModelFromXML(lwr_urdf(tool_shape="ball"))
    data = model.createData()
    lwr = models.load("lwr", tool_shape="ball")
    context = lwr.plant.CreateDefaultContext()
    q = np.random.default_rng(1).uniform(-2.0, 2.0, 7)
    lwr.plant.SetPositions(context, q)
    pin.framesForwardKinematics(model, data, q)
    for frame in ("ee", "tool_tip", "shoulder", "elbow"):
        X_WF = lwr.frame(frame).CalcPoseInWorld(context)
        oMf = data.oMf[model.getFrameId(frame)]
        np.testing.assert_allclose(oMf.translation, X_WF.translation(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(oMf.rotation, X_WF.rotation().matrix(), rtol=0, atol=1e-12)


def test_tsid_posture_tick_equals_the_eq_2_12_torque(pin):
    """TSID's posture-only tick gives eq. 2.12's τ (difference ∝ TSID's Hessian regularization)."""
    from primo.systems.controllers.joint_pd import InverseDynamicsPdController

    plant = models.load("lwr").plant
    controller = InverseDynamicsPdController(plant, kp=400.0, kd=40.0)
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(2)
    reference = [rng.normal(scale=0.5, size=7) for _ in range(3)]
    for name, value in zip(("position", "velocity", "acceleration"), reference):
        controller.GetInputPort(f"{name}_desired").FixValue(context, value)
    # A large weight makes TSID's fixed Hessian regularization (≈ 1e-8 I) negligible.
    peer = bench_peers.tsid_lwr(
        ee=None, posture=(400.0, 40.0, *reference), posture_weight=1e6, q0=reference[0]
    )
    tick = bench_peers.primo_tick(controller, context)
    for x in bench_peers.lwr_states(10, seed=3):
        np.testing.assert_allclose(peer.tick(x[:7], x[7:]), tick(x), rtol=0, atol=1e-9)


def test_anymal_state_conversion_matches_drake_feet_and_base_velocity(pin):
    """Drake → pinocchio ANYmal states: the same foot centres and base spatial velocity."""
    from primo.models import anymal

    robot = models.load("anymal")
    plant = robot.plant
    context = plant.CreateDefaultContext()
    x0 = plant.GetPositionsAndVelocities(context).copy()
    model = pin.buildModelFromUrdf(str(anymal.urdf_path()), pin.JointModelFreeFlyer())
    data = model.createData()
    for x in bench_peers.anymal_states(plant, x0, 5, seed=4):
        rng = np.random.default_rng(5)
        x[: plant.num_positions()] += 0.1 * rng.normal(size=plant.num_positions())  # all of q
        x[plant.num_positions() :] += rng.normal(size=plant.num_velocities())  # and of v
        plant.SetPositionsAndVelocities(context, x)
        q, v = bench_peers.drake_to_pinocchio_state(plant, model, x)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        for leg in anymal.LEGS:
            p_pin = data.oMf[model.getFrameId(f"{leg}_FOOT")].act(
                np.asarray(anymal.FOOT_SPHERE_OFFSET)
            )
            p_drake = robot.frame(f"{leg}_FOOT").CalcPoseInWorld(context).translation()
            np.testing.assert_allclose(p_pin, p_drake, rtol=0, atol=1e-12)
        base = model.getFrameId("base")
        V_pin = pin.getFrameVelocity(model, data, base, pin.LOCAL_WORLD_ALIGNED)
        V_drake = plant.GetBodyByName("base").EvalSpatialVelocityInWorld(context)
        np.testing.assert_allclose(V_pin.angular, V_drake.rotational(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(V_pin.linear, V_drake.translational(), rtol=0, atol=1e-12)


def test_run_bench_peers_quick_prints_the_ratios_of_its_medians(pin, capsys):
    """A few-tick run: every case reports medians, task sets, and prints primo/TSID of them."""
    results = bench_peers.run_bench_peers(repeats=20, blocks=2, warmup=5)
    printed = capsys.readouterr().out
    cases = ("lwr_ee_posture", "lwr_ee_posture_weighted", "lwr_joint_pd", "anymal_standing")
    for case in cases:
        result = results[case]
        assert result["primo_median_us"] > 0 and result["tsid_median_us"] > 0
        assert result["ratio"] == pytest.approx(
            result["primo_median_us"] / result["tsid_median_us"], rel=1e-12
        )
        assert result["primo_tasks"] and result["tsid_tasks"]
        assert result["ratio_in_place"] == pytest.approx(
            result["primo_in_place_median_us"] / result["tsid_median_us"], rel=1e-12
        )
        match = re.search(
            rf"^{case}: primo (\S+) µs, TSID (\S+) µs, primo/TSID (\S+); in place (\S+) µs, "
            rf"(\S+)$",
            printed,
            re.M,
        )
        assert match, printed
        primo, peer, ratio, in_place, in_place_ratio = (float(x) for x in match.groups())
        assert in_place == pytest.approx(result["primo_in_place_median_us"], rel=1e-3)
        assert in_place_ratio == pytest.approx(result["ratio_in_place"], rel=1e-3)
        assert primo == pytest.approx(result["primo_median_us"], rel=1e-3)
        assert peer == pytest.approx(result["tsid_median_us"], rel=1e-3)
        assert ratio == pytest.approx(result["ratio"], rel=1e-3)
        assert ratio == pytest.approx(primo / peer, rel=2e-3)
    assert results["lwr_joint_pd"]["max_torque_difference_Nm"] < 1e-4
    standing = results["anymal_standing"]
    assert standing["tsid_support_force_N"] == pytest.approx(standing["weight_N"], rel=1e-2)
    assert results["ticks"] == 20


def test_run_bench_peers_without_tsid_names_the_extra(monkeypatch):
    """Without TSID the benchmark raises ImportError naming ``pip install -e '.[peers]'``."""
    real_import = builtins.__import__

    def no_tsid(name, *args, **kwargs):
        if name.split(".")[0] == "tsid":
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tsid)
    with pytest.raises(ImportError, match=re.escape("pip install -e '.[peers]'")):
        bench_peers.run_bench_peers(repeats=1)


@pytest.mark.parametrize("case", ["joint_pd", "dynghc", "pidc"])
def test_in_place_tick_equals_the_fix_value_tick(case):
    """The in-place state write gives FixValue's torque bit for bit, state after state.

    Alternating between the two ticks on 12 seeded states checks that writing into the held
    fixed value invalidates the torque (a stale cache would repeat the previous torque).
    """
    from primo.systems.controllers.dynghc.controller import DynGhcController
    from primo.systems.controllers.dynghc.task_spec import TaskSpec
    from primo.systems.controllers.joint_pd import InverseDynamicsPdController

    rng = np.random.default_rng(7)
    if case == "pidc":
        controller, context, plant, x0, _ = bench_peers.primo_anymal()
        states = bench_peers.anymal_states(plant, x0, 12, seed=8)
    else:
        plant = models.load("lwr").plant
        if case == "joint_pd":
            controller = InverseDynamicsPdController(plant, kp=400.0, kd=40.0)
        else:
            specs = [
                TaskSpec("ee", kind="position", frame="ee", kp=100.0, kd=20.0),
                TaskSpec("posture", kind="posture", kp=10.0, kd=5.0),
            ]
            controller = DynGhcController(
                plant, specs, bench_peers.PSI_EE_ABOVE_POSTURE, "inverse_inertia"
            )
        context = controller.CreateDefaultContext()
        for index in range(controller.num_input_ports()):
            port = controller.get_input_port(index)
            if port.get_name() not in ("state", "priorities"):
                port.FixValue(context, rng.normal(scale=0.3, size=port.size()))
        states = bench_peers.lwr_states(12, seed=9)
    fixed = bench_peers.primo_tick(controller, context)
    in_place = bench_peers.primo_tick(controller, context, in_place=True)
    previous = None
    for x in states:
        expected = np.array(fixed(x))
        got = np.array(in_place(x))
        np.testing.assert_array_equal(got, expected)
        if previous is not None:
            assert not np.array_equal(got, previous)  # a new state, a new torque
        previous = got
