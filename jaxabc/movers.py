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
