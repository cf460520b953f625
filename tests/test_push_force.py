"""primo.systems.sources.disturbances.PushForce: a push given by its direction and magnitude."""

import numpy as np
import pytest

from primo.systems.core.errors import ConfigError
from primo.systems.sources.disturbances import PushForce


def test_push_force_keeps_the_direction_and_sets_the_magnitude():
    """Random directions and magnitudes: ‖F‖ = m (1e-14) and F ∥ the direction, same sense."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        direction = rng.normal(size=3)
        magnitude = rng.uniform(20.0, 120.0)
        force = PushForce(direction, magnitude)
        assert np.linalg.norm(force) == pytest.approx(magnitude, rel=1e-14)
        # Parallel and pointing the same way: the cross product vanishes, the dot product > 0.
        assert np.linalg.norm(np.cross(force, direction)) <= 1e-12 * magnitude
        assert force @ direction > 0


def test_push_force_without_magnitude_is_the_given_vector():
    """Magnitude 0: the force as given."""
    assert np.array_equal(PushForce([0.0, 40.0, -2.0]), [0.0, 40.0, -2.0])


def test_normalized_gaussian_directions_are_uniform_on_the_circle():
    """Normalized isotropic Gaussian directions are uniform in azimuth (a histogram test)."""
    # Horizontal directions drawn as a batch does (σ = (1, 1, 0)): the azimuth histogram of
    # 40 000 samples is flat to within 5 standard errors per bin.
    rng = np.random.default_rng(7)
    samples = np.array([PushForce(rng.normal(size=3) * [1, 1, 0], 60.0) for _ in range(40_000)])
    assert np.allclose(samples[:, 2], 0.0)
    counts, _ = np.histogram(
        np.arctan2(samples[:, 1], samples[:, 0]), bins=8, range=(-np.pi, np.pi)
    )
    expected = len(samples) / 8
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


@pytest.mark.parametrize(
    "force, magnitude, key",
    [
        ([0.0, 0.0, 0.0], 30.0, "push.force"),
        ([1.0, np.nan, 0.0], 0.0, "push.force"),
        ([1.0, 0.0], 0.0, "push.force"),
        ([1.0, 0.0, 0.0], -5.0, "push.magnitude"),
        ([1.0, 0.0, 0.0], np.inf, "push.magnitude"),
    ],
)
def test_push_force_refuses_bad_input_naming_the_key(force, magnitude, key):
    """A zero direction with a magnitude, NaN, a 2-vector, a negative or infinite magnitude."""
    with pytest.raises(ConfigError) as error:
        PushForce(force, magnitude)
    assert key in str(error.value)
