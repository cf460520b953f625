"""Priority schedules for DynGHC and the extended SoT: Ψ(t) and per-dimension activations a(t).

:data:`PrioritySchedule` is a source (no inputs, no state) that outputs

- ``priorities`` (K·K): the priority matrix Ψ(t) (eq. 4.25) row-major, starting from Ψ₀ and
  changed by :class:`PriorityTransition` s — each moves one entry α_{i,j} from its current value
  to a target over [t₁, t₂] with the sigmoid of eq. 4.35,
  α_{i,j}(t) = v₀ + (v₁ − v₀) (0.5 − 0.5 cos(π (t − t₁)/(t₂ − t₁))), and, for a *pair*
  transition (i ≠ j), keeps α_{j,i} = 1 − α_{i,j} (eq. 4.36). For v₀ = 0, v₁ = 1 this is
  eq. 4.35 literally. Several pairs may be in transition at once; one entry may not be in two
  overlapping transitions. Diagonal transitions (i = j) insert (α_{i,i} → 0) or remove
  (α_{i,i} → 1) task i (sec. 4.4.1).
- ``activations`` (H, only when ``activation_dims`` is given): the stacked per-dimension
  activations a(t) ∈ [0, 1]^H of the extended SoT (sec. 4.3, Fig. 4.3), starting from a₀ and
  changed by :class:`ActivationRamp` s — linear ramps from the current value to a target.

Templated over float and AutoDiffXd (the outputs depend only on time; the ramps' kinks are
decided on the time's value).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import cos
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.dynghc.priority_projector import (
    PriorityMatrixError,
    priority_matrix_check,
)
from primo.systems.core.errors import ConfigError

__all__ = [
    "ActivationRamp",
    "PrioritySchedule",
    "PrioritySchedule_",
    "PriorityTransition",
    "sigmoid_transition",
]


@dataclass(frozen=True)
class PriorityTransition:
    """α_{i,j}: current value → ``target`` on [t1, t2] (eq. 4.35); ``pair``: α_{j,i} = 1 − α_{i,j}.

    Attributes:
        i, j: the entry of Ψ (row i: task i's priorities w.r.t. task j), 0-based.
        t1, t2: start and end of the transition [s], 0 ≤ t1 < t2.
        target: the value at t2, in [0, 1].
        pair: also drive α_{j,i} = 1 − α_{i,j} (eq. 4.36); must be False for i = j.
    """

    i: int
    j: int
    t1: float
    t2: float
    target: float = 1.0
    pair: bool = True


@dataclass(frozen=True)
class ActivationRamp:
    """Activation ``index`` (stacked H-vector): current value → ``target`` on [t1, t2], linear.

    Attributes:
        index: 0-based index into the stacked activations (task offsets + dimension).
        t1, t2: start and end of the ramp [s], 0 ≤ t1 < t2.
        target: the value at t2, in [0, 1].
    """

    index: int
    t1: float
    t2: float
    target: float


def sigmoid_transition(t: float, t1: float, t2: float) -> float:
    """σ(t) = 0.5 − 0.5 cos(π (t − t1)/(t2 − t1)) on [t1, t2], 0 before, 1 after (eq. 4.35)."""
    if t <= t1:
        return 0.0
    if t >= t2:
        return 1.0
    return 0.5 - 0.5 * float(np.cos(np.pi * (t - t1) / (t2 - t1)))


def _check_interval(what: str, t1, t2) -> None:
    if not (np.isfinite(t1) and np.isfinite(t2) and 0.0 <= t1 < t2):
        raise ConfigError(
            f"{what}: need 0 <= t1 < t2 [s], got t1={t1}, t2={t2}", key=what, value=(t1, t2)
        )


def _check_unit(what: str, value) -> None:
    if not (np.isfinite(value) and 0.0 <= value <= 1.0):
        raise ConfigError(f"{what}: target must lie in [0, 1], got {value}", key=what, value=value)


def _segments(start: np.ndarray, changes: list[tuple[int, float, float, float]], what: str):
    """Per entry, the time-sorted segments (t1, t2, v0, v1), v0 = the value reached before."""
    per_entry: dict[int, list] = {}
    for entry, t1, t2, target in sorted(changes, key=lambda c: (c[0], c[1])):
        segments = per_entry.setdefault(entry, [])
        if segments and t1 < segments[-1][1]:
            raise ConfigError(
                f"{what}: entry {entry} has overlapping transitions "
                f"[{segments[-1][0]}, {segments[-1][1]}] and [{t1}, {t2}]",
                key=what,
                value=entry,
            )
        v0 = segments[-1][3] if segments else float(start[entry])
        segments.append((t1, t2, v0, target))
    return per_entry


@TemplateSystem.define("PrioritySchedule_", T_list=[float, AutoDiffXd])
def PrioritySchedule_(T):
    """Template over float and AutoDiffXd; use :data:`PrioritySchedule` for float."""

    class Impl(LeafSystem_[T]):
        """Ψ(t) with eq. 4.35/4.36 transitions and activations a(t) with linear ramps.

        .. pydrake_system::

            name: PrioritySchedule
            output_ports:
            - priorities
            - activations

        (``activations`` only when ``activation_dims`` is given.)

        Args:
            initial_priorities: Ψ₀ (K × K, entries in [0, 1]).
            transitions: the :class:`PriorityTransition` s.
            activation_dims: task dimensions m_1 … m_K of the activations (empty: no
                ``activations`` output).
            initial_activations: a₀ (H entries in [0, 1]; default all ones).
            ramps: the :class:`ActivationRamp` s.

        Raises:
            PriorityMatrixError: a bad Ψ₀.
            ConfigError: bad indices, intervals, targets, overlapping transitions of one entry.
        """

        def _construct(
            self,
            initial_priorities,
            transitions: Sequence[PriorityTransition] = (),
            activation_dims: Sequence[int] = (),
            initial_activations: Sequence[float] | None = None,
            ramps: Sequence[ActivationRamp] = (),
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            Psi0 = np.array(initial_priorities, dtype=float)
            K = Psi0.shape[0] if Psi0.ndim == 2 else int(round(np.sqrt(Psi0.size)))
            if Psi0.size != K * K:
                raise PriorityMatrixError(
                    f"initial priorities must be K × K, got {Psi0.shape}", value=Psi0.shape
                )
            Psi0 = priority_matrix_check(Psi0.reshape(K, K), K)
            self._args = (
                Psi0.copy(),
                tuple(transitions),
                tuple(int(m) for m in activation_dims),
                None if initial_activations is None else tuple(initial_activations),
                tuple(ramps),
            )
            self.K = K
            changes = []
            for k, tr in enumerate(self._args[1]):
                what = f"transitions[{k}]"
                if not (0 <= tr.i < K and 0 <= tr.j < K):
                    raise ConfigError(
                        f"{what}: (i, j) = ({tr.i}, {tr.j}) outside a {K}×{K} Ψ",
                        key=what,
                        value=(tr.i, tr.j),
                    )
                if tr.pair and tr.i == tr.j:
                    raise ConfigError(
                        f"{what}: a diagonal entry (task insertion/removal) cannot be a pair",
                        key=what,
                    )
                _check_interval(what, tr.t1, tr.t2)
                _check_unit(what, tr.target)
                changes.append((tr.i * K + tr.j, float(tr.t1), float(tr.t2), float(tr.target)))
                if tr.pair:
                    changes.append(
                        (tr.j * K + tr.i, float(tr.t1), float(tr.t2), 1.0 - float(tr.target))
                    )
            self._psi0 = Psi0.reshape(-1)
            self._psi_segments = _segments(self._psi0, changes, "transitions")
            for k, tr in enumerate(self._args[1]):
                if not tr.pair:
                    continue
                # Eq. 4.36 throughout the transition needs α_{i,j} + α_{j,i} = 1 at t1 already.
                v_ij = next(s[2] for s in self._psi_segments[tr.i * K + tr.j] if s[0] == tr.t1)
                v_ji = next(s[2] for s in self._psi_segments[tr.j * K + tr.i] if s[0] == tr.t1)
                if not np.isclose(v_ij + v_ji, 1.0, rtol=0.0, atol=1e-12):
                    raise ConfigError(
                        f"transitions[{k}]: a pair transition needs alpha_ij + alpha_ji = 1 at "
                        f"t1 (eq. 4.36), got {v_ij} + {v_ji}",
                        key=f"transitions[{k}]",
                        value=(v_ij, v_ji),
                    )
            self._priorities = self.DeclareVectorOutputPort(
                "priorities",
                K * K,
                self._calc_priorities,
                prerequisites_of_calc={self.time_ticket()},
            )
            dims = self._args[2]
            self._activations = None
            if dims:
                if min(dims) < 1:
                    raise ConfigError(f"activation_dims must be >= 1, got {dims}", key="dims")
                H = sum(dims)
                a0 = (
                    np.ones(H)
                    if initial_activations is None
                    else np.array(initial_activations, dtype=float)
                )
                if a0.shape != (H,) or not np.all((a0 >= 0.0) & (a0 <= 1.0)):
                    raise ConfigError(
                        f"initial_activations must be {H} values in [0, 1], got {a0.tolist()}",
                        key="initial_activations",
                        value=a0.tolist(),
                    )
                ramp_changes = []
                for k, ramp in enumerate(self._args[4]):
                    what = f"ramps[{k}]"
                    if not 0 <= ramp.index < H:
                        raise ConfigError(
                            f"{what}: index {ramp.index} outside [0, {H})",
                            key=what,
                            value=ramp.index,
                        )
                    _check_interval(what, ramp.t1, ramp.t2)
                    _check_unit(what, ramp.target)
                    ramp_changes.append(
                        (ramp.index, float(ramp.t1), float(ramp.t2), float(ramp.target))
                    )
                self._a0 = a0
                self._ramp_segments = _segments(a0, ramp_changes, "ramps")
                self._activations = self.DeclareVectorOutputPort(
                    "activations",
                    H,
                    self._calc_activations,
                    prerequisites_of_calc={self.time_ticket()},
                )
            elif self._args[4]:
                raise ConfigError("ramps need activation_dims", key="ramps")

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)
            self.set_name(other.get_name())

        def get_priorities_output_port(self):
            """Output ``priorities`` (K·K)."""
            return self._priorities

        def get_activations_output_port(self):
            """Output ``activations`` (H); raises ConfigError if not configured."""
            if self._activations is None:
                raise ConfigError("this PrioritySchedule has no activations (no activation_dims)")
            return self._activations

        @staticmethod
        def _profile(t, t1, t2, kind: str):
            """0 → 1 on [t1, t2] (sigmoid eq. 4.35 or linear), decided on the time's value."""
            value = t.value() if isinstance(t, AutoDiffXd) else float(t)
            if value <= t1:
                return 0.0
            if value >= t2:
                return 1.0
            s = (t - t1) / (t2 - t1)
            return 0.5 - 0.5 * cos(np.pi * s) if kind == "sigmoid" else s

        def _values(self, context, start, segments, kind):
            t = context.get_time()
            out = [start[k] for k in range(start.size)]
            tv = t.value() if isinstance(t, AutoDiffXd) else float(t)
            for entry, segs in segments.items():
                value = start[entry]
                for t1, t2, v0, v1 in segs:
                    if tv < t1:
                        break
                    value = v0 + (v1 - v0) * self._profile(t, t1, t2, kind)
                out[entry] = value
            return np.array(out, dtype=object if T is AutoDiffXd else float)

        def _calc_priorities(self, context, output):
            output.SetFromVector(self._values(context, self._psi0, self._psi_segments, "sigmoid"))

        def _calc_activations(self, context, output):
            output.SetFromVector(self._values(context, self._a0, self._ramp_segments, "linear"))

        def priorities_at(self, t: float) -> np.ndarray:
            """Ψ(t) (K × K) evaluated without a context (float)."""
            context = self.CreateDefaultContext()
            context.SetTime(t)
            return np.asarray(self._priorities.Eval(context), dtype=float).reshape(self.K, self.K)

    return Impl


PrioritySchedule = PrioritySchedule_[None]
"""The float PrioritySchedule."""
