"""Moving obstacles: a padded, masked pytree, their motion, screening (Eq. 8-10), prediction.

Movers are discs of ``radius`` (cells) that move either at constant velocity or as the paper's
random walk "in four directions": a random-walk mover keeps one of the four compass directions
and switches to a uniformly drawn one at random times (mean ``turn_time``). Both reverse when
their next position would come within ``radius`` of a blocked cell or the map border.
Scenes with different mover counts batch together: unused slots are masked out.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance

_COMPASS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], np.float32)


class Movers(NamedTuple):
    """Moving obstacles (a pytree; all arrays have leading axis ``M``, padded and masked)."""

    pos: jax.Array  # (M, 2) float32 world positions
    vel: jax.Array  # (M, 2) float32 velocities (cells per unit time)
    radius: jax.Array  # (M,) float32 disc radius; separation below it is a collision
    speed: jax.Array  # (M,) float32 random-walk speed
    turn_time: jax.Array  # (M,) float32 mean time between random-walk direction changes
    walk: jax.Array  # (M,) bool, True = random walk, False = constant velocity
    mask: jax.Array  # (M,) bool, False = padding slot

    @property
    def count(self) -> int:
        return int(np.sum(np.asarray(self.mask)))

    @staticmethod
    def none() -> Movers:
        """No movers (``M = 0``)."""
        z2 = np.zeros((0, 2), np.float32)
        z = np.zeros((0,), np.float32)
        b = np.zeros((0,), bool)
        return Movers(z2, z2, z, z, z, b, b)

    @staticmethod
    def random_walk(positions, *, radius=0.3, step=0.3, turn_time=2.0, key=None) -> Movers:
        """Random-walk movers ("move randomly in four directions").

        Args:
          positions: ``(M, 2)`` world positions.
          radius: disc radius (scalar or ``(M,)``).
          step: speed in cells per unit time (scalar or ``(M,)``).
          turn_time: mean time between direction changes.
          key: draws the initial directions; default ``jax.random.key(0)``.
        """
        pos = _points(positions)
        m = pos.shape[0]
        key = jax.random.key(0) if key is None else key
        d = np.asarray(jax.random.randint(key, (m,), 0, 4))
        speed = _per(step, m, "step")
        return Movers(pos, _COMPASS[d] * speed[:, None], _per(radius, m, "radius"), speed,
                      _per(turn_time, m, "turn_time"), np.ones(m, bool), np.ones(m, bool))

    @staticmethod
    def constant_velocity(positions, velocities, *, radius=0.3) -> Movers:
        """Movers at constant velocity ``(M, 2)`` (reversing at obstacles)."""
        pos = _points(positions)
        vel = _points(velocities, "velocities")
        if vel.shape != pos.shape:
            raise ValueError(f"velocities: shape {vel.shape} does not match positions "
                             f"{pos.shape}")
        m = pos.shape[0]
        sp = np.linalg.norm(vel, axis=1).astype(np.float32)
        return Movers(pos, vel, _per(radius, m, "radius"), sp, np.ones(m, np.float32),
                      np.zeros(m, bool), np.ones(m, bool))

    def concat(self, other: Movers) -> Movers:
        return Movers(*(np.concatenate([np.asarray(a), np.asarray(b)]) for a, b in
                        zip(self, other, strict=True)))

    def pad(self, m: int) -> Movers:
        """Pads with masked slots to ``m`` movers."""
        n = np.asarray(self.pos).shape[0]
        if m < n:
            raise ValueError(f"pad: {n} movers do not fit in {m} slots")
        return Movers(*(np.concatenate([np.asarray(a), np.zeros((m - n,) + np.shape(a)[1:],
                                                                 np.asarray(a).dtype)])
                        for a in self))


def _points(p, name="positions"):
    try:
        a = np.asarray(p, np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an (M, 2) array of numbers, got {p!r}") from e
    if a.size == 0:  # no movers: [] or an empty array
        a = a.reshape(0, 2)
    if a.ndim == 1 and a.shape == (2,):
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: expected an (M, 2) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a


def _per(v, m, name):
    try:
        a = np.asarray(v, np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a number or {m} numbers, got {v!r}") from e
    if a.ndim > 1 or (a.ndim == 1 and a.shape[0] != m):
        raise ValueError(f"{name}: expected a scalar or one value per mover ({m}), got "
                         f"shape {a.shape}")
    a = np.broadcast_to(a, (m,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
    return a


def advance(pos, vel, movers: Movers, key, dt, padded, height: int, width: int):
    """One time step of mover motion.

    Args:
      pos, vel: ``(M, 2)`` current positions and velocities.
      movers: the static description (radius, speed, turn times, kinds, mask).
      key: PRNG key for the random walk.
      dt: time step.
      padded: ``clearance.pad_blocked(grid)``.

    Returns:
      ``(pos, vel)`` after the step.
    """
    m = pos.shape[0]
    if m == 0:
        return pos, vel
    kt, kd = jax.random.split(key)
    turn = jax.random.uniform(kt, (m,)) < dt / jnp.maximum(movers.turn_time, 1e-6)
    d = jax.random.randint(kd, (m,), 0, 4)
    new_dir = jnp.asarray(_COMPASS)[d] * movers.speed[:, None]
    vel = jnp.where((movers.walk & turn)[:, None], new_dir, vel)
    nxt = pos + vel * dt
    blocked = clearance.point_clearance(nxt, padded, height, width) < movers.radius
    vel = jnp.where(blocked[:, None], -vel, vel)
    pos = jnp.where(blocked[:, None], pos, nxt)
    live = movers.mask[:, None]
    return jnp.where(live, pos, movers.pos), jnp.where(live, vel, 0.0)


def point_line_distance(p, a, b):
    """Eq. (10): distance from points ``p (..., 2)`` to the line through ``a`` and ``b``.

    Written with a cross product rather than the slope ``k_st`` so that vertical lines work.
    """
    d = b - a
    n = jnp.sqrt(jnp.sum(d * d, -1))
    cross = d[..., 0] * (p[..., 1] - a[..., 1]) - d[..., 1] * (p[..., 0] - a[..., 0])
    return jnp.where(n > 0, jnp.abs(cross) / jnp.maximum(n, 1e-12),
                     jnp.sqrt(jnp.sum((p - a) ** 2, -1)))


def screen(movers: Movers, usv, target, d_usv, d_line):
    """Eq. (8)-(10): movers that take part in planning.

    A mover is relevant when its distance to the vehicle (Eq. 9) is below ``d_usv`` or its
    distance to the line ``L_st`` from the vehicle to the target (Eq. 8, 10) is below
    ``d_line``.

    Returns:
      ``(M,)`` bool (always False for padding slots).
    """
    d_obs_usv = jnp.sqrt(jnp.sum((movers.pos - usv) ** 2, -1))  # Eq. (9)
    d_obs_st = point_line_distance(movers.pos, usv, target)  # Eq. (10)
    return movers.mask & ((d_obs_usv < d_usv) | (d_obs_st < d_line))


def predict(movers: Movers, t, horizon):
    """Predicted centres and inflated radii at times ``t (...)`` for planning.

    Constant-velocity movers are extrapolated (``pos + vel t``). A random walker's expected
    position stays put, so it is kept as a disc whose radius grows with the distance it can
    cover within ``horizon``.

    Returns:
      ``(centres (..., M, 2), radii (..., M))``.
    """
    tt = t[..., None, None]
    cv = movers.pos + movers.vel * tt
    centres = jnp.where(movers.walk[:, None], movers.pos, cv)
    grow = jnp.where(movers.walk, movers.speed * horizon, 0.0)
    radii = jnp.broadcast_to(movers.radius + grow, t.shape + movers.radius.shape)
    return centres, radii


TRAP_STEPS = 400  # steps of ``dt`` simulated to find a mover's two turning points
TRAP_LENGTH = 3.0  # cells: a mover shuttling on a segment no longer than this is trapped


def trapped(movers: Movers, grid, *, dt: float = 0.1, steps: int | None = None,
            max_length: float | None = None):
    """Constant-velocity movers that shuttle for ever on one short segment.

    A constant-velocity mover keeps its line of travel and reverses where its next position
    would come within its radius of a blocked cell or the border (:func:`advance`). Once it
    has reversed twice, it moves back and forth between those two turning points for ever. A
    mover that reverses twice within ``steps`` steps of ``dt`` (the motion of :func:`advance`
    is simulated, from the movers' current state) on a segment no longer than ``max_length``
    never leaves that short segment: in a narrow passage it is as good as a static obstacle.
    Random walkers are never trapped (they turn at random).

    The test is the segment's length, not how soon the mover turns: a slow mover on a short
    segment is as trapped as a fast one. (Before, a mover was trapped when it turned twice
    within 100 steps, so a mover of speed 0.27 shuttling on 1.5 cells, turning every 5.5 time
    units, was not, and held the passage the plan went through; the default ``steps`` finds
    both turning points of a segment of ``TRAP_LENGTH`` at speeds down to 0.15.)

    Args:
      movers: the movers (``(M,)``-leading arrays).
      grid: ``(H, W)`` bool, True = blocked.
      dt: the simulation's time step (the turning points depend on it by up to one step).
      steps: steps simulated (static); default :data:`TRAP_STEPS`.
      max_length: the longest segment (cells) that counts as trapped; default
        :data:`TRAP_LENGTH`; ``float("inf")``: any mover that reverses twice within
        ``steps``.

    Returns:
      ``(ends, trapped)``: ``(M, 2, 2)`` the two ends of each mover's segment (where it has
      been within the steps; both at its position for a mover that did not move) and ``(M,)``
      bool, the live constant-velocity movers that reversed at least twice, on a segment of
      at most ``max_length``.

    Examples:
      >>> import numpy as np
      >>> g = np.ones((3, 5), bool); g[1, 1:4] = False  # a closed channel, x in [1, 4]
      >>> mv = Movers.constant_velocity([[2.5, 1.5]], [[0.5, 0.0]], radius=0.4)
      >>> ends, hit = trapped(mv, g)
      >>> bool(hit[0]), [round(float(x), 2) for x in ends[0, :, 0]]  # between the walls
      (True, [1.4, 3.6])
    """
    steps = TRAP_STEPS if steps is None else steps
    max_length = TRAP_LENGTH if max_length is None else max_length
    grid = jnp.asarray(grid, bool)
    h, w = grid.shape[-2:]
    padded = clearance.pad_blocked(grid)
    pos0 = jnp.asarray(movers.pos, jnp.float32)
    vel0 = jnp.asarray(movers.vel, jnp.float32)
    m = pos0.shape[0]
    if m == 0:
        return jnp.zeros((0, 2, 2), jnp.float32), jnp.zeros((0,), bool)
    cv = jnp.asarray(movers.mask, bool) & ~jnp.asarray(movers.walk, bool)
    speed = jnp.sqrt(jnp.sum(vel0 * vel0, -1))
    u = vel0 / jnp.maximum(speed, 1e-9)[:, None]
    # No random turns: the walkers' motion is not needed (they are never trapped).
    still = Movers(*(jnp.asarray(a) for a in movers))._replace(
        walk=jnp.zeros((m,), bool), mask=cv)
    key = jax.random.key(0)

    def body(c, _):
        pos, vel, lo, hi, flips = c
        p2, v2 = advance(pos, vel, still, key, dt, padded, h, w)
        flips = flips + jnp.any(v2 != vel, -1).astype(jnp.int32)
        s = jnp.sum((p2 - pos0) * u, -1)
        return (p2, v2, jnp.minimum(lo, s), jnp.maximum(hi, s), flips), None

    zero = jnp.zeros((m,), jnp.float32)
    (_, _, lo, hi, flips), _ = jax.lax.scan(
        body, (pos0, vel0, zero, zero, jnp.zeros((m,), jnp.int32)), None, length=int(steps))
    ends = jnp.stack([pos0 + lo[:, None] * u, pos0 + hi[:, None] * u], 1)
    return ends, cv & (speed > 0) & (flips >= 2) & (hi - lo <= max_length)


def segment_cells(ends, radius, shape):
    """``(M, H, W)`` bool: the cells that a disc of ``radius`` moving along the segment
    ``ends[i]`` (``(M, 2, 2)`` world points) overlaps (the distance between the segment and
    the closed cell square is below the radius).

    Examples:
      >>> import numpy as np
      >>> cells = segment_cells(np.array([[[1.5, 0.5], [2.5, 0.5]]]), np.array([0.4]), (2, 4))
      >>> cells[0].astype(int).tolist()
      [[0, 0, 0, 0], [0, 1, 1, 0]]
    """
    h, w = shape
    ends = jnp.asarray(ends, jnp.float32)
    x0 = jnp.arange(w, dtype=jnp.float32)[None, None, :]  # cell squares [x0, x0+1] x [y0, y0+1]
    y0 = (h - 1 - jnp.arange(h, dtype=jnp.float32))[None, :, None]
    ax, ay = (ends[:, 0, k, None, None] for k in (0, 1))
    bx, by = (ends[:, 1, k, None, None] for k in (0, 1))

    def to_box(px, py):
        dx = jnp.maximum(jnp.maximum(x0 - px, px - (x0 + 1.0)), 0.0)
        dy = jnp.maximum(jnp.maximum(y0 - py, py - (y0 + 1.0)), 0.0)
        return jnp.sqrt(dx * dx + dy * dy)

    def to_segment(px, py):
        ex, ey = bx - ax, by - ay
        t = jnp.clip(((px - ax) * ex + (py - ay) * ey) / jnp.maximum(ex * ex + ey * ey, 1e-12),
                     0.0, 1.0)
        return jnp.hypot(px - (ax + t * ex), py - (ay + t * ey))

    # Two disjoint convex sets are nearest at a vertex of one of them; if they meet (the
    # segment clipped to the square's slabs is not empty), the distance is 0.
    d = jnp.minimum(to_box(ax, ay), to_box(bx, by))
    for cx, cy in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        d = jnp.minimum(d, to_segment(x0 + cx, y0 + cy))
    lo, hi = jnp.zeros(d.shape), jnp.ones(d.shape)
    for a, e, c in ((ax, bx - ax, x0), (ay, by - ay, y0)):
        moving = jnp.abs(e) > 1e-12
        safe = jnp.where(moving, e, 1.0)
        t1, t2 = (c - a) / safe, (c + 1.0 - a) / safe
        inside = (a >= c) & (a <= c + 1.0)
        lo = jnp.where(moving, jnp.maximum(lo, jnp.minimum(t1, t2)), jnp.where(inside, lo, 2.0))
        hi = jnp.where(moving, jnp.minimum(hi, jnp.maximum(t1, t2)), hi)
    d = jnp.where(lo <= hi, 0.0, d)
    return d < jnp.asarray(radius, jnp.float32)[:, None, None]
