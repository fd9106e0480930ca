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

**The timed pass.** A trapped constant-velocity mover (:func:`jaxabc.movers.trapped`)
shuttling across a one-cell passage can be passed only by a dash timed to its shuttle, which
the avoidance rules, looking ``horizon`` ahead, do not find (docs/algorithm.md). But the
constant-velocity movers' motion does not depend on the key, so which vehicle states get past
them in time is known before any rollout: :func:`pass_table` searches the same lattice
backwards in time, in the window of the path where a trapped mover can reach the vehicle, and
keeps for every step the states at least ``spare`` clear of every constant-velocity mover from
which the window's far end can be reached so. With ``AvoidParams(timed_pass=True)`` a rollout
looks its next state up (:func:`pass_action`): in the window, with a good next state, it takes
the good one that makes the most progress (``Rollout.rule`` code ``TIMED``), near a random
walker only if that move is predicted to keep the rules' buffer from the walkers, and
otherwise the rules act (as a patient vehicle, preferring moves that keep the pass going).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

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


def _accel_lattice(scene, p, params, dt):
    """The lattice of the search with the acceleration limit along the checked path ``p``
    (shared by :func:`_search_accel` and :func:`pass_table`).

    Returns:
      ``(corridor, (u, spacing, k_lo, k_hi, k0), path length, arc lengths, (step, levels))``:
      :func:`speed_lattice`, the number of lattice arc lengths and :func:`_lateral`.
    """
    c = _av.corridor(scene, p, params)
    speeds = speed_lattice(params, dt, float(scene.usv_speed))
    total = float(c.total)
    n_p = int(np.ceil(total / speeds[1] - 1e-6)) + 1
    return c, speeds, total, n_p, _lateral(params, dt)


def _search_accel(scene, p, params, dt, spare, chunk, *, to_goal):
    """The :func:`_reach_accel` search along ``p`` (the lattice of :func:`speed_lattice`),
    with the mover tracks left open."""
    c, (_, spacing, k_lo, k_hi, k0), total, n_p, (step_off, levels) = _accel_lattice(
        scene, p, params, dt)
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


# --------------------------------------------------------------------------------------------
# The timed pass: the same lattice searched backwards from a window's far end, over the
# constant-velocity movers' motion (known before the rollouts), as a policy.
# --------------------------------------------------------------------------------------------

REACH = 0.5  # cells beyond radius + aside_offset + spare where a trapped mover counts as near
LEAD = 1.0  # cells of path before the first near point where the window starts (to brake)
MAX_TABLE_BYTES = 256 * 2 ** 20  # a longer horizon is cut to fit (the rules act after it)
ROWS = 128  # the window's arc lengths are padded to a multiple of this


class PassTable(NamedTuple):
    """The states of a timed pass (a pytree; :func:`pass_table`).

    Bit ``j`` of ``good[t, i, l]`` is set when the state after step ``t`` at arc length
    ``(start + i) * spacing``, lateral offset ``(l - levels) * step_off`` and speed factor
    ``(k_lo + j) * u`` is at least the table's spare clear of every constant-velocity mover
    and the window's last arc length (``i = W - 1``) can be reached from it so, at the
    acceleration limit, by step ``T - 1``.
    """

    good: jax.Array  # (T, W', L) uint32 (rows from W on: padding, never good)
    start: jax.Array  # () int32 first lattice arc length of the window
    length: jax.Array  # () int32 W, the window's arc lengths
    spacing: jax.Array  # () lattice arc-length spacing
    step_off: jax.Array  # () lattice offset spacing
    u: jax.Array  # () speed factor of one level
    k_lo: jax.Array  # () int32 lowest speed level
    levels: jax.Array  # () int32 offset levels to either side


def _pull(h, k_lo, n):
    """``out[i, l, j] = h[clip(i + k_lo + j, 0, n - 1), l, j]``: whether the state at arc
    length ``i`` gets to a set one in ``h`` at speed level ``k_lo + j`` (the arc length
    clipped to the window's ``n`` points, as the forward search clips it to the path)."""
    w, _, n_v = h.shape
    idx = jnp.clip(jnp.arange(w)[:, None] + k_lo + jnp.arange(n_v)[None, :], 0, n - 1)
    return jnp.take_along_axis(h, idx[:, None, :], axis=0)


def _pack(b):
    """``(..., V)`` bool to ``(...)`` uint32, bit ``j`` for entry ``j`` (``V <= 32``)."""
    bits = jnp.left_shift(jnp.uint32(1), jnp.arange(b.shape[-1], dtype=jnp.uint32))
    return jnp.sum(jnp.where(b, bits, jnp.uint32(0)), -1, dtype=jnp.uint32)


@functools.partial(jax.jit, static_argnames=("k_lo", "n_v", "dv"))
def _table(px, py, allowed, tracks, radius, live, reach2, n, *, k_lo, n_v, dv):
    """The packed good states (:class:`PassTable`) of a window of ``n`` arc lengths (the rows
    of ``px, py, allowed`` from ``n`` on are padding), backwards over ``tracks``."""
    w, n_l = allowed.shape
    exit_ = (jnp.arange(w) == n - 1)[:, None] & allowed

    def pre(h):
        moved = _pull(h, k_lo, n)
        moved = moved | _shift(moved, 1, 1) | _shift(moved, -1, 1)
        g = moved
        for d in range(1, dv + 1):
            g = g | _shift(moved, d, 2) | _shift(moved, -d, 2)
        return g

    def back(h_next, m):
        clear = allowed & _clear(px, py, m, reach2, live)
        h = (pre(h_next) | exit_[..., None]) & clear[..., None]
        return h, _pack(h)

    last = jnp.broadcast_to(exit_[..., None], (w, n_l, n_v))
    _, packed = jax.lax.scan(back, last, tracks[::-1])
    return packed[::-1]


def _point_segment(x, y, a, b):
    """Distance of points ``x, y`` (numpy) from the segment ``a``-``b``."""
    d = b - a
    ln2 = float(d @ d)
    t = np.zeros_like(x) if ln2 < 1e-12 else np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1])
                                                     / ln2, 0.0, 1.0)
    return np.hypot(x - (a[0] + t * d[0]), y - (a[1] + t * d[1]))


def pass_table(scene, path, *, dt: float = 0.1, steps: int | None = None,
               params: _av.AvoidParams | None = None, spare: float | None = None):
    """The :class:`PassTable` of a scene and path, or None where there is nothing to time.

    The window is the stretch of ``path`` whose track comes within ``radius + aside_offset +
    spare + REACH`` of a trapped mover's segment (:func:`jaxabc.avoidance.shuttles`), from
    ``LEAD`` cells before its first such point (room to brake) to just past its last. Over it,
    backwards from step ``steps - 1``, the search of :func:`can_get_through`
    with ``accel_limit=True`` (the same lattice and motions) keeps the states at least
    ``spare`` beyond the radius of every constant-velocity mover (trapped or not: their motion
    does not depend on the key) from which the window's far end can be reached so. Random
    walkers are not in it: near one, the rules act.

    Args:
      scene: an unbatched, concrete :class:`jaxabc.Scene`.
      path: the planned path (or a Result), as given to :func:`jaxabc.simulate`.
      dt: the rollouts' time step.
      steps: the rollouts' steps (default :func:`jaxabc.avoidance.default_steps`); a horizon
        whose table would exceed ``MAX_TABLE_BYTES`` is cut to fit.
      params: the rollouts' :class:`jaxabc.avoidance.AvoidParams`.
      spare: separation beyond a mover's radius that counts as clear; default
        ``params.patient_buffer`` (what a patient vehicle keeps from a trapped mover).

    Returns:
      A :class:`PassTable`, or None: no trapped mover near the path, a scene with a current
      (the lattice assumes the speed over ground is the speed through the water), or a speed
      lattice of more than 32 levels.

    Examples:
      >>> import numpy as np, jaxabc
      >>> g = np.ones((5, 9), bool); g[2] = False; g[1:4, 4] = False  # a channel, a side bay
      >>> mv = jaxabc.Movers.constant_velocity([[4.5, 3.6]], [[0.0, -0.5]], radius=0.4)
      >>> sc = jaxabc.Scene.from_grid(g, (0.5, 2.5), (8.5, 2.5), movers=mv, margin=0.3)
      >>> tab = jaxabc.hindsight.pass_table(sc, np.array([[0.5, 2.5], [8.5, 2.5]]), steps=300)
      >>> tab.good.shape[0], int(tab.start) > 0
      (300, True)
    """
    params = _av.AvoidParams() if params is None else params
    spare = float(params.patient_buffer if spare is None else spare)
    if not np.isfinite(spare) or spare < 0:
        raise ValueError(f"spare: expected a finite number >= 0, got {spare!r}")
    p = _av.check_simulate_args(scene, path, dt=dt, steps=steps, params=params)
    steps = _av.default_steps(scene, dt) if steps is None else int(steps)
    if np.any(np.asarray(scene.current) != 0):
        return None
    mv = scene.movers
    mask, walk = np.asarray(mv.mask, bool), np.asarray(mv.walk, bool)
    ends = np.asarray(_av.shuttles(scene, dt=dt))
    trapped = mask & ~walk & np.isfinite(ends[:, 0, 0])
    if not trapped.any():
        return None
    c, (u, spacing, k_lo, k_hi, _), total, n_p, (step_off, levels) = _accel_lattice(
        scene, p, params, dt)
    n_v = k_hi - k_lo + 1
    if n_v > 32:
        return None
    sig = np.minimum(spacing * np.arange(n_p), total)
    gx, gy = (np.asarray(a) for a in c.track(jnp.asarray(sig), jnp.zeros(n_p)))
    radius = np.asarray(mv.radius)
    near = np.zeros(n_p, bool)
    for j in np.nonzero(trapped)[0]:
        near |= _point_segment(gx, gy, ends[j, 0], ends[j, 1]) < (
            radius[j] + params.aside_offset + spare + REACH)
    if not near.any():
        return None
    idx = np.nonzero(near)[0]
    lo = max(0, int(idx[0]) - int(np.ceil(LEAD / spacing)))
    hi = min(n_p - 1, int(idx[-1]) + 1)
    w = hi - lo + 1
    w_pad = -(-w // ROWS) * ROWS  # windows of one size share their compilations
    off = step_off * np.arange(-levels, levels + 1)
    sw = jnp.asarray(sig[np.minimum(np.arange(lo, lo + w_pad), hi)])
    px, py = c.track(sw[:, None], jnp.asarray(off)[None, :])
    allowed = _allowed(jnp.asarray(off), *c.room(sw)) & (jnp.arange(w_pad) < w)[:, None]
    horizon = int(min(steps, max(1, MAX_TABLE_BYTES // (4 * w_pad * off.size))))
    cv = scene._replace(movers=mv._replace(mask=jnp.asarray(mask & ~walk)))
    tracks = mover_tracks(cv, jax.random.key(0)[None], steps=horizon, dt=dt)[0]
    reach2 = jnp.maximum(jnp.asarray(radius) + spare, 0.0) ** 2
    good = _table(px, py, allowed, tracks, jnp.asarray(radius),
                  jnp.asarray(mask & ~walk), reach2, jnp.asarray(w, jnp.int32), k_lo=k_lo,
                  n_v=n_v, dv=LEVELS_PER_STEP)
    return PassTable(good, jnp.asarray(lo, jnp.int32), jnp.asarray(w, jnp.int32),
                     jnp.asarray(spacing, jnp.float32),
                     jnp.asarray(step_off, jnp.float32), jnp.asarray(u, jnp.float32),
                     jnp.asarray(k_lo, jnp.int32), jnp.asarray(levels, jnp.int32))


def pass_action(table: PassTable, sigma, offset, k, step):
    """The timed pass's next move from a vehicle state (traceable, unbatched).

    Args:
      table: a :class:`PassTable`.
      sigma: arc length along the path.
      offset: the lateral offset the vehicle is at (clipped to the corridor).
      k: its speed factor.
      step: the step about to be taken (0-based; ``round(t / dt)``).

    Returns:
      ``(ok, target, offset_to)``: whether the vehicle is in the window with a good next
      state (then it should take it), the speed factor and the offset of that state: of the
      good ones (:func:`is_good`; a speed level at most ``LEVELS_PER_STEP`` and an offset at
      most one level away), the fastest, then the nearest the track.
    """
    n_l = table.good.shape[2]
    i = jnp.round(sigma / table.spacing).astype(jnp.int32) - table.start
    l0 = jnp.round(offset / table.step_off).astype(jnp.int32) + table.levels
    v = jnp.round(k / table.u).astype(jnp.int32)
    v2 = (v + jnp.arange(-LEVELS_PER_STEP, LEVELS_PER_STEP + 1))[:, None]  # (5, 1)
    l2 = (l0 + jnp.arange(-1, 2))[None, :]  # (1, 3)
    i2 = jnp.minimum(i + v2, table.length - 1)  # past the window's end: at it, as searched
    cand = is_good(table, (table.start + i2) * table.spacing,
                   (l2 - table.levels) * table.step_off, v2 * table.u, step)
    cand = cand & (l2 >= 0) & (l2 < n_l)
    score = v2 * (2 * n_l + 1) - jnp.abs(l2 - table.levels)
    best = jnp.argmax(jnp.where(cand, score, jnp.iinfo(jnp.int32).min).reshape(-1))
    bv = v2.reshape(-1)[best // 3]
    bl = l2.reshape(-1)[best % 3]
    ok = (i >= 0) & (i < table.length - 1) & (step >= 0) & jnp.any(cand)
    dtype = jnp.asarray(k).dtype
    return (ok & (step < table.good.shape[0]), (bv * table.u).astype(dtype),
            ((bl - table.levels) * table.step_off).astype(dtype))


def is_good(table: PassTable, sigma, offset, k, step):
    """Whether the states at ``sigma, offset, k`` (arrays of one shape) after step ``step``
    are good ones of ``table`` (traceable). States before the window or past its end count
    as good (the table does not restrict them), and so do all after its last step.

    Args:
      table: a :class:`PassTable`.
      sigma: arc lengths along the path.
      offset: the lateral offsets the vehicle is at (clipped to the corridor).
      k: speed factors.
      step: the step (0-based) after which the states are taken.
    """
    t_n, _, n_l = table.good.shape
    w = table.length
    i = jnp.round(sigma / table.spacing).astype(jnp.int32) - table.start
    l2 = jnp.round(offset / table.step_off).astype(jnp.int32) + table.levels
    j = jnp.round(k / table.u).astype(jnp.int32) - table.k_lo
    word = table.good[jnp.clip(step, 0, t_n - 1), jnp.clip(i, 0, w - 1),
                      jnp.clip(l2, 0, n_l - 1)]
    bit = (jnp.right_shift(word, jnp.clip(j, 0, 31).astype(jnp.uint32)) & 1) == 1
    inside = bit & (j >= 0) & (j < 32) & (l2 >= 0) & (l2 < n_l)
    return (i < 0) | (i > w - 1) | (step >= t_n) | inside
