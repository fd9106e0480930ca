"""End-to-end planning: result structure, certified feasibility against the reference
geometry, optimality bounds, determinism, batching, tracing and argument validation."""

from __future__ import annotations

import contextlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc

try:
    from . import reference as ref
    from .conftest import tiny_grid
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref
    from conftest import tiny_grid

def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


def _cell(scene, p):
    return ref.xy_to_cell(scene.shape, float(p[0]), float(p[1]))


@pytest.fixture(scope="module")
def paper_results(small_cfg, key):
    out = []
    for i in (1, 2, 3, 4):
        scene = jaxabc.scenes.paper(i)
        out.append((scene, _np(jaxabc.solve(scene, key=key, config=small_cfg))))
    return out


@pytest.fixture(scope="module")
def paper_refs(paper_results):
    refs = []
    for scene, _ in paper_results:
        g = np.asarray(scene.grid)
        octile = ref.octile_dijkstra(g, _cell(scene, scene.start), _cell(scene, scene.goal))
        any_angle = ref.any_angle_shortest(g, np.asarray(scene.start, np.float64),
                                           np.asarray(scene.goal, np.float64))
        refs.append((octile, any_angle))
    return refs


# --------------------------------------------------------------------------------------------
# Result structure
# --------------------------------------------------------------------------------------------


def test_result_shapes(paper_results, small_cfg):
    scene, r = paper_results[0]
    k = small_cfg.waypoints
    assert isinstance(r, jaxabc.Result)
    assert r.waypoints.shape == (k + 2, 2)
    assert r.path.ndim == 2 and r.path.shape[1] == 2 and r.path.shape[0] > k + 2
    assert r.history.shape == (small_cfg.iterations,)
    for name in ("length", "feasible", "clearance", "cost", "evaluations", "grid_length"):
        assert getattr(r, name).shape == (), name
    assert r.feasible.dtype == np.bool_
    assert r.path.dtype == np.float32 and r.waypoints.dtype == np.float32


def test_path_ends_exactly_at_start_and_goal(paper_results):
    for scene, r in paper_results:
        start, goal = np.asarray(scene.start), np.asarray(scene.goal)
        np.testing.assert_array_equal(r.path[0], start)
        np.testing.assert_array_equal(r.path[-1], goal)
        np.testing.assert_array_equal(r.waypoints[0], start)
        np.testing.assert_array_equal(r.waypoints[-1], goal)


def test_length_is_polyline_length(paper_results):
    for _, r in paper_results:
        want = np.linalg.norm(np.diff(r.path.astype(np.float64), axis=0), axis=1).sum()
        assert float(r.length) == pytest.approx(want, rel=1e-5)


def test_paper_scenes_feasible_and_certified_by_reference(paper_results):
    for scene, r in paper_results:
        g = np.asarray(scene.grid)
        margin = float(scene.margin)
        exact = ref.polyline_clearance(g, r.path.astype(np.float64))
        assert bool(r.feasible)
        assert exact >= margin - 1e-5 and exact > 0
        # The reported clearance is a certified lower bound, exact below the 1.5 cap.
        assert float(r.clearance) <= exact + 1e-5
        assert float(r.clearance) == pytest.approx(min(exact, 1.5), abs=1e-4)
        # The waypoint polygon itself is feasible too (it was certified before smoothing).
        assert ref.polyline_clearance(g, r.waypoints.astype(np.float64)) >= margin - 1e-5


def test_paper_scenes_length_between_reference_bounds(paper_results, paper_refs):
    for (_, r), (octile, any_angle) in zip(paper_results, paper_refs, strict=True):
        assert math.isfinite(octile) and math.isfinite(any_angle)
        assert float(r.length) <= octile
        assert float(r.length) >= any_angle - 1e-4
        # Smoothing never lengthens the polygon.
        wl = np.linalg.norm(np.diff(r.waypoints.astype(np.float64), axis=0), axis=1).sum()
        assert float(r.length) <= wl + 1e-4


def test_grid_length_matches_octile_dijkstra(paper_results, paper_refs):
    for (_, r), (octile, _) in zip(paper_results, paper_refs, strict=True):
        assert float(r.grid_length) == pytest.approx(octile, rel=1e-5)


def test_cost_is_path_cost_of_waypoints(paper_results, small_cfg):
    for scene, r in paper_results:
        full = float(jaxabc.path_cost(jnp.asarray(r.waypoints[1:-1]), scene,
                                      small_cfg.cost_params))
        assert float(r.cost) == pytest.approx(full, rel=1e-4)
        wl = np.linalg.norm(np.diff(r.waypoints.astype(np.float64), axis=0), axis=1).sum()
        assert float(r.cost) >= wl - 1e-4
        # The chosen polygon can be no better than the best cost the colony saw.
        assert float(r.cost) >= float(r.history[-1]) - 1e-4


def test_waypoints_within_bounds(paper_results):
    for scene, r in paper_results:
        m = float(scene.margin)
        h, w = scene.shape
        inner = r.waypoints[1:-1]
        assert np.all(inner >= m - 1e-6)
        assert np.all(inner[:, 0] <= w - m + 1e-6) and np.all(inner[:, 1] <= h - m + 1e-6)


def test_history_non_increasing(paper_results):
    for _, r in paper_results:
        assert np.all(np.diff(r.history) <= 0)
        assert np.all(np.isfinite(r.history))


def test_evaluation_count(paper_results, small_cfg):
    s, t = small_cfg.num_sources, small_cfg.iterations
    for _, r in paper_results:
        assert s + 2 * s * t <= int(r.evaluations) <= s + 2 * s * t + t


# --------------------------------------------------------------------------------------------
# Infeasible scenes
# --------------------------------------------------------------------------------------------


def _walled_scene(kind):
    g = np.zeros((20, 20), bool)
    if kind == "wall":
        g[:, 10] = True
    else:  # an anti-diagonal of cells touching only at their corners
        g[np.arange(20), 19 - np.arange(20)] = True
    return jaxabc.Scene.from_grid(g, start=(0.5, 19.5), goal=(19.5, 0.5))


@pytest.mark.parametrize("kind", ["wall", "diagonal_pinch"])
def test_walled_off_goal_is_infeasible(small_cfg, key, kind):
    scene = _walled_scene(kind)
    g = np.asarray(scene.grid)
    assert ref.octile_dijkstra(g, (0, 0), (19, 19)) == math.inf
    r = _np(jaxabc.solve(scene, key=key, config=small_cfg))
    assert not bool(r.feasible)
    assert float(r.grid_length) == math.inf
    # Any continuous path from start to goal meets the wall.
    assert ref.polyline_clearance(g, r.path.astype(np.float64)) == 0.0
    assert float(r.clearance) == 0.0
    np.testing.assert_array_equal(r.path[0], np.asarray(scene.start))
    np.testing.assert_array_equal(r.path[-1], np.asarray(scene.goal))


# --------------------------------------------------------------------------------------------
# Determinism, batching, vmap
# --------------------------------------------------------------------------------------------


def test_deterministic_in_key(paper_results, small_cfg, key):
    scene, r0 = paper_results[0]
    r1 = _np(jaxabc.solve(scene, key=key, config=small_cfg))
    for a, b in zip(jax.tree_util.tree_leaves(r0), jax.tree_util.tree_leaves(r1), strict=True):
        np.testing.assert_array_equal(a, b)
    r2 = _np(jaxabc.solve(scene, key=jax.random.key(123), config=small_cfg))
    assert not np.array_equal(r2.waypoints, r0.waypoints)


def _assert_results_close(a, b):
    # The stated guarantee of solve_batch against solve: equal feasibility, lengths within
    # 1e-3 relative; at this small config the runs agree much more closely (checked below).
    np.testing.assert_array_equal(a.feasible, b.feasible)
    np.testing.assert_allclose(a.length, b.length, rtol=1e-3)
    for name in ("waypoints", "path", "length", "cost", "history", "clearance"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-5,
                                   err_msg=name)
    np.testing.assert_array_equal(a.evaluations, b.evaluations)


@pytest.fixture(scope="module")
def batch_inputs(key):
    scenes = [jaxabc.scenes.paper(i) for i in (1, 2, 3)]
    keys = jax.random.split(jax.random.fold_in(key, 7), 3)
    return scenes, jaxabc.stack_scenes(scenes), keys


@pytest.fixture(scope="module")
def batch_result(batch_inputs, small_cfg):
    _, stacked, keys = batch_inputs
    return _np(jaxabc.solve_batch(stacked, keys, small_cfg))


def test_solve_batch_equals_single(batch_inputs, batch_result, small_cfg):
    scenes, _, keys = batch_inputs
    rb = batch_result
    assert rb.waypoints.shape == (3, small_cfg.waypoints + 2, 2)
    assert rb.history.shape == (3, small_cfg.iterations)
    for i, scene in enumerate(scenes):
        ri = _np(jaxabc.solve(scene, key=keys[i], config=small_cfg))
        _assert_results_close(jax.tree_util.tree_map(lambda x, i=i: x[i], rb), ri)
    assert np.all(rb.feasible)


def test_vmap_of_solve(batch_inputs, batch_result, small_cfg):
    _, stacked, keys = batch_inputs
    rv = _np(jax.vmap(lambda s, k: jaxabc.solve(s, key=k, config=small_cfg))(stacked, keys))
    assert rv.path.shape == batch_result.path.shape
    _assert_results_close(rv, batch_result)


def test_solve_batch_default_keys(batch_inputs, small_cfg):
    _, stacked, _ = batch_inputs
    rb = _np(jaxabc.solve_batch(stacked, config=small_cfg))
    keys = jax.random.split(jax.random.key(0), 3)
    rb2 = _np(jaxabc.solve_batch(stacked, keys, small_cfg))
    np.testing.assert_array_equal(rb.waypoints, rb2.waypoints)


# --------------------------------------------------------------------------------------------
# Tracing
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def count_traces(fun_name):
    """Counts the times jax traces a function named ``fun_name`` for compilation (jax's own
    compile events)."""
    box = [0]

    def listener(event, duration, **kw):
        del duration
        if event == "/jax/core/compile/jaxpr_trace_duration" and kw.get("fun_name") == fun_name:
            box[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield box
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def test_solve_traces_once_per_config_and_shape(tiny_scene, paper_results, small_cfg):
    cfg = jaxabc.Config(num_sources=4, waypoints=2, iterations=3, smooth="none", polish=0)
    other = jaxabc.Scene.from_grid(np.asarray(tiny_scene.grid), start=(1.5, 6.5),
                                   goal=(6.5, 1.5), margin=0.2)
    with count_traces("_solve") as n:
        r1 = _np(jaxabc.solve(tiny_scene, key=jax.random.key(1), config=cfg))
        assert n[0] == 1
        r2 = _np(jaxabc.solve(other, key=jax.random.key(2), config=cfg))
        r3 = _np(jaxabc.solve(tiny_scene, key=jax.random.key(3), config=jaxabc.Config(
            num_sources=4, waypoints=2, iterations=3, smooth="none", polish=0)))  # equal, new
        # Numbers are traced: another weight, noise, spread or limit does not recompile ...
        r4 = _np(jaxabc.solve(tiny_scene, key=jax.random.key(1), config=cfg.replace(
            penalty_weight=3.0, init_noise=0.1, smooth_spread=0.2, limit=2, max_crab=1.0)))
        assert n[0] == 1
        # ... and gives what the same numbers passed as params give.
        r5 = _np(jaxabc.solve(tiny_scene, key=jax.random.key(1), config=cfg,
                              params=cfg.replace(penalty_weight=3.0, init_noise=0.1,
                                                 smooth_spread=0.2, limit=2,
                                                 max_crab=1.0).params))
        assert n[0] == 1
        # smooth="none": the path is the waypoint polygon.
        np.testing.assert_array_equal(r1.path, r1.waypoints)
        assert r1.waypoints.shape == (4, 2) and r1.history.shape == (3,)
        np.testing.assert_array_equal(r2.path[0], [1.5, 6.5])
        assert not np.array_equal(r1.waypoints, r3.waypoints)
        assert not np.array_equal(r1.history, r4.history)
        np.testing.assert_array_equal(r4.waypoints, r5.waypoints)
        # A different grid shape traces again ...
        jaxabc.solve(jaxabc.pad_scene(tiny_scene, (9, 8)), key=jax.random.key(1), config=cfg)
        assert n[0] == 2
        # ... while a (structure, shape) pair compiled earlier (by paper_results) does not.
        jaxabc.solve(jaxabc.scenes.paper(3), key=jax.random.key(9), config=small_cfg)
        assert n[0] == 2


def test_vmapped_penalty_weight_sweep(tiny_scene):
    """32 penalty weights in one vmapped call; each element equals its own solve, and the
    cost reported is the cost under that element's weight."""
    cfg = jaxabc.Config(num_sources=4, waypoints=2, iterations=3, smooth="none", polish=0)
    weights = jnp.linspace(0.0, 310.0, 32)
    sweep = cfg.params.sweep(penalty_weight=weights)
    assert sweep.limit.shape == (32,) and sweep.guide.shape == (32,)
    key = jax.random.key(1)
    rs = _np(jax.vmap(lambda p: jaxabc.solve(tiny_scene, key=key, config=cfg, params=p))(
        sweep))
    assert rs.cost.shape == (32,) and rs.waypoints.shape == (32, 4, 2)
    for i in (0, 31):
        one = _np(jaxabc.solve(tiny_scene, key=key, config=cfg.replace(
            penalty_weight=float(weights[i]))))
        np.testing.assert_allclose(rs.waypoints[i], one.waypoints, atol=1e-5)
        want = jaxabc.path_cost(jnp.asarray(rs.waypoints[i, 1:-1]), tiny_scene,
                                cfg.replace(penalty_weight=float(weights[i])).cost_params)
        assert float(rs.cost[i]) == pytest.approx(float(want), rel=1e-4)
    # The weight matters: weight 0 ignores obstacles, so its polygon cuts through the wall
    # at least as often as the heaviest one does.
    g = np.asarray(tiny_scene.grid)
    clear = [ref.polyline_clearance(g, rs.waypoints[i].astype(np.float64)) for i in (0, 31)]
    assert clear[0] <= clear[1]


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("num_sources", 1),
        ("num_sources", 2.5),
        ("num_sources", True),
        ("waypoints", 0),
        ("waypoints", "many"),
        ("seed_window", 0),
        ("seed_tighten", -1),
        ("iterations", 0),
        ("limit", -1),
        ("smooth", "foo"),
        ("variant", "xyz"),
        ("init", "random"),
        ("smooth_spread", 0.9),
        ("smooth_spread", -0.1),
        ("penalty_weight", -1.0),
        ("penalty_buffer", float("nan")),
        ("bspline_order", 1),
        ("smooth_samples", 0),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=rf"Config\.{field}"):
        jaxabc.Config(**{field: value})


def test_config_is_hashable_and_defaults_valid():
    a, b = jaxabc.Config(), jaxabc.Config()
    assert a == b and hash(a) == hash(b)
    assert a.replace(iterations=5).iterations == 5
    assert a.waypoints == "auto" and a.abandon_limit is None  # sized per solve
    c = a.replace(waypoints=12)
    assert c.abandon_limit == c.num_sources * c.waypoints
    assert jaxabc.Config(limit=3).abandon_limit == 3


def test_solve_rejects_non_scene(small_cfg, tiny_scene):
    with pytest.raises(TypeError, match="scene"):
        jaxabc.solve(np.zeros((8, 8), bool), config=small_cfg)
    with pytest.raises(TypeError, match="scene"):
        jaxabc.solve(tuple(tiny_scene), config=small_cfg)
    with pytest.raises(TypeError, match="config"):
        jaxabc.solve(tiny_scene, config={"iterations": 3})
    with pytest.raises(TypeError, match="scene"):
        jaxabc.solve_batch(np.zeros((2, 8, 8), bool), config=small_cfg)


def test_config_accepts_numpy_scalars():
    a = jaxabc.Config(iterations=np.int64(5), num_sources=np.int32(8),
                      penalty_weight=np.float32(3.0), limit=np.int16(4))
    b = jaxabc.Config(iterations=5, num_sources=8, penalty_weight=3.0, limit=4)
    assert a == b and hash(a) == hash(b) and type(a.iterations) is int
    assert a.abandon_limit == 4


@pytest.mark.parametrize("field, value, error, match", [
    ("iterations", 10**12, ValueError, "more than the supported"),
    ("waypoints", 10**6, ValueError, "more than the supported"),
    ("num_sources", 10**7, ValueError, "more than the supported"),
    ("smooth_spread", "0.2", TypeError, "expected a number"),
    ("penalty_weight", None, TypeError, "expected a number"),
    ("init_noise", True, TypeError, "expected a number"),
    ("max_crab", 1j, TypeError, "expected a number"),
    ("smooth", 3, ValueError, "is not one of"),
])
def test_config_names_the_field(field, value, error, match):
    with pytest.raises(error, match=rf"Config\.{field}: .*{match}"):
        jaxabc.Config(**{field: value})


def test_config_rejects_oversized_colony_and_iabc_options_under_abc():
    with pytest.raises(ValueError, match="num_sources \\* \\(waypoints \\+ 1\\)"):
        jaxabc.Config(num_sources=4096, waypoints=4096)
    with pytest.raises(ValueError, match="Config.guide: applies to variant='iabc' only"):
        jaxabc.Config(guide=2.0)
    with pytest.raises(ValueError, match="Config.mover_weight"):
        jaxabc.Config(variant="iabc", mover_weight=3.0).replace(variant="abc")
    assert jaxabc.Config(variant="iabc", guide=2.0).params.guide == 2.0


def test_params_are_the_config_numbers():
    cfg = jaxabc.Config(penalty_weight=7.0, limit=5, smooth_spread=0.25)
    p = cfg.params
    assert isinstance(p, jaxabc.Params) and p._fields == jaxabc.planner.NUMBERS
    assert float(p.penalty_weight) == 7.0 and int(p.limit) == 5
    assert float(p.smooth_spread) == 0.25 and p.limit.dtype == jnp.int32
    # One source of defaults: Config, Params and CostParams agree.
    d, c = jaxabc.Config(), jaxabc.CostParams()
    for name in jaxabc.planner.NUMBERS:
        assert getattr(d, name) == getattr(jaxabc.Params(), name), name
    assert (d.penalty_weight, d.penalty_buffer, d.penalty_samples, d.max_crab) == (
        c.weight, c.buffer, c.samples, c.max_crab)
    assert cfg.structure == jaxabc.Config() and hash(cfg.structure) == hash(jaxabc.Config())
    with pytest.raises(ValueError, match="Params.sweep: unknown"):
        p.sweep(weight=jnp.ones(3))
    with pytest.raises(ValueError, match="Params.sweep: expected 1-D arrays of one length"):
        p.sweep(penalty_weight=jnp.ones(3), guide=jnp.ones(2))


def test_solve_names_bad_keys_and_params(tiny_scene, small_cfg):
    stacked = jaxabc.stack_scenes([tiny_scene, tiny_scene])
    with pytest.raises(TypeError, match=r"key: expected a JAX PRNG key such as jax.random.key"):
        jaxabc.solve(tiny_scene, key=0, config=small_cfg)
    with pytest.raises(TypeError, match="key: expected a JAX PRNG key"):
        jaxabc.solve(tiny_scene, key=np.zeros(2, np.float32), config=small_cfg)
    with pytest.raises(ValueError, match="key: expected one key"):
        jaxabc.solve(tiny_scene, key=jax.random.split(jax.random.key(0), 2), config=small_cfg)
    with pytest.raises(TypeError, match="keys: got a Config"):
        jaxabc.solve_batch(stacked, small_cfg)
    with pytest.raises(TypeError, match="config: expected a jaxabc.Config"):
        jaxabc.solve_batch(stacked, config={"iterations": 3})
    with pytest.raises(ValueError, match=r"keys: expected 2 keys, jax.random.split"):
        jaxabc.solve_batch(stacked, jax.random.split(jax.random.key(0), 3), small_cfg)
    with pytest.raises(ValueError, match="keys: expected 2 keys"):
        jaxabc.solve_batch(stacked, jax.random.key(0), small_cfg)
    with pytest.raises(ValueError, match="keys: expected 2 keys"):
        jaxabc.solve_batch(stacked, jax.random.PRNGKey(0), small_cfg)
    with pytest.raises(TypeError, match="params: expected a jaxabc.Params"):
        jaxabc.solve(tiny_scene, config=small_cfg, params={"penalty_weight": 1.0})
    with pytest.raises(ValueError, match="params.penalty_weight: expected a scalar"):
        jaxabc.solve(tiny_scene, config=small_cfg,
                     params=small_cfg.params.sweep(penalty_weight=jnp.ones(3)))
    with pytest.raises(TypeError, match="params.guide"):
        jaxabc.solve(tiny_scene, config=small_cfg, params=small_cfg.params._replace(guide="x"))


def test_start_equal_goal_and_empty_mover_list(tiny_scene):
    """start == goal is a valid problem: length 0, every waypoint at the start."""
    cfg = jaxabc.Config(num_sources=4, waypoints=2, iterations=3, smooth="none", polish=0)
    g = np.asarray(tiny_scene.grid)
    scene = jaxabc.Scene.from_grid(g, start=(0.5, 7.5), goal=(0.5, 7.5), margin=0.1,
                                   movers=jaxabc.Movers.random_walk([]))
    r = _np(jaxabc.solve(scene, key=jax.random.key(4), config=cfg))
    assert float(r.length) == 0.0 and float(r.travel_time) == 0.0 and bool(r.feasible)
    np.testing.assert_array_equal(r.path, np.broadcast_to([0.5, 7.5], r.path.shape))
    np.testing.assert_array_equal(r.waypoints, np.broadcast_to([0.5, 7.5], (4, 2)))
    assert float(r.cost) < 1e-4


def test_solve_rejects_batched_scene(tiny_scene, small_cfg):
    batched = jaxabc.stack_scenes([tiny_scene, tiny_scene])
    with pytest.raises(ValueError, match="scene"):
        jaxabc.solve(batched, config=small_cfg)
    with pytest.raises(ValueError, match="scenes"):
        jaxabc.solve_batch(tiny_scene, config=small_cfg)


# --------------------------------------------------------------------------------------------
# Built-in and random scenes
# --------------------------------------------------------------------------------------------


def test_paper_scenes_layout():
    for i in (1, 2, 3, 4):
        s = jaxabc.scenes.paper(i)
        assert s.shape == (20, 20)
        np.testing.assert_array_equal(np.asarray(s.start), [0.5, 19.5])
        np.testing.assert_array_equal(np.asarray(s.goal), [19.5, 0.5])
        np.testing.assert_array_equal(np.asarray(s.grid), jaxabc.scenes.paper_grid(i))
        assert 0.05 < np.asarray(s.grid).mean() < 0.4
    for bad in (0, 5, "1"):
        with pytest.raises(ValueError, match="^i:"):
            jaxabc.scenes.paper_grid(bad)


def test_random_scenes_solvable_and_deterministic():
    grids = []
    for seed in range(5):
        k = jax.random.key(seed)
        s = jaxabc.scenes.random(k, (12, 15), density=0.3)
        g = np.asarray(s.grid)
        assert g.shape == (12, 15)
        start, goal = _cell(s, s.start), _cell(s, s.goal)
        assert not g[start] and not g[goal]
        assert math.isfinite(ref.octile_dijkstra(g, start, goal))
        s2 = jaxabc.scenes.random(k, (12, 15), density=0.3)
        np.testing.assert_array_equal(np.asarray(s2.grid), g)
        np.testing.assert_array_equal(np.asarray(s2.start), np.asarray(s.start))
        grids.append(g)
    assert len({g.tobytes() for g in grids}) == 5
    assert 0.15 < np.mean(grids) < 0.4


def test_random_scene_arguments():
    with pytest.raises(ValueError, match="density"):
        jaxabc.scenes.random(jax.random.key(0), density=1.0)
    with pytest.raises(RuntimeError):
        jaxabc.scenes.random(jax.random.key(0), (6, 6), density=0.95, max_tries=3)
    b = jaxabc.scenes.random_batch(jax.random.key(1), 3, shape=(10, 10))
    assert b.grid.shape == (3, 10, 10)
    for i in range(3):
        assert math.isfinite(ref.octile_dijkstra(np.asarray(b.grid[i]), (0, 0), (9, 9)))


# --------------------------------------------------------------------------------------------
# Grid search used for seeding (and for Result.grid_length)
# --------------------------------------------------------------------------------------------


def test_distance_field_and_route_match_octile_dijkstra():
    rng = np.random.default_rng(0)
    dist = jax.jit(jaxabc.gridsearch.distance_field)
    route = jax.jit(jaxabc.gridsearch.grid_route, static_argnums=3)
    h, w = 9, 11
    checked = unreachable = 0
    for _ in range(4):
        g = rng.random((h, w)) < 0.3
        free = np.argwhere(~g)
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        d = np.asarray(dist(g, goal))
        assert np.all(np.isinf(d[g]))
        for cell in free[rng.choice(len(free), 8, replace=False)]:
            cell = tuple(int(v) for v in cell)
            want = ref.octile_dijkstra(g, cell, goal)
            if math.isinf(want):
                assert math.isinf(d[cell])
                unreachable += 1
                continue
            assert d[cell] == pytest.approx(want, rel=1e-5)
            start_xy = jnp.asarray(ref.cell_centre(g.shape, *cell), jnp.float32)
            goal_xy = jnp.asarray(ref.cell_centre(g.shape, *goal), jnp.float32)
            pts, length, ok = route(g, start_xy, goal_xy, h * w)
            pts = np.asarray(pts, np.float64)
            assert bool(ok) and float(length) == pytest.approx(want, rel=1e-5)
            np.testing.assert_array_equal(pts[0], np.asarray(start_xy))
            np.testing.assert_array_equal(pts[-1], np.asarray(goal_xy))
            steps = np.diff(pts, axis=0)
            assert np.all(np.abs(steps) <= 1 + 1e-6)  # 8-connected moves (or staying put)
            assert np.linalg.norm(steps, axis=1).sum() == pytest.approx(want, rel=1e-5)
            # No move enters a blocked cell or cuts a blocked corner.
            assert ref.polyline_clearance(g, pts) > 0
            checked += 1
    assert checked >= 10


def _serpentine(n):
    """``n x n`` maze of horizontal walls with gaps at alternating ends, plus a few pillars:
    the route from the top to the bottom turns at every wall."""
    g = np.zeros((n, n), bool)
    for i, r in enumerate(range(2, n - 1, 3)):
        g[r, :] = True
        g[r, 0 if i % 2 else n - 1] = False
    g[np.arange(1, n, 7), np.arange(1, n, 7)[::-1]] = True
    return g


def test_distance_field_exact_on_a_maze_and_random_maps():
    """The swept field equals an independent Dijkstra everywhere, also where the route turns
    at every wall (many sweeps) and on random maps."""
    rng = np.random.default_rng(3)
    dist = jax.jit(jaxabc.gridsearch.distance_field)
    grids = [_serpentine(32)]
    for _ in range(2):
        g = rng.random((32, 32)) < rng.uniform(0.2, 0.4)
        grids.append(g)
    goals, wants = [], []
    for g in grids:
        free = np.argwhere(~g)
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        want = ref.octile_distances(g, goal)
        got = np.asarray(dist(g, goal), np.float64)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5)
        goals.append(goal)
        wants.append(want)
    assert np.nanmax(np.where(np.isfinite(want), want, np.nan)) > 0
    # Vmapped over the three maps (the sweeps update a batched field in place; the loop runs
    # until every field has settled, and a settled field stays as it is): as one by one.
    batched = jax.jit(jax.vmap(lambda g, q: jaxabc.gridsearch.distance_field(g, (q[0], q[1]))))
    got = np.asarray(batched(np.stack(grids), np.array(goals)), np.float64)
    for b, want in enumerate(wants):
        np.testing.assert_array_equal(np.isinf(got[b]), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[b][fin], want[fin], rtol=1e-5)
    # The serpentine's corner-to-corner route is long and winding (many turns).
    g = grids[0]
    assert ref.octile_distances(g, (0, 0))[-1, -1] > 3 * g.shape[0]


def test_distance_field_stopped_at_the_start_is_exact_up_to_it():
    """With ``start_rc`` the sweeps stop once the cells nearer the goal than the start are
    final: those equal an independent Dijkstra, bit for bit the full field, and no cell is
    below its distance; the route from the start is the full field's."""
    rng = np.random.default_rng(8)
    gs = jaxabc.gridsearch
    dist = jax.jit(gs.distance_field)
    early = jax.jit(lambda g, q, s: gs.distance_field(g, q, s))
    route = jax.jit(gs.grid_route, static_argnums=3)
    stopped_early = 0
    for trial in range(6):
        g = _serpentine(32) if trial == 0 else rng.random((32, 32)) < 0.3
        free = np.argwhere(~g)
        goal, start = (tuple(int(v) for v in free[rng.integers(len(free))]) for _ in range(2))
        want = ref.octile_distances(g, goal)
        full = np.asarray(dist(g, goal))
        got = np.asarray(early(g, goal, start))
        below = want < want[start] + 1.0
        np.testing.assert_array_equal(got[below], full[below])
        np.testing.assert_allclose(got[below], want[below], rtol=1e-5)
        assert np.all(got >= full)
        stopped_early += int(np.any(got != full))
        # The route down the field, as the full field's steepest descent gives it.
        pts = np.asarray(route(g, jnp.asarray(ref.cell_centre(g.shape, *start), jnp.float32),
                               jnp.asarray(ref.cell_centre(g.shape, *goal), jnp.float32),
                               400)[0])
        cells = [ref.xy_to_cell(g.shape, *p) for p in pts[1:]]
        here = start
        for nxt in cells:
            if here == goal:
                assert nxt == goal
                continue
            assert full[nxt] + math.hypot(nxt[0] - here[0], nxt[1] - here[1]) == pytest.approx(
                full[here], rel=1e-6)
            here = nxt
    assert stopped_early >= 2  # the test can tell a full field from a stopped one


def test_distance_field_with_16_moves_matches_independent_dijkstra():
    """``moves=16`` adds the knight moves: the field equals a separate Dijkstra with 16 moves
    (tests/reference.py), bit for bit the weighted sweeps with each move's length as its
    cost, and is below the octile field where a route runs at a slant."""
    rng = np.random.default_rng(11)
    gs = jaxabc.gridsearch
    dist16 = jax.jit(lambda g, q: gs.distance_field(g, q, moves=16))
    lengths = np.array([math.hypot(*m) for m in gs.MOVES16], np.float32)
    lower = 0
    for g in (_serpentine(24), rng.random((20, 23)) < 0.3):
        free = np.argwhere(~g)
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        want = ref.lattice16_distances(g, goal)
        got = np.asarray(dist16(g, goal))
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5)
        cost = np.broadcast_to(lengths[:, None, None], (16, *g.shape))
        np.testing.assert_array_equal(got, np.asarray(gs.weighted_distance_field(g, goal, cost)))
        octile = ref.octile_distances(g, goal)
        assert np.all(want[fin] <= octile[fin] + 1e-9)
        lower += int(np.sum(want[fin] < octile[fin] - 1e-3))
    assert lower > 10
    with pytest.raises(ValueError, match="moves"):
        gs.distance_field(np.zeros((3, 3), bool), (0, 0), moves=12)


def test_grid_route_with_16_moves_takes_the_side_shorter_at_any_angle():
    """A wall with a way round above and below: the shortest 8-connected route goes above,
    though below is shorter at any angle (both by the references, each way on its own);
    ``grid_route(..., moves=16)`` goes below, still with 8-connected moves that keep off the
    blocked cells, and its length is that of its own moves."""
    g = np.zeros((24, 24), bool)
    g[3:12, 6] = True
    s_rc, g_rc = (4, 2), (19, 23)
    above, below = g.copy(), g.copy()
    above[12:, 6] = True  # only the way above
    below[:3, 6] = True  # only the way below
    s_xy, g_xy = ref.cell_centre(g.shape, *s_rc), ref.cell_centre(g.shape, *g_rc)
    assert ref.octile_dijkstra(above, s_rc, g_rc) < ref.octile_dijkstra(below, s_rc, g_rc) - 0.5
    assert ref.any_angle_shortest(below, s_xy, g_xy) < ref.any_angle_shortest(above, s_xy,
                                                                            g_xy) - 0.5
    route = jax.jit(jaxabc.gridsearch.grid_route, static_argnums=(3, 4))
    sides = {}
    for moves in (8, 16):
        pts, length, ok = route(g, jnp.asarray(s_xy, jnp.float32), jnp.asarray(g_xy, jnp.float32),
                                24 * 24, moves)
        pts = np.asarray(pts, np.float64)
        assert bool(ok) and np.all(pts[-1] == g_xy) and np.all(pts[0] == s_xy)
        steps = np.diff(pts, axis=0)
        assert np.all(np.abs(steps) <= 1 + 1e-6)  # 8-connected moves (or staying put)
        assert float(length) == pytest.approx(np.linalg.norm(steps, axis=1).sum(), rel=1e-5)
        assert ref.polyline_clearance(g, pts) > 0  # no blocked cell, no cut corner
        at_wall = pts[np.abs(pts[:, 0] - 6.5) < 1e-6, 1]  # where it crosses the wall's column
        sides[moves] = "above" if np.all(at_wall > 24 - 3) else (
            "below" if np.all(at_wall < 24 - 12) else "?")
    assert sides == {8: "above", 16: "below"}
    assert float(route(g, jnp.asarray(s_xy, jnp.float32), jnp.asarray(g_xy, jnp.float32),
                       24 * 24, 8)[1]) == pytest.approx(ref.octile_dijkstra(g, s_rc, g_rc),
                                                        rel=1e-5)


# A 40x40 maze with corridors two cells wide (from benchmarks/generated_maps.py's generator):
# from S the way to G that is shorter at any angle slants through the corridors round the
# wall block north of S; the lattice of cell centres cannot slant there and goes round.
_ZIGZAG = """
########################################
#........#...........#.................#
#........#...........#.................#
#..#######..####..#..#..#..##########..#
#..#........#..#..#.....#.....#.....#..#
#..#........#..#..#.....#.....#.....#..#
#..#..#######..#..#..#######..#..####..#
#.....#........#..#...........#........#
#.....#........#..#...........#........#
#..####..#..#..#..###################..#
#..#.....#..#..#....................#..#
#..#.....#..#..#....................#..#
#..#..####..######################..####
#..#.....#..#....................#.....#
#..#.....#..#....................#.....#
#..#######..#..#..#############..####..#
#........#.....#.....#.....#........#..#
#........#.....#.....#.....#........#..#
#..####..#######..#..#..#..#..#######..#
#.....#........#..#.....#..#.....#.....#
#.....#........#..#.....#..#.....#.....#
#..#..#######..##########..####..#..#..#
#..#.....#.................#.....#..#..#
#..#.....#G................#.....#..#..#
#..####..#..####..####..##########..#..#
#..#..#.....#..#....................#..#
#..#..#.....#..#....................#..#
#..#..#######..#..#..#..#############..#
#.....#........#..#..#..#........#.....#
#.....#........#..#..#..#........#.....#
####..####..#..#..#..#..####..####..####
#..#.....#..#.....#..#.....#..#.....#..#
#..#.....#..#.....#..#.....#..#.....#..#
#..####..##########..####..#..#..####..#
#.....#..#..............#..#..#..#.....#
#..S..#..#..............#..#..#..#.....#
#..#..#..#..#######..#..#..#..#..####..#
#...........#...........#..#...........#
#...........#...........#..#...........#
########################################
"""


def _art(art):
    rows = art.strip().splitlines()
    grid = np.array([[ch == "#" for ch in row] for row in rows])
    at = {ch: next((r, row.index(ch)) for r, row in enumerate(rows) if ch in row) for ch in "SG"}
    return grid, at["S"], at["G"]


def _best_along(grid, pts, s_xy, g_xy):
    """The any-angle optimum (keeping a 0.1 margin) among the cells the route ``pts`` visits
    and their 8 neighbours, every other cell blocked: the best way in the route's corridors."""
    h, w = grid.shape
    keep = np.zeros_like(grid)
    cells = np.array([ref.xy_to_cell(grid.shape, *p) for p in pts])
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            keep[np.clip(cells[:, 0] + dr, 0, h - 1), np.clip(cells[:, 1] + dc, 0, w - 1)] = True
    return ref.any_angle_shortest(grid | ~keep, s_xy, g_xy, eps=0.1, push=0.1001)


def test_grid_route_on_half_cells_slants_through_narrow_corridors():
    """In corridors two cells wide the 16-move route over cell centres goes the long way
    (its corridors allow no way within 2 % of the any-angle optimum, by the reference); on
    half cells (``subdivide=2``) it takes the corridors of the optimum. Both are routes of
    8-connected (sub-)cell moves on free cells, with exact ends, whose length is that of
    their moves in cells."""
    g, s_rc, g_rc = _art(_ZIGZAG)
    s_xy, g_xy = ref.cell_centre(g.shape, *s_rc), ref.cell_centre(g.shape, *g_rc)
    best = ref.any_angle_shortest(g, s_xy, g_xy, eps=0.1, push=0.1001)
    route = jax.jit(jaxabc.gridsearch.grid_route, static_argnums=(3, 4, 5))
    along = {}
    for f in (1, 2):
        pts, length, ok = route(g, jnp.asarray(s_xy, jnp.float32), jnp.asarray(g_xy, jnp.float32),
                                f * f * g.size, 16, f)
        pts = np.asarray(pts, np.float64)
        assert bool(ok) and np.all(pts[-1] == g_xy) and np.all(pts[0] == s_xy)
        # The route's ends are the start and the goal; its length runs between the centres
        # of their sub-cells.
        def centre(p, f=f):
            return (np.floor(np.asarray(p) * f) + 0.5) / f

        walked = np.where(np.all(pts == g_xy, axis=1)[:, None], centre(g_xy), pts)
        walked[0] = centre(s_xy)
        steps = np.diff(walked, axis=0)
        assert np.all(np.abs(steps) <= 1 / f + 1e-6)  # (sub-)cell moves, or staying put
        assert float(length) == pytest.approx(np.linalg.norm(steps, axis=1).sum(), rel=1e-5)
        assert ref.polyline_clearance(g, pts) > 0
        along[f] = _best_along(g, pts, s_xy, g_xy) / best
    assert along[1] > 1.02 and along[2] < 1.001, along
    # The planner seeds a map of this size (above 32, at most SEED_HALF_CELLS_UPTO cells) with
    # corridors two cells wide from the half-cell route; the same maze drawn twice as large
    # (corridors four cells wide) from the route over cell centres.
    seed = jax.jit(lambda sc: jaxabc.planner._seed_route(sc, "length", 1.0)[0])
    pts = np.asarray(seed(jaxabc.Scene.from_grid(g, s_xy, g_xy)), np.float64)
    assert _best_along(g, pts, s_xy, g_xy) / best < 1.001
    inner = pts[1:][~np.all(pts[1:] == g_xy, axis=1)]
    assert np.all(np.abs(inner % 1 - 0.5) == 0.25)  # sub-cell centres
    big = np.repeat(np.repeat(g, 2, 0), 2, 1)
    assert big.size <= jaxabc.planner.SEED_HALF_CELLS_UPTO
    ends = [np.asarray(p) * 2 - 0.5 for p in (s_xy, g_xy)]
    pts = np.asarray(seed(jaxabc.Scene.from_grid(big, *ends)), np.float64)
    assert len(pts) == 4 * big.size + 1  # padded to the half-cell route's length
    assert np.all(pts % 1 == 0.5)  # cell centres (the ends among them)
    # Under a vmap each scene still gets its own lattice: the maze half cells, the open map
    # of the same size cell centres.
    both = jaxabc.stack_scenes([jaxabc.Scene.from_grid(g, s_xy, g_xy),
                                jaxabc.Scene.from_grid(np.zeros_like(g), s_xy, g_xy)])
    pts = np.asarray(jax.jit(jax.vmap(seed))(both), np.float64)
    np.testing.assert_array_equal(pts[0], np.asarray(seed(jaxabc.Scene.from_grid(g, s_xy, g_xy))))
    open_pts = pts[1][1:][~np.all(pts[1][1:] == g_xy, axis=1)]
    assert len(open_pts) > 10 and np.all(open_pts % 1 == 0.5)
    with pytest.raises(ValueError, match="subdivide"):
        jaxabc.gridsearch.grid_route(g, jnp.asarray(s_xy), jnp.asarray(g_xy), 10, subdivide=0)


def test_route_walk_stops_pads_and_truncates():
    """The walk stops at the goal and pads with it; a short ``max_steps`` truncates the same
    route; an unreachable goal leaves the route at the start (checked against a Dijkstra)."""
    g = _serpentine(20)
    route = jax.jit(jaxabc.gridsearch.grid_route, static_argnums=3)
    start = jnp.asarray(ref.cell_centre(g.shape, 0, 0), jnp.float32)
    goal = jnp.asarray(ref.cell_centre(g.shape, 19, 19), jnp.float32)
    want = ref.octile_dijkstra(g, (0, 0), (19, 19))
    full, length, ok = (np.asarray(x) for x in route(g, start, goal, 400))
    steps = np.linalg.norm(np.diff(full.astype(float), axis=0), axis=1)
    moves = int(np.count_nonzero(steps))
    assert bool(ok) and moves > 60 and steps.sum() == pytest.approx(want, rel=1e-5)
    assert np.all(steps[:moves] > 0) and np.all(full[moves:] == np.asarray(goal))
    short = np.asarray(route(g, start, goal, 37)[0])  # not a multiple of the walk's chunk
    np.testing.assert_array_equal(short, full[:38])
    walled = g.copy()
    walled[17, :] = True  # cuts the goal off
    pts, length, ok = (np.asarray(x) for x in route(walled, start, goal, 400))
    assert not ok and math.isinf(float(length)) and np.all(pts == np.asarray(start))


def test_seed_anchors_are_clear_and_reused_exactly():
    """Consecutive seed anchors see each other (exact clearance of every chord, computed
    independently), their count is what sizing asks for, and pulling from the stored anchors
    gives the same waypoints as pulling the route again; tightening the pulled seed keeps
    every chord clear and shortens it."""
    g = _serpentine(20)
    scene = jaxabc.Scene.from_grid(g, start=(0.5, 19.5), goal=(19.5, 0.5), margin=0.1)
    route = jax.jit(jaxabc.gridsearch.grid_route, static_argnums=3)(
        scene.grid, scene.start, scene.goal, 400)[0]
    clear = jaxabc.planner._seed_is_clear(scene, 0.05)
    gs = jaxabc.gridsearch

    @jax.jit
    def pulls(route):
        idx, steps = gs.anchor_indices(route, clear, window=16, samples=64, max_anchors=32)
        need = gs.anchors_needed(route, clear, window=16, samples=64)
        again = gs.string_pull(route, clear, 24, window=16, samples=64)
        reused = gs.string_pull(route, clear, 24, window=16, samples=64, anchors=idx)
        poly = jnp.concatenate([scene.start[None], reused, scene.goal[None]])
        return idx, steps, need, again, reused, poly, gs.tighten(poly, clear)

    idx, steps, need, again, reused, seed, taut = (np.asarray(x) for x in pulls(route))
    assert int(steps) == int(need) + 1 and 5 <= int(need) < 24
    poly = np.concatenate([np.asarray(scene.start)[None], np.asarray(route)[idx[:steps]]])
    np.testing.assert_array_equal(poly[-1], np.asarray(scene.goal))
    assert np.all(np.diff(idx[:steps]) > 0) and np.all(idx[steps:] == route.shape[0] - 1)
    for a, b in zip(poly[:-1], poly[1:], strict=True):
        assert ref.polyline_clearance(g, np.stack([a, b]).astype(float)) >= 0.1
    np.testing.assert_array_equal(again, reused)
    np.testing.assert_array_equal(taut[[0, -1]], seed[[0, -1]])
    for a, b in zip(taut[:-1], taut[1:], strict=True):
        assert ref.polyline_clearance(g, np.stack([a, b]).astype(float)) >= 0.1

    def length(p):
        return np.linalg.norm(np.diff(p.astype(float), axis=0), axis=1).sum()

    assert length(taut) < length(seed) - 0.5
    assert length(taut) >= ref.any_angle_shortest(g, scene.start, scene.goal) - 1e-4


# --------------------------------------------------------------------------------------------
# Config(waypoints="auto")
# --------------------------------------------------------------------------------------------


def test_auto_waypoints_sizes_k_from_the_route(tiny_scene):
    cfg = jaxabc.Config(num_sources=12, iterations=40, polish=0)
    assert cfg.auto
    sized = jaxabc.size_config(tiny_scene, cfg)
    k = sized.waypoints
    assert k in jaxabc.planner.WAYPOINT_SIZES
    assert sized.window == jaxabc.planner.auto_window(tiny_scene.shape)
    assert jaxabc.size_config(tiny_scene, sized) is sized  # integer K: unchanged
    r = _np(jaxabc.solve(tiny_scene, config=cfg))
    assert r.waypoints.shape == (k + 2, 2)
    assert r.feasible
    clear = ref.polyline_clearance(tiny_grid(), np.asarray(r.path, float))
    assert clear >= float(tiny_scene.margin) - 1e-6
    np.testing.assert_array_equal(r.path[0], np.asarray(tiny_scene.start))
    np.testing.assert_array_equal(r.path[-1], np.asarray(tiny_scene.goal))


def test_auto_waypoints_batch_takes_the_largest_and_vmap_needs_sizing(tiny_scene):
    # A serpentine route needs many more anchors than the tiny map's.
    g = _serpentine(32)
    long = jaxabc.Scene.from_grid(g, start=(0.5, 31.5), goal=(31.5, 0.5), margin=0.1)
    cfg = jaxabc.Config(num_sources=12, iterations=40, polish=0)
    k_long = jaxabc.size_config(long, cfg).waypoints
    assert k_long > jaxabc.size_config(tiny_scene, cfg).waypoints
    # Every wall is a turn: the route needs at least one anchor per wall.
    assert k_long >= (g.sum(1) > g.shape[1] // 2).sum()
    both = jaxabc.stack_scenes([long, long.replace(start=long.goal, goal=long.start)])
    assert jaxabc.size_config(both, cfg).waypoints == k_long
    with pytest.raises(ValueError, match="size_config"):
        jax.vmap(lambda s: jaxabc.solve(s, config=cfg))(both)


def test_candidates_are_certified_in_order_until_the_first_clear_one(tiny_scene):
    from jaxabc import clearance, planner

    s, g = (0.5, 7.5), (7.5, 0.5)
    polys = np.array([[s, (3.0, 5.0), (5.0, 3.0), g],  # straight across the wall
                      [s, (5.5, 7.5), (5.5, 0.5), g],  # through the gap
                      [s, (5.5, 7.5), (5.2, 0.5), g],  # through the gap, skewed
                      [s, (4.0, 7.5), (4.0, 0.5), g]], np.float32)  # into the wall
    clear = [ref.polyline_clearance(tiny_grid(), p.astype(float)) >= 0.1 for p in polys]
    assert clear == [False, True, True, False]  # the reference's verdicts
    padded = clearance.pad_blocked(tiny_scene.grid)
    extra = planner.certify_points(tiny_scene.shape)
    src = jnp.asarray(polys[:, 1:-1].reshape(4, 4))  # the sources: interior waypoints
    first = jax.jit(lambda o: planner._first_certified(
        src, o, tiny_scene, padded, extra, jnp.float32(math.pi / 3)))
    for order in ([0, 3, 2, 1], [3, 1, 2, 0], [0, 3]):
        want = next((j for j in order if clear[j]), -1)
        found, blend = first(jnp.asarray(order))
        assert int(found) == want and int(blend) == -1
    # With blends, candidate 0 is the polished one: it is not clear, candidate 1 is, and
    # then the first of the blends x1 + a (x0 - x1) that is clear is taken.
    blends = (0.9, 0.6, 0.3, 0.1)
    mixed = [polys[1] + a * (polys[0] - polys[1]) for a in blends]
    mixed_clear = [ref.polyline_clearance(tiny_grid(), m.astype(float)) >= 0.1 for m in mixed]
    assert not all(mixed_clear) and any(mixed_clear)
    found, blend = planner._first_certified(src, jnp.asarray([0, 1, 2, 3]), tiny_scene, padded,
                                            extra, jnp.float32(math.pi / 3), blends=blends)
    assert int(found) == 1 and int(blend) == mixed_clear.index(True)
    # The polished candidate clear: no blend.
    found, blend = planner._first_certified(src[jnp.asarray([1, 0, 2, 3])],
                                            jnp.asarray([0, 1, 2, 3]), tiny_scene, padded,
                                            extra, jnp.float32(math.pi / 3), blends=blends)
    assert int(found) == 0 and int(blend) == -1


# --- planning around trapped movers ---------------------------------------------------------


def _held_gap_scene(south_open=True, walker=False):
    """8x8: a wall down column 4 with a gap at the top (row 0, the short way from the start to
    the goal) and, if ``south_open``, one at the bottom (row 7). A constant-velocity mover
    shuttles in the top gap for ever (between the north border and the wall below it)."""
    g = np.zeros((8, 8), bool)
    g[1:7, 4] = True
    g[7, 4] = not south_open
    if walker:
        mv = jaxabc.Movers.random_walk([[4.5, 7.5]], radius=0.4, step=0.3)
    else:
        mv = jaxabc.Movers.constant_velocity([[4.5, 7.5]], [[0.0, 0.3]], radius=0.4)
    return jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 7.5), margin=0.1, movers=mv)


def _distance_to_mover_gap(path):
    """Smallest distance from the path (densely resampled) to the segment x = 4.5,
    y in [7.4, 7.6] that the trapped mover sweeps (NumPy)."""
    p = np.asarray(path, np.float64)
    t = np.linspace(0, 1, 50)[:, None, None]
    q = (p[:-1] + t * (p[1:] - p[:-1])).reshape(-1, 2)
    y = np.clip(q[:, 1], 7.4, 7.6)
    return float(np.min(np.hypot(q[:, 0] - 4.5, q[:, 1] - y)))


def test_block_trapped_blocks_the_held_gap_only():
    sc = _held_gap_scene()
    bt = jaxabc.block_trapped(sc)
    changed = np.argwhere(np.asarray(bt.grid) != np.asarray(sc.grid)).tolist()
    assert changed == [[0, 4]]
    assert not bool(bt.movers.mask[0])
    # No other way round, or a random walker (not trapped): the scene stays as it is.
    for other in (_held_gap_scene(south_open=False), _held_gap_scene(walker=True)):
        same = jaxabc.block_trapped(other)
        assert np.array_equal(np.asarray(same.grid), np.asarray(other.grid))
        assert bool(same.movers.mask[0])
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(jaxabc.block_trapped)(sc)
    with pytest.raises(TypeError, match="block_trapped"):
        jaxabc.Config(block_trapped="yes")


def test_block_trapped_takes_the_movers_one_by_one():
    # A trapped mover in each gap: blocking both leaves no route, so the first is blocked
    # and the second, which then holds the only way, is kept (before, neither was blocked).
    sc = _held_gap_scene()
    two = jaxabc.Movers.constant_velocity([[4.5, 7.5], [4.5, 0.5]], [[0.0, 0.3], [0.0, 0.3]],
                                          radius=0.4)
    sc = sc._replace(movers=two)
    bt = jaxabc.block_trapped(sc)
    changed = np.argwhere(np.asarray(bt.grid) != np.asarray(sc.grid)).tolist()
    assert changed == [[0, 4]]  # the top gap only
    assert np.asarray(bt.movers.mask).tolist() == [False, True]
    # An independent check that a route is left: BFS over the free cells (4-connected).
    free = ~np.asarray(bt.grid)
    seen, todo = {(0, 0)}, [(0, 0)]
    while todo:
        r, c = todo.pop()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (r + dr, c + dc)
            if 0 <= q[0] < 8 and 0 <= q[1] < 8 and free[q] and q not in seen:
                seen.add(q)
                todo.append(q)
    assert (0, 7) in seen


def test_solve_goes_round_a_trapped_mover(small_cfg, key):
    sc = _held_gap_scene()
    r = jaxabc.solve(sc, key=key, config=small_cfg)
    assert bool(r.feasible)
    assert float(np.min(np.asarray(r.path)[:, 1])) < 1.0  # by the south gap
    assert _distance_to_mover_gap(r.path) > 2.0
    # What solve planned on: the same as solving the blocked scene without blocking again.
    off = small_cfg.replace(block_trapped=False)
    same = jaxabc.solve(jaxabc.block_trapped(sc), key=key, config=off)
    np.testing.assert_array_equal(np.asarray(r.path), np.asarray(same.path))
    # Without it, the plan goes through the held gap, into the mover's disc.
    r0 = jaxabc.solve(sc, key=key, config=off)
    assert bool(r0.feasible) and _distance_to_mover_gap(r0.path) < 0.4


# --- planning around random walkers in one-cell corridors -----------------------------------


def _narrow_numpy(grid):
    """One-cell corridor cells by explicit loops (blocked or off the map across)."""
    h, w = grid.shape

    def blocked(r, c):
        return not (0 <= r < h and 0 <= c < w) or bool(grid[r, c])

    out = np.zeros((h, w), bool)
    for r in range(h):
        for c in range(w):
            if not grid[r, c]:
                out[r, c] = ((blocked(r - 1, c) and blocked(r + 1, c))
                             or (blocked(r, c - 1) and blocked(r, c + 1)))
    return out


def _bfs_numpy(seed_rc, allowed):
    """4-connected breadth-first search from ``seed_rc`` through ``allowed`` (and the seed)."""
    h, w = allowed.shape
    seen = np.zeros((h, w), bool)
    seen[seed_rc] = True
    todo = [seed_rc]
    while todo:
        r, c = todo.pop()
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            q = (r + dr, c + dc)
            if 0 <= q[0] < h and 0 <= q[1] < w and allowed[q] and not seen[q]:
                seen[q] = True
                todo.append(q)
    return seen


def _run_lengths(grid):
    """``(H, W, 2)``: the length of the run of free cells through each free cell along its
    column and along its row (0 where blocked), by explicit loops."""
    h, w = grid.shape
    out = np.zeros((h, w, 2), int)
    for r in range(h):
        for c in range(w):
            if grid[r, c]:
                continue
            for axis, (dr, dc) in enumerate(((1, 0), (0, 1))):
                n = 1
                for sign in (-1, 1):
                    rr, cc = r + sign * dr, c + sign * dc
                    while 0 <= rr < h and 0 <= cc < w and not grid[rr, cc]:
                        n, rr, cc = n + 1, rr + sign * dr, cc + sign * dc
                out[r, c, axis] = n
    return out


def test_narrow_cells_and_flood_fill_against_numpy():
    rng = np.random.default_rng(3)
    narrow = jax.jit(jaxabc.gridsearch.narrow_cells, static_argnums=1)
    flood = jax.jit(jaxabc.gridsearch.flood_fill)
    for density in (0.2, 0.35, 0.5):
        g = rng.random((9, 11)) < density
        want = _narrow_numpy(g)
        np.testing.assert_array_equal(np.asarray(narrow(g, 1)), want)
        # Corridors up to two cells wide: a free run of at most 2 along a column or a row.
        runs = _run_lengths(g)
        np.testing.assert_array_equal(~g & (runs.min(-1) == 1), want)
        wide2 = ~g & (runs.min(-1) <= 2)
        np.testing.assert_array_equal(np.asarray(narrow(g, 2)), wide2)
        assert np.any(wide2 & ~want)
        for rc in [tuple(int(v) for v in x) for x in rng.integers(0, (9, 11), (3, 2))]:
            seed = np.zeros(g.shape, bool)
            seed[rc] = True
            np.testing.assert_array_equal(np.asarray(flood(seed, want)),
                                          _bfs_numpy(rc, want))


def _corridor_scene(south_open=True, radius=0.4):
    """8x8: a random walker in a corridor along the north border (row 0, columns 2-5, walled
    in by the block of rows 1-2 beneath it): the short way from the start to the goal. If
    ``south_open``, the long way round is open (column 0 and row 7)."""
    g = np.zeros((8, 8), bool)
    g[1:3, 2:6] = True
    g[1:8, 6] = True  # everything else goes through the corridor ...
    g[7, 6] = not south_open  # ... or round the south end of this wall
    mv = jaxabc.Movers.random_walk([[3.5, 7.5]], radius=radius, step=0.3)
    return jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 7.5), margin=0.1, movers=mv)


def test_block_corridors_blocks_the_walkers_corridor():
    sc = _corridor_scene()
    g = np.asarray(sc.grid)
    want = _bfs_numpy((0, 3), _narrow_numpy(g)) & ~g  # the corridor, found independently
    assert np.argwhere(want).tolist() == [[0, c] for c in range(2, 7)]
    bc = jaxabc.block_corridors(sc)
    np.testing.assert_array_equal(np.asarray(bc.grid), g | want)
    assert bool(bc.movers.mask[0])  # the walker stays (it may come out)
    # The signed distance is the blocked grid's.
    np.testing.assert_array_equal(np.asarray(bc.sdf), np.asarray(sc.with_grid(g | want).sdf))
    # No other way, a walker the vehicle can pass, or a batch: as the rules say.
    for other in (_corridor_scene(south_open=False), _corridor_scene(radius=0.25)):
        same = jaxabc.block_corridors(other)
        assert np.array_equal(np.asarray(same.grid), np.asarray(other.grid))
    batch = jaxabc.stack_scenes([sc, _corridor_scene(south_open=False)])
    both = jaxabc.block_corridors(batch)
    np.testing.assert_array_equal(np.asarray(both.grid[0]), g | want)
    np.testing.assert_array_equal(np.asarray(both.grid[1]), np.asarray(batch.grid[1]))
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(jaxabc.block_corridors)(sc)
    with pytest.raises(ValueError, match="buffer"):
        jaxabc.block_corridors(sc, buffer=-0.1)
    with pytest.raises(TypeError, match="block_corridors"):
        jaxabc.Config(block_corridors=1)
    # Its default buffer is the avoidance rules' (the vehicle keeps it from a walker).
    assert jaxabc.planner.HOLD_BUFFER == jaxabc.AvoidParams().buffer


def _distance_to_corridor_line(path):
    """Smallest distance from the path (densely resampled) to the segment y = 7.5,
    x in [2.5, 5.5] that the walker of :func:`_corridor_scene` walks along (NumPy)."""
    p = np.asarray(path, np.float64)
    t = np.linspace(0, 1, 50)[:, None, None]
    q = (p[:-1] + t * (p[1:] - p[:-1])).reshape(-1, 2)
    x = np.clip(q[:, 0], 2.5, 5.5)
    return float(np.min(np.hypot(q[:, 0] - x, q[:, 1] - 7.5)))


def test_solve_goes_round_a_walkers_corridor(small_cfg, key):
    sc = _corridor_scene()
    r = jaxabc.solve(sc, key=key, config=small_cfg)
    assert bool(r.feasible)
    assert float(np.min(np.asarray(r.path)[:, 1])) < 1.0  # round the south end of the wall
    assert _distance_to_corridor_line(r.path) > 1.5
    r0 = jaxabc.solve(sc, key=key, config=small_cfg.replace(block_corridors=False))
    assert bool(r0.feasible) and _distance_to_corridor_line(r0.path) < 0.3


def test_anchor_indices_is_the_greedy_furthest_clear_chord():
    """The anchor search tests a few samples of every chord first and all samples only of
    the furthest chords that pass them; its anchors are those of testing every chord of the
    window at every sample, furthest first (computed here chord by chord). Thin obstacles,
    which the first samples miss, make many chords fail only on the full test."""
    rng = np.random.default_rng(4)
    route = np.cumsum(rng.uniform(-0.2, 1.0, (120, 2)), 0).astype(np.float32)
    route = np.concatenate([route, np.repeat(route[-1:], 8, 0)])  # padded with the goal
    centres = jnp.asarray(route[:-8][rng.choice(112, 60)] + rng.normal(0, 1.5, (60, 2)),
                          jnp.float32)

    def clear(q):  # discs thinner than the spacing of a long chord's first samples
        return jnp.all(jnp.sum((q[..., None, :] - centres) ** 2, -1) > 0.25 ** 2, -1)

    window, samples = 16, 64
    idx, steps = jax.jit(lambda r: jaxabc.gridsearch.anchor_indices(
        r, clear, window=window, samples=samples, max_anchors=64))(jnp.asarray(route))
    t = (np.arange(samples, dtype=np.float32) + 0.5) / samples
    chord_clear = jax.jit(lambda p, q: jnp.all(clear(p + t[:, None] * (q - p))))
    want, a, n, full_only = [], 0, len(route), 0
    while not np.all(route[a] == route[-1]):
        for off in range(window, 0, -1):
            j = min(a + off, n - 1)
            if off == 1 or bool(chord_clear(route[a], route[j])):
                break
            full_only += bool(jnp.all(clear(route[a] + t[2::4, None] * (route[j] - route[a]))))
        want.append(j)
        a = j
    assert int(steps) == len(want) and full_only >= 3
    np.testing.assert_array_equal(np.asarray(idx)[:len(want)], want)
