"""Could the vehicle have got through? A hindsight check of rollouts among moving obstacles.

The movers do not react to the vehicle, so once a rollout's mover trajectories are known
(:func:`mover_tracks` regenerates them for every step from the rollout's key, independently of
the vehicle), whether *any* vehicle motion along the planned path could have reached the goal
without coming closer than a mover's radius is a search in time over the positions the vehicle
may take (:func:`can_get_through`): arc lengths along the path and lateral offsets inside the
corridor that keeps the static margin (the water :func:`jaxabc.simulate` lets the vehicle use),
moving each step at most ``fast_factor`` times the nominal speed forward, ``-back_factor``
times it backwards and ``aside_speed`` sideways, with no acceleration limit and knowing every
mover's future. It is a judge of the avoidance rules, not a policy: a rollout it calls
unwinnable could not have been won by any vehicle on that path (that goes no faster than the
search, whose speeds are rounded down to whole samples), so the rules' success is measured on
the winnable ones, and an unwinnable one must end "not reached, no collision". With
``accel_limit=True`` the search also respects the vehicle's acceleration limit, on a lattice
that holds every speed and arc length the simulated vehicle reaches (:func:`speed_lattice`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import avoidance as _av
from jaxabc import clearance
from jaxabc import movers as _mov


@functools.partial(jax.jit, static_argnames=("steps", "dt"))
def _tracks(scene, keys, *, steps, dt):
    padded = clearance.pad_blocked(scene.grid)
    h, w = scene.grid.shape[-2:]
    mv = scene.movers

    def one(key):
        split = jax.random.split(key, steps)

        def adv(c, k):
            pos, vel = _mov.advance(c[0], c[1], mv, k, dt, padded, h, w)
            return (pos, vel), pos

        first = adv((mv.pos, mv.vel), split[0])[0]
        _, rest = jax.lax.scan(adv, first, split[1:])
        return jnp.concatenate([first[0][None], rest], 0)

    return jax.vmap(one)(keys)


def mover_tracks(scene, keys, *, steps: int, dt: float = 0.1):
    """Every step's mover positions of the rollouts with ``keys``, had nothing stopped them.

    Row ``i`` is where the movers are during step ``i`` (``Rollout.movers[i]`` of
    :func:`jaxabc.simulate` and :func:`jaxabc.simulate_batch` with the same key, up to the
    vehicle's arrival, after which those freeze).

    Args:
      scene: an unbatched :class:`jaxabc.Scene`.
      keys: ``(N,)`` PRNG keys, as given to :func:`jaxabc.simulate_batch`.
      steps: number of steps.
      dt: time step.

    Returns:
      ``(N, steps, M, 2)`` positions.

    Examples:
      >>> import jax, numpy as np, jaxabc
      >>> mv = jaxabc.Movers.constant_velocity([[3.0, 2.0]], [[0.5, 0.0]])
      >>> sc = jaxabc.Scene.from_grid(np.zeros((4, 8), bool), (0.5, 0.5), (7.5, 0.5), movers=mv)
      >>> tr = jaxabc.hindsight.mover_tracks(sc, jax.random.split(jax.random.key(0), 2), steps=4)
      >>> tr.shape, [round(float(x), 2) for x in tr[0, :, 0, 0]]
      ((2, 4, 1, 2), [3.05, 3.1, 3.15, 3.2])
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps: expected an integer >= 1, got {steps!r}")
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
    keys = jnp.asarray(keys)
    if not jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) or keys.ndim != 1:
        raise ValueError(f"keys: expected a 1-d array of PRNG keys, got dtype {keys.dtype} "
                         f"and shape {keys.shape}")
    return _tracks(scene, keys, steps=int(steps), dt=float(dt))


def _shift(a, k, axis):
    """``a`` shifted by ``k`` along ``axis`` (``out[i] = a[i - k]``), False where it enters."""
    if k == 0:
        return a
    n = a.shape[axis]
    pad = [(0, 0)] * a.ndim
    if k > 0:
        pad[axis] = (k, 0)
        return jnp.pad(jax.lax.slice_in_dim(a, 0, n - k, axis=axis), pad)
    pad[axis] = (0, -k)
    return jnp.pad(jax.lax.slice_in_dim(a, -k, n, axis=axis), pad)


def _lateral(params, dt):
    """``(step, levels)``: the searches' lateral offsets are ``step * (-levels..levels)``, the
    multiples of ``aside_speed * dt`` up to ``aside_offset``."""
    step_off = params.aside_speed * dt
    return step_off, int(np.floor(params.aside_offset / step_off + 1e-6))


def _allowed(off, left, right):
    """``(P, L)`` bool: the offsets ``off (L,)`` inside the corridor of room ``left, right
    (P,)``."""
    return (off[None] <= left[:, None] + 1e-6) & (-off[None] <= right[:, None] + 1e-6)


def _clear(px, py, m, reach2, live):
    """``(P, L)`` bool: the positions ``px, py`` at least ``sqrt(reach2)`` from every live
    mover at ``m (M, 2)`` (the criterion of ``Rollout.collided`` plus the spare)."""
    d2 = (px[..., None] - m[:, 0]) ** 2 + (py[..., None] - m[:, 1]) ** 2
    return jnp.all((d2 >= reach2) | ~live, -1)


def _in_chunks(advance, at_goal, start, tracks, *, chunk, to_goal):
    """Runs ``reach = advance(reach, tracks[i])`` step by step from ``start``, ``chunk`` steps
    at a time, until the set is empty, the steps run out or (``to_goal``) ``at_goal(reach)``.

    Returns:
      ``(first step at the goal or -1, whether the set is still non-empty at the end)``.
    """
    steps = tracks.shape[0]
    n_chunks = -(-steps // chunk)
    pad = n_chunks * chunk - steps
    tr = jnp.concatenate([tracks, jnp.repeat(tracks[-1:], pad, 0)], 0)

    def tick(carry, m):
        reach, first, i = carry
        reach = advance(reach, m)
        first = jnp.where((first < 0) & at_goal(reach), i, first)
        return (reach, first, i + 1), None

    def more(c):
        (reach, first, i), j = c
        going = (first < 0) if to_goal else True
        return (j < n_chunks) & going & jnp.any(reach)

    def body(c):
        carry, j = c
        part = jax.lax.dynamic_slice_in_dim(tr, j * chunk, chunk, 0)
        carry, _ = jax.lax.scan(tick, carry, part)
        return carry, j + 1

    (reach, first, i), _ = jax.lax.while_loop(
        more, body, ((start, jnp.asarray(-1, jnp.int32), jnp.asarray(0, jnp.int32)),
                     jnp.asarray(0, jnp.int32)))
    first = jnp.where(first < steps, first, -1)
    return first, jnp.any(reach)


@functools.partial(jax.jit, static_argnames=("fwd", "back", "levels", "step_off", "chunk",
                                             "to_goal"))
def _reach(gx, gy, nx, ny, room_l, room_r, tracks, radius, live, spare, *, fwd, back, levels,
           step_off, chunk, to_goal=True):
    """``(first step at the goal or -1, whether some position is still clear at the end)``;
    with ``to_goal=False`` the search does not stop at the goal (only the second counts)."""
    n_s = gx.shape[0]
    off = step_off * jnp.arange(-levels, levels + 1)  # (L,)
    allowed = _allowed(off, room_l, room_r)
    px = gx[:, None] + off[None] * nx[:, None]  # (n_s, L)
    py = gy[:, None] + off[None] * ny[:, None]
    start = jnp.zeros((n_s, 2 * levels + 1), bool).at[0, levels].set(True)
    reach2 = jnp.maximum(radius + spare, 0.0) ** 2  # clear: distance >= radius + spare

    def advance(reach, m):
        grow = reach
        for k in range(1, fwd + 1):
            grow = grow | _shift(reach, k, 0)
        for k in range(1, back + 1):
            grow = grow | _shift(reach, -k, 0)
        grow = grow | _shift(grow, 1, 1) | _shift(grow, -1, 1)
        return grow & allowed & _clear(px, py, m, reach2, live)

    return _in_chunks(advance, lambda r: r[-1, levels], start, tracks, chunk=chunk,
                      to_goal=to_goal)


def _clamp_shift(a, k):
    """``a`` moved by ``k`` along axis 0 (``out[i] |= a[i - k]``), what would leave the array
    piled up at its first or last entry (the vehicle's arc length is clipped to the path)."""
    n = a.shape[0]
    if k == 0:
        return a
    if abs(k) >= n:
        return jnp.zeros_like(a).at[-1 if k > 0 else 0].set(jnp.any(a, 0))
    out = _shift(a, k, 0)
    if k > 0:
        return out.at[-1].set(out[-1] | jnp.any(a[n - k:], 0))
    return out.at[0].set(out[0] | jnp.any(a[:-k], 0))


@functools.partial(jax.jit, static_argnames=("levels", "k_lo", "k_hi", "k0", "dv", "chunk",
                                             "to_goal"))
def _reach_accel(px, py, allowed, tracks, radius, live, spare, *, levels, k_lo, k_hi, k0, dv,
                 chunk, to_goal=True):
    """:func:`_reach` with the speed as a third dimension: ``px, py, allowed`` are ``(P, L)``
    on a lattice of arc lengths one speed level's step apart, speed level ``v`` (``k_lo`` to
    ``k_hi``) moves ``v`` lattice points a step, and a step changes it by at most ``dv``
    levels. The vehicle starts at arc length 0 on the track at the levels ``k0``."""
    n_v = k_hi - k_lo + 1
    start = jnp.zeros(px.shape + (n_v,), bool)
    for k in k0:
        start = start.at[0, levels, k - k_lo].set(True)
    reach2 = jnp.maximum(radius + spare, 0.0) ** 2

    def advance(reach, m):
        src = reach
        for d in range(1, dv + 1):
            src = src | _shift(reach, d, 2) | _shift(reach, -d, 2)
        # The whole step at the speed reached at its end (as jaxabc.avoidance.step).
        moved = jnp.stack([_clamp_shift(src[..., j], k_lo + j) for j in range(n_v)], -1)
        moved = moved | _shift(moved, 1, 1) | _shift(moved, -1, 1)
        return moved & (allowed & _clear(px, py, m, reach2, live))[..., None]

    return _in_chunks(advance, lambda r: jnp.any(r[-1, levels]), start, tracks, chunk=chunk,
                      to_goal=to_goal)


def can_get_through(scene, path, tracks, *, dt: float = 0.1, spare: float = 0.0,
                    params: _av.AvoidParams | None = None, chunk: int = 100,
                    accel_limit: bool = False):
    """Whether some vehicle motion along ``path`` reaches the goal among the given movers.

    A search in time (one step of ``dt`` at a time) over arc lengths along the path (the
    :class:`jaxabc.avoidance.Corridor` samples) and lateral offsets (multiples of
    ``aside_speed * dt`` up to ``aside_offset``, inside the corridor): each step the vehicle may
    move forward by up to ``fast_factor * usv_speed * dt``, backwards by up to
    ``-back_factor * usv_speed * dt`` (both rounded down to whole samples) and one offset to
    either side, and must end the step at least ``spare`` beyond every live mover's radius
    from that mover's position during the step (``tracks[:, i]``), the criterion of
    ``Rollout.collided`` with ``spare = 0``. The vehicle knows the future and has no
    acceleration limit, so this is optimistic for it, except that rounding its fastest
    motions down to whole samples (about 0.04 cells apart on a 20 x 20 map) makes it
    slower than the vehicle can be (0.124 cells a step against 0.15 forward on a path of 33
    cells there): where it says no, a vehicle on this path that can go no faster could not
    have made it. Only scenes without a current are supported (the speed over ground is then
    ``usv_speed``).

    With ``accel_limit`` the search also keeps the vehicle's speed factor, which changes by at
    most ``accel * dt / usv_speed`` a step (as in :func:`jaxabc.avoidance.step`, the vehicle
    moving the whole step at the speed reached at its end), starting at 1 as the rollouts do,
    on the lattice of :func:`speed_lattice`: with the default numbers every speed and arc
    length the simulated vehicle reaches is on it, so the search tries every along-path motion
    the vehicle can make (not only those of the rules), and none faster. Lateral offsets are
    the multiples of ``aside_speed * dt`` as above (where the corridor's edge is not one, the
    vehicle may get a little closer to it than the search). It costs 15-20 times the search
    without it (a median 4.8 s against 0.3 s a rollout on 20 x 20 maps, 2 cores:
    ``benchmarks/movers.py --only judge``); paths whose lattice would exceed ``MAX_LATTICE``
    states are refused.

    Args:
      scene: an unbatched :class:`jaxabc.Scene` without a current.
      path: the planned path ``(P, 2)`` (or a Result), as given to :func:`jaxabc.simulate`.
      tracks: ``(N, steps, M, 2)`` mover positions, e.g. from :func:`mover_tracks`.
      dt: the rollouts' time step.
      spare: separation beyond the radius that counts as clear.
      params: the :class:`jaxabc.avoidance.AvoidParams` of the rollouts (speeds, offsets).
      chunk: steps searched between checks for arrival.
      accel_limit: also respect the acceleration limit (see above).

    Returns:
      ``(N,)`` int32: the first step at which the goal can be reached, or -1 if it cannot
      within the steps of ``tracks``.

    Examples:
      >>> import jax, numpy as np, jaxabc
      >>> grid = np.ones((3, 9), bool); grid[1] = False  # a one-cell channel
      >>> mv = jaxabc.Movers.constant_velocity([[5.5, 1.5]], [[0.0, 0.0]], radius=0.4)
      >>> sc = jaxabc.Scene.from_grid(grid, (0.5, 1.5), (8.5, 1.5), movers=mv, margin=0.3)
      >>> path = np.array([[0.5, 1.5], [8.5, 1.5]])
      >>> tr = jaxabc.hindsight.mover_tracks(sc, jax.random.split(jax.random.key(0), 1),
      ...                                    steps=200)
      >>> jaxabc.hindsight.can_get_through(sc, path, tr).tolist()  # parked in the channel
      [-1]
      >>> jaxabc.hindsight.could_stay_clear(sc, path, tr).tolist()  # waiting before it is safe
      [True]
    """
    return _judge(scene, path, tracks, dt, spare, params, chunk, to_goal=True,
                  accel_limit=accel_limit)


LEVELS_PER_STEP = 2  # speed_lattice's levels per most a step changes the speed factor by


def speed_lattice(params: _av.AvoidParams, dt: float, usv_speed: float = 1.0):
    """The speeds and arc lengths of the search with the acceleration limit
    (``can_get_through(..., accel_limit=True)``).

    Speed factors are multiples of ``u = accel * dt / usv_speed / 2``, half the most a step
    changes them by (so a step changes the level by at most 2), from ``floor(back_factor / u)``
    to ``ceil(fast_factor / u)`` levels; a step at level ``v`` moves ``v`` points of the
    arc-length lattice, ``u * usv_speed * dt`` apart. With the default numbers (``accel`` 2,
    ``dt`` 0.1, speed 1) that is speed factors -1.0, -0.9, ..., 1.5 and arc lengths 0.01
    apart: every speed factor the simulated vehicle takes (it starts at 1 and heads for -1,
    0, 0.4, 1 or 1.5, 0.2 a step) is a level, so every arc length it reaches is on the
    lattice.

    Returns:
      ``(u, spacing, k_lo, k_hi, k0)``: the level's speed factor, the lattice spacing, the
      lowest and highest level and the levels the vehicle may start at (speed factor 1).
    """
    u = params.accel * dt / max(float(usv_speed), 1e-6) / LEVELS_PER_STEP
    if not (np.isfinite(u) and u > 0):
        raise ValueError(f"params: accel must be > 0 for the acceleration limit, got "
                         f"{params.accel!r}")
    k_lo = int(np.floor(params.back_factor / u + 1e-6))
    k_hi = int(np.ceil(params.fast_factor / u - 1e-6))
    k0 = tuple(sorted({int(np.floor(1.0 / u + 1e-6)), int(np.ceil(1.0 / u - 1e-6))}))
    return u, u * float(usv_speed) * dt, k_lo, k_hi, k0


MAX_LATTICE = 4_000_000  # states (arc lengths x offsets x speeds) of the accel_limit search


def _search_accel(scene, p, params, dt, spare, chunk, *, to_goal):
    """The :func:`_reach_accel` search along ``p`` (the lattice of :func:`speed_lattice`),
    with the mover tracks left open."""
    c = _av.corridor(scene, p, params)
    v0 = float(scene.usv_speed)
    _, spacing, k_lo, k_hi, k0 = speed_lattice(params, dt, v0)
    total = float(c.total)
    n_p = int(np.ceil(total / spacing - 1e-6)) + 1
    step_off, levels = _lateral(params, dt)
    n_states = n_p * (2 * levels + 1) * (k_hi - k_lo + 1)
    if n_states > MAX_LATTICE:
        raise ValueError(f"path: {n_states} states of the acceleration-limited search (a path "
                         f"of length {total:.1f} at {spacing:g} apart) exceed MAX_LATTICE "
                         f"({MAX_LATTICE})")
    sig = jnp.minimum(spacing * jnp.arange(n_p), c.total)
    off = step_off * jnp.arange(-levels, levels + 1)
    px, py = c.track(sig[:, None], off[None, :])
    return functools.partial(_reach_accel, px, py, _allowed(off, *c.room(sig)),
                             radius=scene.movers.radius, live=scene.movers.mask,
                             spare=float(spare), levels=levels, k_lo=k_lo, k_hi=k_hi, k0=k0,
                             dv=LEVELS_PER_STEP, chunk=int(chunk), to_goal=to_goal)


def _search(scene, p, params, dt, spare, chunk, *, to_goal):
    """The :func:`_reach` search along the checked path ``p`` in ``scene``, with the mover
    tracks left open."""
    c = _av.corridor(scene, p, params)
    n_s = c.gx.shape[0]
    ds = float(c.total) / (n_s - 1)
    v0 = float(scene.usv_speed)
    fwd = int(np.floor(params.fast_factor * v0 * dt / ds + 1e-6))
    back = int(np.floor(-params.back_factor * v0 * dt / ds + 1e-6))
    step_off, levels = _lateral(params, dt)
    return functools.partial(_reach, c.gx, c.gy, c.nx, c.ny, c.room_l, c.room_r,
                             radius=scene.movers.radius, live=scene.movers.mask,
                             spare=float(spare), fwd=fwd, back=back, levels=levels,
                             step_off=float(step_off), chunk=int(chunk), to_goal=to_goal)


def _check_judge_args(scene, path, tracks, dt, params):
    p = _av.check_simulate_args(scene, path, dt=dt, steps=1, params=params)
    if np.any(np.asarray(scene.current) != 0):
        raise ValueError("scene: the hindsight search supports scenes without a current only")
    tracks = jnp.asarray(tracks)
    m = np.shape(scene.movers.pos)[0]
    if tracks.ndim != 4 or tracks.shape[2:] != (m, 2):
        raise ValueError(f"tracks: expected shape (N, steps, {m}, 2), got {tracks.shape}")
    return p, tracks


def could_stay_clear(scene, path, tracks, *, dt: float = 0.1, spare: float = 0.0,
                     params: _av.AvoidParams | None = None, chunk: int = 100,
                     accel_limit: bool = False):
    """Whether some vehicle motion along ``path`` keeps clear of every mover for all the steps
    of ``tracks``, arriving or not: the search of :func:`can_get_through` (same motions, same
    criterion) without the goal. A rollout that collided where this says no could not have
    avoided the collision on that path, waiting or not (the vehicle may wait anywhere along the
    path and to either side inside the corridor, but it starts at the path's start, so a
    walker that reaches it there, or in a dead end it waits in, cannot be avoided).

    Args: as :func:`can_get_through`.

    Returns:
      ``(N,)`` bool.

    Examples:
      See :func:`can_get_through`.
    """
    return _judge(scene, path, tracks, dt, spare, params, chunk, to_goal=False,
                  accel_limit=accel_limit)


def _judge(scene, path, tracks, dt, spare, params, chunk, *, to_goal, accel_limit=False):
    """:func:`can_get_through` (``to_goal``: the first step at the goal) or
    :func:`could_stay_clear` (whether some position is clear at the end) per track set."""
    params = _av.AvoidParams() if params is None else params
    if not isinstance(accel_limit, (bool, np.bool_)):
        raise ValueError(f"accel_limit: expected True or False, got {accel_limit!r}")
    p, tracks = _check_judge_args(scene, path, tracks, dt, params)
    search = _search_accel if accel_limit else _search
    f = search(scene, p, params, dt, spare, chunk, to_goal=to_goal)
    if tracks.shape[0] == 0:
        return jnp.zeros((0,), jnp.int32 if to_goal else bool)
    return jax.vmap(lambda t: f(tracks=t)[0 if to_goal else 1])(tracks)
