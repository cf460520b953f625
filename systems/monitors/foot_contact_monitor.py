"""Per-foot contact forces and slip speeds of a legged robot from the plant's contact results."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem, ValueProducer

from primo.systems.core.errors import ConfigError

__all__ = ["FootContactMonitor"]


class FootContactMonitor(LeafSystem):
    """Per-foot contact forces of the simulated plant, from its ``contact_results`` output.

    For each foot body, the sum over all point-pair contacts involving it of the force the
    environment exerts on the foot (world frame) [N], and its normal component n_i · F_i along
    the outward normal of the foot's surface (> 0: the surface pushes the foot: in contact).

    .. pydrake_system::

        name: FootContactMonitor
        input_ports:
        - contact_results
        output_ports:
        - foot_forces
        - normal_forces
        - slip_speeds

    ``slip_speeds``: per foot, the tangential speed of the foot relative to the surface at its
    contact point (``PointPairContactInfo.slip_speed``) [m/s]; rolling of the foot sphere is
    not slip. No state: the per-foot sums are a cache entry of the context (one pass over the
    contacts for all three outputs).

    Args:
        plant: the simulated (discrete, point-contact) plant.
        foot_frames: one frame per foot (fixed in the foot body).
        normals_W: outward unit normal of each foot's contact surface (B × 3).

    Raises:
        ConfigError: the numbers of feet and normals differ, or a normal is not a unit vector.
    """

    def __init__(self, plant: MultibodyPlant, foot_frames, normals_W):
        super().__init__()
        normals = np.asarray(normals_W, dtype=float).reshape(-1, 3)
        if normals.shape[0] != len(foot_frames):
            raise ConfigError(
                f"FootContactMonitor: {len(foot_frames)} feet but {normals.shape[0]} normals",
                key="normals_W",
            )
        if not np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9):
            raise ConfigError("FootContactMonitor: normals must be unit vectors", key="normals_W")
        self._normals = normals
        self._bodies = [frame.body().index() for frame in foot_frames]
        n = len(self._bodies)
        self._contact_results = self.DeclareAbstractInputPort(
            "contact_results",
            AbstractValue.Make(plant.get_contact_results_output_port().Allocate().get_value()),
        )
        self._per_foot = self.DeclareCacheEntry(
            "per_foot",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_per_foot),
            prerequisites_of_calc={self._contact_results.ticket()},
        )
        self._foot_forces = self.DeclareVectorOutputPort("foot_forces", 3 * n, self._calc_forces)
        self._normal_forces = self.DeclareVectorOutputPort("normal_forces", n, self._calc_normal)
        self._slip_speeds = self.DeclareVectorOutputPort("slip_speeds", n, self._calc_slip)
        self.set_name("foot_contact_monitor")

    def get_contact_results_input_port(self):
        """Returns the ``contact_results`` input port."""
        return self._contact_results

    def get_foot_forces_output_port(self):
        """Returns the ``foot_forces`` output port (F_i stacked, 3 B) [N]."""
        return self._foot_forces

    def get_normal_forces_output_port(self):
        """Returns the ``normal_forces`` output port (n_i · F_i, B) [N]."""
        return self._normal_forces

    def get_slip_speeds_output_port(self):
        """Returns the ``slip_speeds`` output port (B) [m/s]."""
        return self._slip_speeds

    def forces(self, context) -> np.ndarray:
        """F_i (B × 3) [N] on each foot from the environment."""
        return self._per_foot.Eval(context)[0]

    def slip_speeds(self, context) -> np.ndarray:
        """Per foot, the largest tangential relative speed of its contact points [m/s]."""
        return self._per_foot.Eval(context)[1]

    def _calc_per_foot(self, context, value):
        """(forces B × 3, slip speeds B) in one pass over the point-pair contacts."""
        results = self._contact_results.Eval(context)
        forces = np.zeros((len(self._bodies), 3))
        speeds = np.zeros(len(self._bodies))
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            f_Bc_W = info.contact_force()  # on body B, at the contact point
            a, b = info.bodyA_index(), info.bodyB_index()
            for i, body in enumerate(self._bodies):
                if a == body:
                    forces[i] -= f_Bc_W
                elif b == body:
                    forces[i] += f_Bc_W
                if body in (a, b):
                    speeds[i] = max(speeds[i], info.slip_speed())
        value.set_value((forces, speeds))

    def _calc_slip(self, context, output):
        output.SetFromVector(self.slip_speeds(context))

    def _calc_forces(self, context, output):
        output.SetFromVector(self.forces(context).reshape(-1))

    def _calc_normal(self, context, output):
        output.SetFromVector(np.einsum("ij,ij->i", self.forces(context), self._normals))
