"""The PIDC / SoT tick as one pipeline of stages after a model-term provider.

One tick (:meth:`PidcPipeline._run_tick`) is

1. the provider's model terms M, h (and poses, point rows) at the state
   (:mod:`primo.systems.controllers.pidc.model_terms`, chosen once at construction);
2. the object's block of M, h from the ``object_model`` input (eqs. 5.13–5.14);
3. the active contact set (input ``contact_active``);
4. the contact rows J_c, J̇_c q̇ (absolute: J_c = J_ee, sec. 5.5.1; rigid grasp:
   J_c = J_a − G_aᵀJ_O, eq. 2.36 with eqs. 5.11–5.12) and the desired forces F_c (centroid,
   sec. 5.4.1, or pushing along −n, sec. 5.5.2);
5. the motion command (:mod:`primo.systems.controllers.pidc.motion`, eqs. 2.49, 2.51, 5.16–5.17);
6. the projection τ of eq. 5.7 (PIDC) or eq. 2.41 (SoT) and the predicted λ
   (:mod:`primo.systems.controllers.pidc.projection`), and the actuated part u = Bᵀτ.

Each stage is written once; where a compiled float kernel pays (``TickTerms.compiled``, a float
provider) it is the float implementation of that stage (the point rows in
:func:`primo.systems.controllers.pidc.kernels.point_rows_kernel`, the object terms in
:func:`primo.systems.controllers.pidc.object_dynamics.free_body_terms_kernel`), equal to the
generic one to rounding (tested).

:class:`PidcPipeline` is a mixin of the controller's LeafSystem: it reads the attributes its
constructor prepares (ports, frames, contact data, gains; see
:mod:`primo.systems.controllers.pidc.controller`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.config import PidcTick, object_model_from_vector
from primo.systems.controllers.pidc.contact import (
    GRAVITY_W,
    ContactError,
    drake_to_thesis_rows,
    skew,
)
from primo.systems.controllers.pidc.contact_forces import (
    centroid_contact_forces,
    pushing_contact_forces,
)
from primo.systems.controllers.pidc.kernels import point_rows_kernel
from primo.systems.controllers.pidc.model_terms import TickTerms
from primo.systems.controllers.pidc.object_dynamics import (
    ObjectModel,
    ObjectModelError,
    free_body_terms_kernel,
    object_bias,
    object_inertia_matrix,
    replace_object_terms,
)
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics.linalg import uniform_scalars

_HORIZONTAL = np.array([1.0, 1.0, 0.0])


@dataclass(slots=True)
class ContactRows:
    """The active contacts' rows of one tick.

    Attributes:
        J_c: constraint Jacobian (rows of the active contacts × nv); Jdot_c_v: J̇_c q̇.
        F_c: desired contact forces stacked like the rows of J_c [N].
        slices, kinds: per active contact, its rows of J_c and its kind.
        normals: active unit normals (b × 3) or None (computed lazily by the diagnostics).
        p_WC: active contact points (b × 3) [m] or None; p_WO: object CoM [m] or None.
    """

    J_c: np.ndarray
    Jdot_c_v: np.ndarray
    F_c: np.ndarray
    slices: list
    kinds: list
    normals: np.ndarray | None
    p_WC: np.ndarray | None
    p_WO: np.ndarray | None


class PidcPipeline:
    """The stages of one PIDC / SoT tick up to the contact rows (mixin of the LeafSystem)."""

    def _run_tick(self, context, provider) -> PidcTick:
        """τ, u = Bᵀτ, λ and what the diagnostics need, with the model terms of ``provider``."""
        x = self._eval(self._state, context)
        port = self._object_model
        object_model_given = port is not None and port.HasValue(context)
        terms = provider.evaluate(x, object_model_given)
        if object_model_given:
            self._object_terms(context, terms)
        active = self._active_mask(context)
        all_active = active is self._all_active or bool(active.all())
        # (one any() per tick: these small-array reductions cost ≈ 1 µs each)
        any_active = self.num_contacts > 0 and (all_active or bool(active.any()))
        if not any_active and not self._config.allow_empty:
            raise ContactError(
                f"system {self.get_name()!r}, port 'contact_active': no active contact "
                "(empty contact set; allow_empty is off)"
            )
        rows = self._contact_rows(context, terms, provider, active, all_active, any_active)
        command = self._motion_command(context, terms)
        tau, lam, route = self._project(terms, rows, command)
        return PidcTick(
            tau=tau,
            u=np.asarray(tau)[self._actuated_v],
            lam=lam,
            task_error=values_of(command.error),
            J_c=rows.J_c,
            v=terms.v,
            active=active,
            slices=rows.slices,
            kinds=rows.kinds,
            normals=rows.normals,
            p_WC=rows.p_WC,
            p_WO=rows.p_WO,
            projection=route,
        )

    # -- inputs ---------------------------------------------------------------------------------
    def _eval_all(self, ports, context) -> list:
        """Float values of several vector inputs, one finiteness check (then per port)."""
        values = [port.Eval(context) for port in ports]
        if not math.isfinite(sum(value.sum() for value in values)):
            values = [self._eval(port, context) for port in ports]  # raises for the port
        return values

    def _active_mask(self, context) -> np.ndarray:
        """Mask of the active contacts (input ``contact_active`` > 0.5; unconnected: all)."""
        if self.num_contacts == 0:
            return np.zeros(0, dtype=bool)
        if not self._active.HasValue(context):
            return self._all_active  # shared, never modified
        return values_of(self._eval(self._active, context)) > 0.5

    def _object_model_value(self, context) -> ObjectModel:
        """The validated ObjectModel of the ``object_model`` input (cached on its value)."""
        value = self._eval(self._object_model, context)
        if value.dtype == object:
            value = values_of(value)
        key = value.tobytes()
        if self._object_cache is None or self._object_cache[0] != key:
            try:
                model = object_model_from_vector(value)
            except ObjectModelError as error:
                raise ObjectModelError(
                    f"system {self.get_name()!r}, port 'object_model': {error}"
                ) from None
            self._object_cache = (key, model)
        return self._object_cache[1]

    def _object_model_fast(self, context) -> ObjectModel:
        """:meth:`_object_model_value` without a copy when the value is the cached one."""
        key = self._object_model.EvalBasicVector(context).value().tobytes()
        if self._object_cache is not None and self._object_cache[0] == key:
            return self._object_cache[1]  # validated (finite) when it was cached
        return self._object_model_value(context)

    def _object_terms(self, context, terms: TickTerms) -> None:
        """Replaces the object block of terms.M, terms.h by the input's (eqs. 5.13–5.14).

        Float providers: :func:`~primo.systems.controllers.pidc.object_dynamics.
        free_body_terms_kernel` in place (the object is an uncoupled free body, checked at
        construction); otherwise ``replace_object_terms`` (any scalar).
        """
        ov = self._object_v
        if terms.compiled:
            model = self._object_model_fast(context)
            R_WO = terms.X_WO[:, :3]
            free_body_terms_kernel(
                terms.M, terms.h, ov, model.mass, model.inertia_O, R_WO, terms.v[ov : ov + 3],
                GRAVITY_W,
            )  # fmt: skip
            return
        model = self._object_model_value(context)
        R_WO = terms.terms.pose(self._object_frame).rotation().matrix()
        w_WO = terms.v[ov : ov + 3]
        M_o = object_inertia_matrix(model, R_WO)
        h_o = object_bias(model, R_WO, w_WO)
        terms.M, terms.h = replace_object_terms(terms.M, terms.h, ov, M_o, h_o)

    # -- contact rows and desired forces -------------------------------------------------------
    def _contact_rows(
        self, context, terms, provider, active, all_active, any_active
    ) -> ContactRows:
        """J_c, J̇_c q̇ and F_c of the active contacts (module docstring, stage 4)."""
        if not any_active and terms.terms is None:  # the forest: no rows, no frame queries
            nv = self.nv
            empty = np.zeros((0, 3))
            return ContactRows(
                np.zeros((0, nv)), np.zeros(0), np.zeros(0), [], [], empty, empty, None
            )
        if terms.compiled and self._all_points and any_active:
            return self._point_constraint(context, terms, provider, active, all_active)
        J_c, Jdot_c_v, slices, p_WC, normals, kinds = self._constraint(terms.terms, active)
        F_c, _ = self._desired_forces(context, active, p_WC, normals, kinds)
        normals = np.array(normals, dtype=float).reshape(-1, 3)
        return ContactRows(J_c, Jdot_c_v, F_c, slices, kinds, normals, p_WC, None)

    def _free_body_jacobian(self, terms, frame):
        """(J [v; ω] rows, J̇q̇) of a frame; constant for a free body's own frame.

        A free body's velocities are [ω_WB; v_WB] in world (Drake's quaternion floating
        joint), so J is a selection and J̇q̇ = 0 (tested against Drake's Jacobian).
        """
        body = frame.body()
        if body.is_floating_base_body() and frame.index() == body.body_frame().index():
            key = frame.index()
            cached = self._selection.get(key)
            if cached is None:
                start = body.floating_velocities_start_in_v()
                J = np.zeros((6, self.nv))
                J[0:3, start + 3 : start + 6] = np.eye(3)
                J[3:6, start : start + 3] = np.eye(3)
                cached = self._selection[key] = J
            v = terms.v()
            if is_float_array(v):
                return cached, np.zeros(6)
            return cached, v[:6] * 0.0
        J = drake_to_thesis_rows(terms.jacobian_spatial(frame))
        return J, drake_to_thesis_rows(terms.jdot_v_spatial(frame))

    def _constraint(self, terms, active):
        """J_c, J̇_c q̇, per-contact row slices, positions and world normals (any scalar).

        ``terms`` is the ModelTerms at the tick's state; only the active contacts' rows.
        """
        v = terms.v()
        grasp = self._config.constraint == "rigid_grasp"
        if self._object_frame is not None:
            p_WO = terms.position(self._object_frame)
            if grasp:
                J_O, a_O = self._free_body_jacobian(terms, self._object_frame)
                J_Ov, J_Ow = J_O[:3], J_O[3:]
                v_O, w_O = J_Ov @ v, J_Ow @ v
        rows, biases, slices, p_WC, normals, kinds = [], [], [], [], [], []
        start = 0
        for i in np.flatnonzero(active):
            frame, kind, offset = self._contact_frames[i], self._kinds[i], self._offsets[i]
            p = terms.position(frame, offset)
            if kind == "full":
                J = drake_to_thesis_rows(terms.jacobian_spatial(frame, offset))
                a = drake_to_thesis_rows(terms.jdot_v_spatial(frame, offset))
            else:
                J = terms.jacobian_translational(frame, offset)
                a = terms.jdot_v_translational(frame, offset)
            if grasp:
                # Contact velocity relative to the object (J_c_rows = J_a − G_aᵀJ_O):
                # v_C − (v_O + ω_O × r), r = p_C − p_O; d/dt adds −(ω × ṙ) terms.
                r = p - p_WO
                S = skew(r)
                r_dot = J[:3] @ v - v_O
                Jt = J[:3] - (J_Ov - S @ J_Ow)
                at = a[:3] - (a_O[:3] - S @ a_O[3:]) + skew(r_dot) @ w_O
                if kind == "full":
                    Jt = np.concatenate([Jt, J[3:] - J_Ow])
                    at = np.concatenate([at, a[3:] - a_O[3:]])
                J, a = Jt, at
            n = self._normals[i]
            if n is None:
                radial = values_of(p - p_WO) * _HORIZONTAL
                n = radial / max(np.linalg.norm(radial), 1e-12)
            if kind == "normal":
                J, a = n @ J, np.atleast_1d(n @ a)
                J = J.reshape(1, -1)
            rows.append(J)
            biases.append(a)
            slices.append(slice(start, start + J.shape[0]))
            start += J.shape[0]
            p_WC.append(values_of(p))
            normals.append(n)
            kinds.append(kind)
        if rows:
            J_c = np.concatenate(rows, axis=0)
            Jdot_c_v = np.concatenate(biases)
        else:
            J_c = (
                np.zeros((0, self.nv))
                if is_float_array(v)
                else uniform_scalars(np.zeros((0, self.nv)))
            )
            Jdot_c_v = np.zeros(0)
        return J_c, Jdot_c_v, slices, np.array(p_WC).reshape(-1, 3), normals, kinds

    def _desired_forces(self, context, active, p_WC, normals, kinds):
        """Stacked F_c (rows of J_c) and the desired force per active contact (world)."""
        if not active.any():
            return np.zeros(0), np.zeros((0, 3))
        f = values_of(self._eval(self._force_desired, context))[active]
        if np.any(f < 0):
            raise ContactError(
                f"system {self.get_name()!r}, port 'contact_force_desired': magnitudes "
                f"must be ≥ 0 [N], got {f.tolist()}"
            )
        if self._config.force_direction == "centroid":
            forces = centroid_contact_forces(p_WC, f)
        else:
            forces = pushing_contact_forces(np.array(normals), f)
        stacked = []
        for F, n, kind in zip(forces, normals, kinds):
            if kind == "point":
                stacked.append(F)
            elif kind == "full":
                stacked.append(np.r_[F, 0.0, 0.0, 0.0])
            else:
                stacked.append([n @ F])
        return np.concatenate(stacked), forces

    def _point_constraint(self, context, terms, provider, active, all_active) -> ContactRows:
        """The rows of point contacts (float providers, at least one active contact).

        The provider's J, J̇v and poses of the contact points; the grasp rows
        (J_c_rows = J_a − G_aᵀJ_O with the free body's selection J_O, as :meth:`_constraint`,
        tested equal), the contact points and the centroid forces in
        :func:`~primo.systems.controllers.pidc.kernels.point_rows_kernel`. p_WC is None when
        neither the constraint nor the forces need it; normals None unless the force heuristic
        needs them (the diagnostics compute them lazily).
        """
        index = self._all_index if all_active else np.flatnonzero(active)
        J_c, Jdot_c_v, poses, offsets = provider.point_rows(terms, index, all_active)
        f = self._force_desired.EvalBasicVector(context).value()  # checked by the kernel
        config = self._config
        grasp = config.constraint == "rigid_grasp"
        centroid = config.force_direction == "centroid"
        p_WO = terms.X_WO[:, 3] if terms.X_WO is not None else None
        status, p_WC, F_c = point_rows_kernel(
            J_c, Jdot_c_v, poses, offsets, index, p_WO if p_WO is not None else self._origin,
            terms.v, self._object_v if grasp else 0, grasp, centroid, f,
        )  # fmt: skip
        if status == 2:
            f = self._eval(self._force_desired, context)  # NonFiniteInputError if not finite
            raise ContactError(
                f"system {self.get_name()!r}, port 'contact_force_desired': magnitudes "
                f"must be ≥ 0 [N], got {(f if all_active else f[active]).tolist()}"
            )
        if status:
            raise ContactError("centroid_contact_forces: a contact coincides with the centroid")
        if not self._need_positions:
            p_WC = None  # not needed by the torque (absolute constraint, given normals)
        normals = None
        if not centroid:
            normals = self._active_normals(active, all_active, p_WC, p_WO)
            if self._unit_normals is not None:  # given unit normals, f checked above
                F_c = (-(f if all_active else f[active])[:, None] * normals).reshape(-1)
            else:
                F_c = pushing_contact_forces(normals, f if all_active else f[active])
                F_c = F_c.reshape(-1)
        b = index.size
        return ContactRows(
            J_c, Jdot_c_v, F_c, self._point_slices[:b], self._point_kinds[:b], normals, p_WC, p_WO
        )

    def _active_normals(self, active, all_active, p_WC, p_WO):
        """Unit normals (b × 3) of the active contacts (radial ones from the positions)."""
        if self._unit_normals is not None:
            return self._unit_normals if all_active else self._unit_normals[active]
        radial = (p_WC - p_WO) * _HORIZONTAL  # horizontal, object frame → contact
        length = np.sqrt((radial * radial).sum(axis=1))
        radial = radial / np.maximum(length, 1e-12)[:, None]
        mask = self._radial_mask if all_active else self._radial_mask[active]
        if mask.all():
            return radial
        given = self._given_normals if all_active else self._given_normals[active]
        return np.where(mask[:, None], radial, given)


__all__ = ["ContactRows", "PidcPipeline"]
