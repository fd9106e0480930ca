"""jaxabc.polish and Config(polish=N): projected Adam on the path cost after the colony."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import clearance, polish

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref


def test_polish_stays_in_the_box_and_never_returns_worse_than_its_start():
    def f(x):
        return jnp.sum((x - jnp.array([3.0, -1.0])) ** 2)

    lo, hi = jnp.zeros(2), jnp.ones(2)
    x, c = jax.jit(lambda x0: polish.polish(f, x0, lo, hi, steps=200, learning_rate=0.1))(
        jnp.array([0.5, 0.5]))
    np.testing.assert_allclose(x, [1.0, 0.0], atol=1e-3)  # the box corner nearest (3, -1)
    np.testing.assert_allclose(c, f(x), rtol=1e-6)
    # A start at the minimum with steps far too large: the start itself comes back.
    x0 = jnp.array([0.25, 0.75])
    x, c = polish.polish(lambda x: jnp.sum((x - x0) ** 2), x0, lo, hi, steps=5,
                         learning_rate=10.0)
    np.testing.assert_array_equal(x, x0)
    assert float(c) == 0.0
    with pytest.raises(ValueError, match="steps"):
        polish.polish(f, x0, lo, hi, steps=0)


@pytest.fixture(scope="module")
def polished(small_cfg, key):
    cfg = small_cfg.replace(polish=30)
    out = []
    for i in (1, 2, 3, 4):
        scene = jaxabc.scenes.paper(i)
        base = jaxabc.solve(scene, key=key, config=small_cfg)  # compiled by test_solve too
        out.append((scene, base, jaxabc.solve(scene, key=key, config=cfg)))
    return out


def test_polish_after_the_same_colony_gives_certified_cheaper_paths(polished, small_cfg):
    # The cost the polish descends: the colony's, with the polish's penalty samples and
    # buffer, plus the penalty at each segment's closest approach.
    # (On the paper's 20x20 maps, no larger than planner.DIP_FROM, that is the colony's cost
    # with the polish's penalty samples.)
    assert max(jaxabc.scenes.paper(1).shape) <= jaxabc.planner.DIP_FROM
    dense = small_cfg.replace(penalty_samples=small_cfg.polish_samples).cost_params

    def descended(poly, scene):
        return float(jaxabc.path_cost(poly[1:-1], scene, dense))

    gain = []
    for scene, base, pol in polished:
        # The colony ran exactly as without the polish.
        np.testing.assert_array_equal(pol.history, base.history)
        assert int(pol.evaluations) == int(base.evaluations)
        # Only a certified polygon is taken; checked independently of the library.
        assert bool(pol.feasible)
        grid = np.asarray(scene.grid)
        assert ref.polyline_clearance(grid, np.asarray(pol.path, float)) >= 0.1 - 1e-5
        np.testing.assert_array_equal(pol.path[0], scene.start)
        np.testing.assert_array_equal(pol.path[-1], scene.goal)
        gain.append(descended(base.waypoints, scene) - descended(pol.waypoints, scene))
    # The polish lowers the cost it descends (never raising it by more than rounding).
    assert min(gain) > -1e-3 and sum(gain) > 0.01, gain


def test_polish_config_is_validated():
    with pytest.raises(ValueError, match="polish"):
        jaxabc.Config(polish=-1)
    with pytest.raises(ValueError, match="polish_rate"):
        jaxabc.Config(polish_rate=-0.1)
    with pytest.raises(ValueError, match="polish_samples"):
        jaxabc.Config(polish_samples=0)
    # The rate is a traced number: changing it does not change the compiled structure.
    assert jaxabc.Config(polish=5, polish_rate=0.1).structure == jaxabc.Config(polish=5).structure


def _serpentine():
    """40x40, four two-cell walls with the gap at alternate ends: a winding route on which
    the default polish ends just inside the margin (clearance 0.097 against 0.1)."""
    g = np.zeros((40, 40), bool)
    for i, c in enumerate((8, 16, 24, 32)):
        if i % 2 == 0:
            g[6:, c:c + 2] = True
        else:
            g[:34, c:c + 2] = True
    return jaxabc.Scene.from_grid(g, (2.5, 2.5), (37.5, 37.5), margin=0.1)


def test_a_polished_polygon_just_inside_the_margin_is_blended_with_a_clear_one(monkeypatch):
    scene = _serpentine()
    # Seeded from the route over cell centres, whose polished polygon ends just inside the
    # margin here (from half cells, the default on this 40x40 map, the colony's own polygon
    # is already certified and as short as the blend).
    monkeypatch.setattr(jaxabc.planner, "SEED_HALF_CELLS_UPTO", 0)
    key = jax.random.key(0)
    grid = np.asarray(scene.grid)
    lengths = {}
    for name, blends in (("none", ()), ("default", jaxabc.planner.POLISH_BLENDS)):
        monkeypatch.setattr(jaxabc.planner, "POLISH_BLENDS", blends)
        jax.clear_caches()  # POLISH_BLENDS is read when solve is traced
        res = jaxabc.solve(scene, key=key)
        assert bool(res.feasible)
        # Clear of the margin, checked independently of the library (in float64, strictly:
        # the certificate asks for planner.certify_slack to spare for its own rounding).
        assert ref.polyline_clearance(grid, np.asarray(res.path, float)) >= 0.1
        np.testing.assert_array_equal(res.path[-1], scene.goal)
        lengths[name] = _length(res.waypoints)  # the polygon (the path has its corners cut)
    # Without the final tightening (on by default on maps larger than DIP_FROM; this one is
    # 40x40) the same polygon is smoothed as it came out of the polish and blend.
    assert max(scene.shape) > jaxabc.planner.DIP_FROM
    loose = jaxabc.solve(scene, key=key, config=jaxabc.Config(tighten=0))
    assert bool(loose.feasible)
    assert ref.polyline_clearance(grid, np.asarray(loose.path, float)) >= 0.1
    jax.clear_caches()
    # Without the blends the colony's polygon is taken, about a cell longer.
    assert lengths["default"] < lengths["none"] - 0.5, lengths
    # The tightening takes back some of the polish's buffer from the walls.
    assert lengths["default"] < _length(loose.waypoints) - 0.01, (lengths,
                                                                   _length(loose.waypoints))
    # On a map this size the smoothing gives up (its bound fails along the segments at the
    # margin), and the path is the polygon with its corners cut: shorter than the
    # waypoints' polygon, and clear (checked above).
    poly = np.asarray(res.waypoints, float)
    assert _length(res.path) < _length(poly) - 0.02, (_length(res.path), _length(poly))
    assert float(res.length) == pytest.approx(_length(res.path), rel=1e-5)


def _four_connected_route(grid, start, goal):
    """Cell centres of a shortest 4-connected route (a BFS of its own): every segment between
    two side-by-side free cells keeps at least 0.5 from every blocked cell."""
    h, w = grid.shape
    prev = {start: None}
    todo = [start]
    for cell in todo:
        if cell == goal:
            break
        r, c = cell
        for nxt in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nxt[0] < h and 0 <= nxt[1] < w and not grid[nxt] and nxt not in prev:
                prev[nxt] = cell
                todo.append(nxt)
    route, cell = [], goal
    while cell is not None:
        route.append((cell[1] + 0.5, h - cell[0] - 0.5))
        cell = prev[cell]
    return np.array(route[::-1])


def _length(p):
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(p, float), axis=0), axis=-1)))


@pytest.mark.parametrize("seed", [0, 1])
def test_tighten_shortens_a_clear_polygon_and_keeps_the_margin(seed):
    rng = np.random.default_rng(seed)
    grid = rng.random((24, 24)) < 0.25
    grid[0, 0] = grid[-1, -1] = False
    grid[0, 1] = grid[1, 0] = grid[-1, -2] = grid[-2, -1] = False
    route = _four_connected_route(grid, (0, 0), (23, 23))
    assert ref.polyline_clearance(grid, route) >= 0.5 - 1e-9
    bits = clearance.neighbour_bits(clearance.pad_blocked(grid))
    margin = 0.1
    out = np.asarray(polish.tighten(jnp.asarray(route, jnp.float32), bits, 24, 24, margin,
                                    rounds=8, pieces=2), float)
    np.testing.assert_array_equal(out[0], route[0])
    np.testing.assert_array_equal(out[-1], route[-1])
    # Clear of the margin, checked independently of the library (float32 rounding aside).
    assert ref.polyline_clearance(grid, out) >= margin - 1e-5
    # Much shorter than the staircase, and never shorter than the exact any-angle optimum.
    optimum = ref.any_angle_shortest(grid, route[0], route[-1])
    assert optimum - 1e-4 <= _length(out) <= _length(route) - 0.5 * (_length(route) - optimum)
    # No slack below NEAR_CAP: nothing moves.
    still = polish.tighten(jnp.asarray(route, jnp.float32), bits, 24, 24,
                           clearance.NEAR_CAP, rounds=4, pieces=2)
    np.testing.assert_array_equal(still, np.asarray(route, np.float32))


@pytest.mark.parametrize("seed", [0, 1])
def test_chamfer_cuts_the_corners_of_a_tight_polygon_and_keeps_the_margin(seed):
    """A polygon pulled tight at the margin (tighten) has its corners cut, twice over: each
    level doubles the vertices, the path gets shorter, stays clear of the margin by an
    independent check, and never gets shorter than the exact optimum among the blocked
    cells grown by the margin's disc's inscribed square (margin / sqrt 2), a lower bound."""
    rng = np.random.default_rng(seed)
    grid = rng.random((24, 24)) < 0.25
    grid[0, 0] = grid[-1, -1] = False
    grid[0, 1] = grid[1, 0] = grid[-1, -2] = grid[-2, -1] = False
    route = _four_connected_route(grid, (0, 0), (23, 23))
    bits = clearance.neighbour_bits(clearance.pad_blocked(grid))
    margin = 0.1
    tight = polish.tighten(jnp.asarray(route, jnp.float32), bits, 24, 24, margin + 1e-5,
                           rounds=8, pieces=2)
    chamfer = jax.jit(polish.chamfer, static_argnums=(2, 3), static_argnames="rounds")
    one = chamfer(tight, bits, 24, 24, margin + 1e-5, rounds=4)
    two = chamfer(one, bits, 24, 24, margin + 1e-5, rounds=4)
    n = tight.shape[0]
    assert one.shape == (2 * n - 2, 2) and two.shape == (4 * n - 6, 2)
    for out in (one, two):
        out = np.asarray(out, float)
        np.testing.assert_array_equal(out[0], route[0])
        np.testing.assert_array_equal(out[-1], route[-1])
        assert ref.polyline_clearance(grid, out) >= margin - 1e-5
    lengths = [_length(p) for p in (tight, one, two)]
    bound = ref.any_angle_shortest(grid, route[0], route[-1], eps=margin / np.sqrt(2),
                                   push=1.001 * margin / np.sqrt(2))
    assert bound - 1e-4 <= lengths[2] < lengths[1] < lengths[0] - 0.01, (bound, lengths)
    # The chords lie in the corners: every new vertex is on an edge of the polygon before.
    def off(q, a, b):  # distance from q to the segment a-b
        d = b - a
        t = np.clip(np.dot(q - a, d) / max(np.dot(d, d), 1e-18), 0.0, 1.0)
        return np.linalg.norm(q - (a + t * d))

    t64 = np.asarray(tight, float)
    on_edge = [min(off(q, a, b) for a, b in zip(t64[:-1], t64[1:], strict=True))
               for q in np.asarray(one, float)]
    assert max(on_edge) < 1e-4
    # No slack below NEAR_CAP: no corner is cut.
    still = np.asarray(chamfer(tight, bits, 24, 24, clearance.NEAR_CAP, rounds=4))
    np.testing.assert_array_equal(still[1:-1:2], np.asarray(tight)[1:-1])
    np.testing.assert_array_equal(still[2:-1:2], np.asarray(tight)[1:-1])


def test_near_clearance_is_exact_below_its_cap():
    rng = np.random.default_rng(3)
    grid = rng.random((10, 12)) < 0.3
    bits = clearance.neighbour_bits(clearance.pad_blocked(grid))
    a = rng.uniform([-0.3, -0.3], [12.3, 10.3], (400, 2))
    ang = rng.uniform(0, 2 * np.pi, 400)
    b = a + rng.uniform(0, 1, 400)[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    got = np.asarray(clearance.near_clearance(jnp.asarray(a), jnp.asarray(b), bits, 10, 12))
    want = np.array([ref.polyline_clearance(grid, np.stack([p, q]))
                     for p, q in zip(a, b, strict=True)])
    np.testing.assert_allclose(got, np.minimum(want, clearance.NEAR_CAP), atol=1e-5)
    assert 0.2 < np.mean(want < clearance.NEAR_CAP) < 0.95  # both sides of the cap are tested


def test_tighten_config_is_validated():
    # The certificate's rounding allowance: 2 ulps of the largest coordinate.
    slack = jaxabc.planner.certify_slack((256, 128), np.float32)
    assert slack == pytest.approx(2 * 256 * float(np.finfo(np.float32).eps))
    with pytest.raises(ValueError, match="tighten"):
        jaxabc.Config(tighten=-1)
    assert jaxabc.Config(tighten=3).tighten == 3
    assert jaxabc.Config().structure != jaxabc.Config(tighten=0).structure
