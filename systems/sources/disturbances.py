"""External disturbance forces: smooth random forces from four 1-D DMPs (thesis sec. 3.3).

Sec. 3.3 perturbs COMAN's right forearm CoM with forces "represented as a combination of smooth
random trajectories by employing four independent, one-dimensional DMPs [62] with random
parameters of the function approximator", modelling the amplitude and the x-, y- and
z-direction of the force, with "an average intensity of 10 N over time".

:class:`Dmp1D` is a discrete dynamic movement primitive (Ijspeert et al.) in its common form

    τ ż = α_z (β_z (g − y) − z) + f(s),   τ ẏ = z,   τ ṡ = −α_s s,
    f(s) = s Σ_i ψ_i(s) w_i / Σ_i ψ_i(s),   ψ_i(s) = exp(−h_i (s − c_i)²)

(without the (g − y0) scaling of f, so a primitive from 0 to 0 still moves), integrated on a
fixed grid once at construction. :class:`DmpForceSource` draws the four primitives from a seed:

- amplitude: y0 = g = 0 (the force starts from zero smoothly), weights ~ N(0, σ_w²); the
  amplitude is |y(t)| rescaled so its time average over the window is ``mean_force`` [N];
- direction x, y, z: y0, g ~ U(−1, 1), weights ~ N(0, σ_w²); the unit direction is
  (y_x, y_y, y_z)/‖·‖;

and applies F_W(t) = a(t) d(t) at the point P of a frame (e.g. ``r_forearm_com``) during
[t_start, t_end) as an ``ExternallyAppliedSpatialForce`` (zero outside the window).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError


class Dmp1D:
    """A one-dimensional discrete DMP (module docstring), rolled out on a fixed time grid.

    Args:
        weights: basis weights w_i (n ≥ 1).
        y0: start value; goal: goal value g.
        duration: the time scale τ [s], > 0 (the phase s decays to e^(−α_s) at t = τ).
        alpha_z, beta_z, alpha_s: the usual gains (critically damped for β_z = α_z / 4).
    """

    def __init__(
        self,
        weights,
        y0: float,
        goal: float,
        duration: float,
        *,
        alpha_z=25.0,
        beta_z=6.25,
        alpha_s=4.0,
    ):
        self.weights = np.asarray(weights, dtype=float).reshape(-1)
        if self.weights.size < 1 or not np.all(np.isfinite(self.weights)):
            raise ConfigError("DMP weights must be a non-empty finite vector", key="weights")
        if not (np.isfinite(duration) and duration > 0):
            raise ConfigError(f"DMP duration must be > 0 [s], got {duration}", key="duration")
        self.y0, self.goal, self.duration = float(y0), float(goal), float(duration)
        self.alpha_z, self.beta_z, self.alpha_s = alpha_z, beta_z, alpha_s
        n = self.weights.size
        # Centres equally spaced in time: c_i = exp(−α_s t_i / τ); widths from the spacing.
        self.centers = np.exp(-alpha_s * np.linspace(0.0, 1.0, n))
        spacing = np.diff(self.centers) if n > 1 else np.array([0.5])
        self.widths = 1.0 / np.r_[spacing, spacing[-1]] ** 2

    def forcing(self, s: np.ndarray) -> np.ndarray:
        """f(s) for phase values s."""
        s = np.asarray(s, dtype=float)
        psi = np.exp(-self.widths * (s[..., None] - self.centers) ** 2)
        return s * (psi @ self.weights) / np.maximum(psi.sum(axis=-1), 1e-300)

    def rollout(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(t, y(t)) on the grid 0, dt, ..., τ (semi-implicit Euler) [s], [unit]."""
        steps = int(np.ceil(self.duration / dt))
        t = np.arange(steps + 1) * (self.duration / steps)
        h = self.duration / steps
        # The phase has the closed form s(t) = exp(−α_s t/τ); f is evaluated once on the grid.
        forcing = self.forcing(np.exp(-self.alpha_s * t / self.duration)).tolist()
        y, z = self.y0, 0.0
        ys = np.empty(steps + 1)
        ys[0] = y
        gain = h / self.duration
        for k in range(steps):
            z += gain * (self.alpha_z * (self.beta_z * (self.goal - y) - z) + forcing[k])
            y += gain * z
            ys[k + 1] = y
        return t, ys


class DmpForceSource(LeafSystem):
    """A smooth random force at a point of a body, from four 1-D DMPs (thesis sec. 3.3).

    .. pydrake_system::

        name: DmpForceSource
        output_ports:
        - spatial_forces
        - force

    - ``spatial_forces``: [ExternallyAppliedSpatialForce] for
      ``MultibodyPlant.get_applied_spatial_force_input_port()``;
    - ``force`` (3): F_W [N] (zero outside the window), for logging.

    Args:
        plant: the simulated plant (float, finalized).
        frame_name: the frame whose origin is the point of application P (fixed in a body).
        mean_force: the time-averaged amplitude over the window [N], > 0.
        t_start, t_end: the window [s], t_end > t_start ≥ 0.
        seed: the random seed of the DMP parameters.
        n_basis: basis functions per DMP.
        weight_std: σ_w of the DMP weights.
        dt: the rollout grid step [s] (the output interpolates linearly on it).

    Raises:
        ConfigError: bad window, mean force, n_basis or dt.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        frame_name: str,
        *,
        mean_force: float = 10.0,
        t_start: float = 0.0,
        t_end: float = 5.0,
        seed: int = 0,
        n_basis: int = 10,
        weight_std: float = 150.0,
        dt: float = 1e-3,
    ):
        super().__init__()
        if not (np.isfinite(t_start) and np.isfinite(t_end) and 0 <= t_start < t_end):
            raise ConfigError(
                f"disturbance window must satisfy 0 <= t_start < t_end, got [{t_start}, {t_end}]",
                key="window",
                value=(t_start, t_end),
            )
        if not (np.isfinite(mean_force) and mean_force > 0):
            raise ConfigError(f"mean_force must be > 0 [N], got {mean_force}", key="mean_force")
        if int(n_basis) != n_basis or n_basis < 1:
            raise ConfigError(f"n_basis must be a positive integer, got {n_basis}", key="n_basis")
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be > 0 [s], got {dt}", key="dt")
        frame = plant.GetFrameByName(frame_name)
        self._body_index = frame.body().index()
        self._p_BoBq_B = np.asarray(frame.GetFixedPoseInBodyFrame().translation(), dtype=float)
        self._t_start, self._t_end = float(t_start), float(t_end)
        self.set_name("dmp_force")
        rng = np.random.default_rng(seed)
        duration = self._t_end - self._t_start
        n = int(n_basis)
        amplitude = Dmp1D(rng.normal(0.0, weight_std, n), 0.0, 0.0, duration)
        directions = [
            Dmp1D(rng.normal(0.0, weight_std, n), rng.uniform(-1, 1), rng.uniform(-1, 1), duration)
            for _ in range(3)
        ]
        step = min(dt, duration / 10.0)
        t, a = amplitude.rollout(step)
        a = np.abs(a)
        mean = np.trapezoid(a, t) / duration
        if not mean > 0:
            raise ConfigError("the amplitude DMP is identically zero; use weight_std > 0")
        a *= mean_force / mean
        d = np.array([dmp.rollout(step)[1] for dmp in directions])
        norm = np.linalg.norm(d, axis=0)
        d = d / np.maximum(norm, 1e-9)
        self._grid = t + self._t_start  # [s]
        self._forces = (a * d).T  # (samples, 3) [N]
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial,
            prerequisites_of_calc={self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "force", 3, self._calc_force, prerequisites_of_calc={self.time_ticket()}
        )

    @property
    def window(self) -> tuple[float, float]:
        """(t_start, t_end) [s]."""
        return self._t_start, self._t_end

    def force_at(self, t: float) -> np.ndarray:
        """F_W(t) [N] (zero outside [t_start, t_end))."""
        if t < self._t_start or t >= self._t_end:
            return np.zeros(3)
        return np.array([np.interp(t, self._grid, self._forces[:, i]) for i in range(3)])

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """The rollout grid times [s] and forces (samples × 3) [N]."""
        return self._grid.copy(), self._forces.copy()

    def _calc_spatial(self, context, output) -> None:
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = self._p_BoBq_B
        force.F_Bq_W = SpatialForce(np.zeros(3), self.force_at(context.get_time()))
        output.set_value([force])

    def _calc_force(self, context, output) -> None:
        output.SetFromVector(self.force_at(context.get_time()))


def PushForce(force_W, magnitude: float = 0.0, *, key: str = "push") -> np.ndarray:
    """The constant push F_W [N] of a scenario's ``push.force`` and ``push.magnitude``.

    With ``magnitude`` = 0 the push is ``force_W`` as given. With ``magnitude`` > 0 only the
    direction of ``force_W`` counts: F_W = magnitude · force_W / ‖force_W‖. A batch draws the
    direction from an isotropic Gaussian (``!GaussianVector`` with equal standard deviations,
    zero in z for a horizontal push), whose normalized samples are uniform on the sphere (the
    circle); the magnitude is drawn on its own. The scenarios apply it on a time window with
    :class:`primo.systems.sources.scheduled_force.ScheduledForceSource`.

    Raises:
        ConfigError: a force that is not a finite 3-vector, a negative or non-finite magnitude,
            or a zero direction with a magnitude > 0 (named by ``key``).
    """
    force = np.asarray(force_W, dtype=float).reshape(-1)
    if force.shape != (3,) or not np.all(np.isfinite(force)):
        raise ConfigError(
            f"{key}.force must be a finite 3-vector [N], got {force_W!r}",
            key=f"{key}.force",
            value=force_W,
        )
    if not (np.isfinite(magnitude) and magnitude >= 0):
        raise ConfigError(
            f"{key}.magnitude must be ≥ 0 [N], got {magnitude}",
            key=f"{key}.magnitude",
            value=magnitude,
        )
    if magnitude == 0:
        return force
    norm = float(np.linalg.norm(force))
    if norm == 0:
        raise ConfigError(
            f"{key}.magnitude = {magnitude} needs a direction: {key}.force is zero",
            key=f"{key}.force",
            value=force_W,
        )
    return force * (magnitude / norm)
