"""Tests of the Ψ-shaped PIDC LeafSystem (pidc/shaped_controller.py; kernel SP.1–SP.14)."""

from dataclasses import replace

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator

from primo import models
from primo.diagrams.anymal.build import LEGS, foot_normals
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.anymal.shaped import (
    MakeShapedAnymalDiagram,
    leg_posture_spec,
    torso_pose_level,
)
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.priority_projector import PriorityMatrixError
from primo.systems.controllers.dynghc.task_spec import TaskSpec, make_task
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.controllers.pidc.shaped_controller import ShapedPidcController
from primo.systems.controllers.pidc.shaped_pidc import ShapedPidcTorque, TaskAcceleration
from primo.systems.core.errors import (
    ConfigError,
    NonFiniteInputError,
    PortSizeError,
    UnknownNameError,
)
from primo.systems.core.ports import FixInput
from primo.systems.dynamics.model_terms import ModelTerms

PLANAR4_TASKS = [
    TaskSpec("A", frame="tip", axes="yz", kp=200.0, kd=20.0, target=(-1.6, 0.0)),
    TaskSpec("B", frame="link2_end", axes="yz", kp=200.0, kd=20.0, target=(-0.8, 0.2)),
]
FORCES = np.array([50.0, 40.0, 60.0, 45.0])  # [N] per foot into the ground
_KV = JacobianWrtVariable.kV


def _close(actual, expected, tol):
    """Relative-to-scale comparison: |a − e| ≤ tol · max(1, max|e|) entrywise."""
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=tol * scale)


@pytest.fixture(scope="module")
def anymal():
    """The ANYmal RobotModel (flat ground), shared by the module's tests."""
    return models.load("anymal")


def _contacts(legs=LEGS):
    normals = foot_normals("anymal")
    return tuple(Contact(f"{leg}_FOOT", "point", tuple(normals[LEGS.index(leg)])) for leg in legs)


def _foot_rows(model, context, legs):
    """(J_c, J̇_c q̇) of the feet's task frames by Drake's translational calls (eq. 2.32)."""
    plant, W = model.plant, model.plant.world_frame()
    frames = [model.frame(f"{leg}_FOOT") for leg in legs]
    o = np.zeros(3)
    J = [plant.CalcJacobianTranslationalVelocity(context, _KV, F, o, W, W) for F in frames]
    a = [plant.CalcBiasTranslationalAcceleration(context, _KV, F, o, W, W) for F in frames]
    return np.vstack(J), np.concatenate([np.ravel(x) for x in a])


def _standing_state(model, rng, legs=LEGS):
    """A perturbed standing state with q̇ on the contact constraint of ``legs`` (seeded)."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    q = model.default_q.copy()
    q[4:7] += 0.01 * rng.normal(size=3)  # base position [m]
    q[7:] += 0.05 * rng.normal(size=12)  # leg joints [rad]
    plant.SetPositions(context, q)
    J_c, _ = _foot_rows(model, context, legs)
    v = 0.3 * rng.normal(size=plant.num_velocities())
    v -= np.linalg.pinv(J_c) @ (J_c @ v)
    return np.r_[q, v]


def _torso_refs(model, x, rng):
    """A torso reference near the pose at state x: p_ref, ṗ_ref, p̈_ref, quaternion."""
    context = model.plant.CreateDefaultContext()
    model.plant.SetPositionsAndVelocities(context, x)
    p = model.frame("base").CalcPoseInWorld(context).translation()
    quaternion = np.r_[1.0, 0.03 * rng.normal(size=3)]
    return (p + 0.02 * rng.normal(size=3), 0.05 * rng.normal(size=3),
            0.2 * rng.normal(size=3), quaternion / np.linalg.norm(quaternion))  # fmt: skip


def _fix_torso(controller, context, refs):
    p, pd, pdd, quaternion = refs
    for kind, value in (("position", p), ("velocity", pd), ("acceleration", pdd)):
        FixInput(controller.get_reference_input_port("torso_position", kind), context, value)
    FixInput(controller.get_reference_input_port("torso_orientation"), context, quaternion)


def test_limit_a_anymal_torso_pose_equals_todays_pidc(anymal, rng):
    """Limit A: one torso pose level, Ψ = 0, anymal_circle's controller = PIDC's τ (1e-10 rel)."""
    c = AnymalScenario().controller  # impedance law, the scenario's gains
    config = PidcConfig(
        contacts=_contacts(), constraint="absolute", force_direction="normal",
        motion="object", law=c.law, kp=tuple(c.kp), kd=tuple(c.kd), task_frame="base",
        delta=c.delta,
    )  # fmt: skip
    pidc = ProjectedInverseDynamicsController(anymal, config)
    shaped = ShapedPidcController(anymal, [torso_pose_level(c)], _contacts())
    for _ in range(3):
        x = _standing_state(anymal, rng)
        refs = _torso_refs(anymal, x, rng)
        forces = FORCES * rng.uniform(0.5, 1.5, 4)
        context = pidc.CreateDefaultContext()
        inputs = dict(zip(pidc.reference_port_names(), refs[:3] + (refs[3],)))
        for name, value in dict(state=x, contact_force_desired=forces, **inputs).items():
            FixInput(pidc.GetInputPort(name), context, value)
        expected = pidc.get_torque_output_port().Eval(context)
        context = shaped.CreateDefaultContext()
        FixInput(shaped.get_state_input_port(), context, x)
        FixInput(shaped.get_contact_force_desired_input_port(), context, forces)
        _fix_torso(shaped, context, refs)
        _close(shaped.get_torque_output_port().Eval(context), expected, 1e-10)


@pytest.mark.parametrize("Psi", [[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.4], [0.6, 0.0]]])
def test_limit_b_planar4_no_contact_equals_dynghc(rng, Psi):
    """Limit B: fixed base, no contacts, two tasks: equals DynGhcController with Ψ (1e-10 rel)."""
    model = models.load("planar4")
    Psi = np.asarray(Psi)
    dynghc = DynGhcController(model.plant, PLANAR4_TASKS, Psi)
    shaped = ShapedPidcController(model.plant, PLANAR4_TASKS, (), Psi)
    for _ in range(3):
        x = np.r_[model.default_q + rng.uniform(-0.3, 0.3, 4), rng.uniform(-0.5, 0.5, 4)]
        refs = [(rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)) for _ in range(2)]
        outputs = []
        for controller in (dynghc, shaped):
            context = controller.CreateDefaultContext()
            FixInput(controller.get_state_input_port(), context, x)
            for spec, ref in zip(PLANAR4_TASKS, refs):
                for kind, value in zip(("position", "velocity", "acceleration"), ref):
                    port = controller.get_reference_input_port(spec.name, kind)
                    FixInput(port, context, value)
            outputs.append(controller.get_torque_output_port().Eval(context))
        _close(outputs[1], outputs[0], 1e-10)


def test_anymal_two_levels_equals_the_kernel_on_drakes_terms(anymal, rng):
    """Torso (PD) ▷ RH swing-foot position, soft Ψ, 3 stance feet: = ShapedPidcTorque (1e-10).

    The kernel's inputs are built independently here (Drake's M, h, foot rows, the task terms on
    a separate context, F_c,des = −f n); the passive part of τ vanishes (1e-9).
    """
    stance = ("LF", "RF", "LH")
    c = AnymalScenario().controller
    pose = tuple(
        TaskSpec(s.name, s.kind, s.frame, s.axes, kp=(100.0,), kd=(20.0,), law="pd")
        for s in torso_pose_level(c)
    )
    swing = TaskSpec("swing", frame="RH_FOOT", axes="xyz", kp=150.0, kd=25.0)
    Psi = np.array([[0.0, 0.0], [0.7, 0.0]])
    shaped = ShapedPidcController(anymal, [pose, swing], _contacts(stance), Psi)
    plant = anymal.plant
    # the plant frames of the task-frame names, resolved here independently of the controller
    frame_specs = [replace(s, frame=anymal.frame(s.frame).name()) for s in (*pose, swing)]
    for _ in range(2):
        x = _standing_state(anymal, rng, stance)
        refs = _torso_refs(anymal, x, rng)
        swing_refs = (rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
        forces = FORCES[:3] * rng.uniform(0.5, 1.5, 3)
        context = shaped.CreateDefaultContext()
        FixInput(shaped.get_state_input_port(), context, x)
        FixInput(shaped.get_contact_force_desired_input_port(), context, forces)
        _fix_torso(shaped, context, refs)
        for kind, value in zip(("position", "velocity", "acceleration"), swing_refs):
            FixInput(shaped.get_reference_input_port("swing", kind), context, value)
        u = shaped.get_torque_output_port().Eval(context)

        plant_context = plant.CreateDefaultContext()
        terms = ModelTerms(plant, plant_context)
        terms.set_state(x)
        M = plant.CalcMassMatrix(plant_context)
        h = plant.CalcBiasTerm(plant_context) - plant.CalcGravityGeneralizedForces(plant_context)
        J_c, Jdot_c_v = _foot_rows(anymal, plant_context, stance)
        normals = foot_normals("anymal")[:3]
        F_des = (-forces[:, None] * normals).reshape(-1)
        task_refs = [refs[:3], (refs[3], np.zeros(3), np.zeros(3)), swing_refs]
        states = [
            make_task(plant, spec).Evaluate(terms, *ref)
            for spec, ref in zip(frame_specs, task_refs)
        ]
        levels = [
            TaskAcceleration(
                np.vstack([s.J for s in states[:2]]),
                np.concatenate([s.Jdot_v for s in states[:2]]),
                np.concatenate([s.acceleration_command() for s in states[:2]]),
            ),
            TaskAcceleration(states[2].J, states[2].Jdot_v, states[2].acceleration_command()),
        ]
        actuated = np.r_[np.zeros(6, dtype=bool), np.ones(12, dtype=bool)]
        tick = ShapedPidcTorque([6, 3], 18).evaluate(
            M, h, J_c, Jdot_c_v, F_des, levels, Psi, actuated
        )
        _close(u, tick.tau[6:], 1e-10)
        _close(shaped.Evaluate(context).tau[:6], np.zeros(6), 1e-9)


def test_contact_active_equals_the_smaller_contact_set(anymal, rng):
    """``contact_active`` = (1, 1, 1, 0) gives the τ of a controller built with 3 feet (1e-12)."""
    level = [torso_pose_level(AnymalScenario().controller)]
    four = ShapedPidcController(anymal, level, _contacts())
    three = ShapedPidcController(anymal, level, _contacts(("LF", "RF", "LH")))
    x = _standing_state(anymal, rng, ("LF", "RF", "LH"))
    refs = _torso_refs(anymal, x, rng)
    outputs = []
    for controller, forces, active in ((four, FORCES, [1, 1, 1, 0]), (three, FORCES[:3], None)):
        context = controller.CreateDefaultContext()
        FixInput(controller.get_state_input_port(), context, x)
        FixInput(controller.get_contact_force_desired_input_port(), context, forces)
        if active is not None:
            FixInput(controller.get_contact_active_input_port(), context, active)
        _fix_torso(controller, context, refs)
        outputs.append(controller.get_torque_output_port().Eval(context))
    _close(outputs[0], outputs[1], 1e-12)


def test_bad_input_raises(anymal, rng):
    """Bad Ψ, sizes, frames, contacts, forces and a NaN state raise primo's errors."""
    c = AnymalScenario().controller
    levels = [torso_pose_level(c), leg_posture_spec(anymal)]
    with pytest.raises(PortSizeError):
        ShapedPidcController(anymal, levels, _contacts(), np.zeros(3))
    with pytest.raises(PriorityMatrixError):
        ShapedPidcController(anymal, levels, _contacts(), [[0.0, 0.0], [1.5, 0.0]])
    with pytest.raises(ConfigError):
        ShapedPidcController(anymal, levels, (Contact("LF_FOOT", "full", (0.0, 0.0, 1.0)),))
    with pytest.raises(ConfigError):
        ShapedPidcController(anymal, [], _contacts())
    with pytest.raises(UnknownNameError):
        ShapedPidcController(anymal, levels, (Contact("no_foot", "point", (0.0, 0.0, 1.0)),))
    controller = ShapedPidcController(anymal, levels, _contacts())
    x = _standing_state(anymal, rng)

    def evaluate(**inputs):
        context = controller.CreateDefaultContext()
        controller.get_state_input_port().FixValue(context, inputs.pop("state", x))
        for name, value in inputs.items():
            controller.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
        return controller.get_torque_output_port().Eval(context)

    assert np.all(np.isfinite(evaluate(contact_force_desired=FORCES)))
    with pytest.raises(PriorityMatrixError):
        evaluate(priorities=[0.0, 0.0, 1.2, 0.0])
    with pytest.raises(NonFiniteInputError):
        evaluate(priorities=[0.0, 0.0, np.nan, 0.0])
    with pytest.raises(NonFiniteInputError):
        evaluate(state=np.where(np.arange(x.size) == 9, np.nan, x))
    with pytest.raises(ContactError):
        evaluate(contact_force_desired=-FORCES)
    with pytest.raises(ContactError):
        evaluate(contact_active=np.zeros(4))
    with pytest.raises(PortSizeError):
        FixInput(controller.get_state_input_port(), controller.CreateDefaultContext(), x[:-1])


def test_closed_loop_anymal_stands_under_torso_over_posture():
    """0.5 s of SAP simulation, torso ▷ leg posture (strict Ψ), 4 feet at 50 N.

    The torso stays within 5 mm and 0.01 rad of its start; the state stays finite.
    """
    built = MakeShapedAnymalDiagram()
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    plant_context = built.plant.GetMyMutableContextFromRoot(context)
    built.plant.SetPositions(plant_context, built.initial_q)
    simulator.AdvanceTo(0.5)
    data = built.loggers["state"].FindLog(context).data()
    assert np.all(np.isfinite(data))
    assert np.abs(data[4:7] - built.p0[:, None]).max() < 5e-3  # base position [m]
    quaternion = data[:4] * np.sign(data[:1])
    angle = 2.0 * np.arccos(np.clip(quaternion.T @ built.quaternion0, -1.0, 1.0))
    assert angle.max() < 1e-2  # [rad]


def test_autodiff_torque_equals_float_and_its_gradient_central_differences(anymal, rng):
    """AutoDiffXd: u = the float u (1e-10 rel), ∂u/∂x = central differences of it (1e-6 rel).

    Three stance feet, torso (impedance) ▷ LF swing foot ▷ posture with a soft Ψ, so every
    scalar-generic path runs (Alg. 1 on object arrays, eq. 5.7 by PidcProjection, (SC.1)); a
    seeded state off the standing pose. Measured: 5e-14 on |u| ≈ 36 N·m, 1e-7 on |∂u/∂x| ≈ 240
    (step 1e-6 [rad, m, rad/s, m/s]).
    """
    stance = ("RF", "LH", "RH")
    levels = [
        torso_pose_level(AnymalScenario().controller),
        TaskSpec("swing", frame="LF_FOOT", axes="xyz", kp=150.0, kd=25.0),
        leg_posture_spec(anymal),
    ]
    Psi = np.array([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [1.0, 1.0, 0.0]])
    shaped = ShapedPidcController(anymal, levels, _contacts(stance), Psi)
    autodiff = shaped.ToAutoDiffXd()
    assert autodiff.get_name() == shaped.get_name()
    x = _standing_state(anymal, rng, stance)
    refs = _torso_refs(anymal, x, rng)

    def torque(controller, state):
        context = controller.CreateDefaultContext()
        controller.get_state_input_port().FixValue(context, state)
        controller.get_contact_force_desired_input_port().FixValue(context, FORCES[:3])
        p, pd, pdd, quaternion = refs
        for kind, value in (("position", p), ("velocity", pd), ("acceleration", pdd)):
            controller.get_reference_input_port("torso_position", kind).FixValue(context, value)
        controller.get_reference_input_port("torso_orientation").FixValue(context, quaternion)
        return controller.get_torque_output_port().Eval(context)

    u = torque(autodiff, InitializeAutoDiff(x).reshape(-1))
    expected = torque(shaped, x)
    _close(ExtractValue(u).reshape(-1), expected, 1e-10)
    step = 1e-6
    columns = [
        (torque(shaped, x + step * e) - torque(shaped, x - step * e)) / (2.0 * step)
        for e in np.eye(x.size)
    ]
    _close(ExtractGradient(u), np.column_stack(columns), 1e-6)



def _contact_point_levels(anymal, swing_offset=None):
    """[LF swing point ▷ torso ▷ posture] levels and strict Ψ; None: without the swing level."""
    c = AnymalScenario().controller
    rest = [torso_pose_level(c), leg_posture_spec(anymal)]
    if swing_offset is None:
        return rest, np.array([[0.0, 0.0], [1.0, 0.0]])
    swing = TaskSpec("swing", frame="LF_FOOT", axes="xyz", offset=swing_offset, kp=400.0, kd=40.0)
    return [swing, *rest], np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])


def _four_feet_context(controller, state, refs, swing_refs=()):
    """A context: 4 feet at FORCES, the torso references and, if given, the swing ones."""
    context = controller.CreateDefaultContext()
    controller.get_state_input_port().FixValue(context, state)
    controller.get_contact_force_desired_input_port().FixValue(context, FORCES)
    p, pd, pdd, quaternion = refs
    for kind, value in (("position", p), ("velocity", pd), ("acceleration", pdd)):
        controller.get_reference_input_port("torso_position", kind).FixValue(context, value)
    controller.get_reference_input_port("torso_orientation").FixValue(context, quaternion)
    for kind, value in zip(("position", "velocity", "acceleration"), swing_refs):
        controller.get_reference_input_port("swing", kind).FixValue(context, value)
    return context


def _four_feet_torque(controller, state, refs, swing_refs=()):
    """The torque u of ``controller`` at :func:`_four_feet_context`."""
    context = _four_feet_context(controller, state, refs, swing_refs)
    return controller.get_torque_output_port().Eval(context)


def test_task_on_an_active_contact_point_gets_no_torque(anymal, rng):
    """(SP.4a): a position task on LF_FOOT's contact point while LF is a contact = no task.

    4 stance feet, [LF swing ▷ torso ▷ posture] vs [torso ▷ posture], a seeded state and swing
    references away from the foot: u equal within 1e-9 relative (measured 4e-16), float and
    AutoDiffXd (value and ∂u/∂x). Before (SP.4a) the swing level's J_iW_cJ_iᵀ ≈ 1e-32 was
    inverted and |u| reached 1e16 N·m.
    """
    levels, Psi = _contact_point_levels(anymal, (0.0, 0.0, 0.0))
    fixed = ShapedPidcController(anymal, levels, _contacts(), Psi)
    levels, Psi = _contact_point_levels(anymal)
    without = ShapedPidcController(anymal, levels, _contacts(), Psi)
    x = _standing_state(anymal, rng)
    refs = _torso_refs(anymal, x, rng)
    swing_refs = (np.array([0.3, 0.2, 0.1]), rng.normal(size=3), rng.normal(size=3))
    tick = fixed.Evaluate(_four_feet_context(fixed, x, refs, swing_refs))
    assert np.array_equal(tick.task_torques[:, 0], np.zeros(18))
    u = _four_feet_torque(fixed, x, refs, swing_refs)
    expected = _four_feet_torque(without, x, refs)
    assert np.all(np.isfinite(u)) and np.abs(expected).max() > 1.0
    _close(u, expected, 1e-9)
    x_ad = InitializeAutoDiff(x).reshape(-1)
    u_ad = _four_feet_torque(fixed.ToAutoDiffXd(), x_ad, refs, swing_refs)
    expected_ad = _four_feet_torque(without.ToAutoDiffXd(), x_ad, refs)
    _close(ExtractValue(u_ad).reshape(-1), expected, 1e-9)
    _close(ExtractGradient(u_ad), ExtractGradient(expected_ad), 1e-9)


@pytest.mark.parametrize("offset", [0.05, 0.01])
def test_contact_fixed_rule_leaves_partly_free_levels_as_before(anymal, rng, monkeypatch, offset):
    """(SP.4a) leaves a level with free rows on the old path: u bit-identical to it.

    A swing point 5 cm / 1 cm up LF's foot while LF is a contact (J_iN_c of rank 2; the ratio
    tr(J_iW_cJ_iᵀ)/(‖J_i‖²tr W_c) is ≈ 1e-6 at 1 cm vs RANK_RTOL = 1e-9): array_equal to the tick
    with the rule switched off (the code before it), at 3 seeded states. On the contact point
    itself the old path gives |u| > 1e6 N·m, so the comparison can fail.
    """
    import primo.systems.controllers.pidc.shaped_pidc as shaped_pidc  # lazy: monkeypatched

    levels, Psi = _contact_point_levels(anymal, (0.0, 0.0, offset))
    controller = ShapedPidcController(anymal, levels, _contacts(), Psi)
    point = ShapedPidcController(
        anymal, _contact_point_levels(anymal, (0.0, 0.0, 0.0))[0], _contacts(), Psi
    )
    cases = []
    for _ in range(3):
        x = _standing_state(anymal, rng)
        refs = _torso_refs(anymal, x, rng)
        cases.append((x, refs, tuple(rng.normal(size=3) for _ in range(3))))
    new = [_four_feet_torque(controller, *case) for case in cases]
    assert np.abs(_four_feet_torque(point, *cases[0])).max() < 1e3
    monkeypatch.setattr(shaped_pidc, "_fixed_by_contacts", lambda *args: False)
    for case, u_new in zip(cases, new):
        assert np.array_equal(_four_feet_torque(controller, *case), u_new)
    assert np.abs(_four_feet_torque(point, *cases[0])).max() > 1e6
