"""The Ψ-shaped PIDC tick builds one contact nullspace and one W_c (SP.1) per tick, same bits.

The controller's (SC.1), the kernel's (SP.1) and q̈_b of (SP.2) share the W_c that
:meth:`ContactNullspace.weighted_inverse` keeps for the tick's M; the kernel takes the tick's
nullspace (``ShapedPidcTorque.evaluate(..., nullspace=...)``). Compared here with the code path
before that change (one nullspace in the controller, one in the kernel, W_c computed three times,
F_c,des by ``pushing_contact_forces``), which the tests rebuild by monkeypatching.
"""

import sys

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from test_shaped_pidc_controller import FORCES, _contacts, _standing_state, _torso_refs

from primo import models
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.anymal.shaped import leg_posture_spec, torso_pose_level
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.pidc import contact_nullspace, shaped_controller
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_forces import pushing_contact_forces
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.shaped_controller import ShapedPidcController
from primo.systems.controllers.pidc.shaped_pidc import ShapedPidcTorque, TaskAcceleration
from primo.systems.numerics import linalg

STANCE = ("RF", "LH", "RH")
PSI = np.array([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [1.0, 1.0, 0.0]])  # soft Ψ, 3 levels
FIELDS = ("tau", "tau_u", "tau_c", "qdd", "task_torques", "W_c", "N_c")


@pytest.fixture(scope="module")
def anymal():
    """The ANYmal RobotModel (flat ground), shared by the module's tests."""
    return models.load("anymal")


@pytest.fixture(scope="module")
def controller(anymal):
    """3 stance feet, torso (impedance, (SC.1)) ▷ LF swing foot ▷ posture, soft Ψ."""
    levels = [
        torso_pose_level(AnymalScenario().controller),
        TaskSpec("swing", frame="LF_FOOT", axes="xyz", kp=150.0, kd=25.0),
        leg_posture_spec(anymal),
    ]
    return ShapedPidcController(anymal, levels, _contacts(STANCE), PSI)


def _inputs(anymal, rng):
    """A seeded state off the standing pose (q̇ on the stance constraint), forces, references."""
    x = _standing_state(anymal, rng, STANCE)
    p, pd, pdd, quaternion = _torso_refs(anymal, x, rng)
    references = {
        ("torso_position", "position"): p,  # [m]
        ("torso_position", "velocity"): pd,  # [m/s]
        ("torso_position", "acceleration"): pdd,  # [m/s²]
        ("torso_orientation", "position"): quaternion,
        ("swing", "position"): p + np.array([0.3, 0.2, -0.4]) + 0.02 * rng.normal(size=3),  # [m]
    }
    return x, FORCES[:3] * rng.uniform(0.5, 1.5, 3), references


def _context(system, x, forces, references):
    context = system.CreateDefaultContext()
    system.get_state_input_port().FixValue(context, x)
    system.get_contact_force_desired_input_port().FixValue(context, forces)
    for (task, kind), value in references.items():
        system.get_reference_input_port(task, kind).FixValue(context, value)
    return context


def _old_code_path(monkeypatch, controller):
    """The tick before the change, rebuilt by monkeypatching.

    A nullspace in the controller and one in the kernel, W_c recomputed by every call, F_c,des
    by ``pushing_contact_forces``.
    """
    original_wi = ContactNullspace.weighted_inverse

    def recomputed(self, M):
        self._kept = None
        return original_wi(self, M)

    monkeypatch.setattr(ContactNullspace, "weighted_inverse", recomputed)
    original_evaluate = ShapedPidcTorque.evaluate

    def own_nullspace(self, *args, nullspace=None):
        return original_evaluate(self, *args)  # the kernel builds its own ContactNullspace

    monkeypatch.setattr(ShapedPidcTorque, "evaluate", own_nullspace)
    original_terms = shaped_controller._ShapedPidcMixin._contact_terms

    def pushing(self, context, tick_terms):
        J_c, Jdot_c_v, _ = original_terms(self, context, tick_terms)
        f = self._eval(self._force_desired, context)
        if f.dtype == object:
            return J_c, Jdot_c_v, _
        return J_c, Jdot_c_v, pushing_contact_forces(self._normals, f).reshape(-1)

    monkeypatch.setattr(shaped_controller._ShapedPidcMixin, "_contact_terms", pushing)


def _count_tick_work(monkeypatch):
    """Counters of ContactNullspace constructions and of W_c computations (its inv_spd)."""
    counts = {"nullspaces": 0, "W_c": 0}
    original_init, original_inv = ContactNullspace.__init__, linalg.inv_spd

    def init(self, *args, **kwargs):
        counts["nullspaces"] += 1
        original_init(self, *args, **kwargs)

    def inv_spd(A):
        counts["W_c"] += sys._getframe(1).f_code.co_name == "weighted_inverse"
        return original_inv(A)

    monkeypatch.setattr(ContactNullspace, "__init__", init)
    monkeypatch.setattr(contact_nullspace.linalg, "inv_spd", inv_spd)
    return counts


def test_float_tick_shares_one_nullspace_and_w_c_bit_identical_to_the_old_path(
    anymal, controller, monkeypatch
):
    """8 seeded states: every tick field and u array_equal to the old path; 1 QR, 1 W_c a tick.

    The old path (rebuilt by monkeypatching) builds 2 nullspaces and computes W_c 3 times; the
    states differ (|Δu| > 1 N·m between them), so a kept W_c of the wrong M would fail.
    """
    rng = np.random.default_rng(20261221)
    cases = [_inputs(anymal, rng) for _ in range(8)]
    counts = _count_tick_work(monkeypatch)
    new = [controller.Evaluate(_context(controller, *case)) for case in cases]
    assert counts == {"nullspaces": 8, "W_c": 8}
    u_new = [controller.get_torque_output_port().Eval(_context(controller, *c)) for c in cases]
    _old_code_path(monkeypatch, controller)
    counts.update(nullspaces=0, W_c=0)
    old = [controller.Evaluate(_context(controller, *case)) for case in cases]
    assert counts == {"nullspaces": 16, "W_c": 24}
    u_old = [controller.get_torque_output_port().Eval(_context(controller, *c)) for c in cases]
    assert np.abs(u_old[0] - u_old[1]).max() > 1.0
    for tick_new, tick_old, a, b in zip(new, old, u_new, u_old):
        assert np.all(np.isfinite(a)) and np.array_equal(a, b)
        for field in FIELDS:
            assert np.array_equal(getattr(tick_new, field), getattr(tick_old, field)), field


def test_autodiff_tick_equals_the_old_path_value_and_derivatives(anymal, controller, monkeypatch):
    """AutoDiffXd: u's value and ∂u/∂x array_equal to the old path's at a seeded state."""
    x, forces, references = _inputs(anymal, np.random.default_rng(7))
    autodiff = controller.ToAutoDiffXd()
    x_ad = InitializeAutoDiff(x).reshape(-1)

    def torque():
        context = _context(autodiff, x_ad, forces, references)
        return autodiff.get_torque_output_port().Eval(context)

    u_new = torque()
    _old_code_path(monkeypatch, controller)
    u_old = torque()
    gradient = ExtractGradient(u_old)
    assert gradient.shape == (12, 37) and np.abs(gradient).max() > 1.0
    assert np.array_equal(ExtractValue(u_new), ExtractValue(u_old))
    assert np.array_equal(ExtractGradient(u_new), gradient)


def test_weighted_inverse_is_kept_for_the_same_inertia_only():
    """W_c is kept for the same M with the same entries, else recomputed; array_equal to fresh.

    Float: the same array and values; AutoDiffXd: the same entry objects. The kept W_c is
    read-only and equals a fresh nullspace's bit for bit.
    """
    rng = np.random.default_rng(5)
    A = rng.normal(size=(7, 7))
    M = A @ A.T + 7.0 * np.eye(7)
    J_c = rng.normal(size=(3, 7))
    nullspace = ContactNullspace(J_c)
    W = nullspace.weighted_inverse(M)
    assert np.array_equal(W, ContactNullspace(J_c).weighted_inverse(M.copy()))
    assert nullspace.weighted_inverse(M) is W and not W.flags.writeable
    y = rng.normal(size=7)
    fresh = ContactNullspace(J_c).solve_constrained_inertia(M, y)
    assert np.array_equal(nullspace.solve_constrained_inertia(M, y), fresh)
    equal_copy = M.copy()
    W_copy = nullspace.weighted_inverse(equal_copy)
    assert W_copy is not W and np.array_equal(W_copy, W)
    equal_copy[2, 2] += 1.0  # changed in place: not the kept entries any more
    W_changed = nullspace.weighted_inverse(equal_copy)
    assert np.array_equal(W_changed, ContactNullspace(J_c).weighted_inverse(equal_copy.copy()))
    assert np.abs(W_changed - W).max() > 1e-6
    N = nullspace.matrix()
    N[0, 0] = 5.0  # matrix() is the caller's copy: the nullspace's own N_c is untouched
    assert np.array_equal(nullspace.weighted_inverse(M), W)

    M_ad = np.array([AutoDiffXd(value, np.array([1.0])) for value in M.flat]).reshape(7, 7)
    W_ad = nullspace.weighted_inverse(M_ad)
    assert nullspace.weighted_inverse(M_ad) is W_ad
    M_ad[0, 0] = AutoDiffXd(M[0, 0], np.array([2.0]))  # same value, new derivative
    W_ad2 = nullspace.weighted_inverse(M_ad)
    assert W_ad2 is not W_ad
    assert not np.array_equal(ExtractGradient(W_ad2.reshape(-1)), ExtractGradient(W_ad.reshape(-1)))


def test_kernel_takes_the_ticks_nullspace_and_rejects_another():
    """evaluate(nullspace=ContactNullspace(J_c)) equals nullspace=None bit for bit.

    A nullspace of another J_c (values or shape) or another type raises ContactError.
    """
    rng = np.random.default_rng(11)
    D, dims = 9, (2, 3)
    A = rng.normal(size=(D, D))
    M, h = A @ A.T + D * np.eye(D), rng.normal(size=D)
    J_c, Jdot_c_v, F_des = rng.normal(size=(4, D)), rng.normal(size=4), rng.normal(size=4)
    tasks = [TaskAcceleration(rng.normal(size=(k, D)), rng.normal(size=k), rng.normal(size=k))
             for k in dims]  # fmt: skip
    actuated = np.r_[np.zeros(3, dtype=bool), np.ones(D - 3, dtype=bool)]
    Psi = np.array([[0.0, 0.0], [0.6, 0.0]])
    kernel = ShapedPidcTorque(dims, D)
    args = (M, h, J_c, Jdot_c_v, F_des, tasks, Psi, actuated)
    nullspace = ContactNullspace(J_c)
    nullspace.weighted_inverse(M)  # kept, as after the controller's (SC.1)
    shared, own = kernel.evaluate(*args, nullspace=nullspace), kernel.evaluate(*args)
    assert np.abs(own.tau).max() > 1e-3
    for field in FIELDS:
        assert np.array_equal(getattr(shared, field), getattr(own, field)), field
    other = J_c.copy()
    other[1, 2] += 1e-3
    for wrong in (ContactNullspace(other), ContactNullspace(J_c[:3]), J_c):
        with pytest.raises(ContactError, match="nullspace"):
            kernel.evaluate(*args, nullspace=wrong)
