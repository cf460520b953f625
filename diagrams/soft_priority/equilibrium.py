"""The rest configuration of a soft-priority closed loop, for its linearization.

The closed loop rests where the controller's torque balances gravity at zero velocity:
τ_ctrl(q, 0) + τ_g(q) = 0 (eq. 2.9 at q̇ = q̈ = 0 without contact: the command equals the
gravity term of h). :func:`find_equilibrium` solves it by bounded least squares, a Newton-type
polish and minimum-norm Gauss–Newton steps, and keeps the candidate of the smallest residual.
"""

from __future__ import annotations

import numpy as np

from primo.systems.core.ports import FixInput


def find_equilibrium(controller, plant, q_guess: np.ndarray, references: dict) -> np.ndarray:
    """The rest configuration q of the closed loop: τ_ctrl(q, 0) + τ_g(q) = 0 (least squares)."""
    from scipy.optimize import least_squares, root  # lazy: scipy.optimize (≈ 0.65 s)

    context = controller.CreateDefaultContext()
    for name, value in references.items():
        FixInput(controller.GetInputPort(name), context, value)
    plant_context = plant.CreateDefaultContext()
    nv = plant.num_velocities()

    def residual(q):
        FixInput(controller.get_state_input_port(), context, np.r_[q, np.zeros(nv)])
        plant.SetPositions(plant_context, q)
        tau = controller.get_torque_output_port().Eval(context)
        return tau + plant.CalcGravityGeneralizedForces(plant_context)

    lower = np.maximum(plant.GetPositionLowerLimits(), q_guess - 2 * np.pi)
    upper = np.minimum(plant.GetPositionUpperLimits(), q_guess + 2 * np.pi)
    q_guess = np.clip(q_guess, lower, upper)  # a settled continuous run may pass a limit
    result = least_squares(residual, q_guess, bounds=(lower, upper), xtol=1e-15, ftol=1e-15)
    candidates = [result.x]
    # Polish with a Newton-type root finder (the valley of ½‖g‖² can stall least squares).
    candidates.append(root(residual, result.x, method="hybr", options={"xtol": 1e-14}).x)
    # Minimum-norm Gauss-Newton steps: the rest configurations of ME form valleys (e.g. a
    # waist yaw that barely changes ‖g‖), where the residual's Jacobian is nearly singular
    # and hybr stalls; the pseudo-inverse step moves to the nearest point of the valley.
    candidates.append(_gauss_newton(residual, min(candidates, key=lambda q: _inf(residual(q)))))
    return min(candidates, key=lambda q: _inf(residual(q)))


def _inf(r) -> float:
    return float(np.max(np.abs(r), initial=0.0))


def _gauss_newton(residual, q, *, iterations: int = 50, step: float = 1e-7) -> np.ndarray:
    """Q ← q − J⁺ r(q) with a central-difference Jacobian, while the residual decreases."""
    r = residual(q)
    for _ in range(iterations):
        if _inf(r) < 1e-13:
            break
        J = np.empty((r.size, q.size))
        for i in range(q.size):
            dq = np.zeros(q.size)
            dq[i] = step
            J[:, i] = (residual(q + dq) - residual(q - dq)) / (2 * step)
        delta = np.linalg.lstsq(J, r, rcond=1e-10)[0]
        for scale in (1.0, 0.5, 0.25, 0.125):
            trial = q - scale * delta
            r_trial = residual(trial)
            if _inf(r_trial) < _inf(r):
                q, r = trial, r_trial
                break
        else:
            break
    return q
