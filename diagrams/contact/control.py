"""What the ch. 5 controllers are told: their PIDC configurations and the hand's object model.

Shared by the simulated closed loops (:mod:`primo.diagrams.contact.build`) and the hand's
rigid-grasp linearization (:mod:`primo.diagrams.contact.linearization`).
"""

from __future__ import annotations

import numpy as np

from primo.diagrams.contact.schema import HandScenario, WipingScenario
from primo.models.lwr_hand import FINGERTIP_CONTACT_OFFSET
from primo.systems.controllers.pidc.config import Contact, PidcConfig, object_model_vector
from primo.systems.controllers.pidc.object_dynamics import ObjectModel
from primo.systems.core.errors import ConfigError

FINGERTIPS = tuple(f"arm{i}.fingertip" for i in range(4))
# The controlled point in the fingertip frame (z along the flange axis, toward the object): the
# sphere's surface point facing the object / the plate centre in the feet's contact plane.
FINGERTIP_POINT = FINGERTIP_CONTACT_OFFSET


def hand_pidc_config(scenario: HandScenario) -> PidcConfig:
    """The PIDC configuration of the hand experiments (rigid grasp, object pose task)."""
    c = scenario.controller
    return PidcConfig(
        contacts=tuple(Contact(frame, "point", offset=FINGERTIP_POINT) for frame in FINGERTIPS),
        constraint="rigid_grasp",
        object_frame="object",
        force_direction="centroid",
        mu=c.mu,
        motion="object",
        law=c.law,
        kp=tuple(c.kp),
        kd=tuple(c.kd),
        posture_kp=c.posture_kp,
        posture_kd=c.posture_kd,
        delta=c.delta,
        force_distribution=c.force_distribution,
        qp_solver=c.qp_solver,
        qp_margin=c.qp_margin,
        qp_force_min=c.qp_force_min,
    )


def wiping_pidc_config(scenario: WipingScenario) -> PidcConfig:
    """Normal contact of the tool (z), x-y circle + orientation task, posture in the nullspace."""
    w = scenario.wiping
    return PidcConfig(
        contacts=(Contact("tool_tip", "normal", (0.0, 0.0, 1.0)),),
        constraint="absolute",
        force_direction="normal",
        mu=w.table_mu,
        motion="task",
        task_frame="tool_tip",
        task_axes="xy",
        task_orientation=True,
        kp=tuple(w.kp),
        kd=tuple(w.kd),
        orientation_kp=w.orientation_kp,
        orientation_kd=w.orientation_kd,
        posture_q=tuple(w.start_q),
        posture_kp=w.posture_kp,
        posture_kd=w.posture_kd,
    )


def object_model_vector_from_body(body) -> np.ndarray:
    """The ``object_model`` vector (7) of a rigid body's default mass and inertia about its CoM."""
    inertia = body.default_rotational_inertia().CopyToFullMatrix3()  # about Bo = CoM here
    return object_model_vector(ObjectModel(body.default_mass(), inertia))


def controller_object_model(scenario: HandScenario, true_model: np.ndarray) -> np.ndarray:
    """The controller's object model (7) from the true one.

    ``neglect_object``: zeros; else the true mass + ``object_mass_error`` and the inertia ×
    ``object_inertia_scale``.

    Raises:
        ConfigError: a model mass < 0 or an inertia scale < 0.
    """
    c = scenario.controller
    if c.neglect_object:
        return np.zeros(7)
    model = true_model.copy()
    model[0] += c.object_mass_error
    if model[0] < 0:
        raise ConfigError(
            f"controller.object_mass_error = {c.object_mass_error:g} kg leaves a negative model "
            f"mass ({model[0]:g} kg; the object weighs {true_model[0]:g} kg)",
            key="controller.object_mass_error",
            value=c.object_mass_error,
        )
    if c.object_inertia_scale < 0:
        raise ConfigError(
            f"controller.object_inertia_scale must be ≥ 0, got {c.object_inertia_scale:g}",
            key="controller.object_inertia_scale",
            value=c.object_inertia_scale,
        )
    model[1:] *= c.object_inertia_scale
    return model


def object_model_schedule(scenario: HandScenario, nominal: np.ndarray):
    """(times [s], values (7)) of the controller's object model over the run.

    The model of :func:`controller_object_model`, then, with ``mass_change`` enabled, its mass
    increased by ``mass_change.update_step`` at each of ``mass_change.update_times`` (the
    inertia scaled with the mass: the same shape, more sand).

    Raises:
        ConfigError: update times that are not increasing and > 0 (and as
            :func:`controller_object_model`).
    """
    nominal = controller_object_model(scenario, nominal)
    value = nominal.copy()
    times, values = [0.0], [value.copy()]
    if scenario.mass_change.enabled and not scenario.controller.neglect_object:
        times_given = np.asarray(scenario.mass_change.update_times, dtype=float)
        if np.any(times_given <= 0) or np.any(np.diff(times_given) <= 0):
            raise ConfigError(
                "mass_change.update_times must be increasing times > 0 [s], got "
                f"{scenario.mass_change.update_times}",
                key="mass_change.update_times",
                value=scenario.mass_change.update_times,
            )
        scale = 1.0
        for t in scenario.mass_change.update_times:
            new_mass = nominal[0] * scale + scenario.mass_change.update_step
            scale = new_mass / nominal[0]
            value = nominal * scale  # inertia scaled with the mass (same shape, more sand)
            times.append(float(t))
            values.append(value.copy())
    return times, values
