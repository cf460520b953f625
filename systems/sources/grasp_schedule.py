"""A re-grasp of the hand (4 → 3 → 4 fingertip contacts): desired forces, contact set, free finger.

Issue 16 item 2 (thesis ch. 6, future direction 2; the hand of sec. 5.4): one finger r of the
four-arm hand releases the object, moves away along its contact normal and re-places while the
three others hold it, under the unchanged PIDC of eq. 5.7
(:class:`primo.systems.controllers.pidc.controller.ProjectedInverseDynamicsController`), which
switches contacts per tick through its ``contact_active`` input. With σ(t; a, b) the cosine of
eq. 4.35 (:func:`primo.systems.controllers.dynghc.priority_schedule.sigmoid_transition`, called,
not copied), S(s) the quintic 10s³ − 15s⁴ + 6s⁵
(:func:`primo.systems.sources.blend_from_rest.smoothstep5`), t₀ the fade start, t₁ the release,
t₃ the touch, t₄ = t₃ + T_f the end of the fade-in, and the desired force magnitudes (B) [N]
F⁴ (four-finger hold), F^rel (the four-contact set at the release and the touch, with r's
small residual squeeze), F³ (three-finger hold, f_r = 0):

    faded:  F(t) = F⁴ + σ(t; t₀, t₁)(F^rel − F⁴)              t < t₁                   (GS.1)
            F(t) = F³                                          t₁ ≤ t < t₃
            F(t) = F^rel + σ(t; t₃, t₄)(F⁴ − F^rel)             t ≥ t₃
    hard:   F(t) = F⁴ for t < t₁ and t ≥ t₃, F³ on [t₁, t₃)   (one tick at each switch)   (GS.2)
    contact_active_r(t) = 0 on [t₁, t₃), 1 elsewhere (both modes)                        (GS.3)

The released finger's joints q_r follow, on [t₁, t₃), T the motion's duration each way,

    q_d(t) = q* + S((t − t₁)/T)(q_away − q*) + S((t − t₃ + T)/T)(q_touch − q_away)      (GS.4)

(q* the grasp posture, PIDC's posture target; q_away the fingertip ``away`` along the contact
normal; q_touch the fingertip on the surface: S has zero velocity and acceleration at both
ends, so the finger leaves and touches with zero joint velocity). PIDC gives a finger that is
not in the contact set only its nullspace posture (its contact rows leave J_c, N_c is the
identity on its decoupled joints and the object task has no columns there): τ_r = h_r +
M_rr(K(q* − q) − D q̇) (module docstring of the controller; tested). :class:`ReleasedFingerMotion`
adds, on [t₁, t₃) only, the posture-target shift

    τ_s = M_rr(q) (q̈_d + K (q_d − q*) + D q̇_d)                                          (GS.5)

so that the arm's torque is the computed-torque law of eq. 2.12 toward q_d(t):
τ_r + τ_s = h_r + M_rr(q̈_d + K(q_d − q) + D(q̇_d − q̇)). τ_s = 0 at t₁ and t₃ (q_d = q*,
q̇_d = q̈_d = 0 at t₁; at t₃ the contact is back and the shift ends).

Float only (piecewise in t).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from primo.systems.controllers.dynghc.priority_schedule import sigmoid_transition
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import EvalFiniteVector
from primo.systems.sources.blend_from_rest import smoothstep5

__all__ = ["MODES", "GraspSchedule", "ReleasedFingerMotion", "check_times", "regrasp_forces"]

MODES = ("faded", "hard")
# The simulator's time of step k is k·h up to rounding; a switch at t₁ is taken when t ≥ t₁ − this.
TIME_SNAP = 1e-9  # [s]


def check_times(times, prefix: str = "") -> tuple[float, float, float, float]:
    """(t₀, t₁, t₃, t₄) [s] with 0 ≤ t₀ < t₁ < t₃ < t₄ (raises ConfigError naming the key)."""
    t0, t1, t3, t4 = (float(t) for t in times)
    rules = (
        ("fade_start", t0, np.isfinite(t0) and t0 >= 0.0, "≥ 0 [s]"),
        ("release", t1, np.isfinite(t1) and t1 > t0, f"> fade_start = {t0:g} s (t₁ > t₀)"),
        ("touch", t3, np.isfinite(t3) and t3 > t1, f"> release = {t1:g} s (t₃ > t₁)"),
        ("fade_in", t4 - t3, np.isfinite(t4) and t4 > t3, "> 0 [s]"),
    )
    for key, value, ok, rule in rules:
        if not ok:
            raise ConfigError(
                f"{prefix}{key} must be {rule}, got {value!r}", key=f"{prefix}{key}", value=value
            )
    return t0, t1, t3, t4


def _force_vector(value, size: int, key: str) -> np.ndarray:
    f = np.asarray(value, dtype=float).reshape(-1)
    if f.shape != (size,) or not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ConfigError(
            f"{key} must be {size} finite force magnitudes ≥ 0 [N], got {value!r}",
            key=key,
            value=value,
        )
    return f


def regrasp_forces(t: float, mode: str, times, F4, F_release, F3) -> tuple[np.ndarray, bool]:
    """(F(t) (B) [N], released) of (GS.1)–(GS.3); ``released``: t₁ ≤ t < t₃."""
    t0, t1, t3, t4 = times
    released = t1 - TIME_SNAP <= t < t3 - TIME_SNAP
    if released:
        return F3, True
    if mode == "hard":
        return F4, False
    if t < t1:
        return F4 + sigmoid_transition(t, t0, t1) * (F_release - F4), False
    return F_release + sigmoid_transition(t, t3, t4) * (F4 - F_release), False


class GraspSchedule(LeafSystem):
    """The desired contact force magnitudes and the contact set of a re-grasp, (GS.1)–(GS.3).

    No inputs, no state (the outputs depend on time only).

    .. pydrake_system::

        name: GraspSchedule
        output_ports:
        - contact_force_desired
        - contact_active

    - ``contact_force_desired`` (B) [N]: PIDC's magnitudes; ``contact_active`` (B): 1 / 0.

    Args:
        mode: "faded" (eq. 4.35 fades) or "hard" (one-tick switches).
        finger: index r of the released contact in the controller's contact order.
        times: (t₀, t₁, t₃, t₄) [s]: fade start, release, touch, end of the fade-in.
        F4, F_release, F3: the force sets (B each) [N] of the module docstring (F3[r] = 0).
        key_prefix: prefixes the keys in errors (a scenario's ``"regrasp."``).

    Raises:
        ConfigError: an unknown mode, a finger index out of range, times not 0 ≤ t₀ < t₁ < t₃ <
            t₄, force sets of the wrong size, negative or not finite, or F3[r] ≠ 0.
    """

    def __init__(self, mode: str, finger: int, times, F4, F_release, F3, *, key_prefix: str = ""):
        super().__init__()
        if mode not in MODES:
            raise ConfigError(
                f"{key_prefix}mode must be one of {MODES}, got {mode!r}",
                key=f"{key_prefix}mode",
                value=mode,
            )
        self._F4 = F4 = np.asarray(F4, dtype=float).reshape(-1)
        B = F4.size
        if not (isinstance(finger, (int, np.integer)) and 0 <= finger < B):
            raise ConfigError(
                f"{key_prefix}finger must be a contact index in [0, {B}), got {finger!r}",
                key=f"{key_prefix}finger",
                value=finger,
            )
        self._F4 = _force_vector(F4, B, f"{key_prefix}F4")
        self._F_release = _force_vector(F_release, B, f"{key_prefix}F_release")
        self._F3 = _force_vector(F3, B, f"{key_prefix}F3")
        if self._F3[finger] != 0.0:
            raise ConfigError(
                f"{key_prefix}F3: the released finger's force must be 0, got {self._F3[finger]}",
                key=f"{key_prefix}F3",
                value=self._F3.tolist(),
            )
        self.mode, self.finger, self.B = mode, int(finger), B
        self.times = check_times(times, key_prefix)
        ticket = {self.time_ticket()}
        self.DeclareVectorOutputPort(
            "contact_force_desired",
            B,
            lambda context, output: output.SetFromVector(self.values(context.get_time())[0]),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "contact_active",
            B,
            lambda context, output: output.SetFromVector(self.values(context.get_time())[1]),
            prerequisites_of_calc=ticket,
        )
        self.set_name("grasp_schedule")

    def values(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(F(t) [N], contact_active(t)) at time ``t`` [s] ((GS.1)–(GS.3))."""
        F, released = regrasp_forces(
            float(t), self.mode, self.times, self._F4, self._F_release, self._F3
        )
        active = np.ones(self.B)
        if released:
            active[self.finger] = 0.0
        return F.copy(), active


class ReleasedFingerMotion(LeafSystem):
    """The posture-target shift torque (GS.5) that moves the released finger along (GS.4).

    .. pydrake_system::

        name: ReleasedFingerMotion
        input_ports:
        - state
        output_ports:
        - torque
        - position_desired

    - ``state``: the controller model's [q; v]; ``torque`` (nu) [N·m]: u = Bᵀτ_s, zero outside
      [t₁, t₃) and on every other joint; ``position_desired`` (7) [rad]: q_d(t) of (GS.4)
      (q* outside [t₁, t₃)).

    No state: the plant context kept here is a scratch workspace overwritten from ``state``.

    Args:
        model: the controller's RobotModel (float plant, the released arm fixed-base).
        velocity_indices: the released arm's joints' velocity (= position) indices (7).
        q_grasp, q_away, q_touch: q*, q_away, q_touch of (GS.4) [rad] (7 each).
        release, touch: t₁, t₃ [s]; duration: T [s], 2T ≤ t₃ − t₁.
        posture_kp, posture_kd: PIDC's posture K [1/s²], D [1/s].
        key_prefix: prefixes the keys in errors.

    Raises:
        ConfigError: postures of the wrong size or not finite, T ≤ 0 or 2T > t₃ − t₁.
    """

    def __init__(
        self,
        model,
        velocity_indices,
        q_grasp,
        q_away,
        q_touch,
        *,
        release: float,
        touch: float,
        duration: float,
        posture_kp: float,
        posture_kd: float,
        key_prefix: str = "",
    ):
        super().__init__()
        plant = model.plant
        self._plant, self._context = plant, plant.CreateDefaultContext()  # scratch
        self._index = np.asarray(velocity_indices, dtype=np.int64).reshape(-1)
        n = self._index.size
        postures = []
        for name, q in (("q_grasp", q_grasp), ("q_away", q_away), ("q_touch", q_touch)):
            q = np.asarray(q, dtype=float).reshape(-1)
            if q.shape != (n,) or not np.all(np.isfinite(q)):
                raise ConfigError(f"{name} must be {n} finite joint angles [rad]", key=name)
            postures.append(q)
        self._q_grasp, self._q_away, self._q_touch = postures
        T = float(duration)
        if not (np.isfinite(T) and T > 0 and 2 * T <= touch - release + TIME_SNAP):
            raise ConfigError(
                f"{key_prefix}away_duration must be > 0 and ≤ (touch − release)/2 = "
                f"{0.5 * (touch - release):g} s, got {duration!r}",
                key=f"{key_prefix}away_duration",
                value=duration,
            )
        self._t1, self._t3, self._T = float(release), float(touch), T
        self._kp, self._kd = float(posture_kp), float(posture_kd)
        self._B_T = plant.MakeActuationMatrix().T  # u = Bᵀτ
        self._state = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities()
        )
        self.DeclareVectorOutputPort("torque", plant.num_actuators(), self._calc_torque)
        self.DeclareVectorOutputPort(
            "position_desired",
            n,
            lambda context, output: output.SetFromVector(self.reference(context.get_time())[0]),
            prerequisites_of_calc={self.time_ticket()},
        )
        self.set_name("released_finger_motion")

    def get_state_input_port(self):
        """Input ``state`` (the controller model's [q; v])."""
        return self._state

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(q_d, q̇_d, q̈_d, released) of (GS.4) at ``t`` [s] [rad, rad/s, rad/s²]."""
        t1, t3, T = self._t1, self._t3, self._T
        released = t1 - TIME_SNAP <= t < t3 - TIME_SNAP
        if not released:
            zero = np.zeros_like(self._q_grasp)
            return self._q_grasp.copy(), zero, zero.copy(), False
        a0, a1, a2 = smoothstep5((t - t1) / T)
        b0, b1, b2 = smoothstep5((t - t3 + T) / T)
        out, back = self._q_away - self._q_grasp, self._q_touch - self._q_away
        q = self._q_grasp + a0 * out + b0 * back
        return q, (a1 * out + b1 * back) / T, (a2 * out + b2 * back) / T**2, True

    def _calc_torque(self, context, output):
        t = context.get_time()
        q_d, v_d, a_d, released = self.reference(t)
        if not released:
            output.SetFromVector(np.zeros(output.size()))
            return
        x = EvalFiniteVector(self, self._state, context)
        self._plant.SetPositionsAndVelocities(self._context, x)
        M = self._plant.CalcMassMatrix(self._context)
        i = self._index
        shift = a_d + self._kp * (q_d - self._q_grasp) + self._kd * v_d  # (GS.5) [rad/s²]
        tau = np.zeros(self._plant.num_velocities())
        tau[i] = M[np.ix_(i, i)] @ shift  # [N·m]
        output.SetFromVector(self._B_T @ tau)
