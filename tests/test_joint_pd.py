"""The eq. 2.12 inverse-dynamics PD controller and the controller interface."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractValue
from pydrake.systems.controllers import InverseDynamicsController

from primo.systems.controllers.joint_pd import (
    InverseDynamicsPdController,
    InverseDynamicsPdController_,
)
from primo.systems.core.errors import ConfigError, ModelError, NonFiniteInputError, PortSizeError
from primo.systems.core.ports import FixInput


def _fix(controller, context, x, q_des, v_des, a_des):
    FixInput(controller.get_state_input_port(), context, x)
    FixInput(controller.GetInputPort("position_desired"), context, q_des)
    FixInput(controller.GetInputPort("velocity_desired"), context, v_des)
    FixInput(controller.GetInputPort("acceleration_desired"), context, a_des)


def test_eq_2_12_matches_drake_inverse_dynamics_controller(chain_plant, rng):
    """τ of eq. 2.12 equals Drake's InverseDynamicsController (RNEA) to 1e-10 N·m."""
    kp, kd = np.array([100.0, 150.0, 200.0]), np.array([20.0, 25.0, 30.0])
    ours = InverseDynamicsPdController(chain_plant, kp=kp, kd=kd)
    drake = InverseDynamicsController(
        chain_plant, kp=kp, ki=np.zeros(3), kd=kd, has_reference_acceleration=True
    )
    ours_context, drake_context = ours.CreateDefaultContext(), drake.CreateDefaultContext()
    for _ in range(5):
        x, q_des, v_des, a_des = (
            rng.normal(size=6),
            rng.normal(size=3),
            rng.normal(size=3),
            rng.normal(size=3),
        )
        _fix(ours, ours_context, x, q_des, v_des, a_des)
        drake.get_input_port_estimated_state().FixValue(drake_context, x)
        drake.get_input_port_desired_state().FixValue(drake_context, np.r_[q_des, v_des])
        drake.get_input_port_desired_acceleration().FixValue(drake_context, a_des)
        np.testing.assert_allclose(
            ours.get_torque_output_port().Eval(ours_context),
            drake.get_output_port_control().Eval(drake_context),
            atol=1e-10,
        )


def test_autodiff_conversion_gives_same_torque(chain_plant, rng):
    """ToAutoDiffXd() works and gives the float torque (values) to 1e-12."""
    controller = InverseDynamicsPdController(chain_plant, kp=50.0, kd=10.0)
    ad = controller.ToAutoDiffXd()
    assert isinstance(ad, InverseDynamicsPdController_[AutoDiffXd])
    values = [rng.normal(size=6), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)]
    context, ad_context = controller.CreateDefaultContext(), ad.CreateDefaultContext()
    _fix(controller, context, *values)
    for port, value in zip(range(4), values):
        ad.get_input_port(port).FixValue(ad_context, [AutoDiffXd(v) for v in value])
    tau = controller.get_torque_output_port().Eval(context)
    tau_ad = ExtractValue(ad.get_torque_output_port().Eval(ad_context)).reshape(-1)
    np.testing.assert_allclose(tau_ad, tau, atol=1e-12)


def test_non_finite_state_raises_naming_system_and_port(chain_plant):
    """A NaN in the state raises NonFiniteInputError naming the system, port and index."""
    controller = InverseDynamicsPdController(chain_plant)
    context = controller.CreateDefaultContext()
    x = np.zeros(6)
    x[2] = np.nan
    controller.get_state_input_port().FixValue(context, x)
    for name in ("position_desired", "velocity_desired", "acceleration_desired"):
        controller.GetInputPort(name).FixValue(context, np.zeros(3))
    with pytest.raises(NonFiniteInputError, match=r"inverse_dynamics_pd.*'state'.*\[2\]"):
        controller.get_torque_output_port().Eval(context)


def test_wrong_port_size_raises(chain_plant):
    """Fixing a wrong-size vector raises PortSizeError naming the port and both sizes."""
    controller = InverseDynamicsPdController(chain_plant)
    context = controller.CreateDefaultContext()
    with pytest.raises(PortSizeError, match="position_desired.*expected a vector of size 3, got 2"):
        FixInput(controller.GetInputPort("position_desired"), context, np.zeros(2))


def test_bad_gains_and_underactuated_plant_rejected(chain_plant):
    """Gains of the wrong size or NaN raise ConfigError; a free body raises ModelError."""
    with pytest.raises(ConfigError, match="kp"):
        InverseDynamicsPdController(chain_plant, kp=[1.0, 2.0])
    with pytest.raises(ConfigError, match="kd"):
        InverseDynamicsPdController(chain_plant, kd=np.nan)
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import SpatialInertia

    floating = MultibodyPlant(0.0)
    floating.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.2, 0.3))
    floating.Finalize()
    with pytest.raises(ModelError, match="nq = nv = nu"):
        InverseDynamicsPdController(floating)


@pytest.mark.filterwarnings("ignore:overflow encountered")
@pytest.mark.filterwarnings("ignore:invalid value encountered")
def test_overflowing_torque_raises_instead_of_passing_inf(chain_plant):
    """Finite inputs whose torque overflows raise NonFiniteOutputError, never inf torques."""
    from primo.systems.core.errors import NonFiniteOutputError

    controller = InverseDynamicsPdController(chain_plant, kp=1e308, kd=0.0)
    context = controller.CreateDefaultContext()
    _fix(controller, context, np.zeros(6), np.full(3, 1e10), np.zeros(3), np.zeros(3))
    with pytest.raises(NonFiniteOutputError, match="'torque'"):
        controller.get_torque_output_port().Eval(context)


def test_default_gains_are_critically_damped(chain_plant):
    """Defaults K = 100 [1/s²], D = 20 [1/s]: D = 2 √K (ζ = 1, the demo's choice for eq. 2.12)."""
    kp, kd = InverseDynamicsPdController(chain_plant).gains()
    np.testing.assert_array_equal(kp, np.full(3, 100.0))
    np.testing.assert_array_equal(kd, 2.0 * np.sqrt(kp))


@pytest.mark.parametrize("kp", [[], [1.0, 2.0], [1.0, 2.0, 3.0, 4.0]])
def test_gain_of_the_wrong_size_is_refused(chain_plant, kp):
    """A gain must be a scalar, a 1-vector or nv entries: 0, 2 or 4 entries are refused."""
    with pytest.raises(ConfigError, match="'kp' must be a scalar or a vector of size 3"):
        InverseDynamicsPdController(chain_plant, kp=kp)


def test_a_joint_without_actuator_is_refused():
    """Nq = nv = 2 but one actuator (nu = 1): eq. 2.12 needs every joint actuated."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia

    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia(0.1, 0.1, 0.1))
    parent = plant.world_frame()
    for i in range(2):
        body = plant.AddRigidBody(f"b{i}", inertia)
        joint = plant.AddJoint(RevoluteJoint(f"j{i}", parent, body.body_frame(), [0, 0, 1]))
        if i == 0:
            plant.AddJointActuator("u0", joint)
        parent = body.body_frame()
    plant.Finalize()
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == (2, 2, 1)
    with pytest.raises(ModelError):
        InverseDynamicsPdController(plant)


def _drake_eq_2_12(plant, x, q_des, v_des, a_des, kp, kd):
    """Eq. 2.12 from pydrake's own M (CalcMassMatrix) and h (CalcBiasTerm − gravity)."""
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    nq = plant.num_positions()
    a_cmd = a_des + kp * (q_des - x[:nq]) + kd * (v_des - x[nq:])
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    return plant.CalcMassMatrix(context) @ a_cmd + h


@pytest.mark.parametrize("model", ["chain", "lwr"])
def test_forest_tick_equals_drake_terms_at_changing_states_and_references(chain_plant, model):
    """The compiled forest tick equals eq. 2.12 on Drake's M, h to 1e-10 (relative to ‖τ‖).

    States change every tick and references every third tick (the cache entry of the
    references must follow them exactly); seeded.
    """
    from primo import models

    plant = chain_plant if model == "chain" else models.load("lwr").plant
    nq = plant.num_positions()
    rng = np.random.default_rng(7)
    kp, kd = rng.uniform(50.0, 400.0, nq), rng.uniform(5.0, 40.0, nq)
    controller = InverseDynamicsPdController(plant, kp=kp, kd=kd)
    assert controller.model_terms_reason().startswith("kinematic forest")
    context = controller.CreateDefaultContext()
    for k in range(30):
        if k % 3 == 0:
            references = rng.normal(scale=0.5, size=(3, nq))
            for name, value in zip(("position", "velocity", "acceleration"), references):
                controller.GetInputPort(f"{name}_desired").FixValue(context, value)
        x = rng.normal(scale=0.5, size=2 * nq)
        controller.get_state_input_port().FixValue(context, x)
        tau = controller.get_torque_output_port().Eval(context)
        expected = _drake_eq_2_12(plant, x, *references, kp, kd)
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_two_contexts_keep_their_own_references(chain_plant, rng):
    """The cached references are per context: ticking one context leaves the other's intact."""
    controller = InverseDynamicsPdController(chain_plant, kp=80.0, kd=12.0)
    contexts = [controller.CreateDefaultContext() for _ in range(2)]
    values = [rng.normal(size=(4, 3)) for _ in contexts]
    x = rng.normal(size=6)
    for context, (q_des, v_des, a_des, _) in zip(contexts, values):
        _fix(controller, context, x, q_des, v_des, a_des)
    torques = [controller.get_torque_output_port().Eval(c).copy() for c in contexts]
    for context, (q_des, v_des, a_des, _), tau in zip(contexts, values, torques):
        expected = _drake_eq_2_12(chain_plant, x, q_des, v_des, a_des, 80.0, 12.0)
        np.testing.assert_allclose(tau, expected, atol=1e-10)
    assert not np.allclose(torques[0], torques[1])


def test_tick_choice_is_recorded_with_its_reason(chain_plant):
    """Float on a forest plant: the compiled tick; the AutoDiffXd copy says why it is not."""
    controller = InverseDynamicsPdController(chain_plant)
    assert "compiled" in controller.model_terms_reason()
    reason = controller.ToAutoDiffXd().model_terms_reason()
    assert "AutoDiffXd" in reason and "float-only" in reason


def test_non_finite_reference_raises_naming_the_port(chain_plant):
    """A NaN reference raises NonFiniteInputError naming the reference port (forest tick)."""
    controller = InverseDynamicsPdController(chain_plant)
    context = controller.CreateDefaultContext()
    _fix(controller, context, np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3))
    controller.get_torque_output_port().Eval(context)
    controller.GetInputPort("velocity_desired").FixValue(context, [0.0, np.inf, 0.0])
    with pytest.raises(NonFiniteInputError, match=r"'velocity_desired'.*\[1\]"):
        controller.get_torque_output_port().Eval(context)


def test_references_changing_every_tick_are_read_directly_and_stay_exact(chain_plant, rng):
    """References new at every tick (a closed loop's source): the direct reads equal Drake's.

    After a refill of the cache entry the next stale ticks read the ports instead; the torques
    still equal eq. 2.12 on Drake's terms (1e-10), a NaN reference read that way still raises
    NonFiniteInputError naming the port, and fixed references return to the cache entry.
    """
    controller = InverseDynamicsPdController(chain_plant, kp=60.0, kd=9.0)
    context = controller.CreateDefaultContext()
    for _ in range(6):
        x, q_des, v_des, a_des = (rng.normal(size=n) for n in (6, 3, 3, 3))
        _fix(controller, context, x, q_des, v_des, a_des)
        expected = _drake_eq_2_12(chain_plant, x, q_des, v_des, a_des, 60.0, 9.0)
        np.testing.assert_allclose(controller.get_torque_output_port().Eval(context), expected,
                                   atol=1e-10)  # fmt: skip
    assert controller._direct_reads > 0
    controller.GetInputPort("acceleration_desired").FixValue(context, [0.0, 0.0, np.nan])
    with pytest.raises(NonFiniteInputError, match=r"'acceleration_desired'.*\[2\]"):
        controller.get_torque_output_port().Eval(context)
    controller.GetInputPort("acceleration_desired").FixValue(context, a_des)
    for _ in range(20):  # a new state only: the references come from the cache entry again
        x = rng.normal(size=6)
        controller.get_state_input_port().FixValue(context, x)
        expected = _drake_eq_2_12(chain_plant, x, q_des, v_des, a_des, 60.0, 9.0)
        np.testing.assert_allclose(controller.get_torque_output_port().Eval(context), expected,
                                   atol=1e-10)  # fmt: skip
    assert controller._direct_reads == 0


def _plan_scratch(controller):
    """The plan's part after the constant tables: the forest's scratch, the tick's scratch, u."""
    plan = controller._plan
    n_ints = int(plan[0])
    n_nodes, width, node_floats, nv = plan[1 : 1 + n_ints].view(np.int64)[:4]
    return plan[1 + n_ints + n_nodes * node_floats + 3 + 2 * nv :]


@pytest.mark.parametrize("model", ["chain", "lwr"])
def test_forest_tick_writes_its_scratch_before_reading_it(chain_plant, model):
    """Ticks after a NaN- (then 7.0-) poisoned plan scratch are bit-equal to clean ticks.

    The plan's scratch (the forest's workspace, q, v, M, h, a_cmd, u) is shared by every tick
    of a controller: a tick must write each entry before it reads it. The poisoned
    controller's kernel must still return JOINT_PD_OK (no fallback to Drake's terms), its
    torque must equal an unpoisoned twin's bit for bit and eq. 2.12 on Drake's M, h (1e-10
    relative); seeded.
    """
    from primo import models
    from primo.systems.controllers.joint_pd_kernel import JOINT_PD_OK, joint_pd_forest_kernel

    plant = chain_plant if model == "chain" else models.load("lwr").plant
    nq = plant.num_positions()
    rng = np.random.default_rng(31)
    kp, kd = rng.uniform(50.0, 400.0, nq), rng.uniform(5.0, 40.0, nq)
    poisoned, clean = (InverseDynamicsPdController(plant, kp=kp, kd=kd) for _ in range(2))
    scratch = _plan_scratch(poisoned)
    assert scratch.size == poisoned._forest.workspace().size + 4 * nq + nq * nq + nq
    contexts = [c.CreateDefaultContext() for c in (poisoned, clean)]
    for poison in (np.nan, 7.0, np.nan):
        x, q_des, v_des, a_des = (rng.normal(scale=0.5, size=n) for n in (2 * nq, nq, nq, nq))
        scratch[:] = poison
        status = joint_pd_forest_kernel(poisoned._plan, x, q_des, v_des, a_des)
        assert status == JOINT_PD_OK
        scratch[:] = poison
        torques = []
        for controller, context in zip((poisoned, clean), contexts):
            _fix(controller, context, x, q_des, v_des, a_des)
            torques.append(controller.get_torque_output_port().Eval(context).copy())
        np.testing.assert_array_equal(torques[0], torques[1])
        np.testing.assert_array_equal(poisoned._u, torques[0])  # this tick ran the kernel
        expected = _drake_eq_2_12(plant, x, q_des, v_des, a_des, kp, kd)
        scale = np.abs(expected).max()
        np.testing.assert_allclose(torques[0], expected, rtol=0, atol=1e-10 * scale)


def test_cached_forest_ticks_share_no_memory_and_keep_the_state(rng):
    """Two contexts' cached torques are their own arrays: a later tick changes neither, nor x."""
    from primo import models

    plant = models.load("lwr").plant
    controller = InverseDynamicsPdController(plant, kp=150.0, kd=25.0)
    contexts = [controller.CreateDefaultContext() for _ in range(2)]
    values = [rng.normal(scale=0.5, size=(4, 7)) for _ in contexts]
    xs = [np.r_[q, v] for q, v, _, _ in values]
    torques = []
    for context, x, (_, q_des, v_des, a_des) in zip(contexts, xs, values):
        _fix(controller, context, x, q_des, v_des, a_des)
        torques.append(controller.get_torque_output_port().Eval(context))
    first = [tau.copy() for tau in torques]
    _fix(controller, contexts[1], rng.normal(size=14), *rng.normal(size=(3, 7)))  # a third tick
    third = controller.get_torque_output_port().Eval(contexts[1])
    assert not np.array_equal(third, first[1])
    tau0 = controller.get_torque_output_port().Eval(contexts[0])
    np.testing.assert_array_equal(tau0, first[0])
    assert not np.shares_memory(tau0, controller._plan)
    assert not np.shares_memory(third, controller._plan)
    np.testing.assert_array_equal(controller.get_state_input_port().Eval(contexts[0]), xs[0])
    expected = _drake_eq_2_12(plant, xs[0], *values[0][1:], 150.0, 25.0)
    np.testing.assert_allclose(tau0, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_forest_plan_holds_the_forest_tables_and_the_documented_header(chain_plant):
    """The plan's copies of the forest's node tables, gravity and gains equal them (layout doc)."""
    controller = InverseDynamicsPdController(chain_plant, kp=[10.0, 20.0, 30.0], kd=4.0)
    forest, plan = controller._forest, controller._plan
    n_ints = int(plan[0])
    ints = plan[1 : 1 + n_ints].view(np.int64)
    n_nodes, width = forest.nodes_i.shape
    assert list(ints[:6]) == [n_nodes, width, forest.nodes_f.shape[1], 3, 3, forest.work.shape[1]]
    np.testing.assert_array_equal(ints[6 : 6 + n_nodes * width], forest.nodes_i.ravel())
    np.testing.assert_array_equal(ints[6 + n_nodes * width :], controller._actuated_v)
    floats = plan[1 + n_ints :]
    f = forest.nodes_f.size
    np.testing.assert_array_equal(floats[:f], forest.nodes_f.ravel())
    np.testing.assert_array_equal(floats[f : f + 3], forest.gravity_W)
    np.testing.assert_array_equal(floats[f + 3 : f + 9], [10.0, 20.0, 30.0, 4.0, 4.0, 4.0])
    assert controller._u.size == 3 and np.shares_memory(controller._u, plan[-3:])
