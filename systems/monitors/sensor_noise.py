"""Seeded Gaussian measurement noise on a state vector (joint encoders of a simulated robot).

A real controller reads joint encoders, not the simulator's exact state. ``GaussianStateNoise``
adds n_k ~ N(0, diag(σ²)) to its input, with a new sample every ``period`` seconds held in
between (a sampled sensor). The sample of tick k = ⌊t / period⌋ is a pure function of
(seed, k): the same seed gives the same noise in every run, on every machine, whatever the
order in which Drake evaluates the output (no random state in the context).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError

__all__ = ["AddJointEncoderNoise", "GaussianStateNoise", "joint_noise_std"]


def joint_noise_std(plant, position_std: float, velocity_std: float) -> np.ndarray:
    """σ over the plant's state [q; v] for joint encoders.

    ``position_std`` [rad or m] on every revolute/prismatic joint's position, ``velocity_std``
    [rad/s or m/s] on its velocity, 0 elsewhere (free bodies: an object or a floating base is
    not measured by encoders).

    Raises:
        ConfigError: a negative or non-finite σ.
    """
    for key, value in (("position_std", position_std), ("velocity_std", velocity_std)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"sensor_noise.{key} must be ≥ 0, got {value}", key=key, value=value)
    nq = plant.num_positions()
    std = np.zeros(nq + plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.type_name() in ("revolute", "prismatic"):
            std[joint.position_start()] = position_std
            std[nq + joint.velocity_start()] = velocity_std
    return std


class GaussianStateNoise(LeafSystem):
    """``state_measured = state + n_k``, n_k ~ N(0, diag(σ²)), tick k = ⌊t / period⌋.

    .. pydrake_system::

        name: GaussianStateNoise
        input_ports:
        - state
        output_ports:
        - state_measured

    Args:
        std: σ per entry (size n) [the entries' units].
        period: sampling period of the sensor [s] (> 0).
        seed: the noise seed (≥ 0).

    Raises:
        ConfigError: negative/non-finite σ, a period ≤ 0, a negative seed.
    """

    def __init__(self, std, period: float, seed: int = 0):
        super().__init__()
        std = np.asarray(std, dtype=float).reshape(-1)
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ConfigError("sensor noise σ must be finite and ≥ 0", key="std", value=std)
        if not (math.isfinite(period) and period > 0):
            raise ConfigError(f"sensor noise period must be > 0 [s], got {period}", key="period")
        if int(seed) < 0:
            raise ConfigError(f"sensor noise seed must be ≥ 0, got {seed}", key="seed")
        self._std, self._period, self._seed = std, float(period), int(seed)
        self._cached_tick, self._cached_noise = None, None
        n = std.size
        self._state = self.DeclareVectorInputPort("state", n)
        self._measured = self.DeclareVectorOutputPort("state_measured", n, self._calc)

    def get_state_input_port(self):
        """The true state (n)."""
        return self._state

    def get_state_measured_output_port(self):
        """The measured state (n): true + noise."""
        return self._measured

    def noise(self, t: float) -> np.ndarray:
        """n_k of the tick that contains time ``t`` [s] (zeros where σ = 0)."""
        # The small epsilon keeps t = k·period (a publish at the tick) in tick k.
        tick = int(math.floor(t / self._period + 1e-9))
        if tick != self._cached_tick:
            rng = np.random.default_rng([self._seed, tick])
            self._cached_tick, self._cached_noise = (
                tick,
                self._std * rng.standard_normal(self._std.size),
            )
        return self._cached_noise

    def _calc(self, context, output):
        output.SetFromVector(self._state.Eval(context) + self.noise(context.get_time()))


def AddJointEncoderNoise(
    builder, plant, *, position_std: float, velocity_std: float, period: float, seed: int = 0
):
    """Adds a :class:`GaussianStateNoise` on ``plant``'s joint encoders; returns the system.

    Its ``state`` input is connected to the plant's state output; connect its
    ``state_measured`` output where the controller or estimator reads the state. Returns None
    (nothing added) when both σ are 0.
    """
    if position_std == 0 and velocity_std == 0:
        return None
    noise = builder.AddSystem(
        GaussianStateNoise(joint_noise_std(plant, position_std, velocity_std), period, seed)
    )
    noise.set_name("joint_encoder_noise")
    builder.Connect(plant.get_state_output_port(), noise.get_state_input_port())
    return noise
