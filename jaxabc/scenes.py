"""Built-in scenes: four 20x20 maps in the spirit of the paper's Figs. 18-21, and random maps."""

from __future__ import annotations

import jax
import numpy as np

from jaxabc import gridsearch
from jaxabc.scene import DEFAULT_MARGIN, Scene, stack_scenes

# '#' = blocked. Start top-left cell, goal bottom-right cell, as in the paper's figures.
_PAPER = (
    """
    ....................
    ....................
    ..##.....###........
    ..##.....###....##..
    .........###....##..
    ....##..........##..
    ....##.....##.......
    ....##.....##...###.
    ...........##...###.
    ..###...............
    ..###.....####......
    ..###.....####..##..
    ..........####..##..
    ....##..........##..
    .##.##...##.........
    .##......##...###...
    .##...........###...
    .......###..........
    .......###.......#..
    ....................
    """,
    """
    ......#.............
    ......#......##.....
    .##...#......##.....
    .##.......#.........
    ......###.#...###...
    ......###.#...###...
    ..#.............#...
    ..#...##...##.......
    ..#...##...##...##..
    ..........#.....##..
    .####.....#.........
    ..........#...###...
    ....##...........#..
    ....##..###......#..
    ........###...#.....
    .##...........#..##.
    .##...##..##.....##.
    ......##..##........
    ..............#.....
    ..............#.....
    """,
    """
    ....................
    .###....##....###...
    .###....##....###...
    ............#.......
    ....###.....#...##..
    ....###.....#...##..
    .#.......##.........
    .#..##...##...###...
    .#..##........###...
    ..........##........
    ..###.....##...##...
    ..###..#.......##...
    .......#..###.......
    .##....#..###...##..
    .##.............##..
    ......###...#.......
    ......###...#..###..
    ..#.........#..###..
    ..#.................
    ....................
    """,
    """
    ...#................
    ...#....###.........
    ...#....###...##....
    .............###....
    .##....##.......#...
    .##....##...#...#...
    .......##...#.......
    ...###......#..###..
    ...###..##.........#
    ........##...##....#
    .#...........##.....
    .#..###...#.........
    .#..###...#...###...
    ..........#...###...
    ...##.............#.
    ...##...####......#.
    ........####..#.....
    .##...........#..##.
    .##....#.........##.
    .......#............
    """,
)


def _parse(art: str) -> np.ndarray:
    rows = [r.strip() for r in art.strip().splitlines()]
    return np.array([[ch == "#" for ch in r] for r in rows], bool)


def paper_grid(i: int) -> np.ndarray:
    """The ``(20, 20)`` occupancy grid of built-in environment ``i`` (1..4)."""
    if not isinstance(i, int) or not 1 <= i <= len(_PAPER):
        raise ValueError(f"i: built-in environments are numbered 1..{len(_PAPER)}, got {i!r}")
    return _parse(_PAPER[i - 1])


def paper(i: int, *, margin: float = DEFAULT_MARGIN) -> Scene:
    """Built-in 20x20 environment ``i`` (1..4): scattered block obstacles, start in the top-left
    cell ``(0.5, 19.5)``, goal in the bottom-right cell ``(19.5, 0.5)`` (like Figs. 18-21).

    Examples:
      >>> import jaxabc
      >>> jaxabc.scenes.paper(1).shape
      (20, 20)
    """
    g = paper_grid(i)
    h, w = g.shape
    return Scene.from_grid(g, start=(0.5, h - 0.5), goal=(w - 0.5, 0.5), margin=margin)


_distance = jax.jit(gridsearch.distance_field)


def random(key, shape=(20, 20), density: float = 0.2, *, margin: float = DEFAULT_MARGIN,
           start=None, goal=None, max_tries: int = 200) -> Scene:
    """A random map with independently blocked cells that is guaranteed solvable.

    Each cell is blocked with probability ``density``; the start and goal cells are kept free
    and maps whose goal cannot be reached from the start (8-connected, no corner cutting) are
    redrawn (with ``jax.random.fold_in(key, attempt)``), so the result is deterministic in
    ``key``.

    Args:
      key: a JAX PRNG key.
      shape: ``(H, W)``.
      density: probability that a cell is blocked, in ``[0, 1)``.
      start, goal: world points; default the top-left and bottom-right cell centres.

    Raises:
      ValueError: bad arguments; RuntimeError if no solvable map was found in ``max_tries``.
    """
    h, w = shape
    if not 0 <= density < 1:
        raise ValueError(f"density: must be in [0, 1), got {density!r}")
    start = (0.5, h - 0.5) if start is None else tuple(start)
    goal = (w - 0.5, 0.5) if goal is None else tuple(goal)

    def cell(p):
        return h - 1 - min(int(p[1]), h - 1), min(int(p[0]), w - 1)

    for attempt in range(max_tries):
        k = jax.random.fold_in(key, attempt)
        g = np.array(jax.random.bernoulli(k, density, (h, w)))
        g[cell(start)] = False
        g[cell(goal)] = False
        d = np.asarray(_distance(g, cell(goal)))
        if np.isfinite(d[cell(start)]):
            return Scene.from_grid(g, start, goal, margin=margin)
    raise RuntimeError(f"no solvable {shape} map at density {density} in {max_tries} tries")


def random_batch(key, n: int, shape=(20, 20), density=(0.1, 0.3), **kwargs) -> Scene:
    """``n`` solvable random scenes stacked into a batch.

    Args:
      density: a number, or a ``(low, high)`` range drawn uniformly per scene.
    """
    kd, ks = jax.random.split(key)
    keys = jax.random.split(ks, n)
    if np.ndim(density) == 0:
        dens = np.full(n, float(density))
    else:
        lo, hi = density
        dens = np.asarray(jax.random.uniform(kd, (n,), minval=lo, maxval=hi))
    return stack_scenes([random(k, shape, float(d), **kwargs)
                         for k, d in zip(keys, dens, strict=True)])


_MOVER_COUNTS = (4, 5, 6, 3)


def paper_movers(i: int, *, key=None, radius: float = 0.3, step: float = 0.3,
                 turn_time: float = 2.0, margin: float = DEFAULT_MARGIN, current=None,
                 usv_speed: float = 1.0) -> Scene:
    """Built-in environment ``i`` with 3-6 random-walk movers (like the red obstacles of the
    paper's Figs. 18-21) placed in free water near the start-goal diagonal.

    Args:
      i: environment 1..4 (with 4, 5, 6 and 3 movers).
      key: draws the movers' initial directions; default ``jax.random.key(i)``.
      radius, step, turn_time: of :meth:`jaxabc.Movers.random_walk`.
    """
    from jaxabc.movers import Movers

    g = paper_grid(i)
    h, w = g.shape
    start, goal = np.array([0.5, h - 0.5]), np.array([w - 0.5, 0.5])
    rng = np.random.default_rng(1000 + i)
    rows, cols = np.nonzero(~g)
    centres = np.stack([cols + 0.5, h - rows - 0.5], -1)
    d = goal - start
    line = np.abs(d[0] * (centres[:, 1] - start[1]) - d[1] * (centres[:, 0] - start[0]))
    line = line / np.linalg.norm(d)
    # Free on all four sides, so a random walker has room to move.
    gp = np.pad(g, 1, constant_values=True)
    open4 = ~(gp[rows, cols + 1] | gp[rows + 2, cols + 1] | gp[rows + 1, cols]
              | gp[rows + 1, cols + 2])
    ok = ((line < 3.0) & open4 & (np.linalg.norm(centres - start, axis=1) > 4)
          & (np.linalg.norm(centres - goal, axis=1) > 4))
    cand = centres[ok][rng.permutation(int(ok.sum()))]
    chosen = []
    for c in cand:
        if all(np.linalg.norm(c - q) > 3.0 for q in chosen):
            chosen.append(c)
        if len(chosen) == _MOVER_COUNTS[i - 1]:
            break
    key = jax.random.key(i) if key is None else key
    mv = Movers.random_walk(np.array(chosen), radius=radius, step=step, turn_time=turn_time,
                            key=key)
    return Scene.from_grid(g, start, goal, margin=margin, current=current,
                           usv_speed=usv_speed, movers=mv)


# Seeds of jaxabc.scenes.random_movers: tune on the first set only, measure on the second.
# The avoidance rules' defaults (jaxabc.avoidance.AvoidParams) were tuned on seeds 0-199;
# later changes (the horizon, the trapped-mover test and prediction) also on seeds 200-499 and
# 1000-1299 at the default density and 500-799 at density 0.28. Not on HELD_OUT_SEEDS, with
# one exception: seed 10023 at density 0.28 was looked into once (docs/algorithm.md). Seeds
# 31000-31099 (default density) and 32000-32099 (density 0.28) are held out too: measured once
# (docs/benchmarks.md), never tuned on. Seeds 30000-30049 (density 0.28) were measured once and
# 30006 of them looked into (docs/algorithm.md, "What the remaining failures are"). Held out
# on other maps, measured once: seeds 33000-33049 of random_movers on 32 x 32 maps, and
# add_movers seeds 34000-34049 on MovingAI's random-32-32-10, 36000-36049 on arena and
# 35000-35029 on room-64-64-8 (benchmarks/movers.py --map). Seed 20000 at density 0.28 (of
# 20000-20099, measured at 50 rollouts) and room seed 35024 were looked into afterwards.
# Seeds 37000-37299 (density 0.28) are held out for the timed pass (AvoidParams.timed_pass):
# measured once (benchmarks/movers.py --only timed), never tuned on.
TUNING_SEEDS = tuple(range(0, 200))
HELD_OUT_SEEDS = tuple(range(10_000, 10_100))


_route = jax.jit(gridsearch.grid_route, static_argnums=3)


def _blocks(rng, h, w, density):
    """A map of random 1-3 x 1-3 rectangular blocks covering about ``density`` of the cells."""
    g = np.zeros((h, w), bool)
    while g.mean() < density:
        bh, bw = rng.integers(1, 4, 2)
        r, c = rng.integers(0, h - bh + 1), rng.integers(0, w - bw + 1)
        g[r:r + bh, c:c + bw] = True
    return g


def _check_mover_args(movers, radius, speed, walkers, on_route, turn_time):
    lo, hi = movers
    if not (isinstance(lo, (int, np.integer)) and isinstance(hi, (int, np.integer))
            and 1 <= lo <= hi):
        raise ValueError(f"movers: expected integers 1 <= low <= high, got {movers!r}")
    for name, (a, b) in (("radius", radius), ("speed", speed)):
        if not 0 < a <= b:
            raise ValueError(f"{name}: expected 0 < low <= high, got {(a, b)!r}")
    for name, p in (("walkers", walkers), ("on_route", on_route)):
        if not 0 <= p <= 1:
            raise ValueError(f"{name}: must be in [0, 1], got {p!r}")
    if not (np.isfinite(turn_time) and turn_time > 0):
        raise ValueError(f"turn_time: must be a finite number > 0, got {turn_time!r}")


def _candidates(g, start, goal, max_steps):
    """Where :func:`random_movers` may place movers on ``g``: ``(cell centres, indices of those
    on a shortest grid route from ``start`` to ``goal``, indices of those near it)``, more
    than 3 cells from the start and the goal; None when the goal cannot be reached within
    ``max_steps`` route steps."""
    h, w = g.shape
    pts, _, ok = _route(g, np.asarray(start, np.float32), np.asarray(goal, np.float32),
                        max_steps)
    if not bool(ok):
        return None
    route = np.unique(np.asarray(pts), axis=0)
    rows, cols = np.nonzero(~g)
    gp = np.pad(g, 1, constant_values=True)
    open4 = ~(gp[rows, cols + 1] | gp[rows + 2, cols + 1] | gp[rows + 1, cols]
              | gp[rows + 1, cols + 2])
    centres = np.stack([cols + 0.5, h - rows - 0.5], -1)
    d_route = _nearest_distance(centres, route)
    far = ((np.linalg.norm(centres - start, axis=1) > 3)
           & (np.linalg.norm(centres - goal, axis=1) > 3))
    on = np.nonzero(far & (d_route < 0.5))[0]
    near = np.nonzero(far & open4 & (d_route >= 0.5) & (d_route <= 2.5))[0]
    return centres, on, near


def _draw_movers(rng, key, candidates, movers, radius, speed, walkers, on_route, turn_time):
    """Movers drawn from ``rng`` at the ``candidates`` of :func:`_candidates` (the placement
    of :func:`random_movers`), padded to ``movers[1]`` slots; None when they do not fit."""
    from jaxabc.movers import Movers

    centres, on, near = candidates
    lo, hi = movers
    n = int(rng.integers(lo, hi + 1))
    rad = rng.uniform(radius[0], radius[1], n)
    chosen = []
    for j in range(n):
        pool = on if (rng.random() < on_route or near.size == 0) else near
        for c in rng.permutation(pool):
            q = centres[c]
            if all(np.linalg.norm(q - p) >= 2 * (rad[j] + r) + 0.5
                   for p, r in zip(chosen, rad[:len(chosen)], strict=False)):
                chosen.append(q)
                break
        else:
            break
    if len(chosen) < n:
        return None
    pos = np.array(chosen, np.float32)
    sp = rng.uniform(speed[0], speed[1], n).astype(np.float32)
    walk = rng.random(n) < walkers
    ang = rng.uniform(0, 2 * np.pi, n)
    vel = (np.stack([np.cos(ang), np.sin(ang)], -1) * sp[:, None]).astype(np.float32)
    wk = jax.random.fold_in(key, 1)
    mw = Movers.random_walk(pos, radius=rad, step=sp, turn_time=turn_time, key=wk)
    mc = Movers.constant_velocity(pos, vel, radius=rad)
    mv = Movers(*(np.where(walk.reshape((-1,) + (1,) * (np.ndim(a) - 1)), a, b)
                  for a, b in zip(mw, mc, strict=True)))
    return mv.pad(int(hi))


def _nearest_distance(points, targets, chunk: int = 64):
    """``(N,)`` distance from each of ``points`` to the nearest of ``targets``, brute force
    over chunks of the targets (bounded memory on large maps; the same values as over all at
    once)."""
    best = np.full(points.shape[0], np.inf)
    for i in range(0, targets.shape[0], chunk):
        d = np.linalg.norm(points[:, None] - targets[None, i:i + chunk], axis=-1)
        best = np.minimum(best, np.min(d, 1))
    return best


def _rng(key):
    seed = np.asarray(jax.random.key_data(key)).ravel()
    return np.random.default_rng([int(x) for x in seed])


def random_movers(key, shape=(20, 20), density: float = 0.18, *, movers=(3, 6),
                  radius=(0.3, 0.5), speed=(0.2, 0.4), walkers: float = 0.7,
                  on_route: float = 0.5, turn_time: float = 2.0,
                  margin: float = DEFAULT_MARGIN, max_tries: int = 200) -> Scene:
    """A random map with movers placed where they matter, for testing avoidance.

    The map has rectangular blocks (like the built-in environments) covering about
    ``density`` of it, the start in the top-left and the goal in the bottom-right cell, and is
    redrawn until the goal can be reached. Movers are placed along a shortest grid route from
    start to goal (the water a plan uses): a fraction ``on_route`` of them on the route
    itself, the others within 2.5 cells of it, never within 3 cells of the start or the goal,
    in free water with room to move, and at least ``2 (r_1 + r_2) + 0.5`` apart. A fraction
    ``walkers`` are random walkers (:meth:`jaxabc.Movers.random_walk`), the others move at
    constant velocity in a random direction. The movers are padded to ``movers[1]`` slots, so
    that every scene of one call signature batches and compiles alike. :func:`add_movers`
    places movers the same way on a map of your own.

    Args:
      key: a JAX PRNG key; the scene is a deterministic function of it.
      shape: ``(H, W)``.
      density: fraction of blocked cells, in ``[0, 0.5]``.
      movers: ``(low, high)`` number of movers, inclusive.
      radius, speed: ``(low, high)`` ranges, drawn uniformly per mover.
      walkers: probability that a mover is a random walker.
      on_route: probability that a mover starts on the route.
      turn_time: random walkers' mean time between turns.

    Raises:
      ValueError: bad arguments; RuntimeError if no map fitting the movers was found.

    Examples:
      >>> import jax, jaxabc
      >>> sc = jaxabc.scenes.random_movers(jax.random.key(0))
      >>> 3 <= sc.movers.count <= 6
      True
    """
    h, w = (int(s) for s in shape)
    if h < 8 or w < 8:
        raise ValueError(f"shape: need at least 8 x 8, got {shape!r}")
    if not 0 <= density <= 0.5:
        raise ValueError(f"density: must be in [0, 0.5], got {density!r}")
    _check_mover_args(movers, radius, speed, walkers, on_route, turn_time)
    rng = _rng(key)
    start, goal = np.array([0.5, h - 0.5]), np.array([w - 0.5, 0.5])
    for _ in range(max_tries):
        g = _blocks(rng, h, w, density)
        g[:2, :2] = False
        g[-2:, -2:] = False
        cand = _candidates(g, start, goal, 2 * (h + w))
        mv = None if cand is None else _draw_movers(rng, key, cand, movers, radius, speed,
                                                    walkers, on_route, turn_time)
        if mv is not None:
            return Scene.from_grid(g, start, goal, margin=margin, movers=mv)
    raise RuntimeError(f"no {shape} map with {movers} movers in {max_tries} tries")


def add_movers(key, scene: Scene, *, movers=(3, 6), radius=(0.3, 0.5), speed=(0.2, 0.4),
               walkers: float = 0.7, on_route: float = 0.5, turn_time: float = 2.0,
               max_tries: int = 200) -> Scene:
    """``scene`` with random movers placed where they matter, as :func:`random_movers` places
    them on its generated maps: along a shortest 8-connected grid route from the scene's start
    to its goal, a fraction ``on_route`` on the route itself and the others within 2.5 cells
    of it, never within 3 cells of the start or the goal, at least ``2 (r_1 + r_2) + 0.5``
    apart. Use it to try the avoidance on a map of your own (a MovingAI map, a chart's land
    mask). The grid, start, goal, margin, current and speed are kept; the movers are padded to
    ``movers[1]`` slots.

    Args:
      key: a JAX PRNG key; the movers are a deterministic function of it and the scene.
      scene: an unbatched :class:`jaxabc.Scene` without movers.
      movers, radius, speed, walkers, on_route, turn_time: as :func:`random_movers`.
      max_tries: placements tried (each a new random draw) before giving up.

    Raises:
      ValueError: bad arguments, a batched scene or one that has movers already;
        RuntimeError: the goal cannot be reached on the grid, or no placement of the movers
        fitted in ``max_tries`` tries (too little free water on or near the route more than
        3 cells from the start and the goal).

    Examples:
      >>> import jax, numpy as np, jaxabc
      >>> sc = jaxabc.Scene.from_grid(np.zeros((12, 16), bool), (0.5, 11.5), (15.5, 0.5))
      >>> sc = jaxabc.scenes.add_movers(jax.random.key(0), sc, movers=(2, 4))
      >>> 2 <= sc.movers.count <= 4, sc.movers.pos.shape
      (True, (4, 2))
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene: expected a jaxabc.Scene, got {type(scene).__name__}")
    if np.ndim(scene.grid) != 2:
        raise ValueError(f"scene: expected an unbatched scene, got grid shape "
                         f"{np.shape(scene.grid)}")
    if int(np.sum(np.asarray(scene.movers.mask))) > 0:
        raise ValueError("scene: has movers already; add_movers places all of a scene's movers")
    _check_mover_args(movers, radius, speed, walkers, on_route, turn_time)
    if isinstance(max_tries, bool) or not isinstance(max_tries, (int, np.integer)) \
            or max_tries < 1:
        raise ValueError(f"max_tries: expected an integer >= 1, got {max_tries!r}")
    g = np.asarray(scene.grid, bool)
    h, w = g.shape
    start = np.asarray(scene.start, np.float64)
    goal = np.asarray(scene.goal, np.float64)
    # A route visits each free cell at most once: h * w steps always suffice.
    cand = _candidates(g, start, goal, h * w)
    if cand is None:
        raise RuntimeError("scene: the goal cannot be reached from the start on the grid")
    rng = _rng(key)
    for _ in range(max_tries):  # the grid is fixed: only the draw is tried again
        mv = _draw_movers(rng, key, cand, movers, radius, speed, walkers, on_route,
                          turn_time)
        if mv is not None:
            return scene.replace(movers=type(scene.movers)(*(jax.numpy.asarray(a)
                                                             for a in mv)))
    raise RuntimeError(f"no placement of {movers} movers on or near the route in {max_tries} "
                       "tries: too little free water more than 3 cells from the start and goal")
