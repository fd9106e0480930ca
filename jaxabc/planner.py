"""``solve``: plan one scene (or a batch with ``vmap``) with the bee colony, smooth, certify."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance, colony, currents, gridsearch, movers, smooth
from jaxabc.cost import (
    OBJECTIVES,
    CostParams,
    path_length,
    polygon,
    polygon_terms,
    sdf_corners,
    sdf_lookup,
    segment_terms,
)
from jaxabc.scene import Scene

VARIANTS = ("abc", "iabc")
INITS = ("grid", "uniform", "line")


@dataclasses.dataclass(frozen=True)
class Config:
    """Planner settings: a frozen, hashable dataclass (a static argument of the jitted solve).

    Attributes:
      num_sources: colony size ``S`` (= employed bees = onlooker bees).
      waypoints: ``K``, intermediate waypoints of the path (search dimension ``2K``).
      iterations: ABC cycles.
      limit: trials before a source is abandoned to a scout; ``None`` = ``S * 2K / 2``.
      smooth: ``"bspline"`` (collision-safe uniform B-spline, the paper's Advanced_sprcv),
        ``"bezier"`` (quadratic Bezier corners) or ``"none"`` (the waypoint polygon).
      bspline_order: B-spline order ``k`` (MATLAB spcrv's default is 4).
      smooth_samples: points per B-spline span or per Bezier corner.
      smooth_spread: initial corner spread in ``[0, 0.5]`` (how much of each edge a corner
        may round off).
      smooth_rounds: collision-check rounds of the smoother; 0 = unchecked smoothing.
      penalty_weight, penalty_buffer, penalty_samples: the obstacle penalty of the cost
        (:mod:`jaxabc.cost`).
      init: ``"grid"`` (default: sources scattered around a shortest 8-connected grid route),
        ``"uniform"`` (the paper's Eq. 2) or ``"line"`` (around the straight start-goal line).
      init_noise: standard deviation (cells) of the largest scatter around the initial route.
      variant: ``"abc"``, the paper's traditional colony, or ``"iabc"``, the improved colony
        (see ``docs/algorithm.md``: current correction, screened moving-obstacle penalty,
        best-guided waypoint moves, scouts around the best source).
      objective: ``"length"``, ``"time"`` (travel time under the current) or ``"energy"``
        (``integral |v_tw|^3 dt`` at constant ground speed, :mod:`jaxabc.currents`).
      max_crab: crab-angle limit in radians (default pi/3, Eq. 17); stretches beyond it, or
        against a current the vehicle cannot beat, are never part of a feasible path.
      guide: iabc's best-guided step size (GABC's ``C``).
      screen_usv, screen_line: iabc's screening thresholds ``d*_obs-USV`` and ``d*_obs-st``
        (Eq. 8-10), cells.
      mover_weight, mover_clearance, mover_horizon: iabc's moving-obstacle penalty.
    """

    num_sources: int = 32
    waypoints: int = 12
    iterations: int = 200
    limit: int | None = None
    smooth: str = "bspline"
    bspline_order: int = 4
    smooth_samples: int = 8
    smooth_spread: float = 0.5
    smooth_rounds: int = 4
    penalty_weight: float = 100.0
    penalty_buffer: float = 0.05
    penalty_samples: int = 16
    init: str = "grid"
    init_noise: float = 0.5
    variant: str = "abc"
    objective: str = "length"
    max_crab: float = math.pi / 3
    guide: float = 1.5
    screen_usv: float = 5.0
    screen_line: float = 3.0
    mover_weight: float = 50.0
    mover_clearance: float = 0.7
    mover_horizon: float = 1.0

    def __post_init__(self):
        def pos_int(name, lo=1):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ValueError(f"Config.{name}: expected an integer >= {lo}, got {v!r}")

        pos_int("num_sources", 2)
        pos_int("waypoints", 1)
        pos_int("iterations", 1)
        pos_int("bspline_order", 2)
        pos_int("smooth_samples", 1)
        pos_int("penalty_samples", 1)
        pos_int("smooth_rounds", 0)
        if self.limit is not None:
            pos_int("limit", 0)
        if self.smooth not in smooth.MODES:
            raise ValueError(f"Config.smooth: {self.smooth!r} is not one of {smooth.MODES}")
        if self.init not in INITS:
            raise ValueError(f"Config.init: {self.init!r} is not one of {INITS}")
        if self.variant not in VARIANTS:
            raise ValueError(f"Config.variant: {self.variant!r} is not one of {VARIANTS}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"Config.objective: {self.objective!r} is not one of {OBJECTIVES}")
        if not (isinstance(self.max_crab, (int, float)) and 0 < self.max_crab < math.pi / 2):
            raise ValueError(f"Config.max_crab: must be in (0, pi/2) radians, got "
                             f"{self.max_crab!r}")
        if not 0.0 <= self.smooth_spread <= 0.5:
            raise ValueError(f"Config.smooth_spread: must be in [0, 0.5], got "
                             f"{self.smooth_spread!r}")
        for name in ("penalty_weight", "penalty_buffer", "init_noise", "guide", "screen_usv",
                     "screen_line", "mover_weight", "mover_clearance", "mover_horizon"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"Config.{name}: expected a finite number >= 0, got {v!r}")

    @property
    def improved(self) -> bool:
        return self.variant == "iabc"

    @property
    def cost_params(self) -> CostParams:
        return CostParams(
            weight=float(self.penalty_weight), buffer=float(self.penalty_buffer),
            samples=self.penalty_samples, objective=self.objective,
            # The traditional colony plans geometry only (unless the objective itself is
            # current-aware); iabc always corrects for the current and the screened movers.
            currents=self.improved or self.objective != "length",
            max_crab=float(self.max_crab), movers=self.improved,
            mover_weight=float(self.mover_weight),
            mover_clearance=float(self.mover_clearance),
            mover_horizon=float(self.mover_horizon))

    @property
    def moves(self) -> colony.Moves:
        if self.improved:
            return colony.Moves(group=2, guide=float(self.guide))
        return colony.Moves()

    @property
    def dim(self) -> int:
        return 2 * self.waypoints

    @property
    def abandon_limit(self) -> int:
        return self.limit if self.limit is not None else self.num_sources * self.dim // 2

    def replace(self, **kwargs) -> Config:
        return dataclasses.replace(self, **kwargs)


class Result(NamedTuple):
    """What :func:`solve` returns (a pytree; batched results carry a leading axis)."""

    waypoints: jax.Array  # (K + 2, 2) the optimised polygon, start and goal included
    path: jax.Array  # (M, 2) the final path (smoothed when smoothing is on), start to goal
    length: jax.Array  # () length of `path`
    feasible: jax.Array  # () bool: `path` certified to keep `margin` from every blocked cell
    clearance: jax.Array  # () certified lower bound on the clearance of `path` (capped 1.5)
    cost: jax.Array  # () colony cost of `waypoints` (length + obstacle penalty)
    history: jax.Array  # (iterations,) best cost after each iteration
    evaluations: jax.Array  # () int32, cost evaluations the colony counted
    grid_length: jax.Array  # () 8-connected grid route length cell-to-cell (inf: unreachable)
    travel_time: jax.Array  # () time to sail `path` under the current (inf: a stretch fails)


_TRACES = {"solve": 0}
# Candidate polygons that get the (exact, comparatively costly) clearance certification.
CERTIFY = 4


def _active_movers(scene: Scene, cfg: Config):
    """Eq. (8)-(10) screening from the start towards the goal."""
    return movers.screen(scene.movers, scene.start, scene.goal, cfg.screen_usv, cfg.screen_line)


def _path_objective(scene: Scene, cfg: Config, still: bool = False) -> colony.Objective:
    """Path cost with incremental re-evaluation: moving waypoint j changes two segments.

    With time-parameterised mover penalties a move shifts the timing of every later segment,
    so that case re-evaluates the whole polygon. ``still``: the current is known to be zero
    everywhere, so the length objective needs no current correction (it would add exactly 0).
    """
    params = cfg.cost_params
    if still and params.objective == "length":
        params = params._replace(currents=False)
    k = cfg.waypoints
    corners = sdf_corners(scene.sdf)
    timed = params.movers and scene.movers.pos.shape[0] > 0
    active = _active_movers(scene, cfg) if timed else None
    # A current that changes with time: moving one waypoint changes when every later
    # segment is sailed, so those cases re-evaluate the whole polygon too.
    timed = timed or (currents.timed(scene)
                      and (params.currents or params.objective != "length"))

    def full(x):
        poly = polygon(x.reshape(x.shape[0], k, 2), scene)
        seg, _ = polygon_terms(poly, scene, params, corners, active)  # (S, K + 1)
        return jnp.sum(seg, -1), seg

    if timed:
        return colony.Objective(full, lambda x, dims, aux: full(x))

    def partial(x, dims, seg):
        s = x.shape[0]
        poly = polygon(x.reshape(s, k, 2), scene)
        v = dims // 2 + 1  # polygon vertex that moved
        rows = jnp.arange(s)
        prev, here, nxt = poly[rows, v - 1], poly[rows, v], poly[rows, v + 1]
        c, _ = segment_terms(jnp.stack([prev, here], 1), jnp.stack([here, nxt], 1), scene,
                             params, corners)
        # Select rather than scatter: much cheaper on CPU for these small rows.
        col = jnp.arange(k + 1)[None, :]
        seg = jnp.where(col == (v - 1)[:, None], c[:, :1],
                        jnp.where(col == v[:, None], c[:, 1:], seg))
        return jnp.sum(seg, -1), seg

    return colony.Objective(full, partial)


def _initial_sources(key, scene: Scene, cfg: Config, lower, upper):
    h, w = scene.shape
    s, k = cfg.num_sources, cfg.waypoints
    if cfg.init == "uniform":
        u = jax.random.uniform(key, (s, 2 * k))
        x0 = lower + (upper - lower) * u
        return x0, jnp.asarray(jnp.inf), x0[0]
    line = jnp.linspace(scene.start, scene.goal, k + 2)[1:-1]
    if cfg.init == "grid":
        route, glen, ok = gridsearch.grid_route(scene.grid, scene.start, scene.goal, h * w)
        thresh = scene.margin + cfg.penalty_buffer

        def is_clear(p):
            return sdf_lookup(p, scene.sdf, h) >= thresh

        base = jnp.where(ok, gridsearch.string_pull(route, is_clear, k), line)
        glen = jnp.where(ok, glen, jnp.inf)
    else:
        base, glen = line, jnp.asarray(jnp.inf)
    sigma = cfg.init_noise * jnp.arange(s) / max(s - 1, 1)
    noise = jax.random.normal(key, (s, k, 2)) * sigma[:, None, None]
    x0 = (base[None] + noise).reshape(s, 2 * k)
    return jnp.clip(x0, lower, upper), glen, jnp.clip(base.reshape(-1), lower, upper)


def _certify_points(shape) -> int:
    """Points added for certification: pieces stay <= 1 cell for paths up to 3 (H + W) long;
    longer paths are reported infeasible (conservatively) rather than checked less densely."""
    return 3 * (shape[0] + shape[1])


def _certified(clear, margin):
    """A certified clearance passes when it keeps the margin and does not touch (margin 0)."""
    return (clear >= margin) & (clear > 0)


def _solve(scene: Scene, key, cfg: Config, still: bool = False) -> Result:
    _TRACES["solve"] += 1
    h, w = scene.shape
    k = cfg.waypoints
    lo = jnp.tile(jnp.stack([scene.margin, scene.margin]), k)
    hi = jnp.tile(jnp.stack([w - scene.margin, h - scene.margin]), k)
    objective = _path_objective(scene, cfg, still)
    k_init, k_run = jax.random.split(key)
    x0, glen, seed = _initial_sources(k_init, scene, cfg, lo, hi)
    state = colony.init(k_init, objective, lo, hi, cfg.num_sources, x0=x0)
    sampler = None
    if cfg.improved:
        # iabc scouts search around the best source instead of the whole box.
        def sampler(key, st):
            return st.best_x + cfg.init_noise * jax.random.normal(key, st.best_x.shape)

    state, history = colony.run(state, k_run, objective, lo, hi, iterations=cfg.iterations,
                                limit=cfg.abandon_limit, sampler=sampler, moves=cfg.moves)

    # Of the CERTIFY cheapest sources (the best ever seen among them) and the initial seed,
    # take the cheapest whose polygon is certified clear; if none is, the cheapest, which
    # will be reported infeasible.
    padded = clearance.pad_blocked(scene.grid)
    cand = jnp.concatenate([state.best_x[None], state.sources], 0)
    costs = jnp.concatenate([state.best_cost[None], state.costs], 0)
    top = jnp.argsort(costs)[:CERTIFY]
    seed_cost = objective.full(seed[None])[0]
    cand = jnp.concatenate([cand[top], seed[None]], 0)
    costs = jnp.concatenate([costs[top], colony._clean(seed_cost)], 0)
    polys = polygon(cand.reshape(-1, k, 2), scene)
    extra = _certify_points(scene.shape)
    poly_clear = clearance.certify(polys, padded, h, w, extra)
    sailable = jax.vmap(lambda p: jnp.isfinite(currents.travel_time(
        p, scene, max_crab=cfg.max_crab, extra=extra)))(polys)
    ok = _certified(poly_clear, scene.margin) & sailable
    pick = jnp.argmin(jnp.where(ok, costs, jnp.inf))
    pick = jnp.where(jnp.any(ok), pick, jnp.argmin(costs))
    poly = polys[pick]

    path, _ = smooth.safe_smooth(
        poly, padded, h, w, scene.margin, cfg.smooth, spread=cfg.smooth_spread,
        rounds=cfg.smooth_rounds, order=cfg.bspline_order, samples=cfg.smooth_samples)
    clear = clearance.certify(path, padded, h, w, extra)
    ttime = currents.travel_time(path, scene, max_crab=cfg.max_crab, extra=extra)
    feasible = _certified(clear, scene.margin) & jnp.isfinite(ttime)
    return Result(
        waypoints=poly, path=path, length=path_length(path), feasible=feasible,
        clearance=clear, cost=costs[pick], history=history,
        evaluations=state.evaluations, grid_length=glen, travel_time=ttime,
    )


_solve_jit = jax.jit(_solve, static_argnums=(2, 3))


def _still_water(scene: Scene) -> bool:
    """True when the scene's current is concrete (not traced) and zero everywhere."""
    cur = scene.current
    if isinstance(cur, jax.core.Tracer) or isinstance(scene.current_series, jax.core.Tracer):
        return False
    series = scene.current_series
    return not np.any(np.asarray(cur)) and (series is None or not np.any(np.asarray(series)))


def _check_scene(scene):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a jaxabc.Scene (use Scene.from_grid), got "
                        f"{type(scene).__name__}")


def solve(scene: Scene, *, key=None, config: Config | None = None) -> Result:
    """Plans a short, smooth, collision-checked path for one scene (jit-compiled, vmappable).

    Args:
      scene: an unbatched :class:`Scene` (``vmap`` over a stacked batch for many).
      key: a JAX PRNG key; default ``jax.random.key(0)``.
      config: a :class:`Config`; default ``Config()``.

    Returns:
      A :class:`Result`. ``result.feasible`` is True only if ``result.path`` was certified
      to keep ``scene.margin`` from every blocked cell and the map border.

    Examples:
      >>> import jaxabc
      >>> r = jaxabc.solve(jaxabc.scenes.paper(1), config=jaxabc.Config(iterations=20))
      >>> r.path.shape[-1], bool(r.feasible)
      (2, True)
    """
    _check_scene(scene)
    if scene.grid.ndim != 2:
        raise ValueError(f"scene: expected one scene with a (H, W) grid, got grid shape "
                         f"{scene.grid.shape}; use jax.vmap or solve_batch for batches")
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise TypeError(f"config: expected a jaxabc.Config, got {type(config).__name__}")
    key = jax.random.key(0) if key is None else key
    return _solve_jit(scene, key, config, _still_water(scene))


def _solve_batch(scenes, keys, config, still=False):
    return jax.vmap(lambda s, k: _solve(s, k, config, still))(scenes, keys)


_solve_batch_jit = jax.jit(_solve_batch, static_argnums=(2, 3))


def solve_batch(scenes: Scene, keys=None, config: Config | None = None) -> Result:
    """Solves a stacked batch of scenes (leading axis ``B``), one key per scene.

    Args:
      scenes: a batched :class:`Scene` (``stack_scenes``).
      keys: ``(B,)`` keys; default ``jax.random.split(jax.random.key(0), B)``.
      config: a :class:`Config`.

    Returns:
      A batched :class:`Result`; element ``b`` equals ``solve(scenes[b], key=keys[b])``.
    """
    _check_scene(scenes)
    if scenes.grid.ndim != 3:
        raise ValueError(f"scenes: expected a batch with grid shape (B, H, W), got "
                         f"{scenes.grid.shape}; use jaxabc.stack_scenes")
    b = scenes.grid.shape[0]
    config = Config() if config is None else config
    if keys is None:
        keys = jax.random.split(jax.random.key(0), b)
    return _solve_batch_jit(scenes, keys, config, _still_water(scenes))
