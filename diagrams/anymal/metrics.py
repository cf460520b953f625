"""The metrics of ``anymal_circle`` / ``anymal_ramp`` and how the batch compares them."""

from __future__ import annotations

import numpy as np

from primo.diagrams.anymal.build import LEGS, AnymalBuilt
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms


def first_time_staying_below(t: np.ndarray, error: np.ndarray, tolerance: float) -> float:
    """The first time from which ``error`` stays below ``tolerance`` to the end (inf if never)."""
    above = np.flatnonzero(error >= tolerance)
    if above.size == 0:
        return float(t[0]) if t.size else float("inf")
    if above[-1] == error.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def fit_spring_damper_mass(t, x, x_dot, stiffness: float, damping: float):
    """The mass m that best explains a free response by m ẍ + D ẋ + K x = 0 (K, D known).

    The free response from (x(0), ẋ(0)) is [x; ẋ](t) = expm(A t)[x(0); ẋ(0)] with
    A = [[0, 1], [−K/m, −D/m]]; m is found by a bounded scalar least-squares fit of x(t).

    Returns:
        (m [kg], rms residual / max |x|): a small residual means the motion is that of a
        mass-spring-damper with the commanded K and D.
    """
    # Lazy: scipy's linalg/optimize load only for the ramp's fit (start-up speed).
    from scipy.linalg import expm
    from scipy.optimize import minimize_scalar

    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    initial = np.array([x[0], x_dot[0]])
    dt = float(np.median(np.diff(t)))
    steps = np.rint(t / dt).astype(int)

    def response(mass):
        A = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
        step = expm(A * dt)
        out, state = np.empty(steps[-1] + 1), initial.copy()
        for k in range(steps[-1] + 1):
            out[k] = state[0]
            state = step @ state
        return out[steps]

    def cost(log_mass):
        return float(np.mean((response(np.exp(log_mass)) - x) ** 2))

    best = minimize_scalar(cost, bounds=(np.log(1.0), np.log(1000.0)), method="bounded")
    scale = max(float(np.abs(x).max()), 1e-12)
    return float(np.exp(best.x)), float(np.sqrt(best.fun) / scale)


def anymal_metrics(built: AnymalBuilt, scenario: AnymalScenario, root_context) -> dict:
    """Tracking, push response, contact and slip metrics of an ANYmal run.

    Both scenarios:

    - ``min_normal_force`` [N] per foot (LF, RF, LH, RH) from the plant's contact results after
      ``metrics.contact_check_start``; ``all_feet_in_contact``: every one > 0 throughout.
    - ``max_friction_ratio`` per foot: max ‖f_t‖ / f_n of the measured contact force (only where
      f_n > 0); ``max_foot_slip`` [m] per foot: the sliding distance ∫ v_slip dt of the foot on
      its surface after ``contact_check_start`` (v_slip: the contact's tangential relative speed
      from the plant's contact results, so rolling of the foot sphere does not count) and
      ``max_slip_speed`` [m/s]; ``feet_slipped``: some foot slid more than
      ``metrics.slip_tolerance``; ``fell``: the torso dropped more than
      ``metrics.fall_height``; ``kept_contact``: all feet in contact, no slip, no fall.

    ``anymal_circle`` (reference kind ``circle``), e(t) = ‖(p_ref − p)_xy‖ of the torso:

    - ``tracking_error_max`` / ``_rms`` [m] between the end of the blend-in and the push;
    - ``push_peak_error`` [m]: max e after the push onset; ``recovery_time`` [s]: from the push
      onset until e stays below ``metrics.recovery_tolerance``; ``error_after_recovery_max``.

    ``anymal_ramp`` (reference kind ``hold``): ``deflection`` [m] (3): the mean torso
    displacement over the last 20 % of the push (the static response), ``expected_deflection``
    F/K per axis (the spring of eq. 5.17; NaN where K = 0 or for the PD law),
    ``deflection_ratio`` = deflection / (F/K) along the push axis (``push_axis``, the largest
    |F| component); ``max_stiff_axes_deviation`` [m]: max |Δy|, |Δz| over the run;
    ``overshoot`` [m]: the largest excursion past p0 against the push after the release (a damped
    spring returns without a large overshoot); ``spring_damper_mass`` [kg] and
    ``spring_damper_fit_error`` (relative rms): the free response after the release fitted by
    m ẍ + D ẋ + K x = 0 with the commanded K, D (:func:`fit_spring_damper_mass`);
    ``final_deviation`` [m] (3).
    """
    m = scenario.metrics
    p0 = built.p0
    normals = built.normals
    t, x = log_arrays(built, "state", root_context)
    _, p_des = log_arrays(built, "position_desired", root_context)
    t_f, F = log_arrays(built, "foot_forces", root_context)
    n = min(t.size, p_des.shape[1], t_f.size)
    t, x, p_des, F = t[:n], x[:, :n], p_des[:, :n], F[:, :n]
    p = x[4:7]  # base position (q = [quaternion, p_WB, legs]) [m]
    forces = F.reshape(len(LEGS), 3, n)  # (feet, xyz, samples) [N]
    f_n = np.einsum("ij,ijk->ik", normals, forces)
    f_t = np.linalg.norm(forces - f_n[:, None, :] * normals[:, :, None], axis=1)
    window = t >= m.contact_check_start
    needs = f"samples after metrics.contact_check_start = {m.contact_check_start:g} s"
    ratio = np.where(f_n > 1e-9, f_t / np.maximum(f_n, 1e-9), np.inf)
    t_s, speeds = log_arrays(built, "slip_speeds", root_context)
    checked = t_s >= m.contact_check_start
    fell = bool(np.any(p[2] < p0[2] - m.fall_height))
    metrics = Metrics(duration=float(t[-1]))
    metrics.window("min_normal_force", f_n[:, window], np.min, needs)
    metrics.window("max_friction_ratio", ratio[:, window], np.max, needs)
    if checked.sum() > 1:
        # Sliding distance ∫ slip speed dt (trapezoid on the logged samples) [m].
        metrics["max_foot_slip"] = np.trapezoid(speeds[:, checked], t_s[checked], axis=1).tolist()
    else:
        metrics.mark_missing("max_foot_slip", f"needs two {needs}")
    metrics.window("max_slip_speed", speeds[:, checked], np.max, needs)
    if metrics["min_normal_force"] is None or metrics["max_foot_slip"] is None:
        for key in ("all_feet_in_contact", "feet_slipped", "kept_contact"):
            metrics.mark_missing(key, f"needs two {needs}")
    else:
        all_in_contact = bool(np.all(np.asarray(metrics["min_normal_force"]) > 0.0))
        slipped = bool(np.any(np.asarray(metrics["max_foot_slip"]) > m.slip_tolerance))
        metrics["all_feet_in_contact"] = all_in_contact
        metrics["feet_slipped"] = slipped
        metrics["kept_contact"] = all_in_contact and not slipped and not fell
    metrics["fell"] = fell
    push_start, push_end = built.push_window
    pushed = push_end > push_start
    if scenario.reference.kind == "circle":
        error = np.linalg.norm((p_des - p)[:2], axis=0)
        tracking = (t >= scenario.reference.ramp_time) & (t < (push_start if pushed else np.inf))
        needs = f"samples after reference.ramp_time = {scenario.reference.ramp_time:g} s" + (
            f" and before the push at {push_start:g} s" if pushed else ""
        )
        metrics.window("tracking_error_max", error[tracking], np.max, needs)
        metrics.window("tracking_error_rms", error[tracking], rms, needs)
        metrics.window("torso_height_error_max", np.abs(p_des[2] - p[2])[tracking], np.max, needs)
        if pushed:
            after = t >= push_start
            needs = f"samples after the push onset at {push_start:g} s"
            metrics.window("push_peak_error", error[after], np.max, needs)
            recovered = first_time_staying_below(t[after], error[after], m.recovery_tolerance)
            if np.isfinite(recovered):
                metrics["recovery_time"] = recovered - push_start
                metrics.window("error_after_recovery_max", error[t >= recovered], np.max, needs)
            else:
                reason = (
                    f"the error did not stay below metrics.recovery_tolerance = "
                    f"{m.recovery_tolerance:g} m before the run ended"
                )
                metrics.mark_missing("recovery_time", reason)
                metrics.mark_missing("error_after_recovery_max", reason)
    else:
        deviation = p - p_des
        metrics["final_deviation"] = deviation[:, -1].tolist()
        metrics["max_stiff_axes_deviation"] = float(np.abs(deviation[1:3]).max())
        if pushed:
            force = built.push_force_W  # [N]
            kp = np.asarray(scenario.controller.kp, dtype=float).reshape(-1)
            kp = np.full(6, kp[0]) if kp.size == 1 else kp
            with np.errstate(divide="ignore", invalid="ignore"):
                expected = np.where(
                    (kp[:3] > 0) & (scenario.controller.law == "impedance"), force / kp[:3], np.nan
                )
            steady_start = push_end - 0.2 * (push_end - push_start)
            steady = (t >= steady_start) & (t < push_end)
            needs = f"samples in the last 20 % of the push, [{steady_start:g}, {push_end:g}) s"
            metrics.window("deflection", deviation[:, steady], np.mean, needs)
            metrics["expected_deflection"] = expected.tolist()
            axis = int(np.argmax(np.abs(force)))  # the push axis
            metrics["push_axis"] = "xyz"[axis]
            if metrics["deflection"] is None:
                metrics.mark_missing("deflection_ratio", needs)
            elif np.isfinite(expected[axis]) and expected[axis] != 0:
                metrics["deflection_ratio"] = float(metrics["deflection"][axis] / expected[axis])
            else:
                metrics.mark_missing(
                    "deflection_ratio", "no expected deflection F/K (K = 0 or the PD law)"
                )
            released = t >= push_end
            nq = built.plant.num_positions()
            velocity = x[nq + 3 + axis]  # v_WB along the push axis (v = [ω_WB, v_WB, legs])
            if released.sum() > 10 and kp[axis] > 0:
                mass, fit = fit_spring_damper_mass(
                    t[released] - t[released][0],
                    deviation[axis, released],
                    velocity[released],
                    kp[axis],
                    float(np.asarray(scenario.controller.kd, dtype=float).reshape(-1)[axis]),
                )
                metrics["spring_damper_mass"] = mass
                metrics["spring_damper_fit_error"] = fit
            else:
                why = "needs > 10 samples after the push ends" + (
                    "" if kp[axis] > 0 else " and K > 0 along the push axis"
                )
                metrics.mark_missing("spring_damper_mass", why)
                metrics.mark_missing("spring_damper_fit_error", why)
            direction = np.sign(force[axis]) if force[axis] != 0 else 1.0
            against = -(direction * deviation[axis, released])  # excursion past p0 [m]
            needs = f"samples after the push ends at {push_end:g} s"
            metrics.window("overshoot", np.maximum(against, 0.0), np.max, needs)
    return metrics


#: How :func:`anymal_metrics` are compared (primo.diagrams.metric_spec). Times found by a threshold
#: crossing on the logged signal are compared to one logger period (5 ms): a last-bit change
#: of the error can move the crossing by one sample.
ANYMAL_METRIC_SPECS = (
    Exact("all_feet_in_contact", "bool", "lower", "every foot's normal force > 0 throughout"),
    Exact("feet_slipped", "bool", "higher", "a foot slid more than metrics.slip_tolerance"),
    Exact("fell", "bool", "higher", "the torso dropped more than metrics.fall_height"),
    Exact("kept_contact", "bool", "lower", "all feet in contact, no slip, no fall"),
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("tracking_error_*", "m", "higher", "horizontal torso error before the push"),
    MetricSpec("push_peak_error", "m", "higher", "max torso error after the push onset"),
    MetricSpec("recovery_time", "s", "higher", "push onset until the error stays low", atol=5e-3),
    MetricSpec("error_after_recovery_max", "m", "higher", "torso error once recovered"),
    MetricSpec("torso_height_error_max", "m", "higher", "|z_des − z| of the torso"),
    MetricSpec("max_stiff_axes_deviation", "m", "higher", "max |Δy|, |Δz| on the ramp"),
    MetricSpec("deflection_ratio", "1", "both", "static deflection / (F/K), eq. 5.17"),
    MetricSpec("overshoot", "m", "higher", "excursion past p0 after the release"),
    MetricSpec("spring_damper_mass", "kg", "both", "mass of the fitted m ẍ + D ẋ + K x = 0"),
    MetricSpec("spring_damper_fit_error", "1", "higher", "relative rms of that fit"),
)


def _foot_positions(built, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sole centres (4 × 3 × samples) and the swing task's point P (3 × samples), world [m].

    From the logged plant states through the simulated plant's frames.
    """
    plant = built.plant
    context = plant.CreateDefaultContext()
    nq = plant.num_positions()
    feet = np.empty((len(built.foot_frames), 3, x.shape[1]))
    point = np.empty((3, x.shape[1]))
    swing_frame = built.foot_frames[built.schedule.foot_index]
    for k in range(x.shape[1]):
        plant.SetPositions(context, x[:nq, k])
        for i, frame in enumerate(built.foot_frames):
            feet[i, :, k] = frame.CalcPoseInWorld(context).translation()
        point[:, k] = swing_frame.CalcPoseInWorld(context) @ built.swing_point
    return feet, point


def foot_lift_metrics(built, scenario, root_context) -> Metrics:
    """Torso, swing-foot, torque-transition and stance metrics of ``anymal_foot_lift``.

    Everything is read off the simulated plant (its logged state through the foot and base
    frames, its contact results through the FootContactMonitor) and the applied torque; t₁ is
    the release, t_td the touchdown, the swing is [t₁, t_td), its central half
    [t₁ + T/4, t_td − T/4]:

    - ``torso_position_error_max`` / ``_rms`` [m]: ‖p_T,des − p_T‖ during the swing;
      ``torso_orientation_error_max`` / ``_rms`` [rad]: the angle of the torso's rotation from
      its standing orientation (the reference) during the swing;
    - ``swing_foot_error_max`` / ``_rms`` [m]: ‖p_F,des − p_F‖ of the swing foot during the
      swing (P: the task's point, ``swing_point_offset`` up the foot from the sole centre);
      ``swing_foot_min_height`` [m]: the sole centre's lowest height above its start in the central
      half (the reference is ≥ 0.42 apex there), ``swing_foot_peak_height`` [m];
      ``swing_foot_left_ground``: zero measured normal force on it in the central half and a
      positive min height; ``touchdown_impact_force`` [N]: its largest normal force from the
      last quarter of the swing (it lands before t_td, ``schedule.touchdown_depth``) to
      ``metrics.transition_window`` after t_td; ``swing_foot_return_offset`` [m]: its final
      horizontal distance from its start;
    - ``torque_jump_release`` / ``_touchdown`` [N·m]: max_j |τ_j(t_k) − τ_j(t_{k−1})| at the
      first logged sample t_k ≥ t₁ (t_td): the jump of τ at the switch (one log period,
      ``logger.signal_period``; = one control tick when it equals ``time_step``);
      ``torque_rate_peak_release`` / ``_touchdown`` [N·m/s]: max_k max_j |Δτ_j/Δt| over
      [t − w, t + w], w = ``metrics.transition_window``; ``torque_rate_peak_swing`` over the
      central half (the rate without a transition);
    - ``stance_contact_displacement_max`` [m]: the largest horizontal displacement of a stance
      foot's sole centre (above its contact point) from its start over the run: rolling of
      the foot sphere as the legs turn plus sliding; ``stance_slip_max`` [m]: the largest
      sliding distance ∫ v_slip dt of a stance foot (the contact's tangential speed from the
      plant's contact results, rolling excluded, as ``anymal_circle``); ``feet_slipped``: it
      exceeds ``metrics.slip_tolerance``; ``stance_normal_force_max`` / ``_min`` [N]: the stance
      feet's measured normal forces during the swing (min > 0: they kept contact); ``fell``: the
      torso dropped more than ``metrics.fall_height``.
    """
    m, s = scenario.metrics, scenario.schedule
    t, x = log_arrays(built, "state", root_context)
    t_tau, tau = log_arrays(built, "torque", root_context)
    _, p_des = log_arrays(built, "torso_position_desired", root_context)
    _, p_F_des = log_arrays(built, "swing_position_desired", root_context)
    t_f, f_n = log_arrays(built, "normal_forces", root_context)
    n = min(t.size, p_des.shape[1], p_F_des.shape[1], t_f.size)
    t, x, p_des, p_F_des, f_n = t[:n], x[:, :n], p_des[:, :n], p_F_des[:, :n], f_n[:, :n]
    foot = built.schedule.foot_index
    stance = [k for k in range(len(LEGS)) if k != foot]
    t1, t_td, T = s.release, s.touchdown, s.swing_duration
    snap = 1e-9  # [s] the switches' rounding guard (contact_schedule.TIME_SNAP)
    swing = (t >= t1 - snap) & (t < t_td - snap)
    central = (t >= t1 + 0.25 * T) & (t <= t_td - 0.25 * T)
    metrics = Metrics(duration=float(t[-1]) if t.size else 0.0)
    p = x[4:7]  # base position [m]
    quaternion = x[:4] * np.where(x[:1] < 0, -1.0, 1.0)
    angle = 2.0 * np.arccos(np.clip(np.abs(built.quaternion0 @ quaternion), 0.0, 1.0))  # [rad]
    torso_error = np.linalg.norm(p_des - p, axis=0)
    p_F, p_P = _foot_positions(built, x)  # [m]
    foot_error = np.linalg.norm(p_F_des - p_P, axis=0)
    height = p_F[foot, 2] - built.geometry.p_feet_W[foot, 2]
    needs = f"samples in the swing [{t1:g}, {t_td:g}) s"
    metrics.window("torso_position_error_max", torso_error[swing], np.max, needs)
    metrics.window("torso_position_error_rms", torso_error[swing], rms, needs)
    metrics.window("torso_orientation_error_max", angle[swing], np.max, needs)
    metrics.window("torso_orientation_error_rms", angle[swing], rms, needs)
    metrics.window("swing_foot_error_max", foot_error[swing], np.max, needs)
    metrics.window("swing_foot_error_rms", foot_error[swing], rms, needs)
    metrics.window("swing_foot_peak_height", height[swing], np.max, needs)
    needs_central = (
        f"samples in the swing's central half [{t1 + 0.25 * T:g}, {t_td - 0.25 * T:g}] s"
    )
    metrics.window("swing_foot_min_height", height[central], np.min, needs_central)
    if metrics["swing_foot_min_height"] is None:
        metrics.mark_missing("swing_foot_left_ground", f"needs {needs_central}")
    else:
        metrics["swing_foot_left_ground"] = bool(
            np.all(f_n[foot, central] <= 0.0) and metrics["swing_foot_min_height"] > 0.0
        )
    landing = (t >= t_td - 0.25 * T) & (t <= t_td + m.transition_window)
    metrics.window(
        "touchdown_impact_force", f_n[foot, landing], np.max, f"samples around t_td = {t_td:g} s"
    )
    if t[-1] >= t_td:
        metrics["swing_foot_return_offset"] = float(
            np.linalg.norm(p_F[foot, :2, -1] - built.geometry.p_feet_W[foot, :2])
        )
    else:
        metrics.mark_missing("swing_foot_return_offset", f"needs samples after t_td = {t_td:g} s")
    # Torque jumps and rates from the applied torque's samples.
    dtau = np.abs(np.diff(tau, axis=1)).max(axis=0) if tau.shape[1] > 1 else np.zeros(0)  # [N·m]
    rate = dtau / np.diff(t_tau) if dtau.size else dtau  # [N·m/s] at t_tau[1:]
    for name, instant in (("release", t1), ("touchdown", t_td)):
        k = int(np.searchsorted(t_tau, instant - snap))
        if 1 <= k < t_tau.size:
            metrics[f"torque_jump_{name}"] = float(dtau[k - 1])
        else:
            metrics.mark_missing(f"torque_jump_{name}", f"needs samples around {instant:g} s")
        window = np.abs(t_tau[1:] - instant) <= m.transition_window
        metrics.window(
            f"torque_rate_peak_{name}", rate[window], np.max, f"samples around {instant:g} s"
        )
    tau_central = (t_tau[1:] >= t1 + 0.25 * T) & (t_tau[1:] <= t_td - 0.25 * T)
    metrics.window("torque_rate_peak_swing", rate[tau_central], np.max, needs_central)
    shift = np.linalg.norm(p_F[stance, :2] - p_F[stance, :2, :1], axis=1)  # (3, samples) [m]
    metrics["stance_contact_displacement_max"] = float(shift.max()) if shift.size else None
    t_s, speeds = log_arrays(built, "slip_speeds", root_context)
    if t_s.size > 1:
        slid = np.trapezoid(speeds[stance], t_s, axis=1)  # ∫ slip speed dt per stance foot [m]
        metrics["stance_slip_max"] = float(slid.max())
        metrics["feet_slipped"] = bool(slid.max() > m.slip_tolerance)
    else:
        metrics.mark_missing("stance_slip_max", "needs two samples")
        metrics.mark_missing("feet_slipped", "needs two samples")
    metrics.window("stance_normal_force_max", f_n[stance][:, swing].reshape(-1), np.max, needs)
    metrics.window("stance_normal_force_min", f_n[stance][:, swing].reshape(-1), np.min, needs)
    metrics["fell"] = bool(np.any(p[2] < built.p0[2] - m.fall_height))
    return metrics


#: How :func:`foot_lift_metrics` are compared (primo.diagrams.metric_spec).
FOOT_LIFT_METRIC_SPECS = (
    Exact("fell", "bool", "higher", "the torso dropped more than metrics.fall_height"),
    Exact("feet_slipped", "bool", "higher", "a stance foot moved more than metrics.slip_tolerance"),
    Exact("swing_foot_left_ground", "bool", "lower", "no force on the swing foot mid-swing"),
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("torso_position_error_*", "m", "higher", "torso position error during the swing"),
    MetricSpec("torso_orientation_error_*", "rad", "higher", "torso angle error in the swing"),
    MetricSpec("swing_foot_error_*", "m", "higher", "swing-foot tracking error"),
    MetricSpec("swing_foot_min_height", "m", "lower", "lowest mid-swing foot height"),
    MetricSpec("swing_foot_peak_height", "m", "both", "highest swing-foot height"),
    MetricSpec("swing_foot_return_offset", "m", "higher", "final horizontal foot offset"),
    MetricSpec("touchdown_impact_force", "N", "higher", "swing foot's peak force at touchdown"),
    MetricSpec("torque_jump_*", "N·m", "higher", "max |Δτ| over the switch's tick"),
    MetricSpec("torque_rate_peak_*", "N·m/s", "higher", "peak |Δτ/Δt| around a transition"),
    MetricSpec("stance_slip_max", "m", "higher", "largest stance-foot sliding distance"),
    MetricSpec("stance_contact_displacement_max", "m", "higher", "stance sole-centre drift"),
    MetricSpec("stance_normal_force_max", "N", "higher", "peak stance normal force in the swing"),
    MetricSpec("stance_normal_force_min", "N", "lower", "least stance normal force in the swing"),
)
