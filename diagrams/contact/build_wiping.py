"""The closed loop of ``lwr_wiping`` (thesis sec. 5.1, Figs. 5.1–5.3): PIDC vs Stack-of-Tasks.

The LWR presses its tool with 5 N on a table while the tool tip follows a circle of radius
0.1 m in x-y with its orientation held and the posture as secondary task; PIDC (eqs.
2.49/2.51) or the Stack-of-Tasks baseline (eq. 2.41). The metrics run both and report mean/std
of the contact force, the tracking error and the mean |τ| (``compare_sot``). The controller's
contact is one normal row at the frame ``tool_tip``
(``Contact("tool_tip", "normal", (0, 0, 1))``: only the normal velocity is constrained, the
tangential wiping motion is free).

Simulation choices that make the simulated force the commanded one (each tested): a ball tool
(``wiping.tool = "ball"``, one contact point at ``tool_tip``; the flat disc of
``primo.models.lwr`` is flush with the flange face and rocks on its rim), the ``lagged``
discrete contact approximation (SAP's convex friction model lifts a sliding contact off the
table every step, normal velocity ≈ μ‖v_t‖, so the force is impulsive), a table only under the
circle (the upper arm hits a larger one), and a circle that starts at the tool and runs away
from the base (the elbow limit A4 = 120° is reached near the base). The desired force ramps up
in ``force_ramp``; optional PI feedback of the measured normal force
(:class:`~primo.systems.sources.normal_force_command.NormalForceCommand`) rejects the normal
force the unmodeled table friction induces through the arm's inertia coupling
(≈ Λ_c J_c M⁻¹J_tᵀ f_t, ±0.5 N without it). With the exact model PIDC and SoT give the same τ
(proof in :mod:`primo.systems.controllers.pidc.controller`), so their numbers agree to
rounding.

Diagram::

    CircleSource ──► MatrixGain (x-y) ── position/velocity/acceleration_desired ──┐
    orientation (constant) ── orientation_desired ────────────────────────────────┤
    NormalForceCommand ── force_command → contact_force_desired ──────────────────┤
          ▲ force_measured                                                        ▼
    ContactForceMeter ◄── state, generalized_contact_forces ── plant ◄─torque─ PIDC / SoT
                                                                 └──── state ────►┘
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.contact.control import wiping_pidc_config
from primo.diagrams.contact.schema import WipingConfig, WipingScenario
from primo.models import sdf
from primo.models.registry import get_add_function
from primo.systems.controllers.pidc.controller import (
    ProjectedInverseDynamicsController,
    StackOfTasksContactController,
)
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.core.ports import Connect
from primo.systems.monitors.contact_force_meter import AddContactForceMeter
from primo.systems.sources.closed_form_references import CircleSource
from primo.systems.sources.normal_force_command import NormalForceCommand

TABLE_SIZE = (0.5, 0.5, 0.05)  # [m] (only under the circle: the upper arm must not touch it)


@dataclass(kw_only=True)
class WipingBuilt(BuiltDiagram):
    """The ``lwr_wiping`` loop with the facts its metrics, plots and tests need.

    Attributes:
        scene_graph: the simulated plant's SceneGraph (the table's geometry).
        scheme: the simulated controller, "pidc" or "sot".
        p_tool: the start tool tip, world [m] (3): the controllers' nominal surface.
        p_table_top: p_WT, the simulated table top's centre, world [m] (3).
        force_command: the :class:`NormalForceCommand` (its ``reference(t)`` is f_ref).
        other_run: ``(built, simulator)`` of the other scheme's run, set by
            :func:`primo.diagrams.contact.metrics.wiping_metrics` with ``compare_sot`` (for the
            plots); ``None`` before.
    """

    scene_graph: object
    scheme: str
    p_tool: np.ndarray
    p_table_top: np.ndarray
    force_command: NormalForceCommand
    other_run: tuple | None = None


def MakeWipingDiagram(
    scenario: WipingScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    scheme: str | None = None,
) -> WipingBuilt:
    """Builds ``lwr_wiping`` (module docstring); ``scheme`` overrides ``wiping.scheme``.

    Args:
        scenario: the typed wiping scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: not provided (raises).
        scheme: "pidc" or "sot", the simulated controller (``None``: ``wiping.scheme``).

    Raises:
        ConfigError: ``linearization`` (the wiping contact is unilateral; not provided), or an
            inconsistent scenario value.
        UnknownNameError: an unknown scheme.
    """
    if linearization:
        raise ConfigError("lwr_wiping has no linearization (a sliding unilateral contact)")
    w = scenario.wiping
    scheme = scheme or w.scheme
    if scheme not in ("pidc", "sot"):
        raise UnknownNameError("wiping scheme", scheme, ["pidc", "sot"])
    builder = DiagramBuilder()
    ctrl_model = models.load("lwr", tool_shape=w.tool)
    q0 = np.asarray(w.start_q, float)
    if q0.shape != (7,):
        raise ConfigError("wiping.start_q must have 7 entries", key="wiping.start_q")
    if len(w.center_offset) != 2:
        raise ConfigError(
            f"wiping.center_offset must be [dx, dy] (2 entries) [m], got {w.center_offset}",
            key="wiping.center_offset",
            value=w.center_offset,
        )
    context = ctrl_model.plant.CreateDefaultContext()
    ctrl_model.plant.SetPositions(context, q0)
    X_WE = ctrl_model.frame("tool_tip").CalcPoseInWorld(context)
    p_tool = X_WE.translation()
    center = p_tool + np.array([w.center_offset[0] + w.radius, w.center_offset[1], 0.0])
    if not math.isfinite(w.surface_height_error):
        raise ConfigError(
            f"wiping.surface_height_error must be finite [m], got {w.surface_height_error}",
            key="wiping.surface_height_error",
            value=w.surface_height_error,
        )
    # Only the simulated table moves: the controllers' nominal surface is the start tool tip.
    p_table_top = center + np.array([0.0, 0.0, w.surface_height_error])  # p_WT [m]
    plant, scene_graph = _lwr_with_table(
        builder, scenario.time_step, scenario.contact_approximation, p_table_top, w
    )
    config = wiping_pidc_config(scenario)
    cls = ProjectedInverseDynamicsController if scheme == "pidc" else StackOfTasksContactController
    controller = builder.AddSystem(cls(ctrl_model, config))
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    circle = builder.AddSystem(CircleSource(center, w.radius, frequency=w.frequency, phase=math.pi))
    circle.set_name("circle")
    selector = np.zeros((2, 3))
    selector[0, 0] = selector[1, 1] = 1.0
    for name in ("position", "velocity", "acceleration"):
        gain = builder.AddSystem(MatrixGain(selector))
        gain.set_name(f"{name}_xy")
        Connect(builder, circle.GetOutputPort(name), gain.get_input_port())
        Connect(builder, gain.get_output_port(), controller.GetInputPort(f"{name}_desired"))
    quat = X_WE.rotation().ToQuaternion().wxyz()
    orientation = builder.AddSystem(ConstantVectorSource(quat))
    Connect(builder, orientation.get_output_port(), controller.GetInputPort("orientation_desired"))
    meter = AddContactForceMeter(
        builder, plant, "tool_tip", plant.GetModelInstanceByName("lwr")
    ).get_force_output_port()
    force = builder.AddSystem(
        NormalForceCommand(
            w.force,
            w.force_ramp,
            w.force_kp,
            w.force_ki,
            scenario.time_step or 1e-3,
            key="wiping.force",
        )
    )
    Connect(builder, meter, force.get_force_measured_input_port())
    Connect(
        builder,
        force.get_force_command_output_port(),
        controller.GetInputPort("contact_force_desired"),
    )
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "torque": LogVectorOutput(controller.get_torque_output_port(), builder, period),
        "reference": LogVectorOutput(circle.GetOutputPort("position"), builder, period),
        "contact_force_sim": LogVectorOutput(meter, builder, period),
        "force_command": LogVectorOutput(force.GetOutputPort("force_command"), builder, period),
        "task_error": LogVectorOutput(controller.GetOutputPort("task_error"), builder, period),
    }
    if rerun_path is not None and scenario.logger.rerun:
        from primo.systems.recording.rerun_logger import AddRerunLogger  # lazy: the rerun SDK

        rerun = AddRerunLogger(
            builder,
            plant,
            scene_graph,
            path=rerun_path,
            extra_ports={"ee_position_desired": ["x", "y", "z"], "task_error": 5},
            **scenario.logger.rerun_options(),
        )
        Connect(builder, controller.get_torque_output_port(), rerun.GetInputPort("torque"))
        Connect(
            builder, circle.GetOutputPort("position"), rerun.GetInputPort("ee_position_desired")
        )
        Connect(builder, controller.GetOutputPort("task_error"), rerun.GetInputPort("task_error"))
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name(f"lwr_wiping_{scheme}")
    return WipingBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0,
        scene_graph=scene_graph,
        scheme=scheme,
        p_tool=p_tool,
        p_table_top=p_table_top,
        force_command=force,
    )


def _lwr_with_table(builder, time_step: float, approximation: str, p_top, w: WipingConfig):
    """The simulated LWR (registry add function) plus a static table box welded to the world.

    The table's top face is at p_top (the tool tip's start height), centered at p_top's x-y
    (the circle center); Coulomb friction ``w.table_mu``, point-contact stiffness and
    dissipation (Hunt-Crossley for ``lagged``/``similar``, relaxation time for ``sap``) from
    ``w``; ``approximation`` is the plant's discrete contact approximation.
    """
    config = MultibodyPlantConfig(time_step=time_step)
    if time_step > 0:
        config.discrete_contact_approximation = approximation
    plant, scene_graph = AddMultibodyPlant(config, builder)
    get_add_function("lwr")(plant, tool_shape=w.tool)
    center = (float(p_top[0]), float(p_top[1]), float(p_top[2]) - TABLE_SIZE[2] / 2)
    # A compliant, damped table surface (a wiping pad).
    body = sdf.collision("top", sdf.box(TABLE_SIZE), center, mu_static=w.table_mu).replace(
        "</drake:proximity_properties>",
        f"<drake:point_contact_stiffness>{w.table_stiffness:.17g}</drake:point_contact_stiffness>"
        f"<drake:hunt_crossley_dissipation>{w.table_dissipation:.17g}"
        "</drake:hunt_crossley_dissipation>"
        f"<drake:relaxation_time>{w.table_relaxation_time:.17g}</drake:relaxation_time>"
        "</drake:proximity_properties>",
    )
    body += sdf.visual("top_visual", sdf.box(TABLE_SIZE), center, rgba=(0.6, 0.45, 0.3, 1))
    Parser(plant).AddModelsFromString(
        sdf.model("table", [sdf.link("table", body)], static=True), "sdf"
    )
    plant.Finalize()
    plant.set_name("lwr")
    return plant, scene_graph
