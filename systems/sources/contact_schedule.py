"""A foot-lift contact schedule (4 → 3 → 4 contacts): Ψ(t), contact set, forces and references.

Issue 16 item 2 (thesis ch. 6, future direction 2): a legged robot lifts one foot and puts it
back while a Ψ-shaped PIDC (:mod:`primo.systems.controllers.pidc.shaped_controller`) keeps the
torso task on top. The levels of Ψ are ordered [swing foot, torso, lower levels …]; the swing
foot's position task exists throughout and is *removed* by α_{0,0} = 1 (the DynGHC semantics of
:func:`primo.systems.controllers.dynghc.priority_projector.priority_matrix_check`: α_{i,i} = 1
removes task i, sec. 4.4.1) while the foot is a contact. With σ(t; a, b) the cosine of eq. 4.35
(:func:`primo.systems.controllers.dynghc.priority_schedule.sigmoid_transition`, called, not
copied) and S(s) the quintic 10s³ − 15s⁴ + 6s⁵
(:func:`primo.systems.sources.blend_from_rest.smoothstep5`), t₀ = ``shift_start``,
t₁ = ``release``, t_td = t₁ + ``swing_duration`` (touchdown), T_s = ``swap_duration``,
t_l = t_td + ``load_duration`` (the landed foot loaded again), T_r = ``return_duration``:

    s(t)    = S((t − t₀)/(t₁ − t₀)) − S((t − t_l)/T_r)                        (weight shift)  (CS.1)
    p_T(t)  = p_T0 + s(t) Δ_T ,   c(t) = c₀ + s(t)(c₁ − c₀)     (torso reference, CoM plan)  (CS.2)
    p_F(t)  = p_F0 + (h b(u) − d S(u)) e_z ,  u = (t − t₁)/(t_td − t₁) ,
              b(u) = 64 u³(1 − u)³                                             (swing foot)  (CS.3)
    λ(t)    = 1 − (1 − λ_r) σ(t; t₀, t₁) + σ(t; t_td, t_l) ,  0 on [t₁, t_td)
                                                      (faded; lifting foot's share)        (CS.4)
    α_{0,1} = σ(t; t₁, t₁ + T_s) − σ(t; t_td − T_s, t_td) ,  α_{1,0} = 1 − α_{0,1} on [t₁, t_td)
                                                        (faded; eqs. 4.35, 4.36)          (CS.5)
    α_{0,0} = 0 on [t₁, t_td), 1 elsewhere ;   contact_active_F = 1 − [t₁ ≤ t < t_td] .       (CS.6)

p_F0 is the task point's position at t₁, measured (:class:`SwingStartLatch`, the input
``swing_start``). Outside the swing no level yields to the removed swing task (α_{j,0} = 0 for
j ≥ 1): while the foot is a contact its task's rows J_P N_c (the foot turning about its contact
point) are no motion to protect; with α_{j,0} = 1 before t₁ the torque at t₁ differs by
≤ 0.05 N·m (measured on the shipped scenario).

b(u) rises to b(½) = 1 with b, b', b'' = 0 at both ends: the foot leaves and returns with zero
velocity and acceleration; the reference ends d = ``touchdown_depth`` below the start, so the
foot lands before t_td and is pressed on the ground (an honest touchdown, not a hover: a foot
left a few mm above the ground by the tracking error would re-enter the contact set in the air
and, with no contact force to hold it, drift away). The landing is not at zero speed: the
reference crosses −d on the bump's descent, where b ∝ (1 − u)³, at ≈ 9 cm/s for d = 3 mm
(≈ 20 cm/s for d = 1 cm; measured peak normal force at landing 46 N with 3 mm, ≈ 80 N with
1 cm). The torso starts back only once the landed foot is loaded (t_l): a foot with almost no
normal force cannot take the tangential force of the return's acceleration (it slid ≈ 8 cm
when both began at t_td). Levels k ≥ 2 lie strictly below the swing foot and the torso and
below each other (α_{k,j} = 1 for j < k).

Forces (CS.7): the desired normal magnitudes f_k ≥ 0 keep Σ f_k = m g (the weight) and put the
centre of pressure on the point the planned CoM motion needs, the ZMP of a point mass at height
z_c (the linear inverted pendulum: the weight and the inertial force m c̈ have zero moment about
it), z = c(t) − (z_c/g) c̈(t): Σ f_k (p_k − z)_xy = 0; the lifting foot carries
f_F = λ(t) f_F⁽⁴⁾(z), f⁽⁴⁾ the minimum-norm solution on all four feet, and the three stance
feet the unique solution of the three equations with f_F given (c̈ = 0 at t₁ and t_td: the
quintic's ends). At λ = 1 this is f⁽⁴⁾ itself (the 3 × 3 system is regular), at λ = 0 the
barycentric weights in the stance triangle: continuous in t. The PIDC controls the internal
part of F_c only ((SP.14)); a gravity-consistent F_c,des makes the uncontrolled part vanish at
rest, so the lifting foot's actual force is ≈ 0 when it is released. (Without the inertial term
the torso's deceleration before t₁ moves the actual centre of pressure ≈ 3 cm back and the foot
unloads, and leaves the ground, before its release.)

The residual share λ_r = ``release_share`` (default 0.1, ≈ 4.5 N on ANYmal) is a measured
compromise, not the ideal λ_r = 0: PIDC holds a contact only in its model, so a foot faded to
exactly zero unloads early (the model's uncontrolled part of F_c may ask it to pull) and its leg
drifts (1.3 rad/s at t₁ on a 0.5 s fade), which the swing task then sees as a velocity error;
the short lift of tests/test_anymal_foot_lift.py jumps 5.9 N·m at t₁ with λ_r = 0, 2.6 with
0.1 and 3.1 with 0.25 (the step of λ_r f_F⁽⁴⁾ itself).

Why the release is (nearly) continuous: at t₁ the foot's contact rows leave J_c and, in the same
tick, its position task (zero acceleration, target = its contact point) enters at the top of Ψ.
While it is a contact, J_F N_c = 0 and the (removed) task contributes nothing; after t₁ a strict
top task with ẍ_F = 0 is the constraint the contact imposed, and with f_F = 0 the contact wrench
it drops carried (almost) no force. The two torques still differ: GHC's lower levels use their
own task inertia (Λ_c of 3 vs 4 contacts, not the one projected by the higher levels), the
residual λ_r steps, and the task's point P is not the contact point (below); the jump is measured
(``torque_jump_release``: 1.2 N·m faded vs 9.9 N·m hard on the shipped scenario).

The swing task's point P lies ``swing_point_offset`` up the foot from the sole centre, not on the
contact point: a position task on the contact point itself has J_F N_c = 0 while the foot is a
contact, so the shaped PIDC gives it no torque at all before t₁ (the kernel's rule (SP.4a) in
:mod:`primo.systems.controllers.pidc.shaped_pidc`: a level whose J W_c Jᵀ is at rounding level
against ‖J‖²_F tr W_c is a zero level). Off the contact point the projected Jacobian has rank 2
(the foot turning about the contact), so the task already holds the foot's rotation while it is
still a contact.

The touchdown is the mirror image: the foot task is back on top before t_td (pressing the landed
foot with the PD on the depth d), and at t_td the task leaves Ψ as the contact re-enters
with f_F = 0, faded in over T_l.

``mode = "hard"`` (the baseline): the same references, but λ steps 1 → 0 at t₁ and 0 → 1 at
t_td, and Ψ keeps the torso on top (α_{0,1} = 1, α_{1,0} = 0) with the swing task inserted and
removed in one step by (CS.6).

Float only (the outputs are piecewise in t; the swing-foot and torso laws are C² in t).
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on FootLiftSchedule, which a scenario schema embeds.

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from primo.systems.controllers.dynghc.priority_schedule import sigmoid_transition
from primo.systems.core.errors import ConfigError
from primo.systems.sources.blend_from_rest import smoothstep5

__all__ = [
    "ContactSchedule",
    "FootLiftSchedule",
    "ScheduleValues",
    "StanceGeometry",
    "SwingStartLatch",
    "lift_bump",
    "static_normal_forces",
]

# The simulator's time of step k is k·h up to rounding; a switch at t₁ is taken when t ≥ t₁ − this.
TIME_SNAP = 1e-9  # [s]
MODES = ("faded", "hard")


@dataclass
class FootLiftSchedule:
    """Timing and shape of one foot lift (module docstring, (CS.1)–(CS.6)); times [s]."""

    mode: str = "faded"  # "faded": eqs. 4.35–4.36 swap and force fade; "hard": one-step switch
    foot: str = "LF"  # the lifting foot (one of the geometry's foot names)
    shift_start: float = 0.3  # t₀: the torso starts moving over the stance triangle [s]
    release: float = 1.1  # t₁ > t₀: the foot leaves the contact set [s]
    swing_duration: float = 0.8  # t_td − t₁: lift and put back [s]
    swap_duration: float = 0.15  # T_s ≤ swing/2: each priority swap of eq. 4.35 [s]
    load_duration: float = 0.2  # T_l: the landed foot's force fades back in after t_td [s]
    return_duration: float = 0.8  # T_r: then the torso moves back [s]
    apex: float = 0.07  # h > 0: the swing foot's lift height [m]
    # λ_r ∈ [0, 1): the lifting foot's share left at t₁ (faded), released in one step there; a
    # foot faded to exactly zero unloads early and drifts while still a contact (docstring)
    release_share: float = 0.1
    # d ≥ 0: the swing reference ends this far below its start, so the foot lands on the ground
    # (at ≈ 9 cm/s for 3 mm) and is pressed on it by the PD before the contact re-enters [m]
    touchdown_depth: float = 0.003

    @property
    def touchdown(self) -> float:
        """t_td = t₁ + swing duration [s]."""
        return self.release + self.swing_duration

    @property
    def loaded(self) -> float:
        """t_l = t_td + T_l: the landed foot carries its share again [s]."""
        return self.touchdown + self.load_duration

    @property
    def end(self) -> float:
        """t_l + T_r: the schedule is at rest from here on [s]."""
        return self.loaded + self.return_duration


@dataclass(frozen=True)
class StanceGeometry:
    """The standing robot the schedule is planned on (world frame W, z up).

    Attributes:
        foot_names: the B feet, in the controller's contact order.
        p_feet_W: their contact points at the start, p_WF (B × 3) [m].
        com_W: the CoM's horizontal position c₀ at the start (2) [m].
        com_shifted_W: the CoM's horizontal position c₁ once the torso is shifted (2) [m].
        weight: m g [N], > 0.
        p_torso_W: the torso position p_T0 at the start (3) [m].
        torso_shift_W: the torso displacement Δ_T of the weight shift (3) [m].
        p_swing_W: the swing task's point on the lifting foot at the start, p_F0 (3) [m].
        com_height: the CoM's height z_c above the ground [m] (CS.7's inertial term).
        gravity: g [m/s²], > 0.
    """

    foot_names: tuple
    p_feet_W: np.ndarray
    com_W: np.ndarray
    com_shifted_W: np.ndarray
    weight: float
    p_torso_W: np.ndarray
    torso_shift_W: np.ndarray
    p_swing_W: np.ndarray
    com_height: float
    gravity: float


class ScheduleValues(NamedTuple):
    """The schedule at one instant (outputs of :class:`ContactSchedule`)."""

    priorities: np.ndarray  # Ψ (K × K)
    contact_active: np.ndarray  # (B) 1: active
    contact_force_desired: np.ndarray  # (B) f_k ≥ 0 [N]
    torso: tuple  # (p, v, a) of the torso position (3 each) [m, m/s, m/s²]
    swing: tuple  # (p, v, a) of the swing-foot position (3 each) [m, m/s, m/s²]


def lift_bump(u: float) -> tuple[float, float, float]:
    """b(u) = 64 u³(1 − u)³ on [0, 1] (0 outside) and its first two derivatives in u (CS.3)."""
    if u <= 0.0 or u >= 1.0:
        return 0.0, 0.0, 0.0
    w = 1.0 - u
    return (
        64.0 * u**3 * w**3,
        192.0 * u**2 * w**2 * (1.0 - 2.0 * u),
        384.0 * u * w * ((1.0 - 2.0 * u) ** 2 - u * w),
    )


def static_normal_forces(p_xy, c_xy, weight: float, fixed: dict | None = None) -> np.ndarray:
    """Normal forces f (B) [N] with Σ f = m g and Σ f_k (p_k − c) = 0 (CS.7), some feet fixed.

    The minimum-norm solution over the feet not in ``fixed`` ({index: f [N]}); with three free
    feet not on a line it is the unique one (the barycentric weights of the remaining load).

    Args:
        p_xy: the feet's horizontal positions (B × 2) [m].
        c_xy: the CoM's horizontal position (2) [m].
        weight: m g [N].
        fixed: forces given for some feet.
    """
    p_xy = np.asarray(p_xy, dtype=float).reshape(-1, 2)
    c_xy = np.asarray(c_xy, dtype=float).reshape(2)
    fixed = fixed or {}
    A = np.vstack([np.ones(p_xy.shape[0]), (p_xy - c_xy).T])  # rows: Σ f, moments (x, y)
    f = np.zeros(p_xy.shape[0])
    for k, value in fixed.items():
        f[k] = value
    free = [k for k in range(p_xy.shape[0]) if k not in fixed]
    b = np.array([weight, 0.0, 0.0]) - A @ f
    f[free] = np.linalg.lstsq(A[:, free], b, rcond=None)[0]
    return f


def _check(schedule: FootLiftSchedule, geometry: StanceGeometry, prefix: str) -> int:
    """Validates the schedule; returns the lifting foot's index (raises ConfigError)."""
    s = schedule
    if s.mode not in MODES:
        raise ConfigError(
            f"{prefix}mode must be one of {MODES}, got {s.mode!r}",
            key=f"{prefix}mode",
            value=s.mode,
        )
    names = tuple(geometry.foot_names)
    if s.foot not in names:
        raise ConfigError(
            f"{prefix}foot must be one of {names}, got {s.foot!r}",
            key=f"{prefix}foot",
            value=s.foot,
        )
    rules = (
        ("shift_start", s.shift_start >= 0.0, "≥ 0 [s]"),
        ("release", s.release > s.shift_start, f"> shift_start = {s.shift_start} [s] (t₁ > t₀)"),
        ("swing_duration", s.swing_duration > 0.0, "> 0 [s]"),
        ("swap_duration", 0.0 < s.swap_duration <= 0.5 * s.swing_duration,
         f"in (0, swing_duration/2 = {0.5 * s.swing_duration}] [s]"),
        ("load_duration", s.load_duration > 0.0, "> 0 [s]"),
        ("return_duration", s.return_duration > 0.0, "> 0 [s]"),
        ("apex", s.apex > 0.0, "> 0 [m]"),
        ("release_share", 0.0 <= s.release_share < 1.0, "in [0, 1)"),
        ("touchdown_depth", 0.0 <= s.touchdown_depth < s.apex, f"in [0, apex = {s.apex}) [m]"),
    )  # fmt: skip
    for key, ok, rule in rules:
        value = getattr(s, key)
        if not (np.isfinite(value) and ok):
            raise ConfigError(
                f"{prefix}{key} must be {rule}, got {value!r}", key=f"{prefix}{key}", value=value
            )
    return names.index(s.foot)


class ContactSchedule(LeafSystem):
    """Ψ(t), the contact set, the desired normal forces and the references of a foot lift.

    (CS.1)–(CS.7) of the module docstring; no inputs, no state (every output depends on time
    only).

    .. pydrake_system::

        name: ContactSchedule
        input_ports:
        - swing_start (optional)
        output_ports:
        - priorities
        - contact_active
        - contact_force_desired
        - torso_position
        - torso_velocity
        - torso_acceleration
        - swing_position
        - swing_velocity
        - swing_acceleration

    - ``priorities`` (K·K): Ψ row-major, levels [swing foot, torso, lower levels …].
    - ``contact_active`` (B): 1 active, 0 released; ``contact_force_desired`` (B) [N].
    - ``torso_*`` (3) and ``swing_*`` (3): position [m], velocity [m/s], acceleration [m/s²].
    - ``swing_start`` (3) [m]: p_F0 of (CS.3), e.g. from :class:`SwingStartLatch` (the foot's
      measured point at the release); unconnected: ``geometry.p_swing_W``.

    Args:
        schedule: the :class:`FootLiftSchedule`.
        geometry: the :class:`StanceGeometry` it is planned on.
        num_levels: K ≥ 2, the levels of the controller's Ψ.
        key_prefix: prefixes the schedule's keys in errors (a scenario's ``"schedule."``).
        geometry_key: names the configuration behind the CoM plan in errors.

    Raises:
        ConfigError: a bad schedule value (named by its key), K < 2, or a CoM plan that needs a
            negative normal force (the CoM leaves the support polygon: ``geometry_key``).
    """

    def __init__(
        self,
        schedule: FootLiftSchedule,
        geometry: StanceGeometry,
        num_levels: int = 3,
        *,
        key_prefix: str = "",
        geometry_key: str = "geometry",
    ):
        super().__init__()
        self.set_name("contact_schedule")
        self._foot = _check(schedule, geometry, key_prefix)
        if int(num_levels) < 2:
            raise ConfigError(f"num_levels must be ≥ 2, got {num_levels}", key="num_levels")
        self.schedule = schedule
        self.K = K = int(num_levels)
        self.B = B = len(geometry.foot_names)
        self._p_feet = np.asarray(geometry.p_feet_W, dtype=float).reshape(B, 3)  # [m]
        self._c0 = np.asarray(geometry.com_W, dtype=float).reshape(2)  # [m]
        self._c1 = np.asarray(geometry.com_shifted_W, dtype=float).reshape(2)  # [m]
        self._weight = float(geometry.weight)  # [N]
        self._p_torso = np.asarray(geometry.p_torso_W, dtype=float).reshape(3)  # [m]
        self._shift = np.asarray(geometry.torso_shift_W, dtype=float).reshape(3)  # [m]
        self._p_swing = np.asarray(geometry.p_swing_W, dtype=float).reshape(3)  # [m]
        self._zmp_lever = float(geometry.com_height) / float(geometry.gravity)  # z_c / g [s²]
        for t in np.linspace(0.0, schedule.end, 401):
            f = self.values(t).contact_force_desired
            if np.any(f < -1e-9 * self._weight):
                raise ConfigError(
                    f"{geometry_key}: the planned CoM needs a negative normal force at t = {t:.3f}"
                    f" s ({np.round(f, 3).tolist()} N): it leaves the support polygon",
                    key=geometry_key,
                    value=np.round(f, 3).tolist(),
                )
        ports = (
            ("priorities", K * K, lambda v: v.priorities.reshape(-1)),
            ("contact_active", B, lambda v: v.contact_active),
            # ≥ 0 up to rounding (plans needing a negative force are refused above).
            ("contact_force_desired", B, lambda v: np.maximum(v.contact_force_desired, 0.0)),
            ("torso_position", 3, lambda v: v.torso[0]),
            ("torso_velocity", 3, lambda v: v.torso[1]),
            ("torso_acceleration", 3, lambda v: v.torso[2]),
            ("swing_position", 3, lambda v: v.swing[0]),
            ("swing_velocity", 3, lambda v: v.swing[1]),
            ("swing_acceleration", 3, lambda v: v.swing[2]),
        )
        self._swing_start = self.DeclareVectorInputPort("swing_start", 3)
        # One evaluation of (CS.1)–(CS.7) per time (and swing start) for all nine outputs.
        self._cache = self.DeclareCacheEntry(
            "schedule_values",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_values),
            prerequisites_of_calc={self.time_ticket(), self._swing_start.ticket()},
        )
        for name, size, pick in ports:
            tickets = {self.time_ticket()}
            if name.startswith("swing_"):
                tickets.add(self._swing_start.ticket())
            self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, output, pick=pick: output.SetFromVector(
                    pick(self._cache.Eval(context))
                ),
                prerequisites_of_calc=tickets,
            )

    def _calc_values(self, context, value) -> None:
        start = self._swing_start.Eval(context) if self._swing_start.HasValue(context) else None
        value.set_value(self.values(context.get_time(), start))

    def get_swing_start_input_port(self):
        """Input ``swing_start`` (3) [m]: p_F0 of (CS.3) (unconnected: the planned point)."""
        return self._swing_start

    @property
    def foot_index(self) -> int:
        """The lifting foot's index in the geometry's foot order."""
        return self._foot

    def _shift_profile(self, t: float) -> tuple[float, float, float]:
        """s(t), ṡ, s̈ of (CS.1) [1, 1/s, 1/s²]."""
        s = self.schedule
        T_in, T_out = s.release - s.shift_start, s.return_duration
        a0, a1, a2 = smoothstep5((t - s.shift_start) / T_in)
        b0, b1, b2 = smoothstep5((t - s.loaded) / T_out)
        return a0 - b0, a1 / T_in - b1 / T_out, a2 / T_in**2 - b2 / T_out**2

    def values(self, t: float, swing_start=None) -> ScheduleValues:
        """The schedule at time ``t`` [s] ((CS.1)–(CS.7)); ``swing_start``: p_F0 (None: planned)."""
        s, K, B = self.schedule, self.K, self.B
        p_start = self._p_swing if swing_start is None else np.asarray(swing_start, dtype=float)
        t = float(t)
        swinging = s.release - TIME_SNAP <= t < s.touchdown - TIME_SNAP
        faded = s.mode == "faded"
        # (CS.1)–(CS.2): torso and planned CoM.
        s0, s1, s2 = self._shift_profile(t)
        torso = (self._p_torso + s0 * self._shift, s1 * self._shift, s2 * self._shift)
        # The centre of pressure the planned CoM motion needs (CS.7): c − (z_c/g) c̈.
        c = self._c0 + (s0 - self._zmp_lever * s2) * (self._c1 - self._c0)
        # (CS.3): the swing foot.
        T = s.swing_duration
        u = (t - s.release) / T
        b0, b1, b2 = lift_bump(u)
        d0, d1, d2 = smoothstep5(u)
        e_z = np.array([0.0, 0.0, 1.0])
        h, d = s.apex, s.touchdown_depth
        swing = (
            p_start + (h * b0 - d * d0) * e_z,
            (h * b1 - d * d1) / T * e_z,
            (h * b2 - d * d2) / T**2 * e_z,
        )
        # (CS.4) and (CS.7): the lifting foot's share and the stance feet's forces.
        if faded:
            share = (
                1.0
                - (1.0 - s.release_share) * sigmoid_transition(t, s.shift_start, s.release)
                + sigmoid_transition(t, s.touchdown, s.loaded)
            )
            if swinging:
                share = 0.0
        else:
            share = 0.0 if swinging else 1.0
        p_xy = self._p_feet[:, :2]
        f_lift = share * static_normal_forces(p_xy, c, self._weight)[self._foot]
        forces = static_normal_forces(p_xy, c, self._weight, {self._foot: f_lift})
        active = np.ones(B)
        if swinging:
            active[self._foot] = 0.0
            forces[self._foot] = 0.0
        # (CS.5)–(CS.6): Ψ, levels [swing, torso, lower …].
        Psi = np.zeros((K, K))
        for k in range(2, K):
            Psi[k, 1:k] = 1.0  # strictly below the torso and each other
            Psi[k, 0] = 1.0 if swinging else 0.0  # and below the swing task while it exists
        Psi[0, 0] = 0.0 if swinging else 1.0  # α_{0,0} = 1 removes the swing task (sec. 4.4.1)
        if faded:
            alpha = sigmoid_transition(t, s.release, s.release + s.swap_duration) - (
                sigmoid_transition(t, s.touchdown - s.swap_duration, s.touchdown)
            )  # eq. 4.35 up, then down
        else:
            alpha = 1.0
        Psi[0, 1] = alpha  # swing foot w.r.t. the torso
        Psi[1, 0] = 1.0 - alpha if swinging else 0.0  # eq. 4.36 while the swing task exists
        return ScheduleValues(Psi, active, forces, torso, swing)


class SwingStartLatch(LeafSystem):
    """p_F0 of (CS.3): the swing task's point P on the foot, measured, held from the release on.

    Until t₁ a periodic update copies P_W = X_WB p_BP from the plant's body poses into the state;
    from t₁ on the state holds (the value of the last update before t₁, one ``period`` earlier),
    so the swing reference starts where the foot is, not where a plan put it (the stance foot's
    sphere rolls as the torso shifts: its point P moves ≈ 2 cm from a fixed-centre plan).

    .. pydrake_system::

        name: SwingStartLatch
        input_ports:
        - body_poses
        output_ports:
        - swing_start

    Args:
        plant: the simulated plant (its ``body_poses`` output's type).
        frame: the frame F of the foot on which P lies.
        p_FP: P in F (3) [m].
        release: t₁ [s].
        period: the update period [s], > 0 (the control period).
        initial: the state before the first update (3) [m].

    Raises:
        ConfigError: period ≤ 0.
    """

    def __init__(self, plant, frame, p_FP, release: float, period: float, initial):
        super().__init__()
        self.set_name("swing_start_latch")
        if not (np.isfinite(period) and period > 0):
            raise ConfigError(
                f"SwingStartLatch: period must be > 0 [s], got {period}", key="period"
            )
        self._body = int(frame.body().index())
        self._p_BP = frame.GetFixedPoseInBodyFrame() @ np.asarray(p_FP, dtype=float).reshape(3)
        self._release = float(release)
        self._poses = self.DeclareAbstractInputPort(
            "body_poses",
            AbstractValue.Make(plant.get_body_poses_output_port().Allocate().get_value()),
        )
        state = self.DeclareDiscreteState(BasicVector(np.asarray(initial, dtype=float)))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self.DeclareStateOutputPort("swing_start", state)

    def _update(self, context, discrete_state):
        if context.get_time() < self._release - TIME_SNAP:
            X_WB = self._poses.Eval(context)[self._body]
            discrete_state.set_value(0, X_WB @ self._p_BP)
