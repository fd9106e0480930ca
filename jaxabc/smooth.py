"""Path smoothing: quadratic Bezier corners (Eq. 18-29) and uniform B-splines (Eq. 30, spcrv).

Both smoothers take the waypoint polygon ``(K + 2, 2)`` (start, K waypoints, goal) and one
*spread* per interior corner, ``f in [0, 0.5]``: how far along the two adjacent edges the
corner is rounded off (as a fraction of the shorter edge for Bezier, of each edge for the
B-spline). ``f = 0`` reproduces the polygon exactly at that corner.

**Collision-safe smoothing** (the paper's ``Advanced_sprcv``) is :func:`safe_smooth`: the curve
is checked piece by piece with a conservative (Lipschitz) clearance bound from
:mod:`jaxabc.clearance`; every corner that shapes a piece that may come closer than the margin
has its spread halved, and in the last round set to 0,
which pulls the curve back onto the (checked) polygon locally. The number of rounds is fixed,
so it stays jittable; if a violation survives them, the polygon itself is returned (or the
caller's ``fallback``: the planner passes the polygon with its corners cut,
:func:`jaxabc.polish.chamfer`, on maps larger than 32 cells).

B-spline control points. The curve is the uniform B-spline of order ``k`` (MATLAB's
``spcrv(c, k)``) over the control sequence

    [start x (k-1), in_1, V_1 x (n-2), out_1, ..., in_K, V_K x (n-2), out_K, goal x (k-1)]

with ``n = max(3, k - 1)``, ``in_i = V_i + f_i (V_{i-1} - V_i)`` and
``out_i = V_i + f_i (V_{i+1} - V_i)``. The ends are repeated ``k - 1`` times so the curve starts
exactly at the start and ends exactly at the goal. With ``f_i = 0`` corner ``i`` has
multiplicity ``n >= k - 1``, so every span near it has at most two distinct control points and
lies on the polygon: that is the "repeat control points at the offending corner" rule.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance

MODES = ("none", "bezier", "bspline")
# Clearance samples per curve piece in the smoother's Lipschitz check. Pieces are short
# (a span of 8 samples on a 20x20 map is ~0.07 cells), so 2 samples lose at most ~0.02 cells
# of clearance to the bound at half the cost of 4.
CHECK_SAMPLES = 2


@functools.cache
def _cardinal_basis(order: int, samples: int) -> np.ndarray:
    """``(samples + 1, order)`` uniform B-spline basis at ``t = 0, 1/samples, ..., 1``."""
    def m(k, x):  # cardinal B-spline of order k supported on [0, k]
        if k == 1:
            return np.where((x >= 0) & (x < 1), 1.0, 0.0)
        return (x * m(k - 1, x) + (k - x) * m(k - 1, x - 1)) / (k - 1)

    t = np.arange(samples + 1) / samples
    # Basis j of a span is M_k(t + k - 1 - j); at t = 1 use the limit from the left.
    tt = np.minimum(t, 1 - 1e-12)[:, None]
    j = np.arange(order)[None, :]
    return m(order, tt + order - 1 - j).astype(np.float32)


def _slots(order: int) -> int:
    return max(3, order - 1)


@functools.cache
def bspline_owners(num_corners: int, order: int, samples: int) -> np.ndarray:
    """``(pieces, K)`` bool: which corners' spreads shape each piece of the B-spline path."""
    n = _slots(order)
    owner = ([-1] * (order - 1) + [i for i in range(num_corners) for _ in range(n)]
             + [-1] * (order - 1))
    owner = np.array(owner)
    spans = len(owner) - order + 1
    own = np.zeros((spans, num_corners), bool)
    for s in range(spans):
        for o in owner[s:s + order]:
            if o >= 0:
                own[s, o] = True
    return np.repeat(own, samples, axis=0)


def bspline_control(poly, spread, order: int):
    """Control sequence of the corner-spread B-spline (see the module docstring)."""
    v = poly[1:-1]
    inn = v + spread[:, None] * (poly[:-2] - v)
    out = v + spread[:, None] * (poly[2:] - v)
    n = _slots(order)
    mid = jnp.repeat(v[:, None], n - 2, axis=1)
    per = jnp.concatenate([inn[:, None], mid, out[:, None]], 1).reshape(-1, 2)
    s = jnp.repeat(poly[:1], order - 1, axis=0)
    g = jnp.repeat(poly[-1:], order - 1, axis=0)
    return jnp.concatenate([s, per, g], 0)


def bspline_curve(poly, spread, *, order: int = 4, samples: int = 8):
    """Uniform B-spline of order ``order`` over the spread control polygon (Eq. 30).

    Args:
      poly: ``(K + 2, 2)`` polygon from start to goal.
      spread: ``(K,)`` corner spreads in ``[0, 0.5]``.
      order: B-spline order ``k`` (degree ``k - 1``); MATLAB's spcrv default is 4.
      samples: points per span.

    Returns:
      ``(spans * samples + 1, 2)`` points from exactly ``poly[0]`` to exactly ``poly[-1]``.
    """
    ctrl = bspline_control(poly, spread, order)
    basis = jnp.asarray(_cardinal_basis(order, samples), poly.dtype)
    spans = ctrl.shape[0] - order + 1
    idx = np.arange(spans)[:, None] + np.arange(order)[None, :]
    win = ctrl[idx]  # (spans, k, 2)
    pts = jnp.einsum("tk,skd->std", basis[:-1], win).reshape(-1, 2)
    last = jnp.einsum("k,kd->d", basis[-1], win[-1])
    pts = jnp.concatenate([pts, last[None]], 0)
    return pts.at[0].set(poly[0]).at[-1].set(poly[-1])


@functools.cache
def bezier_owners(num_corners: int, samples: int) -> np.ndarray:
    """``(pieces, K)`` bool: which corners' spreads shape each piece of the Bezier path."""
    rows = []
    first = np.zeros(num_corners, bool)
    first[0] = True
    rows.append(first)  # start -> A_1
    for i in range(num_corners):
        r = np.zeros(num_corners, bool)
        r[i] = True
        rows.extend([r] * samples)  # inside corner i
        c = r.copy()
        if i + 1 < num_corners:
            c[i + 1] = True
        rows.append(c)  # B_i -> A_{i+1}, or B_K -> goal
    return np.array(rows)


def bezier_curve(poly, spread, *, samples: int = 8):
    """Quadratic Bezier corner smoothing (Eq. 23-25).

    Each interior corner ``V_i`` is replaced by the quadratic Bezier curve ``A_i -> V_i -> B_i``
    with ``A_i``, ``B_i`` at distance ``f_i * min(|e_in|, |e_out|)`` from ``V_i`` along the
    adjacent edges (Eq. 29's symmetric ``L``); straight edges join consecutive corners.

    Returns:
      ``(2 + K * (samples + 1), 2)`` points from start to goal.
    """
    v = poly[1:-1]
    e_in = poly[:-2] - v
    e_out = poly[2:] - v
    l_in = jnp.sqrt(jnp.sum(e_in ** 2, -1))
    l_out = jnp.sqrt(jnp.sum(e_out ** 2, -1))
    d = spread * jnp.minimum(l_in, l_out)
    a = v + (d / jnp.maximum(l_in, 1e-12))[:, None] * e_in
    b = v + (d / jnp.maximum(l_out, 1e-12))[:, None] * e_out
    t = jnp.linspace(0.0, 1.0, samples + 1, dtype=poly.dtype)[None, :, None]
    curve = (1 - t) ** 2 * a[:, None] + 2 * t * (1 - t) * v[:, None] + t ** 2 * b[:, None]
    return jnp.concatenate([poly[:1], curve.reshape(-1, 2), poly[-1:]], 0)


def curve(poly, spread, mode: str, *, order: int = 4, samples: int = 8):
    """The smoothed path for ``mode`` in :data:`MODES` (``"none"`` returns the polygon)."""
    if mode == "none":
        return poly
    if mode == "bezier":
        return bezier_curve(poly, spread, samples=samples)
    if mode == "bspline":
        return bspline_curve(poly, spread, order=order, samples=samples)
    raise ValueError(f"smooth: unknown mode {mode!r}; choose one of {MODES}")


def num_points(num_corners: int, mode: str, *, order: int = 4, samples: int = 8) -> int:
    """``M``, the number of points of :func:`curve`'s path for ``K = num_corners`` (from
    :func:`curve` itself, traced for its shape only)."""
    poly = jax.ShapeDtypeStruct((num_corners + 2, 2), jnp.float32)
    spread = jax.ShapeDtypeStruct((num_corners,), jnp.float32)
    out = jax.eval_shape(lambda p, f: curve(p, f, mode, order=order, samples=samples), poly,
                         spread)
    return out.shape[0]


def owners(num_corners: int, mode: str, *, order: int = 4, samples: int = 8) -> np.ndarray:
    if mode == "bezier":
        return bezier_owners(num_corners, samples)
    return bspline_owners(num_corners, order, samples)


def safe_smooth(poly, padded, height: int, width: int, margin, mode: str, *,
                spread: float = 0.5, rounds: int = 4, order: int = 4, samples: int = 8,
                fallback=None):
    """Collision-safe smoothing (``Advanced_sprcv``) of a polygon ``(K + 2, 2)``.

    Args:
      poly: the waypoint polygon.
      padded: ``clearance.pad_blocked(scene.grid)``.
      height, width: map size (static).
      margin: required clearance.
      mode: ``"bezier"`` or ``"bspline"``.
      spread: initial corner spread in ``[0, 0.5]``.
      rounds: checking rounds; 0 returns the unchecked curve (the paper's plain smoothing).
      fallback: optional polygon ``(N, 2)`` (``N <= M``, the same start and goal, checked
        by the caller) to return instead of ``poly`` when a violation survives the rounds,
        with ``M - N`` points added by :func:`jaxabc.clearance.densify` (its vertices kept).

    Returns:
      ``(path (M, 2), spread (K,))``: the smoothed path and the final corner spreads.
    """
    k = poly.shape[0] - 2
    f = jnp.full((k,), spread, poly.dtype)
    if mode == "none" or k == 0:
        return poly, f
    # As a 0/1 matrix: "does a bad piece shape corner i" is then one product (XLA on CPU
    # runs the equivalent any-reduction several times slower).
    own = jnp.asarray(owners(k, mode, order=order, samples=samples), poly.dtype)

    def check(path):
        # The cheap Lipschitz bound is conservative: a piece it passes is clear. The planner
        # still certifies the final path itself (which can fail, e.g. for a path too long
        # for the certification's point budget, and is then reported infeasible).
        return clearance.lipschitz_clearance(path, padded, height, width,
                                             samples=CHECK_SAMPLES) < margin

    for r in range(rounds):
        bad = check(curve(poly, f, mode, order=order, samples=samples))
        hit = (bad.astype(poly.dtype) @ own) > 0
        f = jnp.where(hit, 0.0 if r == rounds - 1 else 0.5 * f, f)
    if rounds == 0:
        return curve(poly, f, mode, order=order, samples=samples), f
    path = curve(poly, f, mode, order=order, samples=samples)
    still = jnp.any(check(path))
    f = jnp.where(still, 0.0, f)
    if fallback is None:
        back = curve(poly, f, mode, order=order, samples=samples)
    else:
        back = clearance.densify(fallback, path.shape[0] - fallback.shape[0])
    path = jnp.where(still, back, path)
    return path, f
