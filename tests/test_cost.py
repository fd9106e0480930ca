"""The differentiable path cost: length, penalty along segments, gradients, SDF lookups."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc.cost import CostParams, path_cost, path_length, sdf_lookup
from jaxabc.scene import SDF_RES, Scene

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref


def _empty_scene(n=12):
    return Scene.from_grid(np.zeros((n, n), bool), (3.0, 3.0), (9.0, 8.0))


def _block_scene():
    g = np.zeros((10, 10), bool)
    g[4:6, 4:6] = True  # x in [4, 6], y in [4, 6]
    return Scene.from_grid(g, (1.5, 5.0), (8.5, 5.0))


def _poly_len(poly):
    poly = np.asarray(poly, np.float64)
    return float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))


def test_cost_equals_length_far_from_obstacles():
    scene = _empty_scene()
    w = jnp.array([[4.0, 5.0], [6.0, 4.0], [8.0, 6.0]])
    poly = np.vstack([np.asarray(scene.start), np.asarray(w), np.asarray(scene.goal)])
    # Every point of this path is >= 2 cells from the map border.
    assert ref.polyline_clearance(np.asarray(scene.grid), poly) >= 2.0
    assert float(path_cost(w, scene)) == pytest.approx(_poly_len(poly), rel=1e-6)


def test_cost_exceeds_length_when_crossing_a_block():
    scene = _block_scene()
    w = jnp.array([[3.0, 5.0], [5.0, 5.0], [7.0, 5.0]])  # the middle waypoint is inside
    poly = np.vstack([np.asarray(scene.start), np.asarray(w), np.asarray(scene.goal)])
    length = _poly_len(poly)
    assert float(path_cost(w, scene)) > length + 1.0
    # Weight 0 switches the penalty off.
    assert float(path_cost(w, scene, CostParams(weight=0.0))) == pytest.approx(length, rel=1e-6)


def test_penalty_is_measured_along_segments():
    scene = _block_scene()
    grid = np.asarray(scene.grid)
    w = jnp.array([[2.5, 5.0], [7.5, 5.0]])  # both waypoints are free, the segment is not
    poly = np.vstack([np.asarray(scene.start), np.asarray(w), np.asarray(scene.goal)])
    assert ref.point_clearance(grid, poly).min() > 1.0
    assert ref.polyline_clearance(grid, poly) == 0.0
    length = _poly_len(poly)
    assert float(path_cost(w, scene)) > length + 10.0
    # A detour above the block with clearance is (nearly) penalty free and cheaper.
    det = jnp.array([[3.0, 7.0], [7.0, 7.0]])
    dpoly = np.vstack([np.asarray(scene.start), np.asarray(det), np.asarray(scene.goal)])
    assert ref.polyline_clearance(grid, dpoly) > 0.5
    assert float(path_cost(det, scene)) == pytest.approx(_poly_len(dpoly), rel=1e-6)
    assert float(path_cost(det, scene)) < float(path_cost(w, scene))


def test_penalty_near_but_outside_an_obstacle():
    scene = _block_scene()  # margin 0.1 + buffer 0.05
    w = jnp.array([[3.0, 6.08], [7.0, 6.08]])  # runs 0.08 above the block's top face
    poly = np.vstack([np.asarray(scene.start), np.asarray(w), np.asarray(scene.goal)])
    assert 0.0 < ref.polyline_clearance(np.asarray(scene.grid), poly) < 0.1
    assert float(path_cost(w, scene)) > _poly_len(poly) + 1e-3


def test_batched_waypoints():
    scene = _block_scene()
    w = jnp.array([[[3.0, 5.0], [7.0, 5.0]], [[3.0, 7.0], [7.0, 7.0]], [[3.0, 3.0], [7.0, 3.0]]])
    batched = np.asarray(path_cost(w, scene))
    assert batched.shape == (3,)
    single = [float(path_cost(w[i], scene)) for i in range(3)]
    np.testing.assert_allclose(batched, single, rtol=1e-6)


def test_gradient_matches_finite_differences():
    with jax.enable_x64(True):
        g = np.zeros((10, 10), bool)
        g[4:6, 4:6] = True
        g[2, 7] = True
        scene = Scene.from_grid(g, (1.5, 5.0), (8.5, 5.5))
        params = CostParams()
        # Crosses the 2x2 block (penalty active along a stretch) and passes the single cell.
        w = jnp.array([[3.137, 4.611], [5.273, 5.389], [7.219, 3.583]], jnp.float64)

        f = jax.jit(lambda x: path_cost(x, scene, params))

        assert f(w).dtype == jnp.float64
        length = _poly_len(np.vstack([np.asarray(scene.start), np.asarray(w),
                                      np.asarray(scene.goal)]))
        assert float(f(w)) > length + 1.0  # the penalty is active
        grad = np.asarray(jax.grad(f)(w))
        h = 1e-6
        fd = np.zeros_like(grad)
        for i in range(w.shape[0]):
            for j in range(2):
                e = jnp.zeros_like(w).at[i, j].set(h)
                fd[i, j] = (float(f(w + e)) - float(f(w - e))) / (2 * h)
        assert np.abs(grad).max() > 1.0
        np.testing.assert_allclose(grad, fd, rtol=1e-3, atol=1e-4)


def test_gradient_nonzero_inside_obstacle():
    scene = _block_scene()
    # Middle waypoint inside the block, on the straight line between its neighbours: the
    # length term has zero gradient there, so any gradient comes from the interpolated field.
    w = jnp.array([[3.0, 5.0], [4.63, 5.0], [7.0, 5.0]])
    grad_len = np.asarray(jax.grad(lambda x: path_cost(x, scene, CostParams(weight=0.0)))(w))
    assert np.abs(grad_len[1]).max() < 1e-5
    grad = np.asarray(jax.grad(lambda x: path_cost(x, scene))(w))
    assert np.all(np.isfinite(grad))
    assert np.linalg.norm(grad[1]) > 1.0
    # A lone waypoint deep in the block, away from the other segments: the gradient of the
    # penalty points out of the block (descent moves it towards the nearer, north, face).
    w2 = jnp.array([[3.0, 8.0], [5.2, 5.7], [7.0, 8.0]])
    g2 = np.asarray(jax.grad(lambda x: path_cost(x, scene))(w2))
    assert np.linalg.norm(g2[1]) > 1.0
    assert -g2[1, 1] > abs(g2[1, 0])


def test_path_length_hand_values():
    assert float(path_length(jnp.array([[0.0, 0.0], [3.0, 4.0]]))) == pytest.approx(5.0)
    assert float(path_length(jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))) == 2.0
    assert float(path_length(jnp.array([[1.0, 1.0], [1.0, 1.0]]))) == 0.0
    assert float(path_length(jnp.array([[2.0, 2.0]]))) == 0.0
    b = jnp.array([[[0.0, 0.0], [0.0, 2.0], [2.0, 2.0]], [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])
    np.testing.assert_allclose(np.asarray(path_length(b)), [4.0, 2 * np.sqrt(2)], rtol=1e-6)
    assert jaxabc.path_length is path_length


def test_sdf_lookup_at_lattice_points(tiny_scene):
    h, w = tiny_scene.shape
    i = np.arange(SDF_RES * h + 1)
    j = np.arange(SDF_RES * w + 1)
    x = np.broadcast_to(j[None, :] / SDF_RES, (len(i), len(j)))
    y = np.broadcast_to(h - i[:, None] / SDF_RES, (len(i), len(j)))
    pts = jnp.asarray(np.stack([x, y], -1), jnp.float32)
    got = np.asarray(sdf_lookup(pts, tiny_scene.sdf, h))
    np.testing.assert_allclose(got, np.asarray(tiny_scene.sdf), atol=1e-6)


def test_sdf_lookup_is_bilinear_between_lattice_points(tiny_scene):
    h = tiny_scene.shape[0]
    sdf = np.asarray(tiny_scene.sdf, np.float64)
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.01, 7.99, (300, 2))
    got = np.asarray(sdf_lookup(jnp.asarray(pts, jnp.float32), tiny_scene.sdf, h))
    u = pts[:, 0] * SDF_RES
    v = (h - pts[:, 1]) * SDF_RES
    j0, i0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - j0, v - i0
    want = ((1 - fu) * (1 - fv) * sdf[i0, j0] + fu * (1 - fv) * sdf[i0, j0 + 1]
            + (1 - fu) * fv * sdf[i0 + 1, j0] + fu * fv * sdf[i0 + 1, j0 + 1])
    np.testing.assert_allclose(got, want, atol=2e-5)
    # The interpolated field is within the lattice spacing of the true clearance in free space.
    clear = ref.point_clearance(np.asarray(tiny_scene.grid), pts)
    free = clear > 0.3
    assert np.all(np.abs(got[free] - np.minimum(clear[free], 2.0)) < 0.5 / SDF_RES)


@pytest.mark.parametrize("objective", ["length", "time"])
def test_path_objective_partial_equals_full(objective):
    scene = jaxabc.scenes.paper(2)
    k = 5
    params = CostParams(objective=objective, currents=objective != "length")
    ob = jaxabc.cost.path_objective(scene, params, waypoints=k)
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.uniform(1, 19, (6, 2 * k)), jnp.float32)
    c, seg = ob.full(x)
    np.testing.assert_allclose(c, path_cost(x.reshape(6, k, 2), scene, params), rtol=1e-5)
    dims = jnp.asarray(rng.integers(0, 2 * k, 6) // 2 * 2, jnp.int32)
    moved = x.at[jnp.arange(6), dims].add(0.7).at[jnp.arange(6), dims + 1].add(-0.4)
    c2, seg2 = ob.partial(moved, dims, seg)
    want_c, want_seg = ob.full(moved)
    np.testing.assert_allclose(c2, want_c, rtol=1e-5)
    np.testing.assert_allclose(seg2, want_seg, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("shape", [(8,), (4, 3), (2, 4, 1)])
def test_path_cost_names_bad_waypoint_shapes(shape):
    scene = jaxabc.scenes.paper(1)
    with pytest.raises(ValueError, match=r"waypoints: expected \(K, 2\)"):
        path_cost(jnp.ones(shape), scene)


def test_path_cost_names_swapped_or_wrong_arguments():
    scene = jaxabc.scenes.paper(1)
    with pytest.raises(TypeError, match=r"^waypoints: got a Scene"):
        path_cost(scene, jnp.ones((4, 2)))
    with pytest.raises(TypeError, match=r"^scene: expected a jaxabc.Scene, got dict"):
        path_cost(jnp.ones((4, 2)), {})


# --------------------------------------------------------------------------------------------
# The mover penalty (closed form)
# --------------------------------------------------------------------------------------------


def _dense_intrusion(r0, w, radius, n=8000):
    """NumPy midpoint rule with ``n`` samples of ``mean_s relu(radius - |r0 + w s|)``."""
    s = (np.arange(n) + 0.5) / n
    p = r0[:, None, :] + w[:, None, :] * s[None, :, None]
    return np.mean(np.maximum(radius[:, None] - np.linalg.norm(p, axis=-1), 0.0), -1)


def test_disc_intrusion_matches_dense_sampling():
    rng = np.random.default_rng(0)
    n = 300
    r0 = rng.normal(size=(n, 2)) * 1.5
    w = rng.normal(size=(n, 2)) * 2.0
    w[:40] *= 1e-4  # slow relative motion (stretched), and none at all
    w[40:50] = 0.0
    r0[50:60] = np.array([-1.0, 0.0]) * rng.uniform(0.5, 2, (10, 1))  # through the centre
    w[50:60] = -2.0 * r0[50:60]
    radius = rng.uniform(0.2, 1.5, n)
    got = np.asarray(jax.jit(jaxabc.cost.disc_intrusion)(jnp.asarray(r0, jnp.float32),
                                                jnp.asarray(w, jnp.float32),
                                                jnp.asarray(radius, jnp.float32)))
    want = _dense_intrusion(r0, w, radius)
    assert 0.2 < np.mean(want > 0) < 0.8  # both kinds of case occur
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert np.all(got[want == 0] == 0)


def test_disc_intrusion_gradient_is_finite_and_matches_finite_differences():
    r0 = jnp.array([[-1.0, 0.0], [-1.0, 0.3], [0.2, -0.9], [0.0, 0.0], [3.0, 3.0]])
    w = jnp.array([[2.0, 0.0], [1.5, 0.1], [0.3, 1.6], [1e-7, 0.0], [1.0, 0.0]])
    radius = jnp.ones(5)
    f = jax.jit(lambda r, v: jnp.sum(jaxabc.cost.disc_intrusion(r, v, radius)))
    g_r, g_w = jax.grad(f, argnums=(0, 1))(r0, w)
    assert np.all(np.isfinite(g_r)) and np.all(np.isfinite(g_w))
    eps = 1e-3
    for i, j in [(1, 0), (1, 1), (2, 0), (2, 1)]:
        e = jnp.zeros_like(r0).at[i, j].set(eps)
        fd_r = (f(r0 + e, w) - f(r0 - e, w)) / (2 * eps)
        fd_w = (f(r0, w + e) - f(r0, w - e)) / (2 * eps)
        assert abs(float(g_r[i, j]) - float(fd_r)) < 5e-3
        assert abs(float(g_w[i, j]) - float(fd_w)) < 5e-3


def _mixed_mover_scene():
    """paper_movers(3)'s map with two random walkers and two constant-velocity movers."""
    walkers = jaxabc.Movers.random_walk([[5.5, 16.5], [13.5, 6.5]], radius=0.3, step=0.3)
    cv = jaxabc.Movers.constant_velocity([[6.5, 10.5], [11.5, 3.5]], [[-0.4, 0.3], [0.5, 0.2]],
                                         radius=0.4)
    sc = jaxabc.scenes.paper_movers(3)
    return sc._replace(movers=jax.tree_util.tree_map(jnp.asarray, walkers.concat(cv)))


def test_mover_penalty_is_the_time_parameterised_intrusion_integral():
    # Independent check: the vehicle at a uniform pace along each segment, movers at their
    # extrapolated positions at the sampled times (walkers still, their disc grown), the
    # intrusion averaged over 2000 samples per segment.
    scene = _mixed_mover_scene()
    params = CostParams(movers=True)
    rng = np.random.default_rng(1)
    way = rng.uniform(2, 18, (3, 4, 2))
    poly = np.asarray(jaxabc.cost.polygon(jnp.asarray(way, jnp.float32), scene), np.float64)
    terms = jax.jit(lambda q, sc: jaxabc.cost.polygon_terms(q, sc, params)[0]
                    - jaxabc.cost.polygon_terms(q, sc, params._replace(movers=False))[0])
    got = np.asarray(terms(jnp.asarray(poly, jnp.float32), scene))
    mv = jax.tree_util.tree_map(np.asarray, scene.movers)
    a, b = poly[:, :-1], poly[:, 1:]
    length = np.linalg.norm(b - a, axis=-1)
    dur = length / float(scene.usv_speed)
    t0 = np.cumsum(dur, -1) - dur
    s = (np.arange(2000) + 0.5) / 2000
    p = a[..., None, :] + (b - a)[..., None, :] * s[:, None]  # (3, K+1, n, 2)
    t = t0[..., None] + dur[..., None] * s  # (3, K+1, n)
    vel = np.where(mv.walk[:, None], 0.0, mv.vel)
    m = mv.pos + vel * t[..., None, None]  # (3, K+1, n, M, 2)
    rad = mv.radius + np.where(mv.walk, mv.speed * params.mover_horizon, 0.0) \
        + params.mover_clearance
    sep = np.linalg.norm(p[..., None, :] - m, axis=-1)
    want = params.mover_weight * length * np.sum(np.mean(np.maximum(rad - sep, 0), -2), -1)
    assert np.any(want > 1.0)
    np.testing.assert_allclose(got, want, atol=2e-3 * params.mover_weight)


def test_path_objective_with_movers_partial_equals_full():
    scene = _mixed_mover_scene()
    k = 4
    params = CostParams(movers=True)
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.uniform(1, 19, (6, 2 * k)), jnp.float32)
    dims = jnp.asarray(rng.integers(0, 2 * k, 6) // 2 * 2, jnp.int32)
    # Moving an early waypoint changes when the later segments are sailed (and so their
    # constant-velocity mover penalty), which partial must see.
    moved = x.at[jnp.arange(6), dims].add(0.9).at[jnp.arange(6), dims + 1].add(-0.6)

    @jax.jit
    def run(sc):
        ob = jaxabc.cost.path_objective(sc, params, waypoints=k)
        c, aux = ob.full(x)
        return (c, aux, path_cost(x.reshape(6, k, 2), sc, params),
                ob.partial(moved, dims, aux), ob.full(moved))

    c, aux, direct, (c2, aux2), (want_c, want_aux) = run(scene)
    assert isinstance(aux, jaxabc.cost.MoverAux)
    np.testing.assert_allclose(c, direct, rtol=1e-5)
    np.testing.assert_allclose(c2, want_c, rtol=1e-5)
    np.testing.assert_allclose(aux2.duration, want_aux.duration, rtol=1e-6)


def test_sdf_lookup_reads_a_stack_in_place(tiny_scene):
    h = tiny_scene.shape[0]
    stack = jnp.stack([tiny_scene.sdf, tiny_scene.sdf + 1.0, tiny_scene.sdf * 2.0])
    pts = jnp.asarray(np.random.default_rng(1).uniform(0.01, 7.99, (50, 2)), jnp.float32)
    for i in range(3):
        want = np.asarray(sdf_lookup(pts, stack[i], h))
        np.testing.assert_array_equal(np.asarray(sdf_lookup(pts, stack, h, index=i)), want)
        traced = jax.jit(lambda k: sdf_lookup(pts, stack, h, index=k))(i)
        np.testing.assert_array_equal(np.asarray(traced), want)
