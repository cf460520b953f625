"""Simulating a built chapter-3 loop with its stop rules (errors become a message).

A goal simulation never raises for a failed run: errors raised inside the simulation
(non-finite inputs/torques, solver failures) end it and are returned as a message, and the
:class:`~primo.systems.monitors.stop_rules.StopRules` may end it early (a limit violated, or
at rest).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydrake.systems.analysis import Simulator

from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.wall_time import AdvanceOrReport, AttachWallTimeLimit

if TYPE_CHECKING:  # build.py imports this module (its settle run): no import at run time
    from primo.diagrams.soft_priority.build import SoftPriorityBuilt


def run_built(built: SoftPriorityBuilt, scenario: SoftPriorityScenario):
    """Simulates ``built`` (its StopRules may end it early); returns (simulator, error message).

    Errors raised inside the simulation (non-finite inputs/torques, solver failures) end the run
    and are returned as a message instead of propagating.
    """
    return run_built_in(built, scenario, built.diagram.CreateDefaultContext())


def run_built_in(built: SoftPriorityBuilt, scenario: SoftPriorityScenario, context):
    """:func:`run_built` from a given root ``context`` (its plant state is overwritten).

    The stop rules keep their state in ``context``: a fresh context starts a fresh run.
    """
    simulator = Simulator(built.diagram, context)
    built.configure_integrator(simulator)
    built.set_initial_state(context)
    AttachWallTimeLimit(simulator, built.diagram)
    error = AdvanceOrReport(simulator, scenario.duration, initialize=True)
    built.error = error
    return simulator, error
