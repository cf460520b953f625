"""The result of a scenario builder: the diagram and the handles the runners need."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Error-controlled integrators of continuous plants stop with SimulationError below this step
# instead of creeping forward for hours on a loop too stiff for them (planar3 with λ_JM = 1e9:
# RK3 steps of ≈ 2.5e-9 s, 4e8 steps per simulated second). The shipped continuous scenarios'
# smallest adapted steps are 6.6e-5 s (coman_switching) and 1e-4 s (planar2_shaping).
MINIMUM_STEP_SIZE = 1e-6  # [s]


@dataclass
class BuiltDiagram:
    """A built closed-loop diagram with its main subsystems.

    A scenario family whose metrics need more facts (targets, segment timing, run handles)
    subclasses it with typed fields: ``@dataclass(kw_only=True) class HandBuilt(BuiltDiagram)``
    in ``diagrams/<family>/build.py``.

    Attributes:
        diagram: the Drake ``Diagram``.
        plant: the simulated ``MultibodyPlant``.
        controller: the controller system.
        loggers: named ``VectorLogSink``s (and the rerun logger under ``"rerun"``).
        initial_q: initial generalized positions for simulation (``None`` for linearization).
        equilibrium: the plant state [q; v] to linearize about (linearization builds only).
        integrator: ``(name, step [s])`` for Drake's ``ResetIntegratorFromFlags`` when the
            scenario asks for a particular integrator of its continuous plant (``None``:
            Drake's default, error-controlled RK3).
    """

    diagram: object
    plant: object
    controller: object
    loggers: dict = field(default_factory=dict)
    initial_q: np.ndarray | None = None
    equilibrium: np.ndarray | None = None
    integrator: tuple[str, float] | None = None

    def configure_integrator(self, simulator) -> None:
        """Applies :attr:`integrator` to ``simulator`` and the minimum-step guard.

        An error-controlled integrator of a continuous diagram throws (a RuntimeError the
        runners turn into :class:`primo.systems.core.errors.SimulationError`) instead of taking
        steps
        below :data:`MINIMUM_STEP_SIZE`.
        """
        if self.integrator is not None:
            from pydrake.systems.analysis import ResetIntegratorFromFlags

            ResetIntegratorFromFlags(simulator, *self.integrator)
        integrator = simulator.get_mutable_integrator()
        if simulator.get_context().num_continuous_states() and not integrator.get_fixed_step_mode():
            integrator.set_requested_minimum_step_size(MINIMUM_STEP_SIZE)
            integrator.set_throw_on_minimum_step_size_violation(True)

    def set_initial_state(self, diagram_context) -> None:
        """Writes the initial (or equilibrium) plant state into a diagram context."""
        plant_context = self.plant.GetMyMutableContextFromRoot(diagram_context)
        if self.equilibrium is not None:
            self.plant.SetPositionsAndVelocities(plant_context, self.equilibrium)
        elif self.initial_q is not None:
            self.plant.SetPositions(plant_context, self.initial_q)
