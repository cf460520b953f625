"""Benchmark against a peer: primo's controller ticks vs TSID's, same models and states.

``primo bench peers`` times, in one process and on the same seeded random states, one tick of
a primo controller and one tick of the TSID (Del Prete et al., github.com/stack-of-tasks/tsid,
1.7.1 with its eiquadprog solver) formulation that solves the same control problem:

- ``lwr_ee_posture``: the LWR with the end-effector position task above a joint posture task.
  primo: :data:`primo.systems.controllers.dynghc.controller.DynGhcController`, strict Ψ (posture in
  the nullspace of the
  end effector), W = M⁻¹ (eq. 4.26). TSID: ``InverseDynamicsFormulationAccForce`` with a
  ``TaskSE3Equality`` on ``ee`` masked to its position, at priority level 0 (an equality
  constraint of the QP: the strict level TSID offers, it has just two, constraints and one
  weighted cost) and a ``TaskJointPosture`` at level 1 (weight 1e-3, the only cost).
- ``lwr_ee_posture_weighted``: the same TSID tasks in TSID's usual weighted form, both at
  level 1, end effector weight 1, posture 1e-3 (primo's tick is the same as above, timed again).
- ``lwr_joint_pd``: the eq. 2.12 joint PD
  (:data:`primo.systems.controllers.joint_pd.InverseDynamicsPdController`,
  as in ``primo bench controller``) vs TSID with only the posture task (weight 1) at the same
  gains and reference: for a fixed-base, fully actuated arm both give τ = M (q̈_d + K e + D ė) + h,
  reported as ``max_torque_difference_Nm`` over 20 states (≈ 5e-6 N·m of ≈ 180 N·m: TSID adds a
  fixed ≈ 1e-8 I to its QP Hessian, so the difference scales as 1/weight; tested at weight 1e6).
- ``anymal_standing``: ANYmal B standing on 4 point feet with a 6-D torso task. primo: the
  PIDC tick of ``anymal_circle`` (eq. 5.7, torso pose impedance eq. 5.17, desired contact forces
  from the normal heuristic; its scenario configuration). TSID: ``TaskSE3Equality`` on ``base``
  (weight 1, the scenario's K, D), ``TaskJointPosture`` (weight 1e-3, the standing posture), 4
  ``ContactPoint`` at the foot sphere centres with friction cones (μ = 0.8, world frame,
  ``useLocalFrame(False)``, normal force ≥ 0, force regularization toward m g / 4 per foot,
  weight 1e-5) as rigid contacts (level 0). States: the standing pose with random joint
  velocities, as :mod:`primo.analysis.bench.anymal` times the PIDC tick; Drake's floating-base state
  is converted to pinocchio's (:func:`drake_to_pinocchio_state`, tested: the same feet and torso
  velocity). ``tsid_support_force_N`` (Σ f_z at the standing state) against ``weight_N`` shows
  TSID's problem is the standing one. The two controllers are not expected to give the same
  torques (different force distributions; primo's are in Drake's joint order LF, RF, LH, RH,
  TSID's in pinocchio's LF, LH, RF, RH).

One tick: primo = ``FixValue`` of the new state on the controller's ``state`` port + ``Eval`` of
``torque`` (:func:`primo.analysis.bench.timing.time_controller_ticks`; ``ratio``), and the same
with the new state written into the port's one fixed value (:func:`primo_tick` with
``in_place``: ``ratio_in_place``, what a loop that keeps its context pays); TSID =
``computeProblemData(t, q, v)``
+ ``SolverHQuadProgFast.solve`` + ``getActuatorForces``. Both run on their own model: primo on
the Drake plant of ``primo.models.load``, TSID on pinocchio's model of the same robot (the LWR from
:func:`primo.models.lwr_urdf.lwr_urdf`, whose M and h equal the Drake plant's to round-off, tested;
ANYmal from the URDF of the same ``example-robot-data`` package, which primo loads with one
1e-6 kg placeholder inertia repaired, :mod:`primo.models.anymal`). The ticks run in interleaved
blocks (primo, TSID, TSID, primo, ...) after a warm-up, timed with ``time.perf_counter_ns``;
the medians are over all timed ticks and ``ratio`` = primo median / TSID median. The caller
sets ``OPENBLAS_NUM_THREADS=1`` (``primo bench`` does; this module sets it on import as a
fallback, like :mod:`primo.analysis.bench.anymal`). A benchmark, never a timed assertion in a test.

TSID and pinocchio are optional (``pip install -e '.[peers]'``); without them
:func:`run_bench_peers` raises ImportError, which ``primo bench`` reports as skipped.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


import numpy as np  # noqa: E402

from primo import models
from primo.analysis.bench.timing import compare, compare_in_place, primo_tick, time_interleaved
from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.toppra.build import PSI_EE_ABOVE_POSTURE
from primo.diagrams.toppra.schema import DynGhcTrackingConfig
from primo.models import anymal
from primo.models.lwr import LWR_DEFAULT_Q
from primo.models.lwr_urdf import lwr_urdf
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.joint_pd import InverseDynamicsPdController

INSTALL_HINT = "pip install -e '.[peers]'"
EE_WEIGHT = 1.0  # TSID weight of the end-effector task (weighted variant)
POSTURE_WEIGHT = 1e-3  # TSID weight of the posture task next to a motion task
FORCE_REGULARIZATION_WEIGHT = 1e-5  # TSID weight of ‖f − f_ref‖² per contact
CONTACT_MIN_FORCE = 0.0  # [N] TSID contact normal force bounds
CONTACT_MAX_FORCE = 1000.0  # [N]
CONTACT_GAIN = 10.0  # TSID contact motion task Kp [1/s²] (Kd = 2 √Kp)
GRAVITY = 9.81  # [m/s²] pinocchio's default (URDF models), as Drake's


def import_peers():
    """``(pinocchio, tsid)``: TSID's Python bindings (``tsid.tsid_pywrap``) and pinocchio.

    Raises:
        ImportError: TSID or pinocchio is not installed (names ``pip install -e '.[peers]'``).
    """
    try:
        import pinocchio
        from tsid import tsid_pywrap
    except ImportError as error:
        raise ImportError(
            f"primo bench peers needs TSID 1.7.1 and pinocchio: {INSTALL_HINT} ({error})"
        ) from error
    return pinocchio, tsid_pywrap


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def _race(primo, in_place, peer, states, q, v, repeats: int, *, blocks: int, warmup: int) -> dict:
    """Times primo's two ticks on ``states[k]`` against the peer's on ``(q[k], v[k])``."""
    times = time_interleaved(
        {
            "primo": lambda k: primo(states[k]),
            "in_place": lambda k: in_place(states[k]),
            "tsid": lambda k: peer.tick(q[k], v[k]),
        },
        repeats,
        blocks=blocks,
        warmup=warmup,
    )
    return {
        **compare(times["primo"], times["tsid"]),
        **compare_in_place(times["in_place"], times["tsid"]),
    }


# --------------------------------------------------------------------------------------------
# TSID formulations
# --------------------------------------------------------------------------------------------


class TsidController:
    """A TSID formulation with its solver; :meth:`tick` is one control step.

    TSID's Python objects wrap C++ objects that hold references to each other (tasks to the
    robot, the formulation to tasks and contacts): every one is kept alive in :attr:`keep`,
    otherwise the formulation would read freed memory.

    Attributes:
        robot: the ``tsid.RobotWrapper``.
        formulation: the ``InverseDynamicsFormulationAccForce``.
        solver: the ``SolverHQuadProgFast``.
        keep: every TSID object the formulation refers to.
        tasks: a description of the task set.
    """

    def __init__(self, tsid, robot, name: str):
        self.tsid = tsid
        self.robot = robot
        self.formulation = tsid.InverseDynamicsFormulationAccForce(name, robot, False)
        self.keep: list = [robot]
        self.tasks: list[str] = []
        self.solver = None

    def add_motion_task(self, task, weight: float, level: int, description: str) -> None:
        """Adds a motion task (level 0 ``L0``: equality constraint, 1: cost of weight ``w``)."""
        self.keep.append(task)
        self.formulation.addMotionTask(task, weight, level, 0.0)
        self.tasks.append(f"{description} L0" if level == 0 else f"{description} w={weight:g}")

    def finish(self, q: np.ndarray, v: np.ndarray) -> None:
        """Creates and sizes the solver (after all tasks and contacts are added)."""
        self.formulation.computeProblemData(0.0, q, v)
        self.solver = self.tsid.SolverHQuadProgFast("eiquadprog")
        self.solver.resize(self.formulation.nVar, self.formulation.nEq, self.formulation.nIn)
        self.keep.append(self.solver)

    def tick(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> np.ndarray:
        """One control step at (q, v): problem data, QP solve, actuator torques [N·m]."""
        problem = self.formulation.computeProblemData(t, q, v)
        return self.formulation.getActuatorForces(self.solver.solve(problem))

    def check(self, q, v, count: int = 20):
        """The QP solution at the first ``count`` states (q[k], v[k]), checked to be solved.

        Raises:
            RuntimeError: a QP status ≠ 0 (the timed ticks would not be solutions).
        """
        for k in range(min(count, len(q))):
            solution = self.solver.solve(self.formulation.computeProblemData(0.0, q[k], v[k]))
            if solution.status != 0:
                raise RuntimeError(f"TSID QP failed at state {k} with status {solution.status}")
        return solution


def _sample(tsid, position, velocity, acceleration):
    sample = tsid.TrajectorySample(len(position), len(velocity))
    sample.value(np.asarray(position, float))
    sample.derivative(np.asarray(velocity, float))
    sample.second_derivative(np.asarray(acceleration, float))
    return sample


def _gains(value, n: int) -> np.ndarray:
    gain = np.asarray(value, dtype=float).reshape(-1)
    return np.full(n, gain[0]) if gain.size == 1 else gain


def tsid_lwr(
    *,
    ee: tuple[float, float, np.ndarray] | None,
    posture: tuple,
    ee_level: int = 0,
    posture_weight: float = POSTURE_WEIGHT,
    q0: np.ndarray,
) -> TsidController:
    """TSID on the LWR URDF (fixed base): optional ee position task, posture task.

    Args:
        ee: ``(kp, kd, p_desired)`` of the ee position task (``None``: no ee task).
        posture: ``(kp, kd, q_desired, v_desired, a_desired)`` of the posture task.
        ee_level: the ee task's TSID level (0: constraint, 1: weight :data:`EE_WEIGHT`).
        posture_weight: weight of the posture task (level 1).
        q0: a configuration to size the solver.
    """
    pin, tsid = import_peers()

    model = pin.buildModelFromXML(lwr_urdf())
    robot = tsid.RobotWrapper(model, tsid.FIXED_BASE_SYSTEM, False)
    controller = TsidController(tsid, robot, "lwr")
    nv = robot.nv
    if ee is not None:
        kp, kd, p_desired = ee
        task = tsid.TaskSE3Equality("ee", robot, "ee")
        task.setKp(_gains(kp, 6))
        task.setKd(_gains(kd, 6))
        task.setMask(np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))  # position only
        task.useLocalFrame(False)  # errors and gains along world axes, as primo's task
        trajectory = tsid.TrajectorySE3Constant("ee_reference", pin.SE3(np.eye(3), p_desired))
        reference = trajectory.computeNext()
        task.setReference(reference)
        controller.keep += [trajectory, reference]
        controller.add_motion_task(task, EE_WEIGHT, ee_level, "ee pos (SE3 mask xyz)")
    kp, kd, q_desired, v_desired, a_desired = posture
    task = tsid.TaskJointPosture("posture", robot)
    task.setKp(_gains(kp, nv))
    task.setKd(_gains(kd, nv))
    reference = _sample(tsid, q_desired, v_desired, a_desired)
    task.setReference(reference)
    controller.keep.append(reference)
    controller.add_motion_task(task, posture_weight, 1, "posture")
    controller.finish(q0, np.zeros(nv))
    return controller


# --------------------------------------------------------------------------------------------
# The LWR cases
# --------------------------------------------------------------------------------------------


def lwr_states(count: int, seed: int = 0) -> np.ndarray:
    """``count`` random LWR states [q; v]: q = default + N(0, 0.3²) [rad], v ~ N(0, 0.5²)."""
    rng = np.random.default_rng(seed)
    q = np.asarray(LWR_DEFAULT_Q) + 0.3 * rng.normal(size=(count, 7))
    return np.hstack([q, 0.5 * rng.normal(size=(count, 7))])


def bench_lwr_ee_posture(repeats: int, blocks: int, warmup: int, seed: int = 0) -> dict:
    """Cases ``lwr_ee_posture`` (ee task a TSID constraint) and ``..._weighted`` (module doc)."""
    gains = DynGhcTrackingConfig()
    lwr = models.load("lwr")
    plant = lwr.plant
    q_posture = np.asarray(LWR_DEFAULT_Q, dtype=float)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q_posture + 0.1)
    p_desired = lwr.frame("ee").CalcPoseInWorld(plant_context).translation().copy()  # [m]
    specs = [
        TaskSpec("ee", kind="position", frame="ee", kp=gains.kp_ee, kd=gains.kd_ee),
        TaskSpec("posture", kind="posture", kp=gains.kp_posture, kd=gains.kd_posture),
    ]
    controller = DynGhcController(plant, specs, PSI_EE_ABOVE_POSTURE, "inverse_inertia")
    context = controller.CreateDefaultContext()
    fixed = {
        "ee.position_desired": p_desired,
        "ee.velocity_desired": np.zeros(3),
        "ee.acceleration_desired": np.zeros(3),
        "posture.position_desired": q_posture,
        "posture.velocity_desired": np.zeros(7),
        "posture.acceleration_desired": np.zeros(7),
    }
    for name, value in fixed.items():
        controller.GetInputPort(name).FixValue(context, value)
    ee = (gains.kp_ee, gains.kd_ee, p_desired)
    posture = (gains.kp_posture, gains.kd_posture, q_posture, np.zeros(7), np.zeros(7))
    strict = tsid_lwr(ee=ee, posture=posture, ee_level=0, q0=q_posture)
    weighted = tsid_lwr(ee=ee, posture=posture, ee_level=1, q0=q_posture)
    states = lwr_states(repeats, seed)
    q, v = np.ascontiguousarray(states[:, :7]), np.ascontiguousarray(states[:, 7:])
    strict.check(q, v)
    weighted.check(q, v)
    primo = primo_tick(controller, context)
    in_place = primo_tick(controller, context, in_place=True)
    times = time_interleaved(
        {
            "primo": lambda k: primo(states[k]),
            "in_place": lambda k: in_place(states[k]),
            "strict": lambda k: strict.tick(q[k], v[k]),
            "weighted": lambda k: weighted.tick(q[k], v[k]),
        },
        repeats,
        blocks=blocks,
        warmup=warmup,
    )
    primo_tasks = "ee pos > posture: DynGHC, strict Psi, W = M^-1"
    return {
        "lwr_ee_posture": {
            **compare(times["primo"], times["strict"]),
            **compare_in_place(times["in_place"], times["strict"]),
            "primo_tasks": primo_tasks,
            "tsid_tasks": " + ".join(strict.tasks),
        },
        "lwr_ee_posture_weighted": {
            **compare(times["primo"], times["weighted"]),
            **compare_in_place(times["in_place"], times["weighted"]),
            "primo_tasks": primo_tasks,
            "tsid_tasks": " + ".join(weighted.tasks),
        },
    }


def bench_lwr_joint_pd(repeats: int, blocks: int, warmup: int, seed: int = 0) -> dict:
    """Case ``lwr_joint_pd``: eq. 2.12 vs TSID's posture task alone (module docstring)."""
    scenario = load_scenario("lwr_joint_motion")
    kp, kd = scenario.controller.kp, scenario.controller.kd
    plant = models.load(scenario.model).plant
    controller = InverseDynamicsPdController(plant, kp=kp, kd=kd)
    context = controller.CreateDefaultContext()
    rng = np.random.default_rng(seed + 1)
    reference = {
        "position_desired": rng.normal(scale=0.5, size=7),
        "velocity_desired": rng.normal(scale=0.5, size=7),
        "acceleration_desired": rng.normal(scale=0.5, size=7),
    }
    for name, value in reference.items():
        controller.GetInputPort(name).FixValue(context, value)
    posture = (kp, kd, *reference.values())
    peer = tsid_lwr(ee=None, posture=posture, posture_weight=1.0, q0=reference["position_desired"])
    states = lwr_states(repeats, seed)
    q, v = np.ascontiguousarray(states[:, :7]), np.ascontiguousarray(states[:, 7:])
    peer.check(q, v)
    primo = primo_tick(controller, context)
    in_place = primo_tick(controller, context, in_place=True)
    difference = max(
        float(np.max(np.abs(np.asarray(primo(states[k])) - peer.tick(q[k], v[k]))))
        for k in range(min(repeats, 20))
    )
    return {
        **_race(primo, in_place, peer, states, q, v, repeats, blocks=blocks, warmup=warmup),
        "max_torque_difference_Nm": difference,
        "primo_tasks": "joint PD eq. 2.12",
        "tsid_tasks": " + ".join(peer.tasks),
    }


# --------------------------------------------------------------------------------------------
# ANYmal
# --------------------------------------------------------------------------------------------


def drake_to_pinocchio_state(plant, pin_model, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) in pinocchio's free-flyer convention of a Drake floating-base state x = [q; v].

    Drake: q = [quaternion wxyz, p_WB, joints], v = [ω_WB, v_WB (world frame), joints];
    pinocchio: q = [p_WB, quaternion xyzw, joints], v = [v_B, ω_B (body frame), joints], the
    joints mapped by name (the two parsers may order the legs differently).
    """
    from pydrake.common.eigen_geometry import Quaternion

    q_drake, v_drake = x[: plant.num_positions()], x[plant.num_positions() :]
    q = np.empty(pin_model.nq)
    v = np.empty(pin_model.nv)
    wxyz = q_drake[:4] / np.linalg.norm(q_drake[:4])
    R_WB = Quaternion(wxyz).rotation()
    q[:3], q[3:7] = q_drake[4:7], np.r_[wxyz[1:], wxyz[0]]
    v[:3], v[3:6] = R_WB.T @ v_drake[3:6], R_WB.T @ v_drake[:3]
    for name in _joint_names(pin_model):
        joint = plant.GetJointByName(name)
        pin_id = pin_model.getJointId(name)
        q[pin_model.idx_qs[pin_id]] = q_drake[joint.position_start()]
        v[pin_model.idx_vs[pin_id]] = v_drake[joint.velocity_start()]
    return q, v


def _joint_names(pin_model) -> list[str]:
    return [pin_model.names[i] for i in range(2, pin_model.njoints)]  # after universe, root


def primo_anymal(scenario_name: str = "anymal_circle"):
    """The scenario's PIDC on its own context with the diagram's inputs fixed, and x0.

    Returns ``(controller, context, plant, x0, scenario)``: every controller input but
    ``state`` is fixed to the value the scenario's diagram feeds it at t = 0 (torso reference,
    orientation, desired contact forces), x0 the scenario's initial (standing) plant state.
    """
    scenario = load_scenario(scenario_name)
    built = get_scenario(scenario_name).build(scenario)
    root = built.diagram.CreateDefaultContext()
    built.set_initial_state(root)
    plant, controller = built.plant, built.controller
    x0 = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root)).copy()
    in_diagram = controller.GetMyContextFromRoot(root)
    context = controller.CreateDefaultContext()
    context.SetTimeStateAndParametersFrom(in_diagram)
    state_port = controller.get_state_input_port()
    for i in range(controller.num_input_ports()):
        port = controller.get_input_port(i)
        if port.get_index() != state_port.get_index() and port.HasValue(in_diagram):
            port.FixValue(context, np.array(port.Eval(in_diagram), dtype=float))
    return controller, context, plant, x0, scenario


def tsid_anymal(scenario, plant, x0: np.ndarray) -> tuple[TsidController, object]:
    """TSID standing formulation of ANYmal (module docstring) at the state x0 (Drake order)."""
    pin, tsid = import_peers()

    model = pin.buildModelFromUrdf(str(anymal.urdf_path()), pin.JointModelFreeFlyer())
    offset = pin.SE3(np.eye(3), np.asarray(anymal.FOOT_SPHERE_OFFSET, dtype=float))
    for leg in anymal.LEGS:  # the foot sphere centres (primo's point contacts)
        parent = model.getFrameId(f"{leg}_FOOT")
        frame = model.frames[parent]
        model.addFrame(
            pin.Frame(
                f"{leg}_FOOT_center",
                frame.parentJoint,
                parent,
                frame.placement * offset,
                pin.FrameType.OP_FRAME,
            )
        )
    robot = tsid.RobotWrapper(model, tsid.FLOATING_BASE_SYSTEM, False)
    controller = TsidController(tsid, robot, "anymal")
    q0, v0 = drake_to_pinocchio_state(plant, model, x0)
    formulation = controller.formulation
    # The references from pinocchio directly: formulation.data() is a copy in Python.
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)

    def pose(frame: str):
        return pin.SE3(data.oMf[model.getFrameId(frame)])

    c = scenario.controller
    mass = float(sum(inertia.mass for inertia in model.inertias))  # [kg]
    normal = np.array([0.0, 0.0, 1.0])
    for leg in anymal.LEGS:
        contact = tsid.ContactPoint(
            f"contact_{leg}",
            robot,
            f"{leg}_FOOT_center",
            normal,
            scenario.mu,
            CONTACT_MIN_FORCE,
            CONTACT_MAX_FORCE,
        )
        contact.useLocalFrame(False)
        contact.setKp(CONTACT_GAIN * np.ones(3))
        contact.setKd(2.0 * np.sqrt(CONTACT_GAIN) * np.ones(3))
        contact.setReference(pose(f"{leg}_FOOT_center"))
        contact.setForceReference(np.array([0.0, 0.0, mass * GRAVITY / len(anymal.LEGS)]))
        formulation.addRigidContact(contact, FORCE_REGULARIZATION_WEIGHT, 1.0, 0)
        controller.keep.append(contact)
    controller.tasks.append(f"4 ContactPoint mu={scenario.mu:g} L0")
    base = tsid.TaskSE3Equality("base", robot, "base")
    base.setKp(np.r_[c.kp])
    base.setKd(np.r_[c.kd])
    base.useLocalFrame(False)
    trajectory = tsid.TrajectorySE3Constant("base_reference", pose("base"))
    reference = trajectory.computeNext()
    base.setReference(reference)
    controller.keep += [trajectory, reference]
    controller.add_motion_task(base, 1.0, 1, "base SE3")
    posture = tsid.TaskJointPosture("posture", robot)
    na = robot.na
    posture.setKp(10.0 * np.ones(na))
    posture.setKd(2.0 * np.sqrt(10.0) * np.ones(na))
    posture_reference = _sample(tsid, q0[7:], np.zeros(na), np.zeros(na))
    posture.setReference(posture_reference)
    controller.keep.append(posture_reference)
    controller.add_motion_task(posture, POSTURE_WEIGHT, 1, "posture")
    controller.finish(q0, v0)
    return controller, model


def anymal_states(plant, x0: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """Standing states x0 with joint velocities + N(0, 0.05²) rad/s (as in bench.anymal).

    The torso and joint positions stay at the standing pose, the torso at rest: larger
    perturbations ask TSID for torso accelerations its friction cones cannot give (the QP
    then works in another active set), which would time a different problem.
    """
    rng = np.random.default_rng(seed)
    nq, nv = plant.num_positions(), plant.num_velocities()
    states = np.repeat(x0[None, :], count, axis=0)
    states[:, nq + 6 :] += 0.05 * rng.normal(size=(count, nv - 6))
    return states


def bench_anymal_standing(repeats: int, blocks: int, warmup: int, seed: int = 0) -> dict:
    """Case ``anymal_standing``: PIDC of ``anymal_circle`` vs TSID (module docstring)."""
    controller, context, plant, x0, scenario = primo_anymal()
    peer, model = tsid_anymal(scenario, plant, x0)
    states = anymal_states(plant, x0, repeats, seed)
    converted = [drake_to_pinocchio_state(plant, model, x) for x in states]
    q = [np.ascontiguousarray(qv[0]) for qv in converted]
    v = [np.ascontiguousarray(qv[1]) for qv in converted]
    peer.check(q, v)
    # TSID carries the robot's weight on the 4 feet at the standing state (a sanity check).
    q0, v0 = drake_to_pinocchio_state(plant, model, x0)
    standing = peer.check([q0], [v0], count=1)
    forces = peer.formulation.getContactForces(standing).reshape(-1, 3)  # [N]
    weight = float(sum(inertia.mass for inertia in model.inertias)) * GRAVITY  # [N]
    primo = primo_tick(controller, context)
    in_place = primo_tick(controller, context, in_place=True)
    return {
        **_race(primo, in_place, peer, states, q, v, repeats, blocks=blocks, warmup=warmup),
        "tsid_support_force_N": float(forces[:, 2].sum()),
        "weight_N": weight,
        "primo_tasks": "PIDC eq. 5.7: base pose (6-D), 4 point feet",
        "tsid_tasks": " + ".join(peer.tasks),
    }


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def run_bench_peers(
    repeats: int = 3000, *, blocks: int = 10, warmup: int = 300, seed: int = 0
) -> dict:
    """Runs the cases (module docstring) and prints one line per case.

    Args:
        repeats: timed ticks per controller and case (the seeded random states).
        blocks: interleaved blocks the ticks are split into.
        warmup: untimed ticks per controller first (numba kernels load or compile here).
        seed: the random states' seed.

    Returns:
        ``{case: {primo_median_us, tsid_median_us, ratio, primo_p90_us, tsid_p90_us,
        primo_in_place_median_us, ratio_in_place, primo_tasks, tsid_tasks}, ..., "versions",
        "ticks", "openblas_threads"}``; the task sets are short labels (``L0``: a TSID level-0
        constraint, ``w=``: a level-1 weight).

    Raises:
        ImportError: TSID or pinocchio is not installed (``pip install -e '.[peers]'``).
    """
    pin, tsid = import_peers()
    from importlib.metadata import version

    results = {}
    results.update(bench_lwr_ee_posture(repeats, blocks, warmup, seed))
    results["lwr_joint_pd"] = bench_lwr_joint_pd(repeats, blocks, warmup, seed)
    results["anymal_standing"] = bench_anymal_standing(repeats, blocks, warmup, seed)
    for case, result in results.items():
        print(
            f"{case}: primo {result['primo_median_us']:.4g} µs, TSID "
            f"{result['tsid_median_us']:.4g} µs, primo/TSID {result['ratio']:.4g}; in place "
            f"{result['primo_in_place_median_us']:.4g} µs, {result['ratio_in_place']:.4g}"
        )
    results["versions"] = f"tsid {version('tsid')}, pinocchio {pin.__version__}"
    results["ticks"] = repeats  # timed ticks per controller and case
    results["openblas_threads"] = os.environ.get("OPENBLAS_NUM_THREADS")
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(run_bench_peers(), indent=1))
