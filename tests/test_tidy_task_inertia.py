"""(TI.1): a task whose J W Jᵀ trace is ≤ ε² (Alg. 2 keeps none of its rows) gets Λ = 0.

The independent answers: the certificate the rule overrides (it would invert such a G to
Λ ≈ 1e33), the plain inverse for a task just above the threshold, and the controller's torque
without the degenerate task (the task must be absent from the tick), on the compiled forest /
fused tick, on the Drake-call tick and on AutoDiffXd.
"""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractValue, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from primo.models import sdf
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS
from primo.systems.controllers.dynghc.task_inertia import (
    _well_conditioned_inverse,
    task_inertia_pinv,
)
from primo.systems.controllers.dynghc.task_spec import TaskSpec

AXIS = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)  # joint 0's axis, not a coordinate axis


def _tilted_chain() -> MultibodyPlant:
    """A 3-link chain whose first joint turns about AXIS (rotations of it round: J ≈ 1e-17)."""
    elements, parent = [], "world"
    for i, axis in enumerate([tuple(AXIS), (0, 1, 0), (0, 0, 1)]):
        inertial = sdf.inertial(1.0 + 0.5 * i, (0, 0.02, 0.2), (0.02, 0.021, 0.005))
        elements.append(sdf.link(f"l{i}", inertial, (0, 0, 0.4 * i)))
        elements.append(sdf.revolute_joint(f"j{i}", parent, f"l{i}", axis, -2.5, 2.5, 3.0, 80.0))
        parent = f"l{i}"
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf.model("chain", elements), "sdf")
    plant.Finalize()
    return plant


TIP = TaskSpec("tip", frame="l2", offset=(0, 0, 0.3), kp=100.0, kd=20.0, target=(0.1, 0.1, 0.9))
# A point on joint 0's axis, one world axis: exactly J = 0, computed ≈ 1e-17 (G is 1 × 1).
ON_AXIS = TaskSpec("on_axis", frame="l0", axes="y", offset=tuple(0.25 * AXIS), target=(0.1,))
POSTURE = TaskSpec("posture", kind="posture", kp=10.0, kd=5.0)
TURN = TaskSpec("turn", kind="orientation", frame="l2", kp=50.0, kd=10.0)  # no forest tick
STRICT3 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])  # 1 ▷ 2 ▷ 3
STRICT4 = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [1, 1, 1, 0]], dtype=float)


def test_rounding_level_jacobian_gets_zero_inertia_and_a_real_one_the_inverse(rng):
    """J = 1e-17 × (full-rank rows): Λ = 0, not the certificate's ≈ 1e34; above ε²: its inverse.

    AutoDiffXd: Λ = 0 too. tr G = 4 ε²: the certificate's inverse, bit for bit (array_equal).
    Without M (the shaped PIDC's form of the call) the rule is not applied.
    """
    D, m = 6, 3
    A = rng.normal(size=(D, D))
    M = A @ A.T + D * np.eye(D)
    M_inv = np.linalg.inv(M)
    J = 1e-17 * rng.normal(size=(m, D))
    G = J @ M_inv @ J.T
    inverse = _well_conditioned_inverse(G)
    assert inverse is not None and np.abs(inverse).max() > 1e30  # what the rule overrides
    np.testing.assert_array_equal(task_inertia_pinv(J, M_inv, M, floor=True), np.zeros((m, m)))
    np.testing.assert_array_equal(task_inertia_pinv(J, M_inv, floor=True), np.zeros((m, m)))
    # Without the floor (the shaped PIDC's call, which applies its own (SP.4a) first): the route
    # before, with or without M.
    np.testing.assert_array_equal(task_inertia_pinv(J, M_inv), inverse)
    np.testing.assert_array_equal(task_inertia_pinv(J, M_inv, M), inverse)
    lam = task_inertia_pinv(InitializeAutoDiff(J.reshape(-1)).reshape(m, D), M_inv, M, floor=True)
    np.testing.assert_array_equal(ExtractValue(lam), np.zeros((m, m)))

    # tr G = 4 ε²: above the threshold, so the unchanged route (the certificate's inverse).
    J_small = J * (2.0 * DEFAULT_EPS / np.sqrt(np.trace(G)))
    G_small = J_small @ M_inv @ J_small.T
    np.testing.assert_array_equal(
        task_inertia_pinv(J_small, M_inv, M, floor=True), _well_conditioned_inverse(G_small)
    )
    np.testing.assert_allclose(
        task_inertia_pinv(J_small, M_inv, M, floor=True) @ G_small, np.eye(m), rtol=0, atol=1e-9
    )


def _torque(controller, x):
    context = controller.CreateDefaultContext()
    controller.get_state_input_port().FixValue(context, x)
    return controller.get_torque_output_port().Eval(context), context


@pytest.mark.parametrize("tick", ["forest", "drake"])
def test_task_on_a_joint_axis_is_absent_from_the_tick(tick, rng):
    """Tip ▷ on_axis ▷ posture: τ = τ of tip ▷ posture (1e-12 rel), its task torque 0.

    Six seeded states (measured: equal to the bit). "forest": the compiled forest / fused tick;
    "drake": with an orientation task on top, Drake's model terms.
    """
    plant = _tilted_chain()
    extra = [] if tick == "forest" else [TURN]
    Psi = STRICT3 if tick == "forest" else STRICT4
    full = DynGhcController(plant, [*extra, TIP, ON_AXIS, POSTURE], priorities=Psi)
    without = DynGhcController(plant, [*extra, TIP, POSTURE], priorities=Psi[:-1, :-1])
    assert (full._forest is not None) == (tick == "forest") == full._fused
    k = len(extra) + 1  # the on_axis task's index
    rounding = 0  # states whose J is at rounding level, not exactly zero (measured: all 6)
    for _ in range(6):
        x = np.r_[rng.uniform(-2.0, 2.0, 3), rng.normal(size=3)]
        tau, context = _torque(full, x)
        expected, _ = _torque(without, x)
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        J = full._tick_cache.Eval(context).states[k].J
        assert np.abs(J).max() < 1e-15
        rounding += bool(np.abs(J).max() > 0.0)
        task_torques = full.get_task_torques_output_port().Eval(context).reshape(-1, 3)
        np.testing.assert_array_equal(task_torques[k], np.zeros(3))
    assert rounding >= 3


def test_autodiff_tick_drops_the_task_on_a_joint_axis(rng):
    """AutoDiffXd ((TI.1) on the values): u = the float u without the task (1e-12 rel)."""
    plant = _tilted_chain()
    full = DynGhcController(plant, [TIP, ON_AXIS, POSTURE], priorities=STRICT3).ToAutoDiffXd()
    without = DynGhcController(plant, [TIP, POSTURE], priorities=STRICT3[:-1, :-1])
    x = np.r_[rng.uniform(-2.0, 2.0, 3), rng.normal(size=3)]
    u, _ = _torque(full, InitializeAutoDiff(x).reshape(-1))
    expected, _ = _torque(without, x)
    np.testing.assert_allclose(
        ExtractValue(u).reshape(-1), expected, rtol=0, atol=1e-12 * np.abs(expected).max()
    )


@pytest.mark.parametrize("tick", ["forest", "drake"])
def test_trace_floor_follows_the_controllers_eps(tick, rng):
    """(TI.1) at the controller's own ε, on the compiled forest tick as on Drake's.

    A point 0.1 mm off joint 0's axis: tr(J M⁻¹ Jᵀ) ≈ 1e-9, above the default ε² (1e-12) and
    below ε² = 1e-6 of a controller built with ε = 1e-3. With ε = 1e-3 the task is absent (τ
    equals tip ▷ posture at the same ε, 1e-12 rel; its task torque 0); with the default ε it
    acts (its task torque is not 0). The compiled tick used the default ε² as its floor before,
    and inverted such a task at ε = 1e-3.
    """
    plant = _tilted_chain()
    perpendicular = np.cross(AXIS, [1.0, 0.0, 0.0])
    perpendicular /= np.linalg.norm(perpendicular)
    near = TaskSpec(
        "near_axis", frame="l0", axes="y", offset=tuple(0.25 * AXIS + 1e-4 * perpendicular),
        target=(0.1,),
    )  # fmt: skip
    extra = [] if tick == "forest" else [TURN]
    Psi = STRICT3 if tick == "forest" else STRICT4
    k = len(extra) + 1
    coarse = DynGhcController(plant, [*extra, TIP, near, POSTURE], priorities=Psi, eps=1e-3)
    without = DynGhcController(plant, [*extra, TIP, POSTURE], priorities=Psi[:-1, :-1], eps=1e-3)
    fine = DynGhcController(plant, [*extra, TIP, near, POSTURE], priorities=Psi)
    assert (coarse._forest is not None) == (tick == "forest") == coarse._fused
    for _ in range(4):
        x = np.r_[rng.uniform(-2.0, 2.0, 3), rng.normal(size=3)]
        tau, context = _torque(coarse, x)
        tick_value = coarse._tick_cache.Eval(context)
        J = tick_value.states[k].J
        trace = float((J @ tick_value.M_inv @ J.T).trace())
        assert DEFAULT_EPS**2 < trace < 1e-6, trace
        expected, _ = _torque(without, x)
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        task_torques = coarse.get_task_torques_output_port().Eval(context).reshape(-1, 3)
        np.testing.assert_array_equal(task_torques[k], np.zeros(3))
        _, fine_context = _torque(fine, x)
        fine_torques = fine.get_task_torques_output_port().Eval(fine_context).reshape(-1, 3)
        assert np.abs(fine_torques[k]).max() > 0.0
