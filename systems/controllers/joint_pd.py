"""Joint-space inverse-dynamics PD control (thesis eq. 2.12)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.joint_pd_kernel import (
    JOINT_PD_OK,
    joint_pd_forest_kernel,
    pack_joint_pd_plan,
)
from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest


def _gain_vector(name: str, value, n: int) -> np.ndarray:
    """A diagonal gain as a size-n vector from a scalar, a 1-vector or an n-vector."""
    gain = np.asarray(value, dtype=float).reshape(-1)
    if gain.size == 1:
        gain = np.full(n, gain[0])
    if gain.shape != (n,):
        raise ConfigError(
            f"gain {name!r} must be a scalar or a vector of size {n}, got {value}",
            key=name,
            value=value,
        )
    if not np.all(np.isfinite(gain)):
        raise ConfigError(f"gain {name!r} must be finite, got {gain}", key=name, value=value)
    return gain


# Stale ticks after a refill of the references' cache entry that read the ports directly (the
# refill costs a Python callback, ≈ 5 µs; three direct reads ≈ 1.5 µs).
_DIRECT_READS = 15


def forest_for_joint_pd(T, plant: MultibodyPlant) -> tuple[KinematicForest | None, str]:
    """(forest, reason): the kinematic forest the float tick uses, or None and why not.

    The compiled tick (:mod:`primo.systems.controllers.joint_pd_kernel`) needs float scalars
    and a plant :class:`KinematicForest` models as a fixed-base tree without free bodies (no
    joint damping: Drake's h, which eq. 2.12 compensates, does not contain it either).
    """
    if T is not float:
        return None, (
            f"Drake's model terms on the {getattr(T, '__name__', T)} plant: the kinematic forest "
            "kernels are float-only (this is the Linearize / scalar-conversion path)"
        )
    try:
        forest = KinematicForest.from_plant(plant)
    except UnsupportedForestError as error:
        return None, f"Drake's model terms: the kinematic forest does not model the plant ({error})"
    if forest.free_velocity_starts or forest.floating_velocity_starts:
        return None, "Drake's model terms: the plant has free or floating bodies"
    return forest, (
        "kinematic forest: M and h (eq. 2.9) and eq. 2.12 in one compiled call "
        "(joint_pd_forest_kernel), the references cached on their own ports (read directly "
        "while they change every tick)"
    )


@TemplateSystem.define("InverseDynamicsPdController_")
def InverseDynamicsPdController_(T):
    """Template over the scalar type; use :data:`InverseDynamicsPdController` for float."""

    class Impl(LeafSystem_[T], TorqueControllerMixin):
        """Joint-space inverse-dynamics PD controller, thesis eq. 2.12.

            τ_cmd = M(q) (q̈_des + K (q_des − q) + D (q̇_des − q̇)) + h(q, q̇)

        with diagonal gains K = diag(kp) [1/s²] and D = diag(kd) [1/s] and h = C q̇ − τ_g.
        With an exact model the closed loop is ë + D ė + K e = 0 per joint (e = q_des − q),
        i.e. asymptotically stable for kp, kd > 0. Negative gains are accepted on purpose
        (the stability analysis tests use them to build an unstable loop).

        For fixed-base, fully actuated robots (nq = nv = nu).

        Two ticks, chosen once at construction (``model_terms_reason()`` says which and why):
        for a float plant the kinematic forest models (:func:`forest_for_joint_pd`), M, h and
        eq. 2.12 are one compiled call (:mod:`primo.systems.controllers.joint_pd_kernel`) with the
        references read from a cache entry of their own ports; otherwise (AutoDiffXd /
        ``Linearize``, plants outside the forest) Drake's model terms. Both give the same
        torque to rounding (tested). A tick the kernel refuses (a non-finite state, reference
        or torque) runs the Drake tick, which raises primo's error for it.

        .. pydrake_system::

            name: InverseDynamicsPdController
            input_ports:
            - state
            - position_desired
            - velocity_desired
            - acceleration_desired
            output_ports:
            - torque

        Args:
            plant: the controller's own finalized model plant (float).
            kp: position gain(s) K [1/s²], scalar or size nv.
            kd: velocity gain(s) D [1/s], scalar or size nv.

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: a gain has the wrong size or is not finite.
        """

        def _construct(self, plant: MultibodyPlant, kp=100.0, kd=20.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if not (plant.num_positions() == plant.num_velocities() == plant.num_actuators()):
                raise ModelError(
                    "InverseDynamicsPdController (eq. 2.12) needs nq = nv = nu, got "
                    f"nq={plant.num_positions()}, nv={plant.num_velocities()}, "
                    f"nu={plant.num_actuators()}"
                )
            self._init_controller(T, plant)
            self._kp = _gain_vector("kp", kp, self.nv)  # [1/s²]
            self._kd = _gain_vector("kd", kd, self.nv)  # [1/s]
            self._q_des = self.DeclareVectorInputPort("position_desired", self.nq)  # [rad]
            self._v_des = self.DeclareVectorInputPort("velocity_desired", self.nv)  # [rad/s]
            self._a_des = self.DeclareVectorInputPort("acceleration_desired", self.nv)  # [rad/s²]
            self._forest, self._model_terms_reason = forest_for_joint_pd(T, plant)
            if self._forest is not None:
                self._init_forest_tick()
            self.set_name("inverse_dynamics_pd")

        def _init_forest_tick(self) -> None:
            """Kernel arguments and the references as a cache entry of their own ports.

            A new state alone does not re-read the three references (exact: Drake invalidates
            the entry whenever one of those ports changes). A tick that finds the entry stale
            refills it, and the next :data:`_DIRECT_READS` ticks that find it stale (a reference
            source in a closed loop: the references change every step) read the three ports
            directly instead of refilling it — a choice of speed only: both read the same port
            values, and the kernel checks their finiteness (the Drake tick then names the
            port). Once the references stop changing, the next refill makes the entry current
            again and the ticks read it.
            """
            gains = np.vstack([self._kp, self._kd])
            self._plan = pack_joint_pd_plan(self._forest, gains, self._actuated_v)
            self._u = self._plan[self._plan.size - self.nu :]  # the view the kernel writes u into
            self._direct_reads = 0  # stale ticks left that read the ports directly (speed only)
            tickets = {
                self.input_port_ticket(port.get_index())
                for port in (self._q_des, self._v_des, self._a_des)
            }
            self._references_cache = self.DeclareCacheEntry(
                description="joint references (q_des, v_des, a_des)",
                value_producer=ValueProducer(
                    allocate=lambda: AbstractValue.Make((np.zeros(self.nv),) * 3),
                    calc=self._calc_references,
                ),
                prerequisites_of_calc=tickets,
            )
            self._load_kernel()

        def _load_kernel(self) -> None:
            """Loads the compiled kernel now, not in the first control tick.

            numba loads a cached kernel on its first call (≈ 0.4 s per process and argument
            layout): a stall that belongs to building the controller, not to a control loop.
            Both layouts the tick passes (the cache entry's copies, read-only port views) at
            the rest state; the result is discarded.
            """
            x = np.zeros(self.nq + self.nv)
            x.setflags(write=False)
            view = np.zeros(self.nv)
            view.setflags(write=False)
            for references in ((np.zeros(self.nv),) * 3, (view,) * 3):
                joint_pd_forest_kernel(self._plan, x, *references)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._plant_float, other._kp, other._kd, converter=converter)
            self.set_name(other.get_name())

        def gains(self) -> tuple[np.ndarray, np.ndarray]:
            """(kp [1/s²], kd [1/s])."""
            return self._kp.copy(), self._kd.copy()

        def model_terms_reason(self) -> str:
            """Which tick this controller runs, and why (chosen once, at construction)."""
            return self._model_terms_reason

        def _calc_references(self, context, value) -> None:
            ports = (self._q_des, self._v_des, self._a_des)
            value.set_value(tuple(self._eval(port, context) for port in ports))  # checked copies

        def _calc_torque(self, context, output) -> None:
            if self._forest is not None:
                cache = self._references_cache
                stale = cache.is_out_of_date(context)
                if stale and self._direct_reads > 0:  # read-only views of the port values
                    self._direct_reads -= 1
                    references = (
                        self._q_des.EvalBasicVector(context).get_value(),
                        self._v_des.EvalBasicVector(context).get_value(),
                        self._a_des.EvalBasicVector(context).get_value(),
                    )
                else:  # the entry (refilled when stale, then the next stale ticks read directly)
                    self._direct_reads = _DIRECT_READS if stale else 0
                    references = cache.Eval(context)
                status = joint_pd_forest_kernel(
                    self._plan,  # the tables, the scratch and u
                    # a read-only view of the port's value (no copy), read by the kernel only
                    self._state.EvalBasicVector(context).get_value(),
                    *references,
                )
                if status == JOINT_PD_OK:
                    output.SetFromVector(self._u)  # a copy
                    return
            # The generic tick: Drake's terms; on a failed kernel tick it raises primo's error
            # for the non-finite state, reference or torque.
            TorqueControllerMixin._calc_torque(self, context, output)

        def CalcGeneralizedForces(self, context, terms):
            """Eq. 2.12 on the controller's own model."""
            q_des = self._eval(self._q_des, context)
            v_des = self._eval(self._v_des, context)
            a_des = self._eval(self._a_des, context)
            a_cmd = a_des + self._kp * (q_des - terms.q()) + self._kd * (v_des - terms.v())
            return terms.mass_matrix() @ a_cmd + terms.h()

    return Impl


InverseDynamicsPdController = InverseDynamicsPdController_[None]
