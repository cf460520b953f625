"""The hand's rigid-grasp closed loop for ``primo linearize`` (thesis sec. 5.4, eq. 5.7).

Drake cannot differentiate through the discrete SAP contact solver, so the hand scenarios are
linearized on a *continuous* plant in which each fingertip is welded to the object: the
rigid-grasp constrained dynamics in local coordinates of the constraint's tangent space
(:class:`primo.systems.dynamics.rigid_grasp_chart.RigidGraspChart`, with the four fingertips
attached, or a subset: the three-finger hold of ``hand_regrasp``, the released arm free under
the controller's nullspace posture), the controller fed the true state, constant references at
the hold pose (:func:`MakeHandLinearizationDiagram`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.contact.control import (
    FINGERTIP_POINT,
    FINGERTIPS,
    controller_object_model,
    hand_pidc_config,
    object_model_vector_from_body,
)
from primo.diagrams.contact.schema import HandScenario
from primo.systems.controllers.pidc.config import PidcConfig
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.dynamics.rigid_grasp_chart import RigidGraspChart


@dataclass(kw_only=True)
class RigidGraspBuilt(BuiltDiagram):
    """The rigid-grasp linearization loop; its state is the chart's local coordinates z.

    ``plant`` is the :class:`RigidGraspChart`, ``equilibrium`` the hand's x* = [default_q; 0];
    the initial state is z = 0 (x = x*).
    """

    def set_initial_state(self, diagram_context) -> None:
        """Sets the chart's state z = 0 (x = x*)."""
        diagram_context.SetContinuousState(np.zeros(diagram_context.num_continuous_states()))


def MakeHandLinearizationDiagram(
    scenario: HandScenario,
    *,
    fingertips: Sequence[str] = FINGERTIPS,
    config: PidcConfig | None = None,
    contact_force=None,
) -> RigidGraspBuilt:
    """The rigid-grasp closed loop at rest (constant references, true state) for Linearize.

    The controller of the simulated experiment (:func:`hand_pidc_config`) closes the loop on a
    :class:`RigidGraspChart` of its own model at the grasp posture (``default_q``, at rest),
    with constant references at the hold pose: the object at p0, the squeeze
    ``motion.squeeze`` and the controller's object model.

    Args:
        scenario: the hand scenario.
        fingertips: the fingertips attached to the object (a subset of :data:`FINGERTIPS`: a
            re-grasp's three-finger hold); the controller's ``contact_active`` is 1 on them and
            0 on the others, whose arms move freely under the controller's nullspace posture.
        config: the controller's PidcConfig (None: :func:`hand_pidc_config`).
        contact_force: the desired force magnitudes (4) [N] (None: ``motion.squeeze`` each).

    Raises:
        ConfigError: a fingertip that is not one of :data:`FINGERTIPS`, fewer than three.
    """
    fingertips = tuple(fingertips)
    unknown = [f for f in fingertips if f not in FINGERTIPS]
    if unknown or len(set(fingertips)) < 3:
        raise ConfigError(
            f"fingertips must be ≥ 3 distinct names of {FINGERTIPS}, got {fingertips}",
            key="fingertips",
            value=list(fingertips),
        )
    builder = DiagramBuilder()
    ctrl_model = models.load("lwr_hand", obj=scenario.obj, fingertip=scenario.fingertip)
    x_star = np.r_[ctrl_model.default_q, np.zeros(ctrl_model.plant.num_velocities())]
    chart = builder.AddSystem(
        RigidGraspChart(ctrl_model, x_star, fingertips=fingertips, fingertip_point=FINGERTIP_POINT)
    )
    chart.set_name("rigid_grasp_hand")
    controller = builder.AddSystem(
        ProjectedInverseDynamicsController(ctrl_model, config or hand_pidc_config(scenario))
    )
    Connect(builder, chart.GetOutputPort("state"), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), chart.GetInputPort("actuation"))
    body = ctrl_model.plant.GetBodyByName("object")
    context = ctrl_model.plant.CreateDefaultContext()
    p0 = ctrl_model.plant.EvalBodyPoseInWorld(context, body).translation()
    nominal = object_model_vector_from_body(body)
    constants = {
        "position_desired": p0,
        "velocity_desired": np.zeros(3),
        "acceleration_desired": np.zeros(3),
        "orientation_desired": np.array([1.0, 0.0, 0.0, 0.0]),
        "contact_force_desired": (
            np.full(4, scenario.motion.squeeze)
            if contact_force is None
            else np.asarray(contact_force, dtype=float)
        ),
        "object_model": controller_object_model(scenario, nominal),
    }
    if fingertips != FINGERTIPS:  # unconnected: every contact active (the thesis' grasp)
        constants["contact_active"] = np.array([float(f in fingertips) for f in FINGERTIPS])
    for name, value in constants.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        source.set_name(f"{name}_constant")
        Connect(builder, source.get_output_port(), controller.GetInputPort(name))
    diagram = builder.Build()
    diagram.set_name("hand_rigid_grasp_linearization")
    return RigidGraspBuilt(diagram=diagram, plant=chart, controller=controller, equilibrium=x_star)
