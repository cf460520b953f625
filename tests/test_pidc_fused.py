"""The fused PIDC tick (controllers/pidc/fused_tick.py) against the staged tick it replaces.

The staged tick (``_run_tick`` with the controller's own provider: the same kernels called one
stage at a time) is the reference; the fused tick must equal it to 1e-10 relative, hand the
ticks it cannot finish back to it (same result or same error) and read its cached inputs
exactly (a changed port invalidates them).
"""

import numpy as np
import pytest
from conftest import anymal_feet_pidc_config, hand_pidc_inputs

from primo import models
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.contact import GRAVITY_W, ContactError
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.controllers.pidc.fused_tick import pack_fused_inputs
from primo.systems.controllers.pidc.motion import rotation_of_quaternion
from primo.systems.core.errors import ConfigError, NonFiniteInputError

TIPS = tuple(f"arm{i}.fingertip" for i in range(4))
RTOL = 1e-10  # relative to max |τ|: the same kernels, inlined into one compiled call


@pytest.fixture(scope="module")
def hand():
    """The lwr_hand model (four arms, a free object)."""
    return models.load("lwr_hand")


@pytest.fixture(scope="module")
def anymal():
    """ANYmal B (floating base, four point feet)."""
    return models.load("anymal")


def _fix(system, context, values):
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.atleast_1d(np.asarray(value, float)))


def _pair(model, config):
    """(fused controller, staged-only controller) of the same model and config."""
    fused = ProjectedInverseDynamicsController(model, config)
    staged = ProjectedInverseDynamicsController(model, config)
    staged._fused_args = None  # every tick staged: the reference
    return fused, staged


def _hand_config(**options):
    return PidcConfig(
        contacts=tuple(Contact(f, "point", offset=(0.0, 0.0, 0.025)) for f in TIPS),
        constraint="rigid_grasp",
        object_frame="object",
        force_direction="centroid",
        motion="object",
        **options,
    )


def _assert_equal_ticks(fused, staged, contexts, inputs, projection="fused_kernel"):
    """τ, u, λ, x̃, J_c and the diagnostics of both controllers on ``inputs`` (RTOL)."""
    for controller, context in zip((fused, staged), contexts):
        _fix(controller, context, inputs)
    a, b = (c._result.Eval(x) for c, x in zip((fused, staged), contexts))
    assert a.projection == projection and b.projection != "fused_kernel"
    scale = max(1.0, np.abs(b.tau).max())
    for name in ("tau", "u", "lam"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(a.task_error, b.task_error, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.J_c, b.J_c, rtol=0, atol=1e-12)
    da, db = (c.Evaluate(x) for c, x in zip((fused, staged), contexts))
    np.testing.assert_allclose(da.contact_force, db.contact_force, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(da.friction_margin, db.friction_margin, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(da.constraint_velocity, db.constraint_velocity, atol=1e-12)
    assert (da.slip, da.friction_violation) == (db.slip, db.friction_violation)
    torques = [c.get_torque_output_port().Eval(x) for c, x in zip((fused, staged), contexts)]
    np.testing.assert_allclose(torques[0], torques[1], rtol=0, atol=RTOL * scale)


def _anymal_inputs(anymal, rng, quaternion_scale=1.0, active=(1.0, 1.0, 1.0, 1.0)):
    """Seeded ANYmal inputs: legs ± 0.05 rad, v ~ 0.2 N(0, 1), a non-unit base quaternion."""
    q = anymal.default_q.copy()
    q[:4] *= quaternion_scale
    q[7:] += 0.05 * rng.normal(size=q.size - 7)
    return dict(
        state=np.r_[q, 0.2 * rng.normal(size=anymal.plant.num_velocities())],
        position_desired=q[4:7] + 0.01 * rng.normal(size=3),
        velocity_desired=0.1 * rng.normal(size=3),
        acceleration_desired=0.1 * rng.normal(size=3),
        orientation_desired=[0.9, 0.1, 0.0, 0.0],
        contact_force_desired=[50.0, 60.0, 70.0, 80.0],
        contact_active=list(active),
    )


@pytest.mark.parametrize("law", ["pd", "impedance"])
def test_fused_tick_equals_staged_tick_anymal(anymal, law):
    """ANYmal's fused tick = the staged tick over seeded states (non-unit quaternions)."""
    fused, staged = _pair(anymal, anymal_feet_pidc_config(law=law))
    assert fused.fused_tick_reason().startswith("fused:"), fused.fused_tick_reason()
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    rng = np.random.default_rng(21)
    for _ in range(8):
        inputs = _anymal_inputs(anymal, rng, quaternion_scale=1.0 + 0.2 * rng.random())
        _assert_equal_ticks(fused, staged, contexts, inputs)


@pytest.mark.parametrize("law", ["pd", "impedance"])
def test_fused_tick_equals_staged_tick_hand(hand, law):
    """The hand's fused tick (rigid grasp, centroid forces, object terms) = the staged tick."""
    fused, staged = _pair(hand, _hand_config(law=law, posture_kp=5.0, posture_kd=10.0))
    assert fused.fused_tick_reason().startswith("fused:"), fused.fused_tick_reason()
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    rng = np.random.default_rng(22)
    for _ in range(8):
        q = hand.default_q.copy()
        q[:28] += 0.05 * rng.normal(size=28)
        q[28:32] *= 1.0 + 0.1 * rng.random()  # non-unit object quaternion
        inputs = dict(
            hand_pidc_inputs(hand),
            state=np.r_[q, 0.3 * rng.normal(size=34)],
            position_desired=[0.0, 0.0, 0.3] + 0.01 * rng.normal(size=3),
            velocity_desired=0.1 * rng.normal(size=3),
            contact_force_desired=[60.0, 70.0, 80.0, 90.0],
        )
        _assert_equal_ticks(fused, staged, contexts, inputs)


def test_fused_tick_hands_back_a_lifted_foot_and_a_missing_object_model(anymal, hand):
    """A contact switched off, or the hand without object_model: the staged tick runs (equal)."""
    fused, staged = _pair(anymal, anymal_feet_pidc_config())
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    inputs = _anymal_inputs(anymal, np.random.default_rng(23), active=(1.0, 1.0, 0.0, 1.0))
    _assert_equal_ticks(fused, staged, contexts, inputs, projection="rotated_kernel")
    fused, staged = _pair(hand, _hand_config())
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    inputs = hand_pidc_inputs(hand)
    del inputs["object_model"]  # the forest's Drake delegate (the model's own object)
    _assert_equal_ticks(fused, staged, contexts, inputs, projection="rotated_kernel")


def test_fused_inputs_follow_every_port_change(anymal):
    """The cached inputs are exact: each changed port changes the fused tick like the staged."""
    fused, staged = _pair(anymal, anymal_feet_pidc_config())
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    rng = np.random.default_rng(24)
    inputs = _anymal_inputs(anymal, rng)
    _assert_equal_ticks(fused, staged, contexts, inputs)
    for name, value in [
        ("position_desired", inputs["position_desired"] + 0.02),
        ("velocity_desired", [0.1, -0.1, 0.0]),
        ("acceleration_desired", [0.0, 0.3, 0.0]),
        ("orientation_desired", [0.8, 0.0, 0.2, 0.0]),
        ("contact_force_desired", [40.0, 40.0, 90.0, 90.0]),
    ]:
        before = fused.get_torque_output_port().Eval(contexts[0]).copy()
        inputs[name] = value
        _assert_equal_ticks(fused, staged, contexts, inputs)
        assert not np.array_equal(before, fused.get_torque_output_port().Eval(contexts[0]))


def _error_of(controller, context):
    with pytest.raises((ContactError, ConfigError, NonFiniteInputError)) as info:
        controller.get_torque_output_port().Eval(context)
    return type(info.value), str(info.value)


@pytest.mark.parametrize(
    "bad",
    [
        dict(state="nan"),
        dict(position_desired=[np.nan, 0.0, 0.3]),
        dict(orientation_desired=[0.0, 0.0, 0.0, 0.0]),
        dict(contact_force_desired=[60.0, -1.0, 60.0, 60.0]),
        dict(object_model=[np.nan, 0.2, 0.2, 0.3, 0.0, 0.0, 0.0]),
        dict(state="zero_quaternion"),
    ],
)
def test_fused_tick_bad_input_raises_as_staged(hand, bad):
    """Bad input: the fused controller raises the staged tick's error (class and message)."""
    fused, staged = _pair(hand, _hand_config())
    errors = []
    for controller in (fused, staged):
        context = controller.CreateDefaultContext()
        inputs = hand_pidc_inputs(hand)
        _fix(controller, context, inputs)
        controller.get_torque_output_port().Eval(context)  # valid first (caches filled)
        bad_inputs = dict(bad)
        if bad.get("state") == "nan":
            bad_inputs["state"] = np.r_[hand.default_q, np.full(34, np.nan)]
        elif bad.get("state") == "zero_quaternion":
            q = hand.default_q.copy()
            q[28:32] = 0.0
            bad_inputs["state"] = np.r_[q, np.zeros(34)]
        _fix(controller, context, bad_inputs)
        errors.append(_error_of(controller, context))
    assert errors[0] == errors[1]


def test_fused_tick_is_chosen_at_construction_with_a_reason(hand):
    """Fused for the forest pose task; staged (with the reason) for task motion and AutoDiff."""
    fused = ProjectedInverseDynamicsController(hand, _hand_config())
    assert fused.fused_tick_reason().startswith("fused:")
    assert fused.ToAutoDiffXd().fused_tick_reason().startswith("staged:")
    lwr = models.load("lwr")
    task = ProjectedInverseDynamicsController(
        lwr,
        PidcConfig(
            contacts=(Contact("tool_tip", "normal", (0.0, 0.0, 1.0)),),
            motion="task",
            task_frame="tool_tip",
            task_axes="xy",
        ),
    )
    assert task.fused_tick_reason().startswith("staged:"), task.fused_tick_reason()
    # The kernel uses J Q = Q[sel]: a pose Jacobian that is not that selection is refused.
    fused._pose_J = fused._pose_J.copy()
    fused._pose_J[0, 0] += 0.5
    reason = fused._prepare_fused(_hand_config())
    assert reason.startswith("staged: the pose task's Jacobian"), reason
    assert fused._fused_args is None


def test_fused_inputs_are_packed_as_documented(hand):
    """The in-place packing of the inputs equals pack_fused_inputs of the ports' values."""
    controller = ProjectedInverseDynamicsController(hand, _hand_config())
    context = controller.CreateDefaultContext()
    inputs = dict(hand_pidc_inputs(hand), orientation_desired=[0.9, 0.1, 0.2, 0.0])
    inputs["object_model"] = [9.2, 0.2, 0.25, 0.3, 0.01, 0.0, 0.0]
    _fix(controller, context, inputs)
    packed = controller._fused_inputs.Eval(context).packed
    model = controller._object_model_value(context)
    expected = pack_fused_inputs(
        model.mass, model.inertia_O, GRAVITY_W,
        np.r_[inputs["position_desired"], inputs["velocity_desired"],
              inputs["acceleration_desired"]],
        rotation_of_quaternion("pidc", np.asarray(inputs["orientation_desired"])),
        inputs["contact_force_desired"],
    )  # fmt: skip
    np.testing.assert_array_equal(packed, expected)


@pytest.mark.parametrize("model_name", ["anymal", "hand"])
def test_fused_tick_writes_its_scratch_before_reading_it(anymal, hand, model_name):
    """A tick after a NaN-poisoned plan workspace/scratch equals the staged tick (all written).

    The plan's workspace and scratch are shared by the ticks of one controller: each tick
    must write every intermediate before it reads it (M and h are zeroed, the forest writes
    its DoFs' entries only). Poisoning them with NaN (and, for M and h, with a finite value
    that would change τ) between ticks must not change any result.
    """
    if model_name == "anymal":
        fused, staged = _pair(anymal, anymal_feet_pidc_config())
        inputs = _anymal_inputs(anymal, np.random.default_rng(25))
    else:
        fused, staged = _pair(hand, _hand_config(posture_kp=5.0, posture_kd=10.0))
        q = hand.default_q.copy()
        q[:28] += 0.05 * np.random.default_rng(26).normal(size=28)
        inputs = dict(hand_pidc_inputs(hand), state=np.r_[q, 0.1 * np.ones(34)])
    plan = fused._fused_plan
    n_ints, n_floats = int(plan[0]), int(plan[1])
    work_and_scratch = plan[2 + n_ints + n_floats :]
    contexts = [c.CreateDefaultContext() for c in (fused, staged)]
    for poison in (np.nan, 7.0):
        work_and_scratch[:] = poison
        _assert_equal_ticks(fused, staged, contexts, inputs)
        inputs["state"] = inputs["state"] + 1e-3  # a new tick on the poisoned plan next


def test_cached_fused_ticks_share_no_memory_and_keep_the_state(anymal):
    """Two contexts' ticks interleaved: each cached result stays its own; x is not written."""
    fused, staged = _pair(anymal, anymal_feet_pidc_config())
    rng = np.random.default_rng(27)
    contexts = [fused.CreateDefaultContext() for _ in range(2)]
    inputs = [_anymal_inputs(anymal, rng) for _ in range(2)]
    ticks = []
    for context, values in zip(contexts, inputs):
        _fix(fused, context, values)
        ticks.append(fused._result.Eval(context))
    first = {name: getattr(ticks[0], name).copy() for name in ("tau", "u", "lam", "J_c")}
    _fix(fused, contexts[1], _anymal_inputs(anymal, rng))  # a third tick on the same plan
    fused._result.Eval(contexts[1])
    for name, value in first.items():
        np.testing.assert_array_equal(getattr(fused._result.Eval(contexts[0]), name), value)
    state = fused.get_state_input_port().Eval(contexts[0])
    np.testing.assert_array_equal(state, inputs[0]["state"])  # the read-only view stays x
    staged_context = staged.CreateDefaultContext()
    _fix(staged, staged_context, inputs[0])
    reference = staged._result.Eval(staged_context)
    scale = max(1.0, np.abs(reference.tau).max())
    np.testing.assert_allclose(first["tau"], reference.tau, rtol=0, atol=RTOL * scale)


def test_fused_plan_holds_the_forest_tables_and_the_documented_header(anymal):
    """The plan's copies of the forest's node tables equal them; the header gives the sizes."""
    from primo.systems.controllers.pidc.fused_tick import scratch_size

    fused = ProjectedInverseDynamicsController(anymal, anymal_feet_pidc_config())
    forest = fused._provider._forest
    plan = fused._fused_plan
    n_ints, n_floats = int(plan[0]), int(plan[1])
    ints = plan[2 : 2 + n_ints].view(np.int64)
    floats = plan[2 : 2 + n_ints + n_floats][n_ints:]
    n_nodes, width_i, width_f, width_work = ints[13:17]
    assert (n_nodes, width_i) == forest.nodes_i.shape and width_f == forest.nodes_f.shape[1]
    assert width_work == forest.work.shape[1]
    assert (ints[0], ints[12]) == (fused.nq, 4)
    np.testing.assert_array_equal(ints[n_ints - n_nodes * width_i :], forest.nodes_i.ravel())
    np.testing.assert_array_equal(floats[n_floats - n_nodes * width_f :], forest.nodes_f.ravel())
    rest = plan.size - (2 + n_ints + n_floats)
    assert rest == n_nodes * width_work + scratch_size(fused.nv, 4)
