"""A force/torque "sensor" at a frame: the contact wrench from the plant's contact forces."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

__all__ = ["AddContactForceMeter", "ContactForceMeter"]


class ContactForceMeter(LeafSystem):
    """The contact force on a frame from the plant's generalized contact forces [N] (world).

    F = (Jᵀ)⁺ τ_contact with J the frame's 6 × nv spatial Jacobian (the wrench at the frame's
    origin that produces the robot's generalized contact forces; a force/torque sensor at
    the tool). The force part [f_x, f_y, f_z] is the output.

    .. pydrake_system::

        name: ContactForceMeter
        input_ports:
        - state
        - generalized_contact_forces
        output_ports:
        - force

    No state: the plant context it keeps is a scratch workspace whose positions and velocities
    are overwritten from ``state`` before every use.

    Args:
        plant: the simulated plant (finalized).
        frame_name: the frame whose contact wrench is measured.
        instance: the model instance of the frame and of ``generalized_contact_forces``.
    """

    def __init__(self, plant, frame_name: str, instance):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()  # scratch (see the class docstring)
        self._frame = plant.GetFrameByName(frame_name, instance)
        n = plant.num_positions() + plant.num_velocities()
        self._state = self.DeclareVectorInputPort("state", n)
        self._tau = self.DeclareVectorInputPort(
            "generalized_contact_forces", plant.num_velocities(instance)
        )
        self._force = self.DeclareVectorOutputPort("force", 3, self._calc)

    def get_state_input_port(self):
        """Returns the ``state`` input port (the plant's [q; v])."""
        return self._state

    def get_generalized_contact_forces_input_port(self):
        """Returns the ``generalized_contact_forces`` input port (the instance's τ_contact)."""
        return self._tau

    def get_force_output_port(self):
        """Returns the ``force`` output port (F, world, 3) [N]."""
        return self._force

    def _calc(self, context, output):
        plant = self._plant
        plant.SetPositionsAndVelocities(self._context, self._state.Eval(context))
        world = plant.world_frame()
        J = plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._frame, np.zeros(3), world, world
        )
        wrench = np.linalg.lstsq(J.T, self._tau.Eval(context), rcond=None)[0]  # [m; f]
        output.SetFromVector(wrench[3:])


def AddContactForceMeter(builder, plant, frame_name: str, instance) -> ContactForceMeter:
    """Adds a :class:`ContactForceMeter` named ``contact_force_meter`` wired to ``plant``.

    Args:
        builder: the DiagramBuilder holding ``plant``.
        plant: the simulated plant (finalized).
        frame_name: the measured frame.
        instance: its model instance.

    Returns:
        The meter; its ``force`` output is the measurement.
    """
    meter = builder.AddSystem(ContactForceMeter(plant, frame_name, instance))
    meter.set_name("contact_force_meter")
    builder.Connect(plant.get_state_output_port(), meter.get_state_input_port())
    builder.Connect(
        plant.get_generalized_contact_forces_output_port(instance),
        meter.get_generalized_contact_forces_input_port(),
    )
    return meter
