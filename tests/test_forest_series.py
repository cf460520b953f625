"""primo.systems.dynamics.forest_series: a point's x, ẋ, ẍ over samples against Drake's own.

The reference is Drake on a separate context, sample by sample: CalcPointsPositions,
CalcJacobianTranslationalVelocity (J_P, so ẋ = J_P v) and CalcBiasTranslationalAcceleration
(J̇_P v, so ẍ = J_P v̇ + J̇_P v). Tolerance 1e-12 (the values are O(1) m, O(10) m/s, O(100)
m/s²; measured ≤ 1e-14). Random states are seeded.
"""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from primo import models
from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.dynamics.forest_series import drake_point_series, point_series
from primo.systems.dynamics.kinematic_forest import KinematicForest


def _drake_series(plant, frame, p_FoP_F, q, v, vdot):
    context, world = plant.CreateDefaultContext(), plant.world_frame()
    x, xd, xdd = [], [], []
    for k in range(q.shape[1]):
        plant.SetPositions(context, q[:, k])
        plant.SetVelocities(context, v[:, k])
        x.append(plant.CalcPointsPositions(context, frame, p_FoP_F, world)[:, 0])
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, p_FoP_F, world, world
        )
        bias = plant.CalcBiasTranslationalAcceleration(
            context, JacobianWrtVariable.kV, frame, p_FoP_F, world, world
        )[:, 0]
        xd.append(J @ v[:, k])
        xdd.append(J @ vdot[:, k] + bias)
    return np.array(x).T, np.array(xd).T, np.array(xdd).T


@pytest.mark.parametrize(
    ("model_name", "frame_key", "offset"),
    [("coman_upper", "ee", (0.02, -0.01, 0.05)), ("planar3", "tip", (0.0, 0.0, 0.0))],
)
def test_point_series_equals_drake(model_name, frame_key, offset):
    """x, ẋ, ẍ of a point (COMAN's EE with an offset, planar3's tip) equal Drake's (1e-12)."""
    model = models.load(model_name)
    plant = model.plant
    frame = model.frame(frame_key)
    n, samples = plant.num_velocities(), 40
    rng = np.random.default_rng(11)
    q = rng.uniform(-1.5, 1.5, (n, samples))
    v = rng.uniform(-3.0, 3.0, (n, samples))
    vdot = rng.uniform(-20.0, 20.0, (n, samples))
    p_FoP_F = np.array(offset)
    forest = KinematicForest.from_plant(plant, include_damping=True)
    points = forest.points([frame], [p_FoP_F])
    expected = _drake_series(plant, frame, p_FoP_F, q, v, vdot)
    x, xd, xdd = point_series(forest, points, q, v, vdot)
    for got, want in zip((x, xd, xdd), expected, strict=True):
        assert got.shape == (3, samples)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # positions only, and positions with velocities: the same numbers
    np.testing.assert_allclose(point_series(forest, points, q), expected[0], rtol=0, atol=1e-12)
    x2, xd2 = point_series(forest, points, q, v)
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(xd2, xd)
    assert np.abs(xdd).max() > 1.0  # the random accelerations are not all ~0


def test_point_series_bad_arguments():
    """Wrong shapes, v̇ without v and two points: ConfigError naming the argument."""
    model = models.load("planar3")
    forest = KinematicForest.from_plant(model.plant, include_damping=True)
    points = forest.points([model.frame("tip")])
    q = np.zeros((3, 5))
    with pytest.raises(ConfigError, match="q must be 3 × 5") as info:
        point_series(forest, points, np.zeros((2, 5)))
    assert info.value.key == "q"
    with pytest.raises(ConfigError, match="v must be 3 × 5"):
        point_series(forest, points, q, np.zeros((3, 4)))
    with pytest.raises(ConfigError, match="vdot needs v"):
        point_series(forest, points, q, None, q)
    with pytest.raises(ConfigError, match="one point, got 2"):
        point_series(forest, forest.points([model.frame("tip"), model.frame("link1")]), q)


def test_point_series_refuses_a_floating_base():
    """ANYmal's floating base: ModelError (the series are for fixed-base forests)."""
    model = models.load("anymal")
    forest = KinematicForest.from_plant(model.plant, include_damping=True)
    frame = model.plant.GetFrameByName("base")
    with pytest.raises(ModelError, match="fixed-base forest"):
        point_series(forest, forest.points([frame]), np.zeros((model.plant.num_positions(), 2)))


def test_drake_point_series_equals_the_forest_series():
    """The Drake fallback (plants outside the forest) and the forest agree (1e-12)."""
    model = models.load("coman_upper")
    frame = model.frame("ee")
    n = model.plant.num_velocities()
    rng = np.random.default_rng(12)
    q, v, vdot = (rng.uniform(-1.0, 1.0, (n, 15)) * s for s in (1.5, 3.0, 20.0))
    forest = KinematicForest.from_plant(model.plant, include_damping=True)
    offset = np.array([0.01, 0.02, -0.03])
    points = forest.points([frame], [offset])
    for args in ((q,), (q, v), (q, v, vdot)):
        fast = point_series(forest, points, *args)
        slow = drake_point_series(model.plant, frame, offset, *args)
        fast, slow = (part if isinstance(part, tuple) else (part,) for part in (fast, slow))
        assert len(fast) == len(args)
        for got, want in zip(fast, slow, strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_scores_take_drake_series_outside_the_forest(monkeypatch):
    """A controller model the forest refuses is scored with Drake's series (the same values)."""
    from primo.diagrams.registry import load_scenario
    from primo.diagrams.soft_priority import build as spb
    from primo.diagrams.soft_priority import scores
    from primo.systems.dynamics.forest_topology import UnsupportedForestError

    built = spb.MakeSoftPriorityDiagram(load_scenario("coman_tracking", ["logger.rerun=false"]))
    n = built.nq
    rng = np.random.default_rng(13)
    q, v, vdot = (rng.uniform(-1.0, 1.0, (n, 10)) * s for s in (1.5, 3.0, 20.0))
    fast = (*scores.ee_series(built, q, v, vdot), scores.full_ee_series(built, q))
    assert scores._forest_of(built.ctrl_model) is not None

    def refuse(*_args, **_kwargs):
        raise UnsupportedForestError("ball", "a joint the forest does not model")

    monkeypatch.setattr(scores.KinematicForest, "from_plant", refuse)
    monkeypatch.setattr(scores, "_FORESTS", {})
    slow = (*scores.ee_series(built, q, v, vdot), scores.full_ee_series(built, q))
    assert scores._forest_of(built.ctrl_model) is None
    for got, want in zip(slow, fast, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
