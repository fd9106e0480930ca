"""The differentiable path cost: length (Eq. 28) plus an obstacle penalty along the polyline.

A path is ``K`` intermediate waypoints between the scene's fixed start and goal. Its cost is

    cost = sum_i L_i + weight * sum_i L_i * mean_s relu(margin + buffer - sdf(p_is))

where ``L_i`` is the length of segment ``i`` (Eq. 28), ``p_is`` are ``samples`` points spread
along that segment (midpoint rule) and ``sdf`` is the signed distance to the blocked cells,
bilinearly interpolated from a lattice of ``SDF_RES`` points per cell. The penalty is the
paper's Eq. (7) idea (fitness worsened by proximity to obstacles) measured along the whole
polyline, not only at the waypoints, and it grows with the depth of a violation, so it has a
useful gradient everywhere near and inside obstacles.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxabc.scene import SDF_RES, Scene


class CostParams(NamedTuple):
    """Numbers of the path cost (static; part of :class:`jaxabc.Config`)."""

    weight: float = 100.0  # penalty per cell of path length and cell of violation depth
    buffer: float = 0.05  # extra clearance beyond the margin that the penalty asks for
    samples: int = 16  # penalty samples per segment


def sdf_corners(sdf):
    """Packs the lattice so that one gather fetches a lattice square's four corner values.

    Returns:
      ``((ni - 1) * (nj - 1), 4)``: ``[s00, s01, s10, s11]`` per square, row-major.
    """
    q = jnp.stack([sdf[:-1, :-1], sdf[:-1, 1:], sdf[1:, :-1], sdf[1:, 1:]], -1)
    return q.reshape(-1, 4)


def sdf_lookup(points, sdf, height, corners=None):
    """Bilinear interpolation of the lattice signed-distance field at world points.

    Args:
      points: ``(..., 2)`` world ``(x, y)``.
      sdf: ``(SDF_RES*H + 1, SDF_RES*W + 1)`` lattice, ``Scene.sdf``.
      height: ``H`` of the map (static int).
      corners: optional :func:`sdf_corners` of ``sdf`` (faster when looked up many times).

    Returns:
      ``(...)`` interpolated signed distance (points outside the map are clamped to it).
    """
    ni, nj = sdf.shape
    u = jnp.clip(points[..., 0] * SDF_RES, 0.0, nj - 1.0)
    v = jnp.clip((height - points[..., 1]) * SDF_RES, 0.0, ni - 1.0)
    j0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, nj - 2)
    i0 = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, ni - 2)
    fu = u - j0
    fv = v - i0
    if corners is None:
        corners = sdf_corners(sdf)
    q = corners[i0 * (nj - 1) + j0]
    s00, s01, s10, s11 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    top = s00 + fu * (s01 - s00)
    bot = s10 + fu * (s11 - s10)
    return top + fv * (bot - top)


def segment_costs(a, b, scene: Scene, params: CostParams | None = None,
                  corners=None):
    """Cost of straight segments ``a -> b``: length plus obstacle penalty.

    Args:
      a, b: ``(..., 2)`` segment endpoints.
      scene: an unbatched :class:`Scene`.
      params: cost numbers.
      corners: optional ``sdf_corners(scene.sdf)``, precomputed.

    Returns:
      ``(...)`` cost of each segment.
    """
    params = CostParams() if params is None else params
    d = b - a
    # sqrt with a floor keeps the gradient finite for zero-length segments.
    length = jnp.sqrt(jnp.sum(d * d, -1) + 1e-12)
    t = (jnp.arange(params.samples, dtype=a.dtype) + 0.5) / params.samples
    pts = a[..., None, :] + t[:, None] * d[..., None, :]
    s = sdf_lookup(pts, scene.sdf, scene.grid.shape[-2], corners)
    viol = jax.nn.relu(scene.margin + params.buffer - s)
    return length + params.weight * length * jnp.mean(viol, -1)


def polygon(waypoints, scene: Scene):
    """``(..., K, 2)`` interior waypoints -> ``(..., K + 2, 2)`` polygon from start to goal."""
    lead = waypoints.shape[:-2]
    s = jnp.broadcast_to(scene.start, lead + (1, 2)).astype(waypoints.dtype)
    g = jnp.broadcast_to(scene.goal, lead + (1, 2)).astype(waypoints.dtype)
    return jnp.concatenate([s, waypoints, g], -2)


def path_cost(waypoints, scene: Scene, params: CostParams | None = None):
    """Differentiable cost of the path ``start -> waypoints -> goal``.

    Args:
      waypoints: ``(K, 2)`` (or ``(..., K, 2)``) interior waypoints in world coordinates.
      scene: an unbatched :class:`Scene`.
      params: cost numbers (``Config().cost_params`` gives the planner's).

    Returns:
      ``()`` (or ``(...)``) cost: length + weighted obstacle penalty.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> w = jnp.linspace(scene.start, scene.goal, 6)[1:-1]
      >>> bool(jaxabc.path_cost(w, scene) > jnp.linalg.norm(scene.goal - scene.start))
      True
    """
    poly = polygon(jnp.asarray(waypoints, jnp.result_type(float)), scene)
    return jnp.sum(segment_costs(poly[..., :-1, :], poly[..., 1:, :], scene, params), -1)


def path_length(path):
    """Length of a polyline ``(..., M, 2)`` (Eq. 28)."""
    d = jnp.diff(path, axis=-2)
    return jnp.sum(jnp.sqrt(jnp.sum(d * d, -1)), -1)
