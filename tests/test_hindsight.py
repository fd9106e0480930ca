"""The hindsight check of rollouts (jaxabc.hindsight) and unwinnable scenes."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxabc
from jaxabc import hindsight

STEPS = 400


def _channel(walker_at):
    """A 7x20 map whose only passage is a one-cell channel (y in [3, 4], x in [4, 16]); a
    parked random walker (speed 0) at ``walker_at``, and a constant-velocity mover in the open
    water at the far end."""
    g = np.ones((7, 20), bool)
    g[1:6, :4] = False
    g[1:6, 16:] = False
    g[3, :] = False
    park = jaxabc.Movers.random_walk([walker_at], step=0.0, radius=0.4, key=jax.random.key(1))
    cv = jaxabc.Movers.constant_velocity([[18.0, 2.0]], [[0.0, 0.3]], radius=0.3)
    return jaxabc.Scene.from_grid(g, (1.5, 3.5), (18.5, 3.5), movers=park.concat(cv))


PATH = np.array([[1.5, 3.5], [18.5, 3.5]], np.float32)


@pytest.fixture(scope="module")
def blocked():
    scene = _channel([10.5, 3.5])
    keys = jax.random.split(jax.random.key(4), 1)
    return scene, keys, jaxabc.simulate_batch(scene, PATH, keys, steps=STEPS)


def test_parked_walker_in_the_only_passage_ends_not_reached_without_collision(blocked):
    scene, keys, r = blocked
    assert not np.asarray(r.reached).any()
    assert not np.asarray(r.collided).any()
    # Independently: every step's separation from every mover stays above its radius.
    usv, mov = np.asarray(r.usv, np.float64), np.asarray(r.movers, np.float64)
    sep = np.linalg.norm(usv[:, :, None] - mov, axis=-1) - np.asarray(scene.movers.radius)
    assert sep.min() > 0
    # It waited in front of the walker instead of going back to the start.
    assert np.all(usv[:, -1, 0] > 6.0)
    tracks = hindsight.mover_tracks(scene, keys, steps=STEPS)
    assert np.ptp(np.asarray(tracks)[0, :, 1, 1]) > 1.0  # the other mover moved
    np.testing.assert_array_equal(np.asarray(tracks), np.asarray(r.movers))  # never arrived
    assert np.asarray(hindsight.can_get_through(scene, PATH, tracks)).tolist() == [-1]


def test_hindsight_finds_a_way_once_the_walker_is_elsewhere(blocked):
    scene, keys, _ = blocked
    tracks = np.array(hindsight.mover_tracks(scene, keys, steps=STEPS))
    tracks[:, :, 0] = [2.0, 1.5]  # the walker parked in the open water at the start instead
    first = np.asarray(hindsight.can_get_through(scene, PATH, tracks))
    # At fast_factor (rounded down to whole corridor samples): no sooner than the length
    # over 1.5 and sooner than at the nominal speed.
    assert 0 <= first[0] and np.floor(17.0 / 0.15) <= first[0] + 1 < 170
    # Asked for 5 cells to spare, the mover near the goal blocks every way.
    assert np.asarray(hindsight.can_get_through(scene, PATH, tracks, spare=5.0)).tolist() == [-1]


def test_hindsight_rejects_bad_input(blocked):
    scene, keys, _ = blocked
    path = PATH
    with pytest.raises(ValueError, match="tracks"):
        hindsight.can_get_through(scene, path, np.zeros((1, 5, 3, 2), np.float32))
    with pytest.raises(ValueError, match="steps"):
        hindsight.mover_tracks(scene, keys, steps=0)
    with pytest.raises(ValueError, match="keys"):
        hindsight.mover_tracks(scene, np.zeros(2), steps=5)
    with pytest.raises(ValueError, match="result"):
        hindsight.can_get_through(scene, path[::-1], np.zeros((1, 5, 2, 2), np.float32))
