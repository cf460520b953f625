"""Closed-loop linearization and stability with Drake's ``Linearize``.

The closed loop (plant + controller + constant references) is linearized at an equilibrium
x* with ``pydrake.systems.primitives.Linearize``, which converts the whole diagram to
AutoDiffXd (every primo controller supports that, see :mod:`primo.systems.controllers.interface`).
:func:`FiniteDifferenceA` gives an independent A from central differences of the
closed-loop time derivatives, used by the tests to check Linearize.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import InputPortSelection, OutputPortSelection
from pydrake.systems.primitives import Linearize

from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.simulate import BuildScenario, ConfigFile, OutDir, write_json
from primo.systems.core.errors import ConfigError, PrimoError


class NotAnEquilibriumError(PrimoError, ValueError):
    """The state to linearize about is not an equilibrium of the closed loop."""


@dataclass
class StabilityReport:
    """Eigen-analysis of a linearized closed loop.

    Attributes:
        A: the state matrix.
        eigenvalues: its eigenvalues.
        discrete: True for a discrete-time loop (x[n+1] = A x[n]).
        margin: spectral abscissa max Re λ (continuous) or spectral radius max |λ| (discrete).
        stable: asymptotically stable (margin < −tol, or < 1 − tol for discrete time).
        max_derivative_at_equilibrium: ‖ẋ(x*)‖∞ (or ‖x[n+1] − x[n]‖∞), the equilibrium check.
    """

    A: np.ndarray
    eigenvalues: np.ndarray
    discrete: bool
    margin: float
    stable: bool
    max_derivative_at_equilibrium: float

    def verdict(self) -> str:
        """One line: stable or not, with the spectral abscissa / radius."""
        kind = "spectral radius" if self.discrete else "spectral abscissa"
        word = "asymptotically stable" if self.stable else "NOT asymptotically stable"
        return f"{word}: {kind} = {self.margin:.6g} ({len(self.eigenvalues)} states)"


def _state_vector(system, context) -> tuple[np.ndarray, bool]:
    if context.num_continuous_states() and context.num_discrete_state_groups():
        raise PrimoError("cannot analyze a loop with both continuous and discrete states")
    if context.num_continuous_states():
        return context.get_continuous_state_vector().CopyToVector(), False
    return context.get_discrete_state_vector().CopyToVector(), True


def _derivative(system, context, discrete: bool) -> np.ndarray:
    if discrete:
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        return (
            update.get_vector().CopyToVector() - context.get_discrete_state_vector().CopyToVector()
        )
    return system.EvalTimeDerivatives(context).CopyToVector()


def LinearizeClosedLoop(system, context, *, equilibrium_tolerance: float = 1e-6):
    """Linearizes a closed loop (no inputs, no outputs) at the state in ``context``.

    Raises:
        NotAnEquilibriumError: ‖ẋ‖∞ at the state exceeds ``equilibrium_tolerance``.
    """
    _, discrete = _state_vector(system, context)
    residual = float(np.max(np.abs(_derivative(system, context, discrete)), initial=0.0))
    if residual > equilibrium_tolerance:
        raise NotAnEquilibriumError(
            f"system {system.get_name()!r}: the state is not an equilibrium "
            f"(max |ẋ| = {residual:.3g} > {equilibrium_tolerance:g}); if the rest set is a "
            "flat valley, linearize at this near-rest state with a larger "
            "--equilibrium-tolerance"
        )
    linear = Linearize(
        system,
        context,
        input_port_index=InputPortSelection.kNoInput,
        output_port_index=OutputPortSelection.kNoOutput,
        equilibrium_check_tolerance=equilibrium_tolerance,
    )
    return linear, residual


def FiniteDifferenceA(system, context, *, step: float = 1e-6) -> np.ndarray:
    """A = ∂ẋ/∂x by central differences of the closed-loop dynamics (independent of AutoDiff)."""
    x0, discrete = _state_vector(system, context)
    work = context.Clone()
    columns = []
    for i in range(x0.size):
        h = step * max(1.0, abs(x0[i]))
        values = []
        for sign in (1.0, -1.0):
            x = x0.copy()
            x[i] += sign * h
            if discrete:
                work.SetDiscreteState(x)
                values.append(
                    system.EvalUniquePeriodicDiscreteUpdate(work).get_vector().CopyToVector()
                )
            else:
                work.SetContinuousState(x)
                values.append(system.EvalTimeDerivatives(work).CopyToVector())
        columns.append((values[0] - values[1]) / (2 * h))
    return np.stack(columns, axis=1)


def AnalyzeStability(
    system, context, *, tolerance: float = 1e-9, equilibrium_tolerance: float = 1e-6
) -> StabilityReport:
    """Linearizes at the state in ``context`` and classifies the equilibrium.

    Args:
        system: a closed loop without inputs (a Diagram of plant and controller).
        context: its context holding the state to linearize at.
        tolerance: eigenvalues need real part < −tolerance (|z| < 1 − tolerance) to be stable.
        equilibrium_tolerance: the largest ‖ẋ‖∞ accepted at the state (raise it for loops whose
            rest set is a flat valley, where no isolated equilibrium exists; the residual is
            reported).
    """
    linear, residual = LinearizeClosedLoop(
        system, context, equilibrium_tolerance=equilibrium_tolerance
    )
    A = np.asarray(linear.A())
    discrete = linear.time_period() > 0
    eigenvalues = np.linalg.eigvals(A) if A.size else np.zeros(0, dtype=complex)
    if discrete:
        margin = float(np.max(np.abs(eigenvalues), initial=0.0))
        stable = margin < 1.0 - tolerance
    else:
        margin = float(np.max(eigenvalues.real, initial=-np.inf))
        stable = margin < -tolerance
    return StabilityReport(
        A=A,
        eigenvalues=eigenvalues,
        discrete=discrete,
        margin=margin,
        stable=stable,
        max_derivative_at_equilibrium=residual,
    )


def RunLinearize(
    name: str,
    *,
    overrides=(),
    out: str | Path | None = None,
    quiet: bool = False,
    equilibrium_tolerance: float = 1e-6,
    allow_unstable: bool = False,
    config: str | Path | None = None,
):
    """Linearizes scenario ``name`` at its equilibrium; writes eigenvalues and a pole plot.

    ``equilibrium_tolerance`` is the largest ‖ẋ‖∞ accepted at the linearization state;
    ``allow_unstable`` accepts negative gains (to study the unstable loop's poles).
    """
    from primo.analysis.plots import plot_poles  # lazy: matplotlib only when a figure is asked for

    if not (np.isfinite(equilibrium_tolerance) and equilibrium_tolerance > 0):
        raise ConfigError(
            f"--equilibrium-tolerance must be a finite number > 0, got {equilibrium_tolerance}",
            key="equilibrium-tolerance",
        )
    entry = get_scenario(name)
    scenario = load_scenario(name, overrides, ConfigFile(config), allow_unstable=allow_unstable)
    built = BuildScenario(entry, name, scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context, equilibrium_tolerance=equilibrium_tolerance)
    out_dir = OutDir(out, f"{name}_linearize")
    write_json(
        out_dir / "eigenvalues.json",
        {
            "eigenvalues_real": report.eigenvalues.real.tolist(),
            "eigenvalues_imag": report.eigenvalues.imag.tolist(),
            "discrete": report.discrete,
            "margin": report.margin,
            "stable": report.stable,
            "max_derivative_at_equilibrium": report.max_derivative_at_equilibrium,
            "equilibrium_tolerance": equilibrium_tolerance,
        },
    )
    plot_poles(
        report.eigenvalues,
        discrete=report.discrete,
        title=f"{name}: closed-loop poles",
        path=out_dir / "poles.png",
    )
    if not quiet:
        residual = report.max_derivative_at_equilibrium
        where = "its equilibrium" if residual <= 1e-6 else "a near-rest state"
        print(f"scenario {name}: linearized at {where} (max |ẋ| = {residual:.2g})")
        print(f"  {report.verdict()}")
        print(f"  wrote {out_dir / 'eigenvalues.json'}, {out_dir / 'poles.png'}")
    return report
