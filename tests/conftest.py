"""Shared pytest fixtures: small inline plants that do not depend on the model registry."""

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from primo.models import sdf


def make_chain_plant(n: int = 3) -> MultibodyPlant:
    """A finalized n-link spatial chain (alternating z/y axes) with valid inertias, no geometry."""
    elements, parent = [], "world"
    for i in range(n):
        elements.append(
            sdf.link(
                f"l{i}",
                sdf.inertial(1.0 + 0.5 * i, (0, 0.02, 0.2), (0.02, 0.021, 0.005)),
                (0, 0, 0.4 * i),
            )
        )
        elements.append(
            sdf.revolute_joint(
                f"j{i}", parent, f"l{i}", (0, 1, 0) if i % 2 else (0, 0, 1), -2.5, 2.5, 3.0, 80.0
            )
        )
        parent = f"l{i}"
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf.model("chain", elements), "sdf")
    plant.Finalize()
    return plant


@pytest.fixture
def chain_plant():
    """A 3-link chain plant (see make_chain_plant)."""
    return make_chain_plant(3)


@pytest.fixture
def rng():
    """A seeded random generator."""
    return np.random.default_rng(1234)


def hand_pidc_inputs(hand, squeeze: float = 60.0) -> dict:
    """Valid PIDC inputs for the lwr_hand: the grasp at rest, the box model, equal squeezes [N]."""
    return dict(
        state=np.r_[hand.default_q, np.zeros(34)],
        position_desired=[0.0, 0.0, 0.3],
        velocity_desired=np.zeros(3),
        acceleration_desired=np.zeros(3),
        orientation_desired=[1.0, 0.0, 0.0, 0.0],
        contact_force_desired=[squeeze] * 4,
        object_model=[9.2, 0.2, 0.2, 0.3, 0.0, 0.0, 0.0],
    )


def anymal_feet_pidc_config(**options):
    """PidcConfig of ANYmal's four point feet (normals up), floating-base pose task, posture."""
    from primo.systems.controllers.pidc.config import Contact, PidcConfig

    base = dict(
        contacts=tuple(
            Contact(f"{leg}_FOOT", "point", (0.0, 0.0, 1.0)) for leg in ("LF", "RF", "LH", "RH")
        ),
        motion="object",
        task_frame="base",
        kp=(1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0),
        kd=(350.0, 350.0, 350.0, 40.0, 40.0, 40.0),
        posture_kp=50.0,
        posture_kd=5.0,
    )
    base.update(options)
    return PidcConfig(**base)
