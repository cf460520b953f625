"""The metrics of the ch. 5 experiments (wiping, hand, the hand re-grasp) and their specs."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw
from pydrake.multibody.tree import JacobianWrtVariable

from primo.diagrams.contact.build import HandBuilt
from primo.diagrams.contact.build_wiping import MakeWipingDiagram, WipingBuilt
from primo.diagrams.contact.control import FINGERTIP_POINT
from primo.diagrams.contact.regrasp import FINGERS, HandRegraspBuilt, MakeHandRegraspDiagram
from primo.diagrams.contact.schema import (
    ContactScenario,
    HandRegraspScenario,
    HandScenario,
    WipingScenario,
)
from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms
from primo.diagrams.simulate import SimulateBuilt


def wiping_signals(built: WipingBuilt, root_context, skip: float) -> Metrics:
    """Contact force, tracking error and mean |τ| of one wiping run (after ``skip`` s).

    ``contact_force_error_max`` [N] is max |f_n − f_ref| over the samples after ``skip``, f_n
    the simulated normal force (the meter's f_z) and f_ref(t) the desired force (its ramp,
    :meth:`~primo.systems.sources.normal_force_command.NormalForceCommand.reference`;
    ``wiping.force`` after the ramp), the success measure of a fault study ("within ±0.5 N of
    5 N after the transient"); ``_50ms`` is the same of the 50 ms running mean (the per-sample
    force carries the lagged contact's step-to-step noise).

    Returns a :class:`primo.diagrams.signals.Metrics`: each number is None, with the reason,
    when the run ended before ``skip``.
    """
    t, force = log_arrays(built, "contact_force_sim", root_context)
    _, error = log_arrays(built, "task_error", root_context)
    _, u = log_arrays(built, "torque", root_context)
    keep = t >= skip
    needs = f"samples after wiping.skip = {skip:g} s"
    fz = force[2, keep]
    window = max(1, int(round(0.05 / max(t[1] - t[0], 1e-9)))) if t.size > 1 else 1
    smooth = np.convolve(fz, np.ones(window) / window, mode="valid") if fz.size >= window else fz
    tracking = np.linalg.norm(error[:2, keep], axis=0)
    command = built.force_command
    force_error = fz - np.array([command.reference(tk) for tk in t[keep]])  # f_n − f_ref [N]
    smooth_error = (
        np.convolve(force_error, np.ones(window) / window, mode="valid")
        if force_error.size >= window
        else force_error
    )
    out = Metrics()
    out.window("contact_force_mean", fz, np.mean, needs)  # [N]
    out.window("contact_force_std", fz, np.std, needs)  # [N], per sample (signal_period)
    out.window("contact_force_std_50ms", smooth, np.std, needs)  # [N], of the 50 ms mean
    out.window("contact_force_error_max", np.abs(force_error), np.max, needs)  # [N]
    out.window("contact_force_error_max_50ms", np.abs(smooth_error), np.max, needs)  # [N]
    out.window("tracking_error_rms", tracking, rms, needs)  # [m]
    out.window("tracking_error_max", tracking, np.max, needs)  # [m]
    out.window("orientation_error_max", np.abs(error[2:, keep]).ravel(), np.max, needs)  # [rad]
    out.window("torque_abs_mean", np.abs(u[:, keep]).ravel(), np.mean, needs)  # [N·m]
    return out


def wiping_metrics(built: WipingBuilt, scenario: WipingScenario, root_context) -> Metrics:
    """Sec. 5.1 numbers for the simulated scheme and (``compare_sot``) the other one.

    The other scheme's run is kept in ``built.other_run`` for :func:`plot_wiping`.
    """
    w = scenario.wiping
    scheme = built.scheme
    runs = {scheme: wiping_signals(built, root_context, w.skip)}
    if w.compare_sot:
        other = "sot" if scheme == "pidc" else "pidc"
        built_other = MakeWipingDiagram(scenario, scheme=other)
        simulator, _ = SimulateBuilt(built_other, scenario.duration)
        runs[other] = wiping_signals(built_other, simulator.get_context(), w.skip)
        built.other_run = (built_other, simulator)
    out = Metrics(scheme=scheme)
    for name, signals in runs.items():
        for key, value in signals.items():
            out[f"{name}_{key}"] = value
        out.missing.update({f"{name}_{key}": why for key, why in signals.missing.items()})
    return out


def _fingertips_in_object(built, root_context, stride: int):
    """Per logged sample (every ``stride``-th): the four ``fingertip`` frames' poses X_OF.

    In the object's body frame, from the true simulated state.
    """
    _, x = log_arrays(built, "state", root_context)
    plant = built.plant
    context = plant.CreateDefaultContext()
    frames = [
        plant.GetFrameByName("fingertip", plant.GetModelInstanceByName(f"arm{i}")) for i in range(4)
    ]
    body = plant.GetBodyByName("object")
    for k in range(0, x.shape[1], stride):
        plant.SetPositionsAndVelocities(context, x[:, k])
        X_OW = plant.EvalBodyPoseInWorld(context, body).inverse()
        yield [X_OW.multiply(f.CalcPoseInWorld(context)) for f in frames]


def contact_drift(built: HandBuilt, root_context, stride: int = 10) -> np.ndarray:
    """Largest fingertip-point displacement in the object frame per sample [m].

    Relative to its grasp-time position (true simulated state: slip / rolling).
    """
    point = np.asarray(FINGERTIP_POINT)
    reference, drift = None, []
    for X_OF in _fingertips_in_object(built, root_context, stride):
        p = np.array([X.multiply(point) for X in X_OF])
        if reference is None:
            reference = p
        drift.append(np.linalg.norm(p - reference, axis=1).max())
    return np.array(drift)


def fingertip_rotation(built: HandBuilt, root_context, stride: int = 10) -> np.ndarray:
    """Largest fingertip rotation relative to the object per sample [rad].

    The angle of R_OF(t) R_OF(0)ᵀ (true simulated state), the worst of the four fingertips: a
    point contact rolls (the sphere), the plate's three feet hold the orientation.
    """
    reference, angles = None, []
    for X_OF in _fingertips_in_object(built, root_context, stride):
        R = [X.rotation() for X in X_OF]
        if reference is None:
            reference = R
        angles.append(
            max(Ri.multiply(R0.inverse()).ToAngleAxis().angle() for Ri, R0 in zip(R, reference))
        )
    return np.array(angles)


def _yaw_error(estimated: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Yaw (about world z) of the estimated minus the true object orientation [rad] per sample.

    Columns of ``estimated``/``true`` are poses [p; q_wxyz] (7).
    """

    def yaw(q):
        return RollPitchYaw(Quaternion(q / np.linalg.norm(q))).yaw_angle()

    d = np.array([yaw(e) - yaw(t) for e, t in zip(estimated[3:7].T, true[3:7].T)])
    return (d + np.pi) % (2 * np.pi) - np.pi


def hand_metrics(built: HandBuilt, scenario: HandScenario, root_context) -> Metrics:
    """Tracking, hold, slip/drop and (mass change / push) numbers of a hand run.

    Windowed numbers the run did not reach are None with the reason (``Metrics.missing``).
    """
    m, mc, pu = scenario.motion, scenario.mass_change, scenario.push
    t, ref = log_arrays(built, "reference", root_context)
    _, true = log_arrays(built, "object_true", root_context)
    _, est = log_arrays(built, "object_estimated", root_context)
    _, violation = log_arrays(built, "friction_violation", root_context)
    _, slip = log_arrays(built, "slip", root_context)
    _, margin = log_arrays(built, "friction_margin", root_context)
    p0 = built.p0
    error = ref - true[:3]
    out = {
        "duration": float(t[-1]),
        "object_drop_max": float(max(0.0, (p0[2] - true[2]).max())),  # below the start [m]
        "object_height_final": float(true[2, -1] - p0[2]),  # [m] relative to the start
        "estimate_error_max": float(np.linalg.norm(est[:3] - true[:3], axis=0).max()),  # [m]
        "contact_drift_max": float(contact_drift(built, root_context).max()),  # [m]
        "fingertip_rotation_max": float(fingertip_rotation(built, root_context).max()),  # [rad]
        "yaw_error_max": float(np.abs(_yaw_error(est, true)).max()),  # [rad] estimated − true
        "friction_violation_fraction": float(violation.mean()),
        "slip_flag_fraction": float(slip.mean()),
        "friction_margin_min": float(margin.min()),  # [N]
    }
    out = Metrics(out)
    lift_end = m.lift_start + m.lift_duration
    hold_end = m.circle_start if m.circle_diameter > 0 else scenario.duration
    hold = (t >= lift_end + 0.3) & (t <= hold_end)
    needs = f"samples in the hold window [{lift_end + 0.3:g}, {hold_end:g}] s"
    out.window("hold_error_mean", np.linalg.norm(error[:, hold], axis=0), np.mean, needs)  # [m]
    out.window("hold_error_z_mean", error[2, hold], np.mean, needs)  # [m] (+: below target)
    if m.circle_diameter > 0:
        circle = t > m.circle_start
        needs = f"samples after motion.circle_start = {m.circle_start:g} s"
        e = np.linalg.norm(error[:, circle], axis=0)
        out.window("circle_rms_error", e, rms, needs)  # [m]
        out.window("circle_max_error", e, np.max, needs)  # [m]
        e_est = np.linalg.norm(ref[:, circle] - est[:3, circle], axis=0)
        out.window("circle_rms_error_estimated", e_est, rms, needs)  # [m]
    if mc.enabled:
        z = true[2] - ref[2]
        before = t < mc.time
        needs = f"samples before mass_change.time = {mc.time:g} s"
        out.window("z_error_before_mass_change", np.abs(z[before]), np.max, needs)
        needs = f"samples after mass_change.time = {mc.time:g} s"
        out.window("z_drop_after_mass_change", -z[t >= mc.time], np.max, needs)  # [m]
        last = mc.update_times[-1] if mc.update_times else mc.time
        if t[-1] >= last + 0.5:
            tail = t >= max(last + 0.5, t[-1] - 0.3)  # settled, at the end
            out["z_error_final"] = float(np.abs(z[tail]).max())  # [m]
        else:
            out.mark_missing(
                "z_error_final",
                f"needs the run to reach the last model update + 0.5 s = {last + 0.5:g} s",
            )
        for k, tu in enumerate(mc.update_times):
            window = (t >= tu - 0.2) & (t < tu)
            needs = f"samples in [{tu - 0.2:g}, {tu:g}) s before model update {k + 1}"
            out.window(f"z_error_before_update_{k + 1}", z[window], np.mean, needs)
    if pu.enabled:
        start, end = pu.start, pu.start + pu.duration
        after, before = t >= end, t < start
        if after.any() and before.any():
            moved = true[:3, after].mean(axis=1) - true[:3, before].mean(axis=1)
            out["push_displacement"] = float(np.linalg.norm(moved))  # [m]
        else:
            out.mark_missing(
                "push_displacement", f"needs samples before {start:g} s and after {end:g} s"
            )
        w0 = end + pu.settle
        window = (t >= w0) & (t <= w0 + pu.drift_window)
        tw = t[window]
        if tw.size > 1 and tw[-1] > tw[0]:
            p = true[:3, window]
            out["drift_speed"] = float(np.linalg.norm(p[:, -1] - p[:, 0]) / (tw[-1] - tw[0]))
        else:
            out.mark_missing(
                "drift_speed",
                f"needs two samples in the drift window [{w0:g}, {w0 + pu.drift_window:g}] s",
            )
    return out


def contact_metrics(built, scenario: ContactScenario, root_context) -> Metrics:
    """The metrics of ``scenario``'s experiment (:func:`wiping_metrics` / :func:`hand_metrics`)."""
    if isinstance(scenario, WipingScenario):
        return wiping_metrics(built, scenario, root_context)
    return hand_metrics(built, scenario, root_context)


def regrasp_forces(built: HandRegraspBuilt, root_context):
    """Per sample: the plant's contact force on each fingertip and the contact geometry.

    The force on fingertip i, F_i = (J_iᵀ)⁺ τ_contact,i (J_i the 6 × 7 spatial Jacobian of the
    ``fingertip`` frame in arm i's joints; the fingertip is the only arm body in contact), its
    normal part f_n = F·ν and tangential part ‖F − f_n ν‖, ν the object's outward horizontal
    normal at the contact point (radial in the object frame: the cylinder's side, the box's
    face centres), the contact points p_OC in the object frame and their normal velocity.

    Returns:
        (t [s] (K), f_n (4 × K) [N], f_t (4 × K) [N], p_OC (4 × K × 3) [m], ν·v_rel (4 × K)
        [m/s], R_WO angle from the start (K) [rad]).
    """
    t, x = log_arrays(built, "state", root_context)
    plant = built.plant
    context = plant.CreateDefaultContext()
    body = plant.GetBodyByName("object")
    frames, columns, torques = [], [], []
    for name in FINGERS:
        instance = plant.GetModelInstanceByName(name)
        frames.append(plant.GetFrameByName("fingertip", instance))
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(instance)]
        columns.append([j.velocity_start() for j in joints if j.num_velocities() == 1])
        torques.append(log_arrays(built, f"{name}.contact_torque", root_context)[1])
    world = plant.world_frame()
    point = np.asarray(FINGERTIP_POINT)
    K = t.size
    f_n, f_t, v_n = np.zeros((4, K)), np.zeros((4, K)), np.zeros((4, K))
    p_OC, angle = np.zeros((4, K, 3)), np.zeros(K)
    for k in range(K):
        plant.SetPositionsAndVelocities(context, x[:, k])
        X_WO = plant.EvalBodyPoseInWorld(context, body)
        V_WO = plant.EvalBodySpatialVelocityInWorld(context, body)
        angle[k] = X_WO.rotation().ToAngleAxis().angle()
        for i, frame in enumerate(frames):
            J = plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kV, frame, point, world, world
            )[:, columns[i]]
            wrench = np.linalg.lstsq(J.T, torques[i][:, k], rcond=None)[0]  # [m; f] at C
            p_WC = frame.CalcPoseInWorld(context).multiply(point)
            p = X_WO.inverse().multiply(p_WC)
            p_OC[i, k] = p
            radial_O = p * np.array([1.0, 1.0, 0.0])
            nu = X_WO.rotation().multiply(radial_O / np.linalg.norm(radial_O))
            F = wrench[3:]
            f_n[i, k] = F @ nu
            f_t[i, k] = np.linalg.norm(F - f_n[i, k] * nu)
            v_C = J @ x[plant.num_positions() :, k][columns[i]]  # [ω; v] of the tip point
            v_O = V_WO.translational() + np.cross(V_WO.rotational(), p_WC - X_WO.translation())
            v_n[i, k] = (v_C[3:] - v_O) @ nu
    return t, f_n, f_t, p_OC, v_n, angle


def regrasp_signals(built: HandRegraspBuilt, scenario: HandRegraspScenario, root_context):
    """The numbers of one re-grasp run (:func:`regrasp_metrics`; missing windows: None)."""
    g = scenario.regrasp
    t1, t3, t4 = g.release, g.touch, g.touch + g.fade_in
    t0 = g.fade_start  # both modes' release window starts here (the faded fade)
    t, f_n, f_t, p_OC, v_n, angle = regrasp_forces(built, root_context)
    _, true = log_arrays(built, "object_true", root_context)
    _, u = log_arrays(built, "torque", root_context)
    geometry = built.geometry
    r, holders = geometry.finger, [i for i in range(4) if i != geometry.finger]
    out = Metrics()
    during = t >= g.fade_start - 1e-9
    needs = f"samples after regrasp.fade_start = {g.fade_start:g} s"
    position = np.linalg.norm(true[:3] - built.p0[:, None], axis=0)
    out.window("object_position_error_max", position[during], np.max, needs)  # [m]
    out.window("object_position_error_rms", position[during], rms, needs)  # [m]
    out.window("object_orientation_error_max", angle[during], np.max, needs)  # [rad]
    out.window("object_orientation_error_rms", angle[during], rms, needs)  # [rad]
    rate = np.abs(np.diff(u, axis=1)).max(axis=0) / np.maximum(np.diff(t), 1e-12)  # [N·m/s]
    t_rate = t[1:]
    for key, a, b in (("release", t0 - 0.05, t1 + 0.1), ("touch", t3 - 0.1, t4 + 0.05)):
        window = (t_rate >= a) & (t_rate <= b)
        out.window(f"torque_rate_{key}_max", rate[window], np.max, f"samples in [{a:g}, {b:g}] s")
    mu = scenario.contact_mu
    ratio = f_t[holders] / (mu * np.maximum(f_n[holders], 1e-9))
    out.window("holder_friction_ratio_max", ratio[:, during].ravel(), np.max, needs)  # [-]
    out.window("holder_normal_force_min", f_n[holders][:, during].ravel(), np.min, needs)  # [N]
    if during.any():  # displacement in the object frame since t₀ (the settled grasp) [m]
        k0 = int(np.argmax(during))
        slip = np.linalg.norm(p_OC[holders] - p_OC[holders, k0 : k0 + 1], axis=2)
        out["holder_slip_max"] = float(slip[:, during].max())
    else:
        out.mark_missing("holder_slip_max", f"needs {needs}")
    for i in range(4):
        out.window(f"arm{i}_normal_force_max", f_n[i], np.max, "samples")  # [N]
    before = (t < t1 - 1e-9) & (t >= t1 - 0.011)
    out.window("release_normal_force", f_n[r, before], np.max, f"samples just before {t1:g} s")
    released = (t >= t1 + 0.1) & (t < t3 - 0.1)
    nu0 = p_OC[r, 0] * np.array([1.0, 1.0, 0.0]) / np.linalg.norm(p_OC[r, 0, :2])
    away = (p_OC[r] - p_OC[r, :1]) @ nu0  # the fingertip's retreat along the normal [m]
    out.window("finger_away_max", away[released], np.max, f"samples in ({t1:g}, {t3:g}) s")
    # the touch: the first sample after the finger left with a plant normal force > 0.5 N
    back = np.flatnonzero((t >= t1 + 0.1) & (f_n[r] > 0.5))
    if back.size and t[back[0]] <= t3 + 0.1:
        out["touch_time"] = float(t[back[0]])  # [s]
        out["touch_normal_velocity"] = float(abs(v_n[r, max(back[0] - 1, 0)]))  # [m/s]
    else:
        for key in ("touch_time", "touch_normal_velocity"):
            out.mark_missing(key, f"needs the released finger back on the object by {t3 + 0.1:g} s")
    three = (t >= t1 + 0.2) & (t < t3)
    for i in holders:  # [N] the plant's normal force of each holder in the three-finger hold
        out.window(
            f"arm{i}_three_finger_normal_force_mean",
            f_n[i, three],
            np.mean,
            f"samples in [{t1 + 0.2:g}, {t3:g}) s",
        )
    return out


def regrasp_metrics(built: HandRegraspBuilt, scenario: HandRegraspScenario, root_context):
    """Both modes' re-grasp numbers (``compare_modes``: the other mode simulated too).

    Keys ``<mode>_<name>`` of :func:`regrasp_signals`, the force sets' numbers, and
    ``torque_rate_{release,touch}_ratio`` = faded / hard.
    """
    mode = built.mode
    runs = {mode: regrasp_signals(built, scenario, root_context)}
    if scenario.regrasp.compare_modes:
        other = "hard" if mode == "faded" else "faded"
        built_other = MakeHandRegraspDiagram(scenario, mode=other)
        simulator, _ = SimulateBuilt(built_other, root_context.get_time())
        runs[other] = regrasp_signals(built_other, scenario, simulator.get_context())
        built.other_run = (built_other, simulator)
    out = Metrics(mode=mode)
    out["duration"] = float(root_context.get_time())
    out["release_squeeze"] = float(built.geometry.F_release[built.geometry.finger])  # f₀ + f_ε
    out["pair_tilt"] = float(built.geometry.theta)  # [rad]
    for name, signals in runs.items():
        for key, value in signals.items():
            out[f"{name}_{key}"] = value
        out.missing.update({f"{name}_{key}": why for key, why in signals.missing.items()})
    for key in ("release", "touch"):
        faded = out.get(f"faded_torque_rate_{key}_max")
        hard = out.get(f"hard_torque_rate_{key}_max")
        if faded is not None and hard:
            out[f"torque_rate_{key}_ratio"] = faded / hard
        else:
            out.mark_missing(f"torque_rate_{key}_ratio", "needs both modes' torque rates")
    return out


#: The re-grasp's metrics (``<mode>_`` prefixes), compared as the batch does.
REGRASP_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("release_squeeze", "N", "both", "f₀ + f_ε: r's squeeze at the switches"),
    MetricSpec("*_touch_time", "s", "both", "the released finger's plant contact is back"),
    MetricSpec("pair_tilt", "rad", "both", "the pair's force tilt θ (RG.1)"),
    MetricSpec("*_torque_rate_*_max", "N·m/s", "higher", "peak |Δτ/Δt| at release / touch"),
    MetricSpec("torque_rate_*_ratio", "1", "higher", "faded / hard peak torque rate"),
    MetricSpec("*_friction_ratio_max", "1", "higher", "holders' max |f_t|/(μ f_n) (< 1: no slip)"),
    MetricSpec("*_orientation_error_*", "rad", "higher", "object orientation error"),
    MetricSpec("*_normal_force*", "N", "both", "plant normal forces"),
    MetricSpec("*_touch_normal_velocity", "m/s", "higher", "released fingertip speed at touch"),
    MetricSpec("*", "m", "higher", "object position error, holder slip, finger retreat"),
)


#: How the chapter-5 contact metrics are compared (primo.diagrams.metric_spec); one tuple for the
#: four scenarios (wiping metrics carry the scheme's prefix ``pidc_`` / ``sot_``).
CONTACT_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("*_contact_force_mean", "N", "both", "mean normal force after the skip (5 N)"),
    MetricSpec("*_contact_force_std*", "N", "higher", "normal force deviation (raw, 50 ms)"),
    MetricSpec("*_contact_force_error_max*", "N", "higher", "max |f_n − f_ref| after the skip"),
    MetricSpec("*_orientation_error_max", "rad", "higher", "tool tilt"),
    MetricSpec("*_torque_abs_mean", "N·m", "higher", "mean |τ| (Fig. 5.3)"),
    MetricSpec("*_tracking_error_*", "m", "higher", "x-y circle tracking error"),
    MetricSpec("friction_margin_min", "N", "lower", "smallest distance to the friction cone"),
    MetricSpec("*_fraction", "1", "higher", "share of samples slipping / outside the cone"),
    MetricSpec("object_height_final", "m", "both", "object height at the end"),
    MetricSpec("hold_error_z_mean", "m", "both", "mean signed height error while held (+: low)"),
    MetricSpec("*_rotation_max", "rad", "higher", "fingertip rotation"),
    MetricSpec("yaw_error_max", "rad", "higher", "object yaw error"),
    MetricSpec("drift_speed", "m/s", "higher", "object drift under assisted gravity compensation"),
    MetricSpec("*", "m", "higher", "an object position error, drop, drift or displacement"),
)
