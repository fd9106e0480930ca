"""The hindsight check of rollouts (jaxabc.hindsight) and unwinnable scenes."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxabc
from jaxabc import hindsight

# Shapes as in simulate_batch's doctest and tests/test_avoidance.py (a 4 x 8 grid, one mover,
# a 2-point path, 3 keys, 2 slots, the default steps), so that the pool compiles once for all.
KEYS = jax.random.split(jax.random.key(4), 3)
PATH = np.array([[1.0, 1.5], [7.0, 1.5]], np.float32)


def _channel(walker_at, step=0.0):
    """A 4x8 map whose only passage is a one-cell channel (y in [1, 2], x in [2, 6]) between
    open water at both ends, with one random walker of radius 0.5 (parked when ``step`` is 0)."""
    g = np.ones((4, 8), bool)
    g[1:3, :2] = False
    g[1:3, 6:] = False
    g[2, :] = False
    mv = jaxabc.Movers.random_walk([walker_at], step=step, radius=0.5, key=jax.random.key(1))
    return jaxabc.Scene.from_grid(g, (1.0, 1.5), (7.0, 1.5), movers=mv)


def _steps(runs):
    return np.asarray(runs.usv).shape[1]


@pytest.fixture(scope="module")
def blocked():
    scene = _channel([4.0, 1.5])  # parked in the middle of the channel
    return scene, jaxabc.simulate_batch(scene, PATH, KEYS, slots=2)


def test_parked_walker_in_the_only_passage_ends_not_reached_without_collision(blocked):
    scene, r = blocked
    assert not np.asarray(r.reached).any()
    assert not np.asarray(r.collided).any()
    # Independently: every step's separation from every mover stays above its radius.
    usv, mov = np.asarray(r.usv, np.float64), np.asarray(r.movers, np.float64)
    sep = np.linalg.norm(usv[:, :, None] - mov, axis=-1) - np.asarray(scene.movers.radius)
    assert sep.min() > 0
    # It waited in front of the walker instead of going back to the start.
    assert np.all(usv[:, -1, 0] > 2.0)
    tracks = hindsight.mover_tracks(scene, KEYS, steps=_steps(r))
    np.testing.assert_array_equal(np.asarray(tracks), np.asarray(r.movers))  # never arrived
    assert np.asarray(hindsight.can_get_through(scene, PATH, tracks)).tolist() == [-1] * 3


def test_mover_tracks_replay_the_random_walk_of_the_rollouts():
    # A walker that moves, in open water: until the vehicle arrives (after which the movers
    # freeze), the replayed tracks are the rollouts' mover positions.
    mv = jaxabc.Movers.random_walk([[4.0, 2.5]], step=0.3, radius=0.4, key=jax.random.key(2))
    scene = jaxabc.Scene.from_grid(np.zeros((4, 8), bool), (1.0, 1.5), (7.0, 1.5), movers=mv)
    runs = jaxabc.simulate_batch(scene, PATH, KEYS, slots=2)
    tracks = np.asarray(hindsight.mover_tracks(scene, KEYS, steps=_steps(runs)))
    mov = np.asarray(runs.movers)
    arrival = np.asarray(runs.arrival_time)
    for b in range(len(KEYS)):
        # Rows before the step of arrival (all rows if it never arrived).
        n = _steps(runs) if not np.isfinite(arrival[b]) else int(arrival[b] / 0.1) - 1
        assert n > 20
        np.testing.assert_allclose(tracks[b, :n], mov[b, :n], atol=1e-5)
        assert np.ptp(tracks[b, :n, 0], axis=0).sum() > 0.5  # it did move
    # Every motion of the simulated vehicle is one the search with the acceleration limit
    # tries (its speeds and arc lengths are on the search's lattice), so it arrives no later
    # than each rollout did.
    assert np.isfinite(arrival).all() and not np.asarray(runs.collided).any()
    first = np.asarray(hindsight.can_get_through(scene, PATH, tracks, accel_limit=True))
    assert np.all((first >= 40) & (first + 1 <= np.round(arrival / 0.1)))


def test_hindsight_finds_a_way_once_the_walker_is_elsewhere(blocked):
    scene, r = blocked
    tracks = np.array(hindsight.mover_tracks(scene, KEYS, steps=_steps(r)))
    tracks[:, :, 0] = [1.0, 2.6]  # the walker parked in the open water at the start instead
    first = np.asarray(hindsight.can_get_through(scene, PATH, tracks))
    # At fast_factor (rounded down to whole corridor samples): no sooner than the length
    # over 1.5 and sooner than at the nominal speed.
    assert np.all(np.floor(6.0 / 0.15) <= first + 1) and np.all(first + 1 < 60)
    # Asked for 5 cells to spare, the walker next to the start blocks every way.
    assert np.asarray(hindsight.can_get_through(scene, PATH, tracks, spare=5.0)).tolist() \
        == [-1] * 3


def test_accel_limit_arrives_when_the_acceleration_limit_allows(blocked):
    # The walker parked out of the way: starting at speed factor 1, the vehicle speeds up by
    # 0.2 a step (accel 2, dt 0.1) to 1.2, 1.4 and 1.5, reaching 0.12, 0.26 and 0.41 cells,
    # then goes 0.15 a step: 6 cells after 3 + ceil(5.59 / 0.15) = 41 steps (index 40). The
    # search without the limit arrives later here: its speeds are rounded down to whole
    # corridor samples (0.1255 cells a step on this path).
    scene, r = blocked
    tracks = np.array(hindsight.mover_tracks(scene, KEYS, steps=_steps(r)))
    tracks[:, :, 0] = [1.0, 2.6]
    first = np.asarray(hindsight.can_get_through(scene, PATH, tracks, accel_limit=True))
    assert first.tolist() == [40] * 3
    free = np.asarray(hindsight.can_get_through(scene, PATH, tracks))
    assert np.all(free >= 40)
    assert hindsight.speed_lattice(jaxabc.AvoidParams(), 0.1)[2:] == (-10, 15, (10,))
    with pytest.raises(ValueError, match="accel_limit"):
        hindsight.can_get_through(scene, PATH, tracks, accel_limit="yes")


def test_accel_limit_refuses_a_lattice_too_large(blocked, monkeypatch):
    # 601 arc lengths x 23 offsets x 26 speeds on this 6-cell path.
    scene, r = blocked
    tracks = hindsight.mover_tracks(scene, KEYS[:1], steps=5)
    monkeypatch.setattr(hindsight, "MAX_LATTICE", 601 * 23 * 26 - 1)
    with pytest.raises(ValueError, match="MAX_LATTICE"):
        hindsight.could_stay_clear(scene, PATH, tracks, accel_limit=True)
    with pytest.raises(ValueError, match="accel must be > 0"):
        hindsight.speed_lattice(jaxabc.AvoidParams(accel=0.0), 0.1)


@pytest.mark.parametrize("x, hit", [(1.05, True), (1.09, True), (1.11, False), (1.15, False)])
def test_accel_limit_knows_the_stopping_distance(x, hit):
    # A one-cell channel without room to step aside (margin 0.45) and a mover of radius 0.4
    # parked in it just ahead of the start. Braking from speed factor 1 at 0.2 a step, the
    # vehicle moves 0.08 + 0.06 + 0.04 + 0.02 = 0.2 cells before it stops, at x = 0.7: it
    # collides where the mover is closer than 0.4 beyond that. The simulated vehicle does (it
    # brakes at once), the search with the acceleration limit says so; the one without it has
    # the vehicle stop on the spot.
    g = np.ones((3, 9), bool)
    g[1] = False
    mv = jaxabc.Movers.constant_velocity([[x, 1.5]], [[0.0, 0.0]], radius=0.4)
    scene = jaxabc.Scene.from_grid(g, (0.5, 1.5), (8.5, 1.5), movers=mv, margin=0.45)
    path = np.array([[0.5, 1.5], [8.5, 1.5]], np.float32)
    run = jaxabc.simulate(scene, path, key=KEYS[0], steps=60)
    usv = np.asarray(run.usv, np.float64)
    assert abs(usv[:, 0].max() - 0.7) < 1e-5 and np.ptp(usv[:, 1]) < 1e-6
    assert bool(run.collided) == hit == (x - 0.7 < 0.4)
    tracks = hindsight.mover_tracks(scene, KEYS[:1], steps=60)
    clear = hindsight.could_stay_clear(scene, path, tracks, accel_limit=True)
    assert np.asarray(clear).tolist() == [not hit]
    assert np.asarray(hindsight.could_stay_clear(scene, path, tracks)).tolist() == [True]


def test_hindsight_rejects_bad_input(blocked):
    scene, _ = blocked
    keys = KEYS
    path = PATH
    with pytest.raises(ValueError, match="tracks"):
        hindsight.can_get_through(scene, path, np.zeros((1, 5, 3, 2), np.float32))
    with pytest.raises(ValueError, match="steps"):
        hindsight.mover_tracks(scene, keys, steps=0)
    with pytest.raises(ValueError, match="keys"):
        hindsight.mover_tracks(scene, np.zeros(2), steps=5)
    with pytest.raises(ValueError, match="result"):
        hindsight.can_get_through(scene, path[::-1], np.zeros((1, 5, 2, 2), np.float32))


def test_could_stay_clear_waiting_or_not(blocked):
    # A walker parked in the channel: waiting before it keeps clear (though the goal is out of
    # reach), for every key.
    scene, r = blocked
    tracks = hindsight.mover_tracks(scene, KEYS, steps=_steps(r))
    assert np.asarray(hindsight.could_stay_clear(scene, PATH, tracks)).tolist() == [True] * 3
    # Tracks that put a mover on the path's start and then sweep it along the whole path
    # (faster than the vehicle can back off): no motion keeps clear.
    steps = 40
    xs = np.linspace(1.0, 7.0, steps)
    sweep = np.stack([xs, np.full(steps, 1.5)], -1)[None, :, None, :].astype(np.float32)
    assert np.asarray(hindsight.could_stay_clear(scene, PATH, sweep)).tolist() == [False]
    with pytest.raises(ValueError, match="tracks"):
        hindsight.could_stay_clear(scene, PATH, sweep[0])


def test_simulate_batch_threads_give_the_same_rollouts(blocked):
    # The fixture ran with the default threads (the process's cores); one pool for all keys
    # gives the same rollouts bit for bit (same shapes: parts of 2 keys in 2 slots).
    scene, r = blocked
    one = jaxabc.simulate_batch(scene, PATH, KEYS, slots=2, threads=1)
    two = jaxabc.simulate_batch(scene, PATH, KEYS, slots=2, threads=2)
    for a, b, c in zip(r, one, two, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(b), np.asarray(c))
    with pytest.raises(ValueError, match="threads"):
        jaxabc.simulate_batch(scene, PATH, KEYS, slots=2, threads=0)
