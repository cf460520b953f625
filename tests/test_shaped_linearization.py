"""Linearize-based stability of ANYmal's stance under the Ψ-shaped PIDC (issue 16 item 2).

The closed loop of :mod:`primo.diagrams.anymal.shaped_linearization` (the stance chart of
:func:`primo.systems.dynamics.rigid_grasp_chart.MakeStanceChart`, feet welded to the ground) at
three instants: 4 stance feet, torso ▷ posture; 3 stance feet with LF lifted 5 cm, torso ▷ swing
foot ▷ posture; the same half-way through the torso/swing-foot swap (eq. 4.35 at its midpoint).
"""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from primo import models
from primo.analysis.linearization import AnalyzeStability, FiniteDifferenceA
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.anymal.shaped import feet_fixed_ik, leg_posture_spec, torso_pose_level
from primo.diagrams.anymal.shaped_linearization import (
    SWING_TASK,
    MakeShapedAnymalLinearizationDiagram,
    midswap_priorities,
    stance_configuration,
    stance_forces,
)
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.core.errors import ConfigError

_KV = JacobianWrtVariable.kV
THREE = ("RF", "LH", "RH")
# ≈ anymal_foot_lift's planned torso shift (CoM 60 % of the way to the RF-LH-RH centroid): with
# the torso at the standing pose the CoM sits on the RF-LH diagonal and RH would carry ≈ 1.5 N
SHIFT = (-0.08, -0.045, 0.0)  # [m]
SWING_GAINS = (400.0, 40.0)  # kp [1/s²], kd [1/s]
INSTANTS = {
    "four_feet": dict(stance_feet=("LF", "RF", "LH", "RH")),
    "three_feet_strict": dict(stance_feet=THREE, torso_shift=SHIFT, swing_gains=SWING_GAINS),
    "three_feet_midswap": dict(
        stance_feet=THREE,
        torso_shift=SHIFT,
        swing_gains=SWING_GAINS,
        priorities=midswap_priorities(3, 0, 1),
    ),
}


def _closed_form_poles(built, lifted: str | None) -> np.ndarray:
    """The poles of a strict torso ▷ [swing] stack whose tasks fill the motion space.

    Independent of the controller's kernels: Drake's M and Jacobians at x*, W_c = Z(ZᵀMZ)⁻¹Zᵀ
    (eq. 2.47) with Z an SVD basis of null(J_c). The torso (exact, (SP.11)) obeys
    ẍ = −Λ_c⁻¹(K x + D ẋ), Λ_c⁻¹ = J_T W_c J_Tᵀ (impedance (SC.1)); the strict swing foot's
    acceleration is P ẍ_cmd plus torso terms (block triangular), with P = (G₂₂ − G₂₁G₁₁⁻¹G₁₂)G₂₂⁻¹
    on G = J W_cJᵀ (the dynamically consistent nullspace of the torso, eq. 4.30), so per
    eigenvalue p of P: s² + p k_d s + p k_p. With 6 (+3) task rows = the motion space's dimension
    the posture level has no room left: these are all the poles.
    """
    model, plant = built.model, built.model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, built.equilibrium)
    W = plant.world_frame()

    def translational(name):
        return plant.CalcJacobianTranslationalVelocity(
            context, _KV, model.frame(name), np.zeros(3), W, W
        )

    J_c = np.vstack([translational(f"{leg}_FOOT") for leg in built.stance_feet])
    _, s, Vt = np.linalg.svd(J_c)
    Z = Vt[int(np.sum(s > 1e-9 * s[0])) :].T
    M = plant.CalcMassMatrix(context)
    W_c = Z @ np.linalg.solve(Z.T @ M @ Z, Z.T)
    J_spatial = plant.CalcJacobianSpatialVelocity(
        context, _KV, model.frame("base"), np.zeros(3), W, W
    )
    J_T = np.vstack([J_spatial[3:], J_spatial[:3]])  # thesis rows [v; ω]
    c = AnymalScenario().controller
    Lambda_inv = J_T @ W_c @ J_T.T
    torso = np.block(
        [[np.zeros((6, 6)), np.eye(6)], [-Lambda_inv @ np.diag(c.kp), -Lambda_inv @ np.diag(c.kd)]]
    )
    poles = [np.linalg.eigvals(torso)]
    if lifted is not None:
        J = np.vstack([J_T, translational(f"{lifted}_FOOT")])
        G = J @ W_c @ J.T
        S = G[6:, 6:] - G[6:, :6] @ np.linalg.solve(G[:6, :6], G[:6, 6:])
        kp, kd = SWING_GAINS
        for p in np.linalg.eigvals(S @ np.linalg.inv(G[6:, 6:])).real:
            poles.append(np.roots([1.0, p * kd, p * kp]))
    return np.concatenate(poles)


@pytest.mark.parametrize("instant", sorted(INSTANTS))
def test_stance_loop_is_an_equilibrium_linearizes_as_finite_differences_and_is_stable(instant):
    """x* is an equilibrium; Linearize's A = FiniteDifferenceA (1e-7 rel); stable; poles.

    Measured: max |ż(0)| ≈ 1e-13 (tolerance 1e-10); |A − A_fd| ≈ 2.4e-7 on max |A| ≈ 300–440
    (central differences, step 1e-6: tolerance 1e-7 · max |A|); spectral abscissa −4.06 to
    −4.09 (slowest modes real, from the torso's rotation impedance). The strict instants' poles
    equal :func:`_closed_form_poles` (measured 3e-13 and 1e-11; tolerance 1e-5, near-double
    swing roots are sensitive). The welded feet's forces at x* push into the ground inside the
    friction cone μ = 0.8 (a feasible instant for real contacts).
    """
    kwargs = INSTANTS[instant]
    built = MakeShapedAnymalLinearizationDiagram(**kwargs)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    assert np.abs(built.diagram.EvalTimeDerivatives(context).CopyToVector()).max() < 1e-10
    report = AnalyzeStability(built.diagram, context, equilibrium_tolerance=1e-10)
    k = 18 - 3 * len(kwargs["stance_feet"])  # motion-space dimension
    assert report.A.shape == (2 * k, 2 * k)
    A_fd = FiniteDifferenceA(built.diagram, context)
    scale = np.abs(A_fd).max()
    np.testing.assert_allclose(report.A, A_fd, rtol=0.0, atol=1e-7 * scale)
    assert report.stable, report.verdict()
    if instant != "three_feet_midswap":
        lifted = None if instant == "four_feet" else "LF"
        expected = _closed_form_poles(built, lifted)
        assert expected.size == report.eigenvalues.size
        for pole in report.eigenvalues:
            assert np.min(np.abs(expected - pole)) < 1e-5, (pole, np.sort_complex(expected))
    controller_context = built.controller.GetMyContextFromRoot(context)
    u = built.controller.get_torque_output_port().Eval(controller_context)
    forces = stance_forces(built.model, built.equilibrium, built.stance_feet, u)
    normal = -forces[:, 2]  # [N], > 0: the ground pushes up (eq. 2.9's sign)
    assert np.all(normal > 10.0), forces
    assert np.all(np.linalg.norm(forces[:, :2], axis=1) < 0.8 * normal), forces


def test_stance_forces_carry_the_weight():
    """At the 4-feet hold pose the feet's vertical forces sum to the weight, no net push (1e-9).

    An independent check of :func:`stance_forces` (KKT of sec. 2.3) and of the controller's
    equilibrium torque: the base's balance of forces, Σ_k F_k = −m g.
    """
    built = MakeShapedAnymalLinearizationDiagram()
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    controller_context = built.controller.GetMyContextFromRoot(context)
    u = built.controller.get_torque_output_port().Eval(controller_context)
    forces = stance_forces(built.model, built.equilibrium, built.stance_feet, u)
    plant = built.model.plant
    robot = [built.model.frame("base").body().model_instance()]  # not the welded ground (1 kg)
    weight = -plant.CalcTotalMass(plant.CreateDefaultContext(), robot) * plant.gravity_field(
    ).gravity_vector()[2]  # [N]
    assert -forces[:, 2].sum() == pytest.approx(weight, rel=1e-9)
    np.testing.assert_allclose(forces[:, :2].sum(axis=0), 0.0, atol=1e-9 * weight)


def test_stance_configuration_places_the_feet_and_rejects_bad_stances():
    """q* keeps the stance feet, lifts the other by ``lift`` (1e-12 m); bad stances raise."""
    built = MakeShapedAnymalLinearizationDiagram(stance_feet=THREE, torso_shift=SHIFT)
    model, plant = built.model, built.model.plant
    standing, lifted = plant.CreateDefaultContext(), plant.CreateDefaultContext()
    plant.SetPositions(standing, model.default_q)
    plant.SetPositions(lifted, built.equilibrium[: plant.num_positions()])
    for leg, rise in (("LF", 0.05), ("RF", 0.0), ("LH", 0.0), ("RH", 0.0)):
        frame = model.frame(f"{leg}_FOOT")
        delta = frame.CalcPoseInWorld(lifted).translation()
        delta = delta - frame.CalcPoseInWorld(standing).translation()
        np.testing.assert_allclose(delta, [0.0, 0.0, rise], atol=1e-12)
    base = model.frame("base")
    shift = base.CalcPoseInWorld(lifted).translation()
    shift = shift - base.CalcPoseInWorld(standing).translation()
    np.testing.assert_allclose(shift, SHIFT, atol=1e-15)
    for feet in (("LF", "RF"), ("LF", "LF", "RH"), ("LF", "RF", "XX")):
        with pytest.raises(ConfigError):
            stance_configuration(model, stance_feet=feet, lift=0.05, torso_shift=(0, 0, 0))
    with pytest.raises(ConfigError):
        stance_configuration(model, stance_feet=THREE, lift=2.0, torso_shift=(0, 0, 0))


def test_level_order_does_not_change_the_linearization():
    """anymal_foot_lift's order [swing, torso, posture] with the torso on top = [torso, swing, …].

    The same hierarchy written in another level order (Ψ permuted alike, Alg. 1 sorts by α)
    gives the same A (1e-9 · max |A|); per-foot forces given as a vector work as a scalar.
    """
    c = AnymalScenario().controller
    swing = TaskSpec(SWING_TASK, frame="LF_FOOT", axes="xyz", kp=400.0, kd=40.0)
    posture = leg_posture_spec(models.load("anymal"))
    torso, f = torso_pose_level(c), c.contact_force
    A = []
    for levels, Psi, force in (
        ([torso, swing, posture], [[0, 0, 0], [1, 0, 0], [1, 1, 0]], f),
        ([swing, torso, posture], [[0, 1, 0], [0, 0, 0], [1, 1, 0]], [f, f, f]),
    ):
        built = MakeShapedAnymalLinearizationDiagram(
            stance_feet=THREE, torso_shift=SHIFT, levels=levels, priorities=Psi, contact_force=force
        )
        context = built.diagram.CreateDefaultContext()
        built.set_initial_state(context)
        A.append(AnalyzeStability(built.diagram, context).A)
    np.testing.assert_allclose(A[1], A[0], rtol=0.0, atol=1e-9 * np.abs(A[0]).max())


def test_feet_fixed_ik_places_points_and_names_the_key_when_out_of_reach():
    """feet_fixed_ik: points P of the feet on their targets (Drake's CalcPointsPositions, 1e-12 m).

    The base is not moved; a target out of reach raises ConfigError naming the caller's key.
    """
    model = models.load("anymal")
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, model.default_q)
    frames = [model.frame(f"{leg}_FOOT") for leg in ("LF", "RF", "LH", "RH")]
    points = [np.array([0.0, 0.0, 0.05]), np.zeros(3), np.array([0.01, 0.0, 0.0]), np.zeros(3)]
    W = plant.world_frame()
    start = [plant.CalcPointsPositions(context, F, p, W).ravel() for F, p in zip(frames, points)]
    targets = [p + d for p, d in zip(start, ([0.0, 0.0, 0.06], [0.02, 0.0, 0.0], [0.0] * 3,
                                             [0.0, -0.01, 0.01]))]  # fmt: skip
    base = plant.GetPositions(context)[:7].copy()
    feet_fixed_ik(plant, context, frames, targets, points_F=points, key="k")
    for F, p, target in zip(frames, points, targets):
        np.testing.assert_allclose(plant.CalcPointsPositions(context, F, p, W).ravel(), target,
                                   rtol=0.0, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(plant.GetPositions(context)[:7], base)
    with pytest.raises(ConfigError) as error:
        feet_fixed_ik(plant, context, frames, [t + [0.0, 0.0, 1.0] for t in targets], key="k")
    assert error.value.key == "k"
