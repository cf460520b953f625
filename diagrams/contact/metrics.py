"""The metrics of the ch. 5 experiments (wiping, hand) and how the batch compares them."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw

from primo.diagrams.contact.build import HandBuilt
from primo.diagrams.contact.build_wiping import MakeWipingDiagram, WipingBuilt
from primo.diagrams.contact.control import FINGERTIP_POINT
from primo.diagrams.contact.schema import ContactScenario, HandScenario, WipingScenario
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
