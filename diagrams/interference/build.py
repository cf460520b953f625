"""Builders of the interference scenarios (thesis ch. 4) and their typed build results.

- ``planar2_shaping`` (sec. 4.2, Fig. 4.1): the 2-DOF arm at rest (horizontal plane, no
  actuation), a static analysis (primo.diagrams.interference.shaping).
- ``planar4_ghc`` (secs. 4.4.3–4.4.4, Fig. 4.7): GHC vs DynGHC on the 4-DOF arm, α_AB ∈ {0, 0.5,
  1}, α_BA = 1 − α_AB: six closed loops side by side in one plant (one model instance per run,
  each with its own DynGhcController), so one simulation and one recording hold all six runs.
- ``lwr_priority_swap`` (sec. 4.4.5, Fig. 4.8): the LWR swaps the strict priorities of the
  end-effector (A) and elbow (B) tasks (posture C lowest) with transitions of 0.1, 1 and 4 s,
  DynGHC and GHC: six loops side by side, each from its own rest equilibrium of Ψ_{A▷B▷C}.
- ``lwr11_extended_sot`` (sec. 4.3, Figs. 4.3–4.4): the 11-DOF arm under the extended SoT with
  the activation schedule of Fig. 4.3 (a reconstruction: the thesis gives the sequence, not
  the times; see the YAML).

Diagram of one loop (the multi-run scenarios repeat it per model instance)::

    PrioritySchedule ──priorities/activations──► controller ──torque──► plant[instance]
    (CircleSource / constants) ──<task>.*_desired──►  ▲                        │
                                                     └──────── state ◄─────────┘

Linearization builds (``linearization=True``, ``primo linearize``): one loop, continuous plant,
constant Ψ (a ``ConstantVectorSource`` whose value is a context parameter, so a sweep can change
it without rebuilding) and constant targets, at an equilibrium
(primo.diagrams.interference.equilibria). ``planar2_shaping`` and ``lwr11_extended_sot`` have
no linearization build (ConfigError).

The multi-run plants get every arm from the model registry's add function
(``get_add_function(scenario.model)``, called once per run with ``instance_name`` and a base
pose), so ``model`` in the YAML chooses the robot as in the single-arm scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.equilibria import (
    lwr_consistent_tasks,
    lwr_initial_state,
    planar4_target_equilibrium,
)
from primo.diagrams.interference.schema import (
    Lwr11ExtendedSotScenario,
    LwrPrioritySwapScenario,
    Planar2ShapingScenario,
    Planar4GhcScenario,
)
from primo.diagrams.interference.tasks import (
    LWR11_TASKS,
    PSI_A_B_C,
    checked_vector,
    lwr11_ramps,
    lwr_tasks,
    planar4_controller_masses,
    planar4_priorities,
    planar4_tasks,
    run_label,
    swap_label,
    weighting_of,
)
from primo.models.registry import get_add_function
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.extended_sot import ExtendedStackOfTasks
from primo.systems.controllers.dynghc.priority_schedule import (
    ActivationRamp,
    PrioritySchedule,
    PriorityTransition,
)
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.sources.closed_form_references import CircleSource


@dataclass(kw_only=True)
class InterferenceBuilt(BuiltDiagram):
    """A multi-run interference build: one closed loop per model instance of the one plant.

    Attributes:
        runs: ``(weighting label, α_AB or transition duration [s] or None, run label)`` per
            run, in build order (None: the single loop of a linearization build).
        instances: run label → the run's model instance in the plant.
        controllers: run label → the run's DynGhcController.
    """

    runs: list[tuple[str, float | None, str]]
    instances: dict[str, ModelInstanceIndex]
    controllers: dict[str, DynGhcController]


@dataclass(kw_only=True)
class Planar4GhcBuilt(InterferenceBuilt):
    """The ``planar4_ghc`` build.

    Attributes:
        priority_sources: run label → the ConstantVectorSource of its Ψ (row-major 2 × 2); a
            linearization sweep changes its value in the context.
        task_dims: the dimensions of tasks A and B (2, 2).
        controller_masses: the controllers' model link masses [kg]; None: the true masses.
    """

    priority_sources: dict[str, ConstantVectorSource]
    task_dims: tuple[int, ...]
    controller_masses: np.ndarray | None


@dataclass(kw_only=True)
class LwrPrioritySwapBuilt(InterferenceBuilt):
    """The ``lwr_priority_swap`` build.

    Attributes:
        equilibria: weighting label → the run's initial (settled) q [rad], or the
            linearization point.
        initial_speed: weighting label → ‖q̇‖ at the end of the settle run [rad/s] (empty in a
            linearization build).
    """

    equilibria: dict[str, np.ndarray]
    initial_speed: dict[str, float]


@dataclass(kw_only=True)
class Lwr11ExtendedSotBuilt(BuiltDiagram):
    """The ``lwr11_extended_sot`` build.

    Attributes:
        ramps: the activation ramps of the schedule (stacked index, times scaled).
    """

    ramps: list[ActivationRamp]


def _plant_with_instances(builder: DiagramBuilder, time_step: float):
    """An empty (MultibodyPlant, SceneGraph) in ``builder``, SAP when discrete."""
    config = MultibodyPlantConfig(time_step=time_step)
    if time_step > 0:
        config.discrete_contact_approximation = "sap"
    return AddMultibodyPlant(config, builder)


def _full_positions(plant, per_instance: dict) -> np.ndarray:
    """The plant's q from per-instance positions ``{instance: q}``."""
    context = plant.CreateDefaultContext()
    for instance, q in per_instance.items():
        plant.SetPositions(context, instance, q)
    return plant.GetPositions(context)


def _add_run_loggers(
    builder: DiagramBuilder, controller, run: str, period: float, loggers: dict, only=None
) -> None:
    """Logs one controller's interference outputs (or those in ``only``) as ``<run>.<port>``."""
    ports = ["torque", "coupling", "coupling_norms", "task_torques"]
    for task in controller.task_names():
        ports += [f"{task}.error", f"{task}.acceleration"]
    if only is not None:
        if set(only) - set(ports):
            raise ConfigError(f"no outputs {sorted(set(only) - set(ports))}", key="log_ports")
        ports = [port for port in ports if port in only]
    for port in ports:
        loggers[f"{run}.{port}"] = LogVectorOutput(controller.GetOutputPort(port), builder, period)


def _add_rerun_logger(builder: DiagramBuilder, plant, scene_graph, path: str, logger, **extra):
    """AddRerunLogger with the scenario's logger options (imported only when recording)."""
    from primo.systems.recording.rerun_logger import AddRerunLogger  # lazy: rerun SDK, ≈ 0.5 s

    return AddRerunLogger(builder, plant, scene_graph, path=path, **extra, **logger.rerun_options())


def _add_run_arm(
    plant, model: str, label: str, X_WB: RigidTransform, **options
) -> ModelInstanceIndex:
    """Adds one run's arm: the registered add function of ``model`` as instance ``label``.

    Args:
        plant: the unfinalized multi-run plant.
        model: the scenario's ``model`` (a registered model name).
        label: the run label, the new instance's name.
        X_WB: the pose of the arm's base in the world.
        **options: more options of the model's add function (e.g. ``effort_limit``).

    Raises:
        ConfigError: (naming ``model``) a model whose add function cannot place a named
            instance at a pose. UnknownNameError: an unregistered model.
    """
    add_arm = get_add_function(model)
    try:
        parts = add_arm(plant, instance_name=label, X_WB=X_WB, **options)
    except TypeError as error:  # the add function has no such options: not a run arm
        raise ConfigError(
            f"model: {model!r} cannot be added as a named run arm ({error})",
            key="model",
            value=model,
        ) from None
    return parts.instances[label]


def _link_masses(plant, instance) -> np.ndarray:
    """The default masses of ``link1`` … ``link<nv>`` of one planar arm instance [kg]."""
    return np.array(
        [
            plant.GetBodyByName(f"link{i + 1}", instance).default_mass()
            for i in range(plant.num_velocities(instance))
        ]
    )


def MakePlanar2ShapingDiagram(
    scenario: Planar2ShapingScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> BuiltDiagram:
    """The planar2 arm at rest at ``scenario.q`` (zero actuation), for the static analysis.

    ``controller`` of the result is the zero-torque source (there is no controller).

    Args:
        scenario: the planar2_shaping scenario.
        rerun_path: write a rerun recording there (if ``logger.rerun``).
        linearization: must be False.

    Raises:
        ConfigError: ``linearization=True`` (nothing to linearize) or bad values.
    """
    if linearization:
        raise ConfigError("planar2_shaping is a static analysis; it has no linearization build")
    builder = DiagramBuilder()
    sim = models.load(scenario.model, builder=builder, time_step=scenario.time_step)
    plant = sim.plant
    q = checked_vector(scenario.q, plant.num_positions(), "q")
    checked_vector(scenario.tau, plant.num_velocities(), "tau")
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    zero.set_name("zero_torque")
    Connect(builder, zero.get_output_port(), plant.get_actuation_input_port())
    loggers = {
        "state": LogVectorOutput(
            plant.get_state_output_port(), builder, scenario.logger.signal_period
        )
    }
    if rerun_path is not None and scenario.logger.rerun:
        loggers["rerun"] = _add_rerun_logger(
            builder, plant, sim.scene_graph, rerun_path, scenario.logger
        )
    diagram = builder.Build()
    diagram.set_name("planar2_shaping")
    return BuiltDiagram(diagram=diagram, plant=plant, controller=zero, loggers=loggers, initial_q=q)


def MakePlanar4GhcDiagram(
    scenario: Planar4GhcScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    log_ports=None,
) -> Planar4GhcBuilt:
    """Six (``alphas`` × ``weightings``) planar4 loops in one plant, or one loop to linearize.

    With ``controller_mass_error`` the controllers' own model (one plant shared by all runs) is
    built with the masses of planar4_controller_masses, so every M, h, g they evaluate is the
    erroneous one; the simulated plant keeps the true masses. The task errors are unaffected
    (kinematics do not depend on the masses).

    Args:
        scenario: the planar4_ghc scenario.
        rerun_path: write a rerun recording there (if ``logger.rerun``; not when linearizing).
        linearization: one loop (``linearize_weighting``, ``linearize_alpha``), continuous
            plant, at the target equilibrium.
        log_ports: log only these controller outputs per run (``None``: all; the Ψ-learning
            goal simulations log the task errors and accelerations only).

    Raises:
        ConfigError: bad values (weighting labels, α outside [0, 1], sizes, mass errors); a
            non-zero mass error in the linearization build (the target is then no equilibrium:
            the controller's gravity compensation is off).
    """
    tasks = planar4_tasks(scenario)
    builder = DiagramBuilder()
    if linearization:
        runs = [(scenario.linearize_weighting, float(scenario.linearize_alpha))]
        time_step = 0.0
    else:
        runs = [(w, float(a)) for w in scenario.weightings for a in scenario.alphas]
        time_step = scenario.time_step
    if not runs:
        raise ConfigError("planar4_ghc needs at least one weighting and one alpha", key="alphas")
    plant, scene_graph = _plant_with_instances(builder, time_step)
    instances = {}
    for k, (weighting, alpha) in enumerate(runs):
        weighting_of(weighting, "weightings")
        label = run_label(weighting, alpha)
        if label in instances:
            raise ConfigError(f"duplicate run {label!r}", key="alphas")
        X_WB = RigidTransform([k * scenario.arm_spacing, 0.0, 0.0])
        instances[label] = _add_run_arm(
            plant, scenario.model, label, X_WB, effort_limit=scenario.effort_limit
        )
    plant.Finalize()
    ctrl_masses = planar4_controller_masses(scenario, _link_masses(plant, instances[label]))
    if ctrl_masses is None:
        ctrl_model = models.load(scenario.model)
    else:
        if linearization and np.any(np.asarray(scenario.controller_mass_error) != 0.0):
            raise ConfigError(
                "controller_mass_error: the linearization build needs the target equilibrium, "
                "which a controller mass error moves (its gravity compensation is off)",
                key="controller_mass_error",
                value=scenario.controller_mass_error,
            )
        # The controllers evaluate their model in their own default contexts (and Linearize in
        # converted copies of the plant), so the error goes into the model's default masses.
        ctrl_model = models.load(scenario.model, link_masses=tuple(ctrl_masses))
    q0 = checked_vector(scenario.initial_q, plant.num_positions(instances[label]), "initial_q")
    loggers, controllers, psi_sources = {}, {}, {}
    for weighting, alpha in runs:
        label = run_label(weighting, alpha)
        instance = instances[label]
        controller = builder.AddSystem(
            DynGhcController(
                ctrl_model.plant, tasks, planar4_priorities(alpha), weighting_of(weighting, "w")
            )
        )
        controller.set_name(f"{label}.controller")
        psi = builder.AddSystem(ConstantVectorSource(planar4_priorities(alpha).reshape(-1)))
        psi.set_name(f"{label}.priorities")
        Connect(builder, psi.get_output_port(), controller.get_priorities_input_port())
        Connect(builder, plant.get_state_output_port(instance), controller.get_state_input_port())
        Connect(
            builder, controller.get_torque_output_port(), plant.get_actuation_input_port(instance)
        )
        controllers[label], psi_sources[label] = controller, psi
        if not linearization:
            _add_run_loggers(
                builder, controller, label, scenario.logger.signal_period, loggers, log_ports
            )
            loggers[f"{label}.state"] = LogVectorOutput(
                plant.get_state_output_port(instance), builder, scenario.logger.signal_period
            )
    if rerun_path is not None and scenario.logger.rerun and not linearization:
        extra = {f"{label}_coupling_norms": 4 for label in controllers}
        rerun = _add_rerun_logger(
            builder, plant, scene_graph, rerun_path, scenario.logger, extra_ports=extra
        )
        for label, controller in controllers.items():
            Connect(
                builder,
                controller.get_coupling_norms_output_port(),
                rerun.GetInputPort(f"{label}_coupling_norms"),
            )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("planar4_ghc")
    equilibrium = None
    initial_q = None
    if linearization:
        q_star = planar4_target_equilibrium(scenario)
        equilibrium = np.r_[q_star, np.zeros(plant.num_velocities())]
    else:
        initial_q = _full_positions(plant, {instances[label]: q0 for label in instances})
    return Planar4GhcBuilt(
        diagram=diagram,
        plant=plant,
        controller=controllers[run_label(*runs[0])],
        loggers=loggers,
        initial_q=initial_q,
        equilibrium=equilibrium,
        runs=[(w, a, run_label(w, a)) for w, a in runs],
        instances=instances,
        controllers=controllers,
        priority_sources=psi_sources,
        task_dims=(2, 2),
        controller_masses=ctrl_masses,
    )


def MakeLwrPrioritySwapDiagram(
    scenario: LwrPrioritySwapScenario, *, rerun_path: str | None = None, linearization: bool = False
) -> LwrPrioritySwapBuilt:
    """Six LWR loops (transition durations × weightings) in one plant, or one loop to linearize.

    Args:
        scenario: the lwr_priority_swap scenario.
        rerun_path: write a rerun recording there (if ``logger.rerun``; not when linearizing).
        linearization: one loop (``linearize_weighting``), continuous plant, constant
            Ψ_{A▷B▷C}, at the consistent-target equilibrium (lwr_consistent_tasks).

    Raises:
        ConfigError: bad values. EquilibriumError: no initial rest equilibrium found.
    """
    if linearization:
        tasks, q_star = lwr_consistent_tasks(scenario)
    else:
        tasks = lwr_tasks(scenario)
    builder = DiagramBuilder()
    if linearization:
        runs = [(scenario.linearize_weighting, None)]
    else:
        runs = [(w, float(T)) for w in scenario.weightings for T in scenario.transition_durations]
    if not runs:
        raise ConfigError("lwr_priority_swap needs weightings and transition_durations")
    time_step = 0.0 if linearization else scenario.time_step
    plant, scene_graph = _plant_with_instances(builder, time_step)
    instances = {}
    for k, (weighting, duration) in enumerate(runs):
        weighting_of(weighting, "weightings")
        label = weighting if duration is None else swap_label(weighting, duration)
        if label in instances:
            raise ConfigError(f"duplicate run {label!r}", key="transition_durations")
        X_WB = RigidTransform([0.0, k * scenario.arm_spacing, 0.0])
        instances[label] = _add_run_arm(plant, scenario.model, label, X_WB)
    plant.Finalize()
    ctrl_model = models.load(scenario.model)
    if linearization:
        equilibria, residual_speed = {scenario.linearize_weighting: q_star}, {}
    else:
        settled = {w: lwr_initial_state(scenario, w) for w in dict.fromkeys(w for w, _ in runs)}
        equilibria = {w: q for w, (q, _) in settled.items()}
        residual_speed = {w: speed for w, (_, speed) in settled.items()}
    schedules, loggers, controllers = {}, {}, {}
    period = scenario.logger.signal_period
    for weighting, duration in runs:
        label = weighting if duration is None else swap_label(weighting, duration)
        controller = builder.AddSystem(
            DynGhcController(ctrl_model.plant, tasks, PSI_A_B_C, weighting_of(weighting, "w"))
        )
        controller.set_name(f"{label}.controller")
        if duration is None:
            source = builder.AddSystem(ConstantVectorSource(PSI_A_B_C.reshape(-1)))
            source.set_name("priorities")
            psi_port = source.get_output_port()
        else:
            if duration not in schedules:
                t1 = float(scenario.transition_start)
                schedules[duration] = builder.AddSystem(
                    PrioritySchedule(
                        PSI_A_B_C, [PriorityTransition(0, 1, t1, t1 + duration, 1.0, pair=True)]
                    )
                )
                schedules[duration].set_name(f"schedule_T{int(round(duration * 1000)):04d}ms")
                loggers[f"schedule_{duration:g}"] = LogVectorOutput(
                    schedules[duration].get_priorities_output_port(), builder, period
                )
            psi_port = schedules[duration].get_priorities_output_port()
        Connect(builder, psi_port, controller.get_priorities_input_port())
        instance = instances[label]
        Connect(builder, plant.get_state_output_port(instance), controller.get_state_input_port())
        Connect(
            builder, controller.get_torque_output_port(), plant.get_actuation_input_port(instance)
        )
        controllers[label] = controller
        if not linearization:
            _add_run_loggers(builder, controller, label, period, loggers)
            loggers[f"{label}.state"] = LogVectorOutput(
                plant.get_state_output_port(instance), builder, period
            )
    if rerun_path is not None and scenario.logger.rerun and not linearization:
        extra = {f"{label}_{task}_error": 3 for label in controllers for task in "AB"}
        rerun = _add_rerun_logger(
            builder, plant, scene_graph, rerun_path, scenario.logger, extra_ports=extra
        )
        for label, controller in controllers.items():
            for task in "AB":
                Connect(
                    builder,
                    controller.get_error_output_port(task),
                    rerun.GetInputPort(f"{label}_{task}_error"),
                )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("lwr_priority_swap")
    per_instance = {instances[w if d is None else swap_label(w, d)]: equilibria[w] for w, d in runs}
    q_all = _full_positions(plant, per_instance)
    first = next(iter(controllers))
    return LwrPrioritySwapBuilt(
        diagram=diagram,
        plant=plant,
        controller=controllers[first],
        loggers=loggers,
        initial_q=None if linearization else q_all,
        equilibrium=np.r_[q_all, np.zeros(plant.num_velocities())] if linearization else None,
        runs=[(w, d, w if d is None else swap_label(w, d)) for w, d in runs],
        instances=instances,
        controllers=controllers,
        equilibria=equilibria,
        initial_speed=residual_speed,
    )


def MakeLwr11ExtendedSotDiagram(
    scenario: Lwr11ExtendedSotScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> Lwr11ExtendedSotBuilt:
    """The lwr11 arm tracking two circles and a static target under the extended SoT.

    Args:
        scenario: the lwr11_extended_sot scenario.
        rerun_path: write a rerun recording there (if ``logger.rerun``).
        linearization: must be False.

    Raises:
        ConfigError: ``linearization=True`` (a tracking experiment, no equilibrium) or bad values.
    """
    if linearization:
        raise ConfigError("lwr11_extended_sot tracks moving targets; it has no linearization build")
    if not scenario.time_scale > 0:
        raise ConfigError("time_scale must be > 0", key="time_scale", value=scenario.time_scale)
    builder = DiagramBuilder()
    sim = models.load(scenario.model, builder=builder, time_step=scenario.time_step)
    plant = sim.plant
    ctrl_model = models.load(scenario.model)
    tasks = [TaskSpec(name, frame=name, kp=scenario.kp, kd=scenario.kd) for name in LWR11_TASKS]
    if scenario.null_damping > 0:
        # Joint damping τ = −M D q̇ in the nullspace of all three tasks (a posture task with
        # K = 0): it damps the self-motion of the 11-joint arm, which no task observes.
        tasks.append(TaskSpec("joint_damping", kind="posture", kp=0.0, kd=scenario.null_damping))
    dims = tuple(3 if k < len(LWR11_TASKS) else plant.num_velocities() for k in range(len(tasks)))
    controller = builder.AddSystem(
        ExtendedStackOfTasks(
            ctrl_model.plant,
            tasks,
            None,
            weighting_of(scenario.weighting, "weighting"),
            shaping=scenario.shaping,
            damping=scenario.damping,
        )
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    ramps = lwr11_ramps(scenario)
    schedule = builder.AddSystem(
        PrioritySchedule(np.zeros((len(dims), len(dims))), (), activation_dims=dims, ramps=ramps)
    )
    schedule.set_name("activation_schedule")
    Connect(
        builder, schedule.get_activations_output_port(), controller.get_activations_input_port()
    )
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "activations": LogVectorOutput(schedule.get_activations_output_port(), builder, period),
    }
    _add_run_loggers(builder, controller, "sot", period, loggers)
    for name, circle in (("ee", scenario.ee_circle), ("elbow", scenario.elbow_circle)):
        source = builder.AddSystem(
            CircleSource(
                checked_vector(circle.center, 3, f"{name}_circle.center"),
                circle.radius,
                frequency=circle.frequency / scenario.time_scale,
                phase=circle.phase,
            )
        )
        source.set_name(f"{name}_circle")
        for kind in ("position", "velocity", "acceleration"):
            Connect(
                builder, source.GetOutputPort(kind), controller.get_reference_input_port(name, kind)
            )
        loggers[f"{name}.desired"] = LogVectorOutput(
            source.GetOutputPort("position"), builder, period
        )
    shoulder = builder.AddSystem(
        ConstantVectorSource(checked_vector(scenario.shoulder_target, 3, "shoulder_target"))
    )
    shoulder.set_name("shoulder_target")
    Connect(builder, shoulder.get_output_port(), controller.get_reference_input_port("shoulder"))
    loggers["shoulder.desired"] = LogVectorOutput(shoulder.get_output_port(), builder, period)
    if rerun_path is not None and scenario.logger.rerun:
        extra = {"activations": sum(dims), **{f"{n}_error": 3 for n in LWR11_TASKS}}
        rerun = _add_rerun_logger(
            builder, plant, sim.scene_graph, rerun_path, scenario.logger, extra_ports=extra
        )
        Connect(builder, controller.get_torque_output_port(), rerun.get_torque_input_port())
        Connect(builder, schedule.get_activations_output_port(), rerun.GetInputPort("activations"))
        for name in LWR11_TASKS:
            Connect(
                builder, controller.get_error_output_port(name), rerun.GetInputPort(f"{name}_error")
            )
        loggers["rerun"] = rerun
    diagram = builder.Build()
    diagram.set_name("lwr11_extended_sot")
    q0 = (
        checked_vector(scenario.initial_q, plant.num_positions(), "initial_q")
        if scenario.initial_q
        else sim.default_q
    )
    return Lwr11ExtendedSotBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0,
        ramps=ramps,
    )
