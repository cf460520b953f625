"""Tests of the trajectory sources (ruckig, toppra, minimum jerk, circle)."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import VectorLogSink

from primo.systems.core.errors import (
    ConfigError,
    NonFiniteInputError,
    PortSizeError,
    TrajectoryGenerationError,
)
from primo.systems.sources.closed_form_references import CircleSource, MinimumJerkSource
from primo.systems.sources.ruckig_source import RuckigTrajectorySource
from primo.systems.sources.toppra_source import ToppraTrajectorySource

DT = 1e-3  # [s]
VMAX = np.array([1.0, 0.8, 1.2])  # [rad/s]
AMAX = np.array([2.0, 3.0, 2.5])  # [rad/s²]
JMAX = np.array([10.0, 20.0, 15.0])  # [rad/s³]


def _ruckig(**overrides) -> RuckigTrajectorySource:
    options = dict(
        max_velocity=VMAX, max_acceleration=AMAX, max_jerk=JMAX, dt=DT, initial_position=np.zeros(3)
    )
    options.update(overrides)
    return RuckigTrajectorySource(3, **options)


def _simulate(source: LeafSystem, t_final: float, target_system: LeafSystem | None = None):
    """Simulates ``source`` (with an optional system feeding its target) and logs its outputs."""
    builder = DiagramBuilder()
    builder.AddSystem(source)
    if target_system is not None:
        builder.AddSystem(target_system)
        builder.Connect(target_system.get_output_port(), source.GetInputPort("target"))
    sinks = {}
    for name in ("position", "velocity", "acceleration"):
        port = source.GetOutputPort(name)
        sinks[name] = builder.AddSystem(VectorLogSink(port.size(), publish_period=DT))
        builder.Connect(port, sinks[name].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(t_final)
    context = simulator.get_context()
    logs = {name: sink.FindLog(context) for name, sink in sinks.items()}
    times = logs["position"].sample_times()
    return times, {name: log.data().T for name, log in logs.items()}, diagram, context


class _SwitchingTarget(LeafSystem):
    """A piecewise-constant target: q_a before t_switch, q_b after (an external re-target)."""

    def __init__(self, q_a, q_b, t_switch):
        super().__init__()
        self._q_a, self._q_b, self._t_switch = np.asarray(q_a), np.asarray(q_b), t_switch
        self.DeclareVectorOutputPort("target", len(q_a), self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self._q_a if context.get_time() < self._t_switch else self._q_b)


def _check_kinematics(times, data, vmax, amax, jmax):
    """Checks the limits and that the position finite difference matches the velocity."""
    q, v, a = data["position"], data["velocity"], data["acceleration"]
    assert np.all(np.abs(v) <= vmax + 1e-6)
    assert np.all(np.abs(a) <= amax + 1e-6)
    assert np.allclose(np.diff(times), DT)
    # Central difference of samples 1 ms apart: |error| ≤ max|d³q/dt³|·dt²/6 ≤ jmax·dt²/6.
    fd = (q[2:] - q[:-2]) / (2 * DT)
    assert np.all(np.abs(fd - v[1:-1]) <= jmax * DT**2 / 6 + 1e-9)
    # Continuity: no sample-to-sample jump beyond what the limits allow (+ round-off).
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * DT + 1e-9)
    assert np.all(np.abs(np.diff(v, axis=0)) <= amax * DT + 1e-9)
    assert np.all(np.abs(np.diff(a, axis=0)) <= jmax * DT + 1e-9)


def test_ruckig_schedule_reaches_each_target_within_limits():
    """Ruckig follows a schedule of targets, reaching each at rest within v/a/j limits."""
    rng = np.random.default_rng(7)
    targets = [
        (0.0, rng.uniform(-0.6, 0.6, 3)),
        (2.5, rng.uniform(-0.6, 0.6, 3)),
        (5.0, np.zeros(3)),
    ]
    source = _ruckig(targets=targets)
    times, data, diagram, context = _simulate(source, 7.5)
    _check_kinematics(times, data, VMAX, AMAX, JMAX)
    for (t_switch, q_target), t_check in zip(targets, (2.499, 4.999, 7.5)):
        k = np.argmin(np.abs(times - t_check))
        assert np.allclose(data["position"][k], q_target, atol=1e-9)
        assert np.allclose(data["velocity"][k], 0.0, atol=1e-9)
    # The limits are used, not just respected: the first motion saturates some joint velocity.
    assert np.max(np.abs(data["velocity"][times < 2.5]) / VMAX) > 0.99
    ttt = source.GetOutputPort("time_to_target").Eval(diagram.GetSubsystemContext(source, context))
    assert ttt[0] == 0.0


def test_ruckig_retarget_through_input_port_is_continuous():
    """A re-target on the input port mid-motion is reached, continuously in q and q̇."""
    q_a, q_b = np.array([1.0, -0.5, 0.7]), np.array([-0.3, 0.4, 0.0])
    source = _ruckig()
    times, data, _, _ = _simulate(source, 4.0, _SwitchingTarget(q_a, q_b, t_switch=0.6))
    _check_kinematics(times, data, VMAX, AMAX, JMAX)
    at_switch = np.argmin(np.abs(times - 0.6))
    # Mid-motion at the re-target: still moving, far from the first target.
    assert np.linalg.norm(data["velocity"][at_switch]) > 0.3
    assert np.linalg.norm(data["position"][at_switch] - q_a) > 0.3
    assert np.allclose(data["position"][-1], q_b, atol=1e-9)
    assert np.allclose(data["velocity"][-1], 0.0, atol=1e-9)


def test_ruckig_time_to_target_at_initialization():
    """time_to_target after initialization equals ruckig's planned duration, then counts down."""
    source = _ruckig(targets=[(0.0, [1.0, 0.0, 0.0])])
    simulator = Simulator(source)
    simulator.Initialize()
    t0 = source.GetOutputPort("time_to_target").Eval(simulator.get_context())[0]
    # Independent bound: a rest-to-rest move of 1 rad needs ≥ 1/vmax + vmax/amax (trapezoid).
    assert t0 >= 1.0 / VMAX[0] + VMAX[0] / AMAX[0] - 1e-9
    simulator.AdvanceTo(0.5)
    t1 = source.GetOutputPort("time_to_target").Eval(simulator.get_context())[0]
    # The update at k·dt advances to (k+1)·dt; the last one before t = 0.5 is at 0.499 s.
    assert t1 == pytest.approx(t0 - 0.5, abs=1e-9)


@pytest.mark.parametrize(
    "overrides",
    [
        {"max_velocity": [1.0, 0.0, 1.0]},
        {"max_acceleration": -1.0},
        {"max_jerk": [1.0, 1.0]},
        {"dt": 0.0},
        {"targets": [(1.0, [0, 0, 0]), (0.5, [1, 1, 1])]},
    ],
)
def test_ruckig_bad_configuration_raises_config_error(overrides):
    """Non-positive limits, wrong sizes, dt <= 0 or an unsorted schedule raise ConfigError."""
    with pytest.raises(ConfigError):
        _ruckig(**overrides)


def test_ruckig_bad_targets_raise():
    """A schedule target of the wrong size raises PortSizeError; a NaN target input raises."""
    with pytest.raises(PortSizeError):
        _ruckig(targets=[(0.0, [1.0, 2.0])])
    source = _ruckig()
    context = source.CreateDefaultContext()
    source.GetInputPort("target").FixValue(context, [0.0, np.nan, 0.0])
    with pytest.raises(NonFiniteInputError):
        Simulator(source, context).AdvanceTo(0.01)
    unconnected = _ruckig()
    with pytest.raises(ConfigError):
        Simulator(unconnected).AdvanceTo(0.01)


def test_ruckig_error_result_raises_trajectory_error():
    """A ruckig error (here: a NaN velocity in the state) raises TrajectoryGenerationError."""
    source = _ruckig(targets=[(0.0, [1.0, 0.0, 0.0])])
    context = source.CreateDefaultContext()
    # A corrupted state is rejected by ruckig's own input validation.
    context.get_mutable_discrete_state(1).SetFromVector([np.nan, 0.0, 0.0])
    with pytest.raises(TrajectoryGenerationError, match="ruckig"):
        Simulator(source, context).AdvanceTo(0.01)


# ---- toppra ----------------------------------------------------------------------------------

WAYPOINTS = np.array([[0.0, 0.0, 0.0], [0.5, -0.3, 0.2], [1.0, 0.2, -0.4], [0.4, 0.6, 0.1]])


def test_toppra_passes_waypoints_in_order_within_limits():
    """Toppra's trajectory visits the waypoints in order, within limits, with an active limit."""
    source = ToppraTrajectorySource(
        WAYPOINTS, max_velocity=VMAX, max_acceleration=AMAX, start_time=0.2
    )
    duration = source.duration()
    times = np.linspace(0.0, 0.2 + duration + 0.3, 10001)
    context = source.CreateDefaultContext()
    q, v, a = [], [], []
    for t in times:
        context.SetTime(t)
        q.append(source.GetOutputPort("position").Eval(context))
        v.append(source.GetOutputPort("velocity").Eval(context))
        a.append(source.GetOutputPort("acceleration").Eval(context))
    q, v, a = np.array(q), np.array(v), np.array(a)
    step = times[1] - times[0]
    # Waypoint visits: the closest sample is within half a step of travel, in path order.
    visit_times = []
    for waypoint in WAYPOINTS:
        distances = np.linalg.norm(q - waypoint, axis=1)
        assert distances.min() <= np.linalg.norm(VMAX) * step
        visit_times.append(times[np.argmin(distances)])
    assert np.all(np.diff(visit_times) > 0)
    assert np.all(np.abs(v) <= VMAX * 1.01)
    assert np.all(np.abs(a) <= AMAX * 1.01)
    # Time-optimality: some velocity or acceleration limit is reached.
    assert max(np.max(np.abs(v) / VMAX), np.max(np.abs(a) / AMAX)) >= 0.99
    # Held at rest outside the motion.
    before, after = times < 0.2, times > 0.2 + duration
    assert np.allclose(q[before], WAYPOINTS[0]) and np.allclose(q[after], WAYPOINTS[-1])
    assert np.all(v[before | after] == 0.0) and np.all(a[before | after] == 0.0)
    # Finite differences of the position match the velocity output (smooth parts, 1e-3 rad/s).
    inside = np.flatnonzero((times > 0.25) & (times < 0.15 + duration))[1:-1]
    fd = (q[inside + 1] - q[inside - 1]) / (2 * step)
    assert np.max(np.abs(fd - v[inside])) < 1e-3


def test_toppra_bad_input_raises():
    """Wrong waypoint shapes, repeated waypoints and bad limits raise ConfigError."""
    with pytest.raises(ConfigError):
        ToppraTrajectorySource(np.zeros(3), max_velocity=1.0, max_acceleration=1.0)
    with pytest.raises(ConfigError):
        ToppraTrajectorySource(WAYPOINTS[[0, 1, 1, 2]], max_velocity=1.0, max_acceleration=1.0)
    with pytest.raises(ConfigError):
        ToppraTrajectorySource(WAYPOINTS, max_velocity=[1.0, 1.0], max_acceleration=1.0)
    with pytest.raises(ConfigError):
        ToppraTrajectorySource(WAYPOINTS, max_velocity=1.0, max_acceleration=0.0)


# ---- closed-form sources -----------------------------------------------------------------------


def _outputs(system, t):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    return [
        np.array(system.GetOutputPort(name).Eval(context))
        for name in ("position", "velocity", "acceleration")
    ]


def _check_finite_differences(system, times, h=1e-4, tol=1e-6):
    """Checks velocity and acceleration against central differences of the outputs."""
    for t in times:
        p_minus, v_minus, _ = _outputs(system, t - h)
        p_plus, v_plus, _ = _outputs(system, t + h)
        _, v, a = _outputs(system, t)
        assert np.allclose((p_plus - p_minus) / (2 * h), v, atol=tol, rtol=0)
        assert np.allclose((v_plus - v_minus) / (2 * h), a, atol=tol, rtol=0)


def _check_autodiff(system, times):
    """ToAutoDiffXd() gives the same outputs, and d(position)/dt by autodiff equals velocity."""
    autodiff = system.ToAutoDiffXd()
    context = autodiff.CreateDefaultContext()
    for t in times:
        context.SetTime(AutoDiffXd(t, [1.0]))
        expected = _outputs(system, t)
        for name, value in zip(("position", "velocity", "acceleration"), expected):
            result = autodiff.GetOutputPort(name).Eval(context)
            assert np.allclose([r.value() for r in result], value, atol=1e-14)
        position = autodiff.GetOutputPort("position").Eval(context)
        d_position = np.array(
            [p.derivatives()[0] if p.derivatives().size else 0.0 for p in position]
        )
        assert np.allclose(d_position, expected[1], atol=1e-12)


def test_minimum_jerk_derivatives_boundaries_and_autodiff():
    """Minimum jerk: FD-consistent derivatives, rest at both ends, same outputs in AutoDiffXd."""
    rng = np.random.default_rng(3)
    x0, x1 = rng.normal(size=4), rng.normal(size=4)
    source = MinimumJerkSource(x0, x1, 2.0, 0.5)
    _check_finite_differences(source, rng.uniform(0.6, 2.4, 10))
    for t, x in ((0.0, x0), (0.5, x0), (2.5, x1), (3.0, x1)):
        p, v, a = _outputs(source, t)
        assert np.allclose(p, x, atol=1e-12)
        assert np.allclose(v, 0, atol=1e-12) and np.allclose(a, 0, atol=1e-12)
    # Midpoint: by symmetry halfway, at the peak velocity 15/8 Δ/T.
    p, v, a = _outputs(source, 1.5)
    assert np.allclose(p, 0.5 * (x0 + x1)) and np.allclose(v, 15 / 8 * (x1 - x0) / 2.0)
    assert np.allclose(a, 0.0, atol=1e-12)
    _check_autodiff(source, [0.2, 0.9, 1.5, 2.2, 2.8])


def test_circle_derivatives_geometry_and_autodiff():
    """Circle: FD-consistent derivatives, radius and center kept, same outputs in AutoDiffXd."""
    rng = np.random.default_rng(5)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    w = np.cross(u, rng.normal(size=3))
    w /= np.linalg.norm(w)
    center, radius, frequency = np.array([0.4, -0.1, 0.8]), 0.15, 0.7
    source = CircleSource(center, radius, u, w, frequency, 0.3)
    _check_finite_differences(source, rng.uniform(0.0, 3.0, 10))
    for t in rng.uniform(0.0, 3.0, 5):
        p, v, a = _outputs(source, t)
        assert np.linalg.norm(p - center) == pytest.approx(radius, abs=1e-12)
        assert abs((p - center) @ np.cross(u, w)) < 1e-12
        assert np.linalg.norm(v) == pytest.approx(radius * 2 * np.pi * frequency, abs=1e-12)
    p, _, _ = _outputs(source, 0.0)
    assert np.allclose(p, center + radius * (np.cos(0.3) * u + np.sin(0.3) * w), atol=1e-12)
    _check_autodiff(source, [0.0, 0.4, 1.3])


def test_closed_form_sources_bad_input_raises():
    """Non-orthonormal axes, radius <= 0, duration <= 0 and size mismatch raise ConfigError."""
    with pytest.raises(ConfigError):
        CircleSource([0, 0, 0], 0.1, [1, 0, 0], [1, 1, 0])
    with pytest.raises(ConfigError):
        CircleSource([0, 0, 0], 0.0)
    with pytest.raises(ConfigError):
        MinimumJerkSource([0, 0], [1, 1], 0.0)
    with pytest.raises(ConfigError):
        MinimumJerkSource([0, 0], [1, 1, 1], 1.0)


def test_toppra_failure_raises_trajectory_error():
    """When toppra finds no parameterization (a vanishing acceleration limit), it is reported."""
    with pytest.raises(TrajectoryGenerationError, match="toppra"):
        ToppraTrajectorySource(WAYPOINTS, max_velocity=1.0, max_acceleration=1e-14)


def test_closed_form_sources_convert_inside_a_diagram():
    """A diagram holding both closed-form sources converts to AutoDiffXd with equal outputs."""
    builder = DiagramBuilder()
    jerk = builder.AddSystem(MinimumJerkSource([0.0, 1.0], [1.0, -1.0], 1.0))
    circle = builder.AddSystem(CircleSource([0.0, 0.0, 1.0], 0.2, frequency=0.5))
    builder.ExportOutput(jerk.GetOutputPort("velocity"), "jerk_velocity")
    builder.ExportOutput(circle.GetOutputPort("acceleration"), "circle_acceleration")
    diagram = builder.Build()
    autodiff = diagram.ToAutoDiffXd()
    context, autodiff_context = diagram.CreateDefaultContext(), autodiff.CreateDefaultContext()
    context.SetTime(0.4)
    autodiff_context.SetTime(AutoDiffXd(0.4))
    for name in ("jerk_velocity", "circle_acceleration"):
        expected = diagram.GetOutputPort(name).Eval(context)
        result = autodiff.GetOutputPort(name).Eval(autodiff_context)
        assert np.allclose([r.value() for r in result], expected, atol=1e-14)


def test_tabulated_reference_exact_at_knots_and_close_between():
    """MakeTabulatedReference = the closed-form circle at the knots (1e-12), close between.

    Between the knots (h = 5 ms) the Hermite position is within 1e-9 m and the linear
    acceleration within 1e-3 m/s² of the closed form; bad times → ConfigError.
    """
    from primo.systems.sources.closed_form_references import CircleSource
    from primo.systems.sources.tabulated_reference import MakeTabulatedReference

    circle = CircleSource([0.1, 0.0, 0.3], 0.05, frequency=0.2, phase=0.3)
    knots = 0.005 * np.arange(401)
    table = MakeTabulatedReference(circle, knots)
    exact_context, table_context = circle.CreateDefaultContext(), table.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for t, at_knot in [(t, True) for t in knots[::37]] + [
        (t, False) for t in rng.uniform(0.0, 2.0, 20)
    ]:
        exact_context.SetTime(t)
        table_context.SetTime(t)
        for name, tolerance in (("position", 1e-9), ("velocity", 1e-6), ("acceleration", 1e-3)):
            exact = circle.GetOutputPort(name).Eval(exact_context)
            tabulated = table.GetOutputPort(name).Eval(table_context)
            np.testing.assert_allclose(tabulated, exact, atol=1e-12 if at_knot else tolerance)
    with pytest.raises(ConfigError):
        MakeTabulatedReference(circle, [0.0])
    with pytest.raises(ConfigError):
        MakeTabulatedReference(circle, [0.0, 0.2, 0.1])
