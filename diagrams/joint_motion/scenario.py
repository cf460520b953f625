"""Scenario ``lwr_joint_motion``: ruckig joint motion under the eq. 2.12 PD controller.

A robot follows a ruckig joint-space motion through posture targets under the joint-space
inverse-dynamics PD controller (thesis eq. 2.12).

Diagram (simulation)::

    (target schedule) ruckig ──position/velocity/acceleration──► controller ──torque──► plant
                                                     ▲                                      │
                                                     └────────────── state ◄────────────────┘

For linearization (``linearization=True``) the plant is continuous, the references are a
constant posture target (the equilibrium), and there is no logger.
"""

# No `from __future__ import annotations` here: yaml_load_typed needs real (not string)
# annotations on the scenario dataclasses.

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect


@dataclass
class JointPdConfig:
    """Gains of eq. 2.12 (diagonal, the same on every joint unless vectors are given)."""

    kp: list[float] = field(default_factory=lambda: [400.0])  # K [1/s²]
    kd: list[float] = field(default_factory=lambda: [40.0])  # D [1/s]


@dataclass
class RuckigMotionConfig:
    """Online jerk-limited joint motion through posture targets (ruckig)."""

    targets: list[list[float]] = field(default_factory=list)  # posture targets [rad]
    segment_duration: float = 3.0  # time each target is commanded before the next [s]
    velocity_scale: float = 0.5  # fraction of the model's joint velocity limits
    max_acceleration: float = 2.0  # [rad/s²]
    max_jerk: float = 10.0  # [rad/s³]
    period: float = 1e-3  # ruckig control period [s]


@dataclass
class LoggerConfig:
    """Recording of the run."""

    rerun: bool = True  # write a .rrd recording (when an output folder is given)
    rerun_period: float = 1.0 / 30.0  # [s]
    rerun_mode: str = "file"  # "file": write recording.rrd; "viewer": stream to a rerun viewer
    rerun_viewer_url: str = ""  # gRPC url of a running viewer ("" = spawn one), viewer mode only
    signal_period: float = 1e-3  # sampling of the logged signals for metrics/plots [s]

    def rerun_options(self) -> dict:
        """The ``period``/``mode``/``viewer_url`` keyword arguments of ``AddRerunLogger``."""
        return {
            "period": self.rerun_period,
            "mode": self.rerun_mode,
            "viewer_url": self.rerun_viewer_url or None,
        }


@dataclass
class SensorNoiseConfig:
    """Gaussian noise on the joint encoders the controller/estimator reads (seeded)."""

    position_std: float = 0.0  # σ of each joint position [rad]; 0 = exact
    velocity_std: float = 0.0  # σ of each joint velocity [rad/s]; 0 = exact
    period: float = 0.0  # sensor sampling period [s]; 0 = the plant step
    seed: int = 0  # noise seed (same seed, same noise)


@dataclass
class JointMotionScenario:
    """Scenario schema of ``lwr_joint_motion`` (and any fixed-base model's joint motion)."""

    model: str = "lwr"  # a registered model name
    duration: float = 12.0  # [s]
    time_step: float = 1e-3  # plant time step [s]; 0 = continuous
    initial_q: list[float] = field(default_factory=list)  # [rad]; empty = model default
    controller: JointPdConfig = field(default_factory=JointPdConfig)
    motion: RuckigMotionConfig = field(default_factory=RuckigMotionConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    linearize_target: int = -1  # which posture target is the equilibrium for `primo linearize`
    seed: int = 0  # random seed (unused by this deterministic scenario, kept for batch runs)


def _initial_q(scenario: JointMotionScenario, model) -> np.ndarray:
    q0 = np.asarray(scenario.initial_q, dtype=float) if scenario.initial_q else model.default_q
    if q0.shape != (model.plant.num_positions(),):
        raise ConfigError(
            f"initial_q must have {model.plant.num_positions()} entries, got {q0.size}",
            key="initial_q",
            value=scenario.initial_q,
        )
    return q0


def _targets(scenario: JointMotionScenario, nq: int) -> np.ndarray:
    targets = np.asarray(scenario.motion.targets, dtype=float)
    if targets.ndim != 2 or targets.shape[0] == 0 or targets.shape[1] != nq:
        raise ConfigError(
            f"motion.targets must be a non-empty list of {nq}-vectors",
            key="motion.targets",
            value=scenario.motion.targets,
        )
    return targets


def _check_within_limits(plant, targets: np.ndarray) -> None:
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for k, q in enumerate(targets):
        if np.any(q < lower) or np.any(q > upper):
            raise ConfigError(
                f"motion.targets[{k}] = {q.tolist()} is outside the joint limits",
                key=f"motion.targets[{k}]",
                value=q.tolist(),
            )


def MakeJointMotionDiagram(
    scenario: JointMotionScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
) -> BuiltDiagram:
    """Builds the closed loop of the joint-motion scenario.

    Args:
        scenario: the typed scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: build the continuous, constant-reference loop around the posture target
            ``scenario.linearize_target`` for Drake's ``Linearize`` instead.

    Raises:
        ConfigError: inconsistent scenario values.
        UnknownNameError: unknown model name.
    """
    builder = DiagramBuilder()
    time_step = 0.0 if linearization else scenario.time_step
    sim = models.load(scenario.model, builder=builder, time_step=time_step)
    ctrl_model = models.load(scenario.model)
    plant = sim.plant
    nq = plant.num_positions()
    targets = _targets(scenario, nq)
    _check_within_limits(plant, targets)
    q0 = _initial_q(scenario, sim)

    controller = builder.AddSystem(
        InverseDynamicsPdController(
            ctrl_model.plant, kp=scenario.controller.kp, kd=scenario.controller.kd
        )
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())

    loggers = {}
    if linearization:
        q_eq = targets[scenario.linearize_target]
        reference = {
            "position": builder.AddSystem(ConstantVectorSource(q_eq)),
            "velocity": builder.AddSystem(ConstantVectorSource(np.zeros(nq))),
            "acceleration": builder.AddSystem(ConstantVectorSource(np.zeros(nq))),
        }
        for name, source in reference.items():
            source.set_name(f"{name}_reference")
            Connect(builder, source.get_output_port(), controller.GetInputPort(f"{name}_desired"))
        equilibrium = np.concatenate([q_eq, np.zeros(plant.num_velocities())])
    else:
        from primo.systems.sources.trajectories import RuckigTrajectorySource  # float-only source

        motion = scenario.motion
        v_max = motion.velocity_scale * plant.GetVelocityUpperLimits()
        # Target k is commanded from k·segment_duration on (ruckig's own schedule mode).
        schedule = [(k * motion.segment_duration, q) for k, q in enumerate(targets)]
        ruckig = builder.AddSystem(
            RuckigTrajectorySource(
                nq,
                max_velocity=v_max,
                max_acceleration=np.full(nq, motion.max_acceleration),
                max_jerk=np.full(nq, motion.max_jerk),
                dt=motion.period,
                initial_position=q0,
                targets=schedule,
            )
        )
        ruckig.set_name("ruckig")
        for name in ("position", "velocity", "acceleration"):
            Connect(builder, ruckig.GetOutputPort(name), controller.GetInputPort(f"{name}_desired"))
        period = scenario.logger.signal_period
        loggers["state"] = LogVectorOutput(plant.get_state_output_port(), builder, period)
        loggers["torque"] = LogVectorOutput(controller.get_torque_output_port(), builder, period)
        loggers["position_desired"] = LogVectorOutput(
            ruckig.GetOutputPort("position"), builder, period
        )
        if rerun_path is not None and scenario.logger.rerun:
            from primo.systems.recording.rerun_logger import AddRerunLogger

            rerun = AddRerunLogger(
                builder,
                plant,
                sim.scene_graph,
                path=rerun_path,
                extra_ports={"position_desired": nq},
                **scenario.logger.rerun_options(),
            )
            Connect(builder, controller.get_torque_output_port(), rerun.GetInputPort("torque"))
            Connect(
                builder, ruckig.GetOutputPort("position"), rerun.GetInputPort("position_desired")
            )
            loggers["rerun"] = rerun
        equilibrium = None

    diagram = builder.Build()
    diagram.set_name("lwr_joint_motion")
    return BuiltDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0 if not linearization else None,
        equilibrium=equilibrium,
        info={"targets": targets, "segment_duration": scenario.motion.segment_duration},
    )


def joint_motion_metrics(built, scenario, root_context) -> dict:
    """Tracking and settling errors of a joint-motion run.

    - ``tracking_error_max``/``_rms``: ‖q_des(t) − q(t)‖_∞ over the run [rad] (q_des: ruckig).
    - ``settled_error_max``: the largest |q − q_target| over the last 0.5 s of every segment,
      i.e. after the motion has settled [rad]; the demo's acceptance number (< 1e-3 rad).
    - ``final_error``: ‖q(T) − last target‖_∞ [rad].
    - ``torque_peak`` [N·m] and ``torque_rms`` per joint.
    """
    nq = built.plant.num_positions()
    t, x = log_arrays(built, "state", root_context)
    _, q_des = log_arrays(built, "position_desired", root_context)
    _, u = log_arrays(built, "torque", root_context)
    q = x[:nq]
    n = min(q.shape[1], q_des.shape[1])
    tracking = np.max(np.abs(q_des[:, :n] - q[:, :n]), axis=0)
    targets = built.info["targets"]
    segment = built.info["segment_duration"]
    settled = []
    for k, target in enumerate(targets):
        end = min((k + 1) * segment, t[-1])
        window = (t >= end - 0.5) & (t <= end)
        if np.any(window) and end - 0.5 >= k * segment:
            settled.append(float(np.max(np.abs(q[:, window] - target[:, None]))))
    metrics = Metrics(
        {
            "duration": float(t[-1]),
            "tracking_error_max": float(tracking.max()),
            "tracking_error_rms": float(np.sqrt(np.mean(tracking**2))),
            "settled_error_per_target": settled,
        }
    )
    metrics.window(
        "settled_error_max",
        settled,
        np.max,
        f"a segment of ≥ 0.5 s (motion.segment_duration = {segment:g} s, run {t[-1]:g} s)",
    )
    metrics.update(
        {
            "final_error": float(np.max(np.abs(q[:, -1] - targets[-1]))),
            "torque_peak": np.max(np.abs(u), axis=1).tolist(),
            "torque_rms": np.sqrt(np.mean(u**2, axis=1)).tolist(),
        }
    )
    return metrics


#: How :func:`joint_motion_metrics` are compared (primo.diagrams.metric_spec).
JOINT_MOTION_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("tracking_error_*", "rad", "higher", "‖q_des − q‖∞ (ruckig reference)"),
    MetricSpec("settled_error_max", "rad", "higher", "|q − q_target| after each segment"),
    MetricSpec("final_error", "rad", "higher", "‖q(T) − last target‖∞"),
)


def plot_joint_motion(built, scenario, root_context, out_dir: Path) -> list[Path]:
    """Joint positions vs ruckig references, tracking error and torques of a joint-motion run."""
    nq = built.plant.num_positions()
    t, x = log_arrays(built, "state", root_context)
    t_ref, q_des = log_arrays(built, "position_desired", root_context)
    _, u = log_arrays(built, "torque", root_context)
    n = min(x.shape[1], q_des.shape[1])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for j in range(nq):
        (line,) = axes[0].plot(t, x[j], label=f"q{j + 1}")
        axes[0].plot(t_ref, q_des[j], "--", color=line.get_color(), linewidth=0.8)
    axes[0].set_ylabel("q [rad] (dashed: ruckig)")
    axes[0].legend(ncol=nq, fontsize=7)
    error = np.max(np.abs(q_des[:, :n] - x[:nq, :n]), axis=0)
    axes[1].semilogy(t[:n], np.maximum(error, 1e-12))
    axes[1].set_ylabel("‖q_des − q‖∞ [rad]")
    for j in range(u.shape[0]):
        axes[2].plot(t[: u.shape[1]], u[j], label=f"τ{j + 1}")
    axes[2].set_ylabel("τ [N·m]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"{built.diagram.get_name()}: inverse-dynamics PD (eq. 2.12)")
    fig.tight_layout()
    path = Path(out_dir) / "joint_motion.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _scenarios():
    from primo.diagrams.registry import ScenarioEntry

    return {
        "lwr_joint_motion": ScenarioEntry(
            schema=JointMotionScenario,
            filename="lwr_joint_motion.yaml",
            build=MakeJointMotionDiagram,
            metrics=joint_motion_metrics,
            metric_specs=JOINT_MOTION_METRIC_SPECS,
            plots=plot_joint_motion,
            description="LWR follows ruckig joint motion through posture targets (eq. 2.12 PD)",
        ),
    }


SCENARIOS = _scenarios()
