"""``solve``: plan one scene (or a batch with ``vmap``) with the bee colony, smooth, certify."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import batching, clearance, colony, currents, gridsearch, movers, smooth, xlaflags
from jaxabc import polish as _polish
from jaxabc.cost import (
    OBJECTIVES,
    CostParams,
    PathObjective,
    closest_approach_penalty,
    gradient_cost,
    path_length,
    path_objective,
    polygon,
    sdf_lookup,
)
from jaxabc.scene import Scene

VARIANTS = ("abc", "iabc")
INITS = ("grid", "uniform", "line")
# Waypoint counts that Config(waypoints="auto") rounds up to (one compilation each; steps of
# at most 1.5x, so K is never much larger than the route needs); routes needing more use the
# next multiple of the largest.
WAYPOINT_SIZES = (8, 12, 16, 24, 32, 48, 64, 96, 128)
# Line-of-sight window (route steps) of the seed's string pulling: an explicit integer K keeps
# the original 16; "auto" looks further on larger maps (fewer anchors on long, open routes),
# up to 64 steps (:func:`auto_window`). Chords are checked at 4 points per window step, so the
# seed's cost grows with the square of the window.
SEED_WINDOW = 16
AUTO_SEED_WINDOW = 64
# Moves of the current-aware seed search (objective "time"/"energy"): 8 or 16.
SEED_NEIGHBOURS = 16
# Anchor indices that waypoints="auto" sizing keeps per scene, so that the solve reuses its
# line-of-sight walk instead of repeating it (a larger K walks again).
SEED_ANCHORS = 512
# Rounds of gridsearch.tighten on the pulled seed: its anchors slide off the route's cell
# centres towards the obstacle corners, so the colony starts near the taut path.
SEED_TIGHTEN_ROUNDS = 3
# waypoints_for: routes needing more anchors than this get half as many again as headroom
# (a quarter below). Tuned on the 8 longest room-64-64-8 and maze-128-128-10 scenarios:
# with a quarter, room's K = 32 gave 1.034x the any-angle optimum, with half, K = 48, 1.025x.
HEADROOM_HALF_FROM = 12


def auto_window(shape) -> int:
    """The seed window that ``waypoints="auto"`` uses on an ``(H, W)`` map: ``max(H, W)``
    route steps (a straight route across the map), within ``[16, 64]``. On 20x20 maps a
    longer window finds no fewer anchors (measured on 768 random maps) but costs 10x more.

    Examples:
      >>> [auto_window(s) for s in ((8, 8), (20, 20), (48, 64), (256, 256))]
      [16, 20, 64, 64]
    """
    return int(min(AUTO_SEED_WINDOW, max(SEED_WINDOW, max(shape[-2:]))))


_COST = CostParams()


class Params(NamedTuple):
    """The planner's numbers: a pytree whose leaves are traced, so changing them never
    recompiles and a batch of them can be ``vmap``-ped (see :meth:`sweep`).

    :class:`Config` holds the same numbers under the same names (it is the convenient front
    door); ``Config.params`` gives them as arrays. Each default below is the only one: the
    matching ``Config`` fields and :class:`jaxabc.cost.CostParams` take theirs from here or
    from ``CostParams``.

    Under ``variant="abc"`` the iabc-only leaves (``guide``, ``screen_usv``, ``screen_line``,
    ``mover_weight``, ``mover_clearance``, ``mover_horizon``) are unused.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> p = jaxabc.Config(waypoints=12, iterations=10).params
      >>> float(p.penalty_weight), int(p.limit)
      (100.0, 384)
      >>> p.sweep(penalty_weight=jnp.array([50.0, 100.0, 200.0])).init_noise.shape
      (3,)
    """

    penalty_weight: Any = _COST.weight  # obstacle penalty per cell of length and violation
    penalty_buffer: Any = _COST.buffer  # extra clearance the penalty asks for beyond margin
    init_noise: Any = 0.5  # largest scatter (cells) around the initial route; iabc scouts
    max_crab: Any = _COST.max_crab  # crab-angle limit, radians
    guide: Any = 1.5  # iabc: best-guided step size (GABC's C)
    screen_usv: Any = 5.0  # iabc: Eq. (9) screening distance to the vehicle, cells
    screen_line: Any = 3.0  # iabc: Eq. (10) screening distance to the start-goal line
    mover_weight: Any = _COST.mover_weight  # iabc: moving-obstacle penalty weight
    mover_clearance: Any = _COST.mover_clearance  # iabc: extra distance around a mover
    mover_horizon: Any = _COST.mover_horizon  # iabc: random-walker inflation horizon
    smooth_spread: Any = 0.5  # initial corner spread of the smoother, [0, 0.5]
    limit: Any = None  # trials before abandonment (int); None: Config.abandon_limit
    polish_rate: Any = 0.03  # initial Adam step of the gradient polish, cells
    polish_buffer: Any = 0.03  # the polish's penalty_buffer (it also sees each closest approach)

    def sweep(self, **values) -> Params:
        """A batch of parameter sets: the given leaves are ``(N,)`` arrays, every other leaf
        is broadcast to ``(N,)``, so ``jax.vmap`` maps over all of them."""
        unknown = set(values) - set(self._fields)
        if unknown:
            raise ValueError(f"Params.sweep: unknown field(s) {sorted(unknown)}; expected "
                             f"some of {self._fields}")
        sizes = {name: np.shape(v) for name, v in values.items()}
        lens = {s[0] if len(s) == 1 else None for s in sizes.values()}
        if not values or None in lens or len(lens) != 1:
            raise ValueError(f"Params.sweep: expected 1-D arrays of one length, got shapes "
                             f"{sizes}")
        (n,) = lens
        # A None limit (Config(waypoints="auto").params) stays None: solve resolves it once
        # it has sized K.
        leaves = self._replace(**values)._asdict()
        return Params(**{name: None if v is None else jnp.broadcast_to(jnp.asarray(v), (n,))
                         for name, v in leaves.items()})


NUMBERS = Params._fields  # Config fields that travel as traced numbers
_P = Params()
# iabc-only numbers: rejected under variant="abc" unless left at their defaults.
_IABC_ONLY = ("guide", "screen_usv", "screen_line", "mover_weight", "mover_clearance",
              "mover_horizon")


# (field, smallest, largest) of the integer fields: the upper bounds keep sizes in int32
# index range and memory within reach (a larger colony is a batch of runs, not one colony).
_INT_FIELDS = (("num_sources", 2, 1 << 16), ("waypoints", 1, 4096),
               ("iterations", 1, 10**8), ("limit", 0, 2**31 - 1), ("bspline_order", 2, 16),
               ("smooth_samples", 1, 1024), ("penalty_samples", 1, 1024),
               ("smooth_rounds", 0, 64), ("polish", 0, 10**6), ("polish_samples", 1, 1024))
# Cost samples per colony phase, S (K + 1) samples: about 2 GiB of float32 intermediates.
_MAX_WORK = 1 << 27


@dataclasses.dataclass(frozen=True)
class Config:
    """Planner settings: a frozen, hashable dataclass, the front door to :func:`solve`.

    The fields in :data:`NUMBERS` (``Params._fields``) are numbers: :func:`solve` passes them
    as a traced :class:`Params` pytree (``Config.params``), so changing one does not
    recompile. The other fields shape the computation (sizes, modes, variant, objective) and
    are static: ``Config.structure`` is the config with the numbers reset, the part that jit
    sees.

    Attributes:
      num_sources: colony size ``S`` (= employed bees = onlooker bees).
      waypoints: ``K``, intermediate waypoints of the path (search dimension ``2K``), or
        ``"auto"`` (default): :func:`solve` and :func:`solve_batch` size ``K`` from the seed
        route before compiling (:func:`size_config`; the line-of-sight anchors the route
        needs plus headroom, rounded up to :data:`WAYPOINT_SIZES`). ``result.waypoints``
        has ``K + 2`` rows. Under your own ``jax.vmap``/``jit`` of :func:`solve`, ``K``
        cannot depend on traced scenes: size the config first with :func:`size_config`.
      seed_window: route steps that one seed chord may span (string pulling of the grid
        route; on half cells, see :data:`SEED_HALF_CELLS_UPTO`, a step is half a cell);
        ``None``: 16 for an integer ``waypoints``; for ``"auto"``, the map's larger side
        within ``[16, 64]`` (:func:`auto_window`).
      seed_tighten: rounds of :func:`jaxabc.gridsearch.tighten` on the string-pulled seed
        (its anchors slide towards the obstacle corners); ``None``: 0 for an integer
        ``waypoints`` (the seed as before), :data:`SEED_TIGHTEN_ROUNDS` for ``"auto"``.
        Not applied to a seed for the time/energy objectives in a current, nor under iabc's
        mover penalty (scenes with movers).
      tighten: rounds of :func:`jaxabc.polish.tighten` on the picked polygon before it is
        smoothed: each vertex slides towards its neighbours' chord by no more than the
        exact clearance its two segments have to spare beyond the margin, so the polygon
        stays certified clear and gets shorter (the polish keeps ``polish_buffer`` from the
        walls; this takes most of it back). ``None`` (default): :data:`TIGHTEN_ROUNDS` on
        maps larger than :data:`DIP_FROM` cells on a side with ``objective="length"``
        (under ``variant="iabc"`` only in still water without movers, where its cost is
        the length too), else 0; an integer applies as given. A tightened polygon that can
        no longer be sailed in the current is not taken.
      iterations: ABC cycles (default 30: with the polish, more cycles buy no shorter paths
        on 20x20 maps; 30 cycles and 150 polish steps came out shorter than 50 and 100 on
        the seed-7 quality set, and faster, ``docs/benchmarks.md``).
      limit: trials before a source is abandoned to a scout; ``None`` = ``S * 2K / 2``.
      smooth: ``"bspline"`` (collision-safe uniform B-spline, the paper's Advanced_sprcv),
        ``"bezier"`` (quadratic Bezier corners) or ``"none"`` (the waypoint polygon). Where
        the collision check gives up on the curve, the path is the polygon; on maps larger
        than 32 cells, the polygon with its corners cut (:func:`jaxabc.polish.chamfer`).
      bspline_order: B-spline order ``k`` (MATLAB spcrv's default is 4).
      smooth_samples: points per B-spline span or per Bezier corner.
      smooth_spread: initial corner spread in ``[0, 0.5]`` (how much of each edge a corner
        may round off).
      smooth_rounds: collision-check rounds of the smoother; 0 = unchecked smoothing.
      penalty_weight, penalty_buffer, penalty_samples: the obstacle penalty of the cost
        (:mod:`jaxabc.cost`).
      init: ``"grid"`` (default: sources scattered around a shortest 8-connected grid route;
        for ``objective="time"``/``"energy"`` in a current, around the fastest (cheapest)
        16-move lattice route, each move weighted by its time or energy and unsailable
        moves left out),
        ``"uniform"`` (the paper's Eq. 2) or ``"line"`` (around the straight start-goal line).
      init_noise: standard deviation (cells) of the largest scatter around the initial route
        (unused by ``init="uniform"`` under ``variant="abc"``).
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
      polish: gradient steps (:mod:`jaxabc.polish`) on the colony's best polygon (default
        150); 0 = off. The polished polygon is taken when it is certified clear, else the
        colony's stands.
      polish_rate: initial Adam step of the polish, cells (cosine-decayed to 0).
      polish_samples: obstacle-penalty samples per segment in the polish's cost (default
        16, as many as the colony's own cost).
      polish_buffer: the ``penalty_buffer`` of the polish's cost on maps larger than
        :data:`DIP_FROM` cells on a side (default 0.03). There the polish also takes the
        penalty at each segment's closest approach to an obstacle, which the samples can
        miss, so it needs less of a buffer than the colony's cost.

      block_trapped: plan around constant-velocity movers trapped on a short segment, as
        static obstacles (default True; :func:`block_trapped`), where that leaves a route.
        Applied by :func:`solve`, :func:`solve_batch` and :func:`size_config` to concrete
        scenes; under your own ``jax.vmap``/``jit`` of :func:`solve` call
        :func:`block_trapped` on the scenes first.
      block_corridors: plan around one-cell corridors that random walkers too wide to pass
        stand in, as static obstacles (default True; :func:`block_corridors`), where that
        leaves a route. Applied like ``block_trapped``, after it.

    ``guide``, ``screen_*`` and ``mover_*`` belong to iabc: under ``variant="abc"`` a value
    other than the default is rejected.
    """

    num_sources: int = 32
    waypoints: int | str = "auto"
    iterations: int = 30
    limit: int | None = None
    smooth: str = "bspline"
    bspline_order: int = 4
    smooth_samples: int = 8
    smooth_spread: float = _P.smooth_spread
    smooth_rounds: int = 4
    penalty_weight: float = _P.penalty_weight
    penalty_buffer: float = _P.penalty_buffer
    penalty_samples: int = _COST.samples
    init: str = "grid"
    init_noise: float = _P.init_noise
    variant: str = "abc"
    objective: str = "length"
    max_crab: float = _P.max_crab
    guide: float = _P.guide
    screen_usv: float = _P.screen_usv
    screen_line: float = _P.screen_line
    mover_weight: float = _P.mover_weight
    mover_clearance: float = _P.mover_clearance
    mover_horizon: float = _P.mover_horizon
    polish: int = 150
    polish_rate: float = _P.polish_rate
    polish_samples: int = 16
    polish_buffer: float = _P.polish_buffer
    seed_window: int | None = None
    seed_tighten: int | None = None
    tighten: int | None = None
    block_trapped: bool = True
    block_corridors: bool = True

    def __post_init__(self):
        def setf(name, v):  # frozen: normalise numpy scalars to Python numbers (hash, repr)
            object.__setattr__(self, name, v)

        def pos_int(name, lo=1, hi=None):
            v = getattr(self, name)
            if isinstance(v, np.integer):
                v = int(v)
                setf(name, v)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ValueError(f"Config.{name}: expected an integer >= {lo}, got {v!r}")
            if hi is not None and v > hi:
                raise ValueError(f"Config.{name}: {v} is more than the supported {hi}")

        for name in ("block_trapped", "block_corridors"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"Config.{name}: expected True or False, got {v!r}")
            setf(name, bool(v))
        if self.waypoints != "auto" and isinstance(self.waypoints, str):
            raise ValueError(f"Config.waypoints: expected an integer >= 1 or 'auto', got "
                             f"{self.waypoints!r}")
        if self.seed_window is not None:
            pos_int("seed_window", 1, 4096)
        if self.seed_tighten is not None:
            pos_int("seed_tighten", 0, 64)
        if self.tighten is not None:
            pos_int("tighten", 0, 64)
        for name, lo, hi in _INT_FIELDS:
            if name == "waypoints" and self.waypoints == "auto":
                continue
            if name != "limit" or self.limit is not None:
                pos_int(name, lo, hi)
        for name in NUMBERS:
            v = getattr(self, name)
            if name == "limit":
                continue
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
                raise TypeError(f"Config.{name}: expected a number, got {v!r} "
                                f"({type(v).__name__})")
            if isinstance(v, np.complexfloating):
                raise TypeError(f"Config.{name}: expected a real number, got {v!r}")
            setf(name, float(v))
        for name, choices in (("smooth", smooth.MODES), ("init", INITS),
                              ("variant", VARIANTS), ("objective", OBJECTIVES)):
            v = getattr(self, name)
            if not isinstance(v, str) or v not in choices:
                raise ValueError(f"Config.{name}: {v!r} is not one of {choices}")
        if not 0 < self.max_crab < math.pi / 2:
            raise ValueError(f"Config.max_crab: must be in (0, pi/2) radians, got "
                             f"{self.max_crab!r}")
        if not 0.0 <= self.smooth_spread <= 0.5:
            raise ValueError(f"Config.smooth_spread: must be in [0, 0.5], got "
                             f"{self.smooth_spread!r}")
        for name in ("penalty_weight", "penalty_buffer", "init_noise", "guide", "screen_usv",
                     "screen_line", "mover_weight", "mover_clearance", "mover_horizon",
                     "polish_rate", "polish_buffer"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Config.{name}: expected a finite number >= 0, got {v!r}")
        sizes = (self.num_sources, self.waypoints, self.penalty_samples)
        work = sizes[0] * (sizes[1] + 1) * sizes[2] if all(
            isinstance(v, int) for v in sizes) else 0
        if work > _MAX_WORK:
            raise ValueError(f"Config: num_sources * (waypoints + 1) * penalty_samples = "
                             f"{work} cost samples per colony phase is more than the supported "
                             f"{_MAX_WORK}; lower num_sources, waypoints or penalty_samples")
        if not self.improved:
            for name in _IABC_ONLY:
                if getattr(self, name) != getattr(_P, name):
                    raise ValueError(f"Config.{name}: applies to variant='iabc' only (unused "
                                     f"by variant={self.variant!r}); leave it at the default "
                                     f"{getattr(_P, name)!r}")

    @property
    def improved(self) -> bool:
        return self.variant == "iabc"

    @property
    def structure(self) -> Config:
        """The static part: this config with every number (:data:`NUMBERS`) at its default.
        Configs that differ only in numbers have equal structures (one compilation)."""
        # block_trapped and block_corridors act before the compiled solve, not inside it.
        return dataclasses.replace(self, **{n: getattr(_P, n) for n in NUMBERS if n != "limit"},
                                   limit=None, block_trapped=True, block_corridors=True)

    @property
    def params(self) -> Params:
        """The numbers of this config as a :class:`Params` of arrays (``limit`` resolved)."""
        f = jnp.result_type(float)
        vals = {n: jnp.asarray(getattr(self, n), f) for n in NUMBERS if n != "limit"}
        lim = self.abandon_limit
        return Params(**vals, limit=None if lim is None else jnp.asarray(lim, jnp.int32))

    @property
    def cost_params(self) -> CostParams:
        """The cost's settings and numbers (plain Python numbers)."""
        return _cost_params(self, self)

    @property
    def moves(self) -> colony.Moves:
        if self.improved:
            return colony.Moves(group=2, guide=float(self.guide))
        return colony.Moves()

    @property
    def auto(self) -> bool:
        """Whether ``K`` is sized per call (``waypoints="auto"``)."""
        return self.waypoints == "auto"

    @property
    def dim(self) -> int:
        if self.auto:
            raise ValueError("Config.dim: waypoints='auto' has no fixed K yet; size the "
                             "config with jaxabc.size_config(scenes, config)")
        return 2 * self.waypoints

    @property
    def abandon_limit(self) -> int | None:
        """``limit``, or ``S * 2K / 2``; ``None`` while ``waypoints="auto"`` is unsized."""
        if self.limit is not None:
            return self.limit
        return None if self.auto else self.num_sources * self.dim // 2

    @property
    def window(self) -> int:
        """The seed's line-of-sight window (``seed_window`` resolved)."""
        if self.seed_window is not None:
            return self.seed_window
        return AUTO_SEED_WINDOW if self.auto else SEED_WINDOW

    @property
    def tighten_rounds(self) -> int:
        """Rounds of seed tightening (``seed_tighten`` resolved)."""
        if self.seed_tighten is not None:
            return self.seed_tighten
        return SEED_TIGHTEN_ROUNDS if self.auto else 0

    def replace(self, **kwargs) -> Config:
        return dataclasses.replace(self, **kwargs)


def _cost_params(cfg: Config, p) -> CostParams:
    """The cost settings of ``cfg`` (static) with the numbers of ``p`` (a Config or Params)."""
    return CostParams(
        weight=p.penalty_weight, buffer=p.penalty_buffer,
        samples=cfg.penalty_samples, objective=cfg.objective,
        # The traditional colony plans geometry only (unless the objective itself is
        # current-aware); iabc always corrects for the current and the screened movers.
        currents=cfg.improved or cfg.objective != "length",
        max_crab=p.max_crab, movers=cfg.improved,
        mover_weight=p.mover_weight, mover_clearance=p.mover_clearance,
        mover_horizon=p.mover_horizon)


class Result(NamedTuple):
    """What :func:`solve` returns (a pytree; batched results carry a leading axis)."""

    waypoints: jax.Array  # (K + 2, 2) the optimised polygon, start and goal included
    path: jax.Array  # (M, 2) the final path (smoothed when smoothing is on), start to goal
    length: jax.Array  # () length of `path`
    feasible: jax.Array  # () bool: `path` certified to keep `margin` from every blocked cell
    #                    (with certify_slack to spare for rounding: 6.1e-5 cells at 256x256)
    clearance: jax.Array  # () certified lower bound on the clearance of `path` (capped 1.5)
    cost: jax.Array  # () colony cost of `waypoints`: the objective (length, time or energy)
    #                   plus the penalties of the config (obstacles; iabc: current, movers)
    history: jax.Array  # (iterations,) the colony's best cost after each iteration, over all
    #                      sources, certified or not: `cost` is that of the polygon picked
    #                      after it (the polished one or the cheapest certified clear), so it
    #                      can be lower (the polish) or higher (the best was not clear)
    evaluations: jax.Array  # () int32, cost evaluations the colony counted
    grid_length: jax.Array  # () 8-connected seed route length cell-to-cell (inf: unreachable;
    #                          on half cells where SEED_HALF_CELLS_UPTO says);
    #                          the shortest route, or the fastest (cheapest) one under a current
    #                          for objective "time" ("energy")
    travel_time: jax.Array  # () time to sail `path` under the current (inf: a stretch fails)


# Candidate polygons that get the (exact, comparatively costly) clearance certification.
CERTIFY = 4
# Blends x + a (x_polish - x) of the polished polygon with the first other candidate x that
# is certified clear, tried in this order when the polished one is not (on long maze routes
# it missed the margin by a few thousandths of a cell at one corner in half the scenes, and
# the colony's polygon, 2-3 % longer, was taken). Tuned on benchmarks/generated_maps.py
# maze-128 with seed 3.
POLISH_BLENDS = (0.97, 0.9, 0.75, 0.5)


def _active_movers(scene: Scene, p: Params):
    """Eq. (8)-(10) screening from the start towards the goal."""
    return movers.screen(scene.movers, scene.start, scene.goal, p.screen_usv, p.screen_line)


def _mover_penalty_on(scene: Scene, cfg: Config) -> bool:
    """Whether the cost carries iabc's timed mover penalty (static: the variant and whether
    the scene has movers at all)."""
    return cfg.improved and scene.movers.pos.shape[0] > 0


def _path_objective(scene: Scene, cfg: Config, p: Params,
                    still: bool = False) -> PathObjective:
    """The incremental path objective with the config's cost. ``still``: the current is
    known to be zero everywhere, so the length objective needs no current correction (it
    would add exactly 0)."""
    params, active = _objective_params(scene, cfg, p, still)
    return path_objective(scene, params, waypoints=cfg.waypoints, active=active)


def _objective_params(scene: Scene, cfg: Config, p: Params, still: bool = False):
    """``(CostParams, active movers or None)`` of :func:`_path_objective`."""
    params = _cost_params(cfg, p)
    if still and params.objective == "length":
        params = params._replace(currents=False)
    timed = _mover_penalty_on(scene, cfg)
    active = _active_movers(scene, p) if timed else None
    return params, active


def _seed_is_clear(scene: Scene, buffer, sdf=None, index=None):
    """The seed's chord test; ``sdf``, ``index``: read the scene's lattice from a batch's
    stack in place (see :func:`jaxabc.cost.sdf_lookup`)."""
    h = scene.shape[0]
    thresh = scene.margin + buffer
    sdf = scene.sdf if sdf is None else sdf

    def is_clear(q):
        return sdf_lookup(q, sdf, h, index=index) >= thresh

    return is_clear


def _seed_mode(cfg: Config, still: bool) -> str:
    """What the seed's grid search minimises: ``"length"`` (octile moves), or the time or
    energy of each move under the current for those objectives (in still water the
    shortest route is also the fastest, so the plain search serves)."""
    return "length" if still or cfg.objective == "length" else cfg.objective


# Maps larger than this (their longer side) seed objective="length" from an 8-connected route
# that descends the 16-move distance field (gridsearch.grid_route(..., moves=16)): on
# benchmarks/generated_maps.py seed 3, maze-128, half the octile routes went round a wall
# block on the side that is 1 % longer at any angle, and the colony and tightening stayed
# there (median 1.034 of the any-angle optimum; 1.025 with the 16-move field). On the
# 20x20 and 32x32 maps the octile route serves, and their results stay as they were.
SEED_MOVES16_FROM = 32
# ... and maps of at most this many cells with a corridor one or two cells wide
# (gridsearch.narrow_cells(grid, 2)) search that field on half cells
# (gridsearch.grid_route(..., subdivide=2)): in such corridors the lattice of cell centres
# overstates a slanting way by up to 16 %, and on benchmarks/generated_maps.py --seed 6,
# maze-w2-64, most routes took a straight corridor where the shorter way zigzags (median
# 1.033 of the any-angle optimum; 1.020 on half cells). The half-cell search about doubles
# the sizing time (seed route and anchors), for nothing where every corridor is wider (the
# same lattice, finer), so those maps keep the cell lattice; so do larger maps (on 256x256
# maps the half-cell search would cost more than the rest of the solve).
SEED_HALF_CELLS_UPTO = 128 * 128


def _seed_subdivide(shape) -> int:
    """Sub-cells per cell side of the length seed's lattice on maps with narrow corridors
    (see above; 1: never)."""
    h, w = shape
    return 2 if SEED_MOVES16_FROM < max(h, w) and h * w <= SEED_HALF_CELLS_UPTO else 1


def _seed_route(scene: Scene, mode: str, max_crab):
    """The seed's grid route: ``(points, length, reachable)`` of a shortest route, or for a
    current-aware ``mode`` the cheapest route by move time (energy), with its ``to_go``
    costs as a fourth element (:func:`gridsearch.weighted_route`)."""
    h, w = scene.shape
    if mode == "length":
        moves = 16 if max(h, w) > SEED_MOVES16_FROM else 8
        f = _seed_subdivide(scene.shape)

        def route(sub):
            return gridsearch.grid_route(scene.grid, scene.start, scene.goal, f * f * h * w,
                                         moves=moves, subdivide=sub)

        if f == 1:
            return route(1)
        # One branch runs where the scenes are searched one by one (the sizing of
        # waypoints="auto", whose routes solve and solve_batch then use); under a vmap (an
        # integer waypoints in solve_batch, or a vmap of your own) both do.
        narrow = jnp.any(gridsearch.narrow_cells(scene.grid, 2))
        return jax.lax.cond(narrow, lambda: route(f), lambda: route(1))
    # 16 moves: with only 8 headings a gentle detour to a current costs up to 8 % too much
    # length and is missed; the knight moves bring that down to under 3 %.
    cost = currents.move_costs(scene, mode, max_crab=max_crab, neighbours=SEED_NEIGHBOURS)
    return gridsearch.weighted_route(scene.grid, scene.start, scene.goal, h * w, cost)


def _seed_chord_ok(scene: Scene, route, mode: str, max_crab, window: int):
    """The string pulling's extra chord test in a current: a shortcut from route point ``a``
    to ``j`` is taken only if it is sailable and not slower (costlier) than the lattice
    route between them, so the seed stays on the fast route (``None`` for ``"length"``)."""
    if mode == "length":
        return None
    pts, to_go = route[0], route[3]

    def chord_ok(a, j):
        chord = currents.stretch_cost(pts[a][None], pts[j], scene, mode, max_crab=max_crab,
                                      samples=4 * window)
        along = to_go[a] - to_go[j]
        return chord <= along + 1e-4 * jnp.abs(along)

    return chord_ok


def _initial_sources(key, scene: Scene, cfg: Config, p: Params, lower, upper, route=None,
                     anchors=None, still: bool = False):
    s, k = cfg.num_sources, cfg.waypoints
    if cfg.init == "uniform":
        u = jax.random.uniform(key, (s, 2 * k))
        x0 = lower + (upper - lower) * u
        return x0, jnp.asarray(jnp.inf), x0[0]
    line = jnp.linspace(scene.start, scene.goal, k + 2)[1:-1]
    if cfg.init == "grid":
        mode = _seed_mode(cfg, still)
        if route is None:
            route = _seed_route(scene, mode, p.max_crab)
        win = cfg.window
        chord_ok = _seed_chord_ok(scene, route, mode, p.max_crab, win)
        route, glen, ok = route[:3]
        is_clear = _seed_is_clear(scene, p.penalty_buffer)
        pulled = gridsearch.string_pull(route, is_clear, k, window=win, samples=4 * win,
                                        chord_ok=chord_ok, anchors=anchors)
        if mode == "length" and not _mover_penalty_on(scene, cfg):
            # Tightening pulls the anchors towards the shortest path: a fast seed in a
            # current keeps them on its route, and with iabc's mover penalty the taut path
            # is where the movers cross (paper_movers(3): cost 242 tightened, 32 not).
            poly = jnp.concatenate([scene.start[None], pulled, scene.goal[None]], 0)
            pulled = gridsearch.tighten(poly, is_clear, rounds=cfg.tighten_rounds)[1:-1]
        base = jnp.where(ok, pulled, line)
        glen = jnp.where(ok, glen, jnp.inf)
    else:
        base, glen = line, jnp.asarray(jnp.inf)
    sigma = p.init_noise * jnp.arange(s) / max(s - 1, 1)
    noise = jax.random.normal(key, (s, k, 2)) * sigma[:, None, None]
    x0 = (base[None] + noise).reshape(s, 2 * k)
    return jnp.clip(x0, lower, upper), glen, jnp.clip(base.reshape(-1), lower, upper)


# Weight of the closest-approach penalty in the polish, relative to one penalty sample.
# DIP_WEIGHT and Params.polish_buffer were chosen together on the seed-7 random 20x20 set and
# seed-0 maps of benchmarks/generated_maps.py (maze-64, rooms-64, city-256).
DIP_WEIGHT = 0.3
# ... on maps larger than this many cells on a side. On 20x20 maps it changed no median length
# by more than 0.1 % (seeds 7, 11 and 1234) and made the polish twice as slow.
DIP_FROM = 32


def _polished(scene: Scene, cfg: Config, p: Params, still: bool, x0, lo, hi):
    """The colony's best source after ``cfg.polish`` gradient steps on the path cost (on maps
    larger than :data:`DIP_FROM` with the penalty also taken at each segment's closest
    approach, :func:`jaxabc.cost.closest_approach_penalty`, and ``polish_buffer``)."""
    params, active = _objective_params(
        scene, cfg.replace(penalty_samples=cfg.polish_samples), p, still)
    k = cfg.waypoints
    dip = max(scene.shape) > DIP_FROM  # small maps: short segments, the samples suffice
    if dip:
        params = params._replace(buffer=p.polish_buffer)

    def cost_fn(x):
        c = gradient_cost(x, scene, params, waypoints=k, active=active)
        if dip:
            poly = polygon(x.reshape(x.shape[:-1] + (k, 2)), scene)
            c = c + DIP_WEIGHT * closest_approach_penalty(poly, scene, params,
                                                          cfg.polish_samples)
        return c

    x, _ = _polish.polish(cost_fn, x0, lo, hi, steps=cfg.polish, learning_rate=p.polish_rate)
    return x


def certify_points(shape) -> int:
    """Points added for certification: pieces stay <= 1 cell for paths up to 3 (H + W) long
    (longer paths are certified by the looser Lipschitz bound alone,
    :func:`jaxabc.clearance.certify_fast`)."""
    return 3 * (shape[0] + shape[1])


# Rounding allowance of the certificate, in units of the last place of the map's largest
# coordinate (float32: 6.1e-5 cells on a 256x256 map, 4.8e-6 on 20x20). The certificate
# computes in the path's own precision, and the points it adds along each segment are rounded
# there: on a 256x256 cave map (benchmarks/memory.py) a polygon it put at 0.100004 was
# 0.099993 from the nearest wall in float64 (tests/reference.py). A path passes only with this
# much to spare. The candidate polygons keep CANDIDATE_SLACK times as much: the path is
# sampled from the picked polygon, and its points are rounded again (a path sampled along a
# polygon certified with the same allowance fell 1.6e-6 below it, benchmarks/
# generated_maps.py --seed 7, maze-128, and was reported infeasible).
CERTIFY_ULPS = 2
CANDIDATE_SLACK = 2


def certify_slack(shape, dtype=None) -> float:
    """What a certified clearance must exceed the margin by: :data:`CERTIFY_ULPS` units in the
    last place of the map's largest coordinate, in ``dtype`` (default: JAX's float)."""
    eps = float(jnp.finfo(jnp.result_type(float) if dtype is None else dtype).eps)
    return CERTIFY_ULPS * eps * max(shape[-2:])


def _certified(clear, margin, slack):
    """A certified clearance passes when it keeps the margin, with ``slack`` to spare for
    rounding, and does not touch (margin 0)."""
    return (clear >= margin + slack) & (clear > 0)


def _travel_time(path, scene: Scene, extra: int, max_crab, still: bool):
    """:func:`jaxabc.currents.travel_time` of ``path``; in still water (``still``: the
    current is known to be zero everywhere) every stretch is sailable at ``usv_speed``, so
    the time is the length over the speed, without the densified walk through the current."""
    if still:
        return path_length(path) / scene.usv_speed
    return currents.travel_time(path, scene, max_crab=max_crab, extra=extra)


def _clear_and_sailable(poly, scene: Scene, padded, extra: int, max_crab, still=False):
    """Whether the polygon ``(K + 2, 2)`` is certified clear and can be sailed."""
    h, w = scene.shape
    slack = CANDIDATE_SLACK * certify_slack(scene.shape, poly.dtype)
    clear = clearance.certify_fast(poly, padded, h, w, extra, target=scene.margin + slack)
    sail = jnp.isfinite(_travel_time(poly, scene, extra, max_crab, still))
    return _certified(clear, scene.margin, slack) & sail


def _first_certified(cand, order, scene: Scene, padded, extra: int, max_crab, still=False,
                     blends=()):
    """The first of ``cand[order]`` (sources, ``(N, 2 K)``) whose polygon certifies, and then,
    with ``blends`` (``cand[0]`` is the polished source, first in ``order``): when that is
    not the polished one, the first blend ``x + a (cand[0] - x)`` of it, over ``a`` in
    ``blends``, that certifies too (one loop, so one certification to compile).

    Returns:
      ``(found, blend)``: the index into ``cand`` (-1 when none certifies) and the index into
      ``blends`` (-1 when no blend was taken).
    """
    n, k = order.shape[0], cand.shape[-1] // 2
    nb = len(blends)
    a = jnp.asarray(blends or (0.0,), cand.dtype)

    def cond(c):
        i, found, b, blend = c
        more = (found < 0) & (i < n)
        return more | ((found > 0) & (b < nb) & (blend < 0)) if nb else more

    def body(c):
        i, found, b, blend = c
        mixing = found >= 0  # a candidate other than the polished one was found: its blends
        j = order[jnp.minimum(i, n - 1)]
        base = cand[jnp.maximum(found, 0)]
        x = jnp.where(mixing, base + a[jnp.minimum(b, nb - 1) if nb else 0] * (cand[0] - base),
                      cand[j])
        ok = _clear_and_sailable(polygon(x.reshape(k, 2), scene), scene, padded, extra,
                                 max_crab, still)
        return (i + jnp.where(mixing, 0, 1), jnp.where(~mixing & ok, j, found),
                b + jnp.where(mixing, 1, 0), jnp.where(mixing & ok, b, blend))

    none = jnp.asarray(-1, order.dtype)
    c = jax.lax.while_loop(cond, body, (jnp.asarray(0), none, jnp.asarray(0), none))
    return c[1], c[3]


def _solve(scene: Scene, key, p: Params, cfg: Config, still: bool = False,
           route=None, anchors=None) -> Result:
    h, w = scene.shape
    k = cfg.waypoints
    lo = jnp.tile(jnp.stack([scene.margin, scene.margin]), k)
    hi = jnp.tile(jnp.stack([w - scene.margin, h - scene.margin]), k)
    objective = _path_objective(scene, cfg, p, still)
    k_init, k_run = jax.random.split(key)
    x0, glen, seed = _initial_sources(k_init, scene, cfg, p, lo, hi, route, anchors, still)
    sampler = None
    if cfg.improved:
        # iabc scouts search around the best source instead of the whole box.
        def sampler(key, st, _):
            return st.best_x + p.init_noise * jax.random.normal(key, st.best_x.shape)

    strategy = colony.ABC(num_sources=cfg.num_sources, num_dims=2 * k,
                          group=2 if cfg.improved else 1, guided=cfg.improved,
                          sampler=sampler)
    cp = colony.ABCParams(lo, hi, p.limit, p.guide)
    c0, aux0 = objective.full(x0)
    state = strategy.init(k_init, c0, x0, cp, aux=aux0)
    state, history = colony.optimize(strategy, objective, state, k_run, cp,
                                     iterations=cfg.iterations)

    # Of the CERTIFY cheapest sources (the best ever seen among them) and the initial seed,
    # take the cheapest whose polygon is certified clear; if none is, the cheapest, which
    # will be reported infeasible.
    padded = clearance.pad_blocked(scene.grid)
    cand = jnp.concatenate([state.best_x[None], state.sources], 0)
    costs = jnp.concatenate([state.best_cost[None], state.costs], 0)
    top = jnp.argsort(costs)[:CERTIFY]
    seed_cost = objective.full(seed[None])[0]
    cand = jnp.concatenate([cand[top], seed[None]], 0)
    costs = jnp.concatenate([costs[top], colony.clean(seed_cost)], 0)
    if cfg.polish:  # one more candidate, first in line, certified like the others
        px = _polished(scene, cfg, p, still, state.best_x, lo, hi)
        cand = jnp.concatenate([px[None], cand], 0)
        costs = jnp.concatenate([colony.clean(objective.full(px[None])[0]), costs], 0)
    polys = polygon(cand.reshape(-1, k, 2), scene)
    extra = certify_points(scene.shape)
    # Candidates in order of preference (the polished one first, then by cost): the first
    # that certifies is the pick. Certifying them one at a time, stopping at the first clear
    # one, usually certifies one or two polygons instead of all of them. When the polished
    # one is not clear but another is, a blend of the two is tried (POLISH_BLENDS): the
    # polish often ends a few thousandths of a cell inside the margin at one corner of a
    # long route, and a blend keeps most of what it gained.
    first = jnp.arange(costs.shape[0]) == 0
    order = jnp.argsort(jnp.where(first, -jnp.inf, costs) if cfg.polish else costs)
    pick, blend = _first_certified(cand, order, scene, padded, extra, p.max_crab, still,
                                   blends=POLISH_BLENDS if cfg.polish else ())
    pick = jnp.where(pick < 0, jnp.argmin(costs), pick)
    poly = polys[pick]
    cost = costs[pick]
    recost = None  # whether the cost of `poly` is not `cost` (one cost call site, compiled once)
    if cfg.polish and POLISH_BLENDS:
        a = jnp.asarray(POLISH_BLENDS, cand.dtype)[jnp.maximum(blend, 0)]
        bx = cand[pick] + a * (cand[0] - cand[pick])
        poly = jnp.where(blend >= 0, polygon(bx.reshape(k, 2), scene), poly)
        recost = blend >= 0
    # The path's rounding allowance (the candidates were certified with CANDIDATE_SLACK
    # times as much).
    slack = certify_slack(scene.shape, poly.dtype)
    # What the tightening and the corner cuts keep: twice the candidates' allowance over the
    # margin, so that what they return certifies.
    keep = scene.margin + 2 * CANDIDATE_SLACK * slack + TIGHTEN_EPS
    rounds = _tighten_rounds(scene, cfg, still)
    levels = _chamfer_levels(scene, cfg)
    bits = clearance.neighbour_bits(padded) if rounds or levels else None
    if rounds:
        pieces = min(64, max(TIGHTEN_PIECES, -(-extra // (k + 1))))
        tp = _polish.tighten(poly, bits, h, w, keep, rounds=rounds, pieces=pieces)
        if not still:  # shorter, but perhaps across a current it cannot beat
            ok = jnp.isfinite(_travel_time(tp, scene, extra, p.max_crab, still))
            tp = jnp.where(ok, tp, poly)
        poly = tp
        recost = jnp.asarray(True)
    if recost is not None:
        cost = jnp.where(recost, colony.clean(objective.full(poly[1:-1].reshape(1, -1))[0][0]),
                         cost)
    # Where the smoothing gives up (on maps larger than DIP_FROM, nearly always: its bound
    # fails along the segments at the margin), the polygon with its corners cut.
    fallback = None
    if levels:
        fallback = poly
        for _ in range(levels):
            fallback = _polish.chamfer(fallback, bits, h, w, keep, rounds=CHAMFER_ROUNDS)
        if not still:  # shorter, but perhaps across a current it cannot beat
            ok = jnp.isfinite(_travel_time(fallback, scene, extra, p.max_crab, still))
            sharp = jnp.concatenate([poly[:1], jnp.repeat(poly[1:-1], 2 ** levels, 0),
                                     poly[-1:]], 0)
            fallback = jnp.where(ok, fallback, sharp)
    # The smoothing keeps the margin with the path's rounding allowance to spare.
    path, _ = smooth.safe_smooth(
        poly, padded, h, w, scene.margin + slack, cfg.smooth, spread=p.smooth_spread,
        rounds=cfg.smooth_rounds, order=cfg.bspline_order, samples=cfg.smooth_samples,
        fallback=fallback)
    # Start == goal: the path stays put (length exactly 0), all waypoints at the start.
    same = jnp.all(scene.start == scene.goal)
    still_x = jnp.tile(scene.start, k).astype(cand.dtype)
    poly = jnp.where(same, polygon(still_x.reshape(k, 2), scene), poly)
    path = jnp.where(same, jnp.broadcast_to(scene.start, path.shape).astype(path.dtype), path)
    cost = jnp.where(same, colony.clean(objective.full(still_x[None])[0][0]), cost)
    clear = clearance.certify_fast(path, padded, h, w, extra, target=scene.margin + slack)
    ttime = _travel_time(path, scene, extra, p.max_crab, still)
    ttime = jnp.where(same, 0.0, ttime)
    feasible = _certified(clear, scene.margin, slack) & jnp.isfinite(ttime)
    return Result(
        waypoints=poly, path=path, length=path_length(path), feasible=feasible,
        clearance=clear, cost=cost, history=history,
        evaluations=state.evaluations, grid_length=glen, travel_time=ttime,
    )


# Config.tighten=None: rounds of polish.tighten on the picked polygon, to margin + twice
# the candidates' allowance (CANDIDATE_SLACK * certify_slack) + TIGHTEN_EPS (so that the
# tightened polygon certifies), with TIGHTEN_PIECES pieces of at most one cell per
# segment, or more when K is small, so that the K + 1 segments hold certify_points pieces
# in all (at most 64 each; longer segments keep their vertices). Tuned on
# benchmarks/generated_maps.py seeds 1 and 2 (maze-64, maze-w2-64, maze-128): 1 round took
# 0.2-0.4 % off the median length, 2 rounds 0.3-0.5 %, 3 rounds 0.02 % more at half as much
# time again; 8 pieces against 4 took 0.2 % more on maze-64 (its segments are up to 8 cells
# long), 16 against 8 nothing.
TIGHTEN_ROUNDS = 2
TIGHTEN_PIECES = 8
TIGHTEN_EPS = 1e-5


# On maps larger than DIP_FROM, where the smoothing gives up, the path is the polygon with
# each corner cut by polish.chamfer, CHAMFER_LEVELS times (each level halves the corners'
# angles: 2 levels come within about 5 % of what an arc round each blocked corner at the
# margin saves), CHAMFER_ROUNDS rounds each (a right-angle bend at the margin comes within
# 0.3 ** rounds of its tangent cut), fewer levels where the path's points cannot hold them.
CHAMFER_LEVELS = 2
CHAMFER_ROUNDS = 4


def _chamfer_levels(scene: Scene, cfg: Config) -> int:
    """Levels of :func:`polish.chamfer` for the smoothing's fallback (static)."""
    if max(scene.shape) <= DIP_FROM or cfg.smooth == "none":
        return 0
    k = cfg.waypoints
    m = smooth.num_points(k, cfg.smooth, order=cfg.bspline_order, samples=cfg.smooth_samples)
    levels = CHAMFER_LEVELS
    while levels and (2 ** levels) * k + 2 > m:
        levels -= 1
    return levels


def _tighten_rounds(scene: Scene, cfg: Config, still: bool) -> int:
    """``Config.tighten`` resolved (static: the map's size, the config, ``still``)."""
    if cfg.tighten is not None:
        return cfg.tighten
    if max(scene.shape) <= DIP_FROM or cfg.objective != "length":
        return 0
    if cfg.improved and (not still or _mover_penalty_on(scene, cfg)):
        return 0  # iabc's cost of a path is then more than its length
    return TIGHTEN_ROUNDS


@functools.cache
def _solve_jit():
    # xlaflags.jit: also under a user's own jax.jit of solve (no nested compiler options)
    return xlaflags.jit(_solve, static_argnums=(3, 4))


def waypoints_for(anchors: int) -> int:
    """``K`` for a seed route that needs ``anchors`` line-of-sight anchors: the anchors plus
    headroom for the colony, rounded up to :data:`WAYPOINT_SIZES` (beyond the largest, to a
    multiple of it). The headroom is a quarter more (at least 2) up to
    :data:`HEADROOM_HALF_FROM` anchors and half as many again beyond: long winding routes
    (room and maze maps) come out shorter with the extra freedom, while short routes keep
    their small ``K``.

    Examples:
      >>> [waypoints_for(a) for a in (0, 5, 6, 12, 13, 16, 24, 30, 100, 200)]
      [8, 8, 8, 16, 24, 24, 48, 48, 256, 384]
    """
    a = int(anchors)
    need = a + (max(2, -(-a // 4)) if a <= HEADROOM_HALF_FROM else -(-a // 2))
    for size in WAYPOINT_SIZES:
        if need <= size:
            return size
    top = WAYPOINT_SIZES[-1]
    return -(-need // top) * top


def _route_and_anchors(scene: Scene, buffer, window: int, mode: str = "length",
                       max_crab=_P.max_crab, sdf=None, index=None):
    """The seed's grid route, the anchors its string pulling needs and their route indices
    (:data:`SEED_ANCHORS` of them; jitted below); ``mode``: :func:`_seed_mode`; ``sdf``,
    ``index``: see :func:`_seed_is_clear`."""
    route = _seed_route(scene, mode, max_crab)
    idx, steps = gridsearch.anchor_indices(
        route[0], _seed_is_clear(scene, buffer, sdf, index), window=window, samples=4 * window,
        max_anchors=SEED_ANCHORS, chord_ok=_seed_chord_ok(scene, route, mode, max_crab, window))
    need = jnp.maximum(steps - 1, 0)  # the last anchor is the goal
    return (route, idx), jnp.where(route[2], need, 0)


@functools.cache
def _route_and_anchors_jit():
    return xlaflags.jit(_route_and_anchors, static_argnums=(2, 3))


def _size(scenes: Scene, config: Config, keys=None, chunk=None, devices=None, threads=None):
    """``(config with integer K, (seed routes, anchor indices) or None)`` for a concrete
    scene or batch.

    The anchors are counted with the config's own ``penalty_buffer`` (params passed to solve
    may be traced); the routes do not depend on it."""
    if not config.auto:
        return config, None
    if config.seed_window is None:
        config = config.replace(seed_window=auto_window(scenes.grid.shape))
    if config.init != "grid":
        # No grid route to measure: the straight line needs no anchors.
        return config.replace(waypoints=WAYPOINT_SIZES[0], seed_window=config.window,
                              seed_tighten=config.tighten_rounds), None
    if batching.is_traced(scenes):
        raise ValueError(
            "config: waypoints='auto' sizes K from the scene before compiling, which is not "
            "possible under jax.vmap/jit of solve (traced scenes); size the config first, "
            "config = jaxabc.size_config(scenes, config), or give an integer waypoints")
    buffer = jnp.asarray(config.penalty_buffer, jnp.result_type(float))
    # Like the buffer, the crab limit of the seed route is the config's own.
    crab = jnp.asarray(config.max_crab, jnp.result_type(float))
    mode = _seed_mode(config, _still_water(scenes))
    if scenes.grid.ndim == 3:
        threads = batching.default_threads(threads)
        if jax.default_backend() == "cpu" and len(batching.local_mesh(devices).devices) == 1:
            # On the CPU the searches run one scene after another on one core, each host
            # thread with its share of the batch, read in place (batching.map_indexed; no
            # chunk copies, and no more working memory than one scene's search per thread,
            # so ``chunk`` does not apply).
            route, need = batching.map_indexed(_route_one, scenes, shared=(buffer, crab),
                                               static=(config.window, mode), threads=threads)
        else:
            # Chunked and sharded like solve_batch itself (_route_batch).
            b = scenes.grid.shape[0]
            keys = jax.random.split(jax.random.key(0), b) if keys is None else keys
            route, need = batching.map_batch(_route_batch, scenes, keys, shared=(buffer, crab),
                                             static=(config.window, mode), chunk=chunk,
                                             devices=devices, threads=threads)
    else:
        route, need = _route_and_anchors_jit()(scenes, buffer, config.window, mode, crab)
    k = waypoints_for(int(jnp.max(need)))
    return config.replace(waypoints=k, seed_window=config.window,
                          seed_tighten=config.tighten_rounds), route


def _route_left(scene: Scene, grid):
    """Whether ``scene`` with the grid ``grid`` (more cells blocked) still has its start and
    goal ``margin`` clear and a route between them."""
    h, w = grid.shape
    ends = jnp.stack([scene.start, scene.goal])
    ends_ok = clearance.point_clearance(ends, clearance.pad_blocked(grid), h, w) >= scene.margin
    start_rc = gridsearch.cell_of(scene.start, h, w)
    d = gridsearch.distance_field(grid, gridsearch.cell_of(scene.goal, h, w), start_rc)
    return jnp.all(ends_ok) & jnp.isfinite(d[start_rc])


def _block_one_by_one(scene: Scene, wanted, cells_of):
    """Blocks, mover after mover ``j`` where ``wanted[j]``, the cells ``cells_of(j)``
    (``(H, W)`` bool, computed only for those movers) where a route is left with them and
    the cells blocked before (:func:`_route_left`).

    Returns:
      ``(grid, blocked)``: the grid, and ``(M,)`` bool, the movers whose cells it took.
    """

    def add(j, carry):
        def block(carry):
            grid, done = carry
            more = grid | cells_of(j)
            ok = _route_left(scene, more)
            return jnp.where(ok, more, grid), done.at[j].set(ok)

        return jax.lax.cond(wanted[j], block, lambda c: c, carry)

    return jax.lax.fori_loop(0, wanted.shape[0], add,
                             (scene.grid, jnp.zeros(wanted.shape, bool)))


def _trapped_scene(scene: Scene, dt):
    """``(scene with its trapped movers' cells blocked, whether that leaves a route)`` for one
    scene (jitted below)."""
    h, w = scene.grid.shape
    mv = scene.movers
    ends, trapped = movers.trapped(mv, scene.grid, dt=dt)
    cells = movers.segment_cells(ends, mv.radius, (h, w)) & trapped[:, None, None]

    # Mover by mover (all or none, a mover that held the only way kept the others from being
    # planned round as well).
    grid, done = _block_one_by_one(scene, trapped, lambda j: cells[j])
    use = jnp.any(done)
    new = scene.with_grid(grid)._replace(movers=mv._replace(mask=mv.mask & ~done))
    return jax.tree_util.tree_map(lambda a, b: jnp.where(use, a, b), new, scene), use


def _scene_by_scene(fn, **jit_kw):
    """``jax.jit`` of ``fn(scene, arg)`` for one scene or a stacked batch, one scene after
    another (``lax.map``: ``fn``'s route searches are while loops)."""
    def batch(scenes, arg):
        if scenes.grid.ndim == 2:
            return fn(scenes, arg)
        return jax.lax.map(lambda sc: fn(sc, arg), scenes)

    return jax.jit(batch, **jit_kw)


def _anywhere(fn, **jit_kw):
    """``jax.jit`` of whether the bool array ``fn(scene, arg)`` is true anywhere in one scene
    or a stacked batch (vmapped: ``fn`` is cheap and loop-free)."""
    def batch(scenes, arg):
        if scenes.grid.ndim == 2:
            return jnp.any(fn(scenes, arg))
        return jnp.any(jax.vmap(lambda sc: fn(sc, arg))(scenes))

    return jax.jit(batch, **jit_kw)


def _check_concrete(scenes, name: str):
    _check_scene(scenes)
    if batching.is_traced(scenes):
        raise ValueError(f"scenes: {name} needs concrete scenes (it runs before compiling the "
                         "solve); call it outside jax.vmap/jit")


@functools.cache
def _trapped_scene_jit():
    return _scene_by_scene(_trapped_scene, static_argnums=1)


@functools.cache
def _any_trapped_jit():
    return _anywhere(lambda sc, dt: movers.trapped(sc.movers, sc.grid, dt=dt)[1],
                     static_argnums=1)


def block_trapped(scenes: Scene, *, dt: float = 0.1) -> Scene:
    """The scene to plan on among movers trapped in place: their cells blocked.

    A constant-velocity mover that reverses twice shuttles for ever on the segment between
    the two turning points (:func:`jaxabc.movers.trapped`). Such a mover in a passage holds
    the passage for good, so waiting for it is in vain. Here the cells its disc sweeps
    (:func:`jaxabc.movers.segment_cells`) are blocked, and it leaves the scene's movers (its
    slot masked out), so a plan goes round it. The movers are taken one after another, and a
    mover is left as it is when blocking its cells (with those blocked before) would block the
    start or goal (within the margin) or leave no route between them. Only the plan
    changes: execute it in the scene itself (:func:`jaxabc.simulate`).

    :func:`solve`, :func:`solve_batch` and :func:`size_config` call this for concrete scenes
    when ``config.block_trapped`` (the default; with the default ``dt``), and the result
    describes the scene planned on: ``feasible`` and ``clearance`` also count the blocked
    cells, ``grid_length`` is the route round them. Call it yourself before your own
    ``jax.vmap``/``jit`` of :func:`solve`. A batch in which some scene has a trapped mover is
    searched scene by scene (a route search each, like the seed search).

    Args:
      scenes: a :class:`Scene` or a stacked batch (concrete arrays).
      dt: the time step of the simulation the plan is for (the turning points depend on it by
        up to one step).

    Returns:
      The scene (or batch) with the cells of trapped movers blocked where that leaves a route,
      and the scene unchanged elsewhere.

    Examples:
      >>> import numpy as np, jaxabc
      >>> g = np.zeros((5, 9), bool); g[2, 2:7] = True; g[1, 4] = True; g[3, 4] = True
      >>> mv = jaxabc.Movers.constant_velocity([[4.5, 4.5]], [[0.0, 0.3]], radius=0.4)
      >>> sc = jaxabc.Scene.from_grid(g, (0.5, 2.5), (8.5, 2.5), movers=mv)
      >>> planned = jaxabc.block_trapped(sc)  # the north passage is held: go south
      >>> bool(planned.grid[0, 4]), bool(planned.movers.mask[0])
      (True, False)
    """
    _check_concrete(scenes, "block_trapped")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
    mv = scenes.movers
    if not np.any(np.asarray(mv.mask) & ~np.asarray(mv.walk)):
        return scenes  # no constant-velocity mover: nothing can be trapped
    if not bool(_any_trapped_jit()(scenes, float(dt))):
        return scenes  # the common case, without the route search (or its compilation)
    return _trapped_scene_jit()(scenes, float(dt))[0]


# The avoidance rules' default safety buffer (jaxabc.AvoidParams.buffer): a walker whose
# radius plus this is more than the water beside it in a one-cell corridor cannot be passed.
HOLD_BUFFER = 0.1


def _holds_corridor(scene: Scene, buffer):
    """``(M,)`` bool: which random walkers stand in or beside a one-cell corridor that the
    vehicle cannot pass them in (:func:`block_corridors`), and ``(H, W)`` narrow cells."""
    h, w = scene.grid.shape
    mv = scene.movers
    narrow = gridsearch.narrow_cells(scene.grid)
    near = jnp.pad(narrow, 1)
    r, c = jax.vmap(lambda p: gridsearch.cell_of(p, h, w))(mv.pos)
    touch = (narrow[r, c] | near[r, c + 1] | near[r + 2, c + 1] | near[r + 1, c]
             | near[r + 1, c + 2])
    wide = mv.radius + buffer > 0.5 - scene.margin
    return mv.mask & mv.walk & wide & touch, narrow


def _corridor_scene(scene: Scene, buffer):
    """``(scene with its walkers' corridors blocked, whether any were)`` for one scene
    (jitted below)."""
    h, w = scene.grid.shape
    mv = scene.movers
    holds, narrow = _holds_corridor(scene, buffer)

    def cells_of(j):  # the corridor the walker is in, or at the mouth of
        seed = jnp.zeros((h, w), bool).at[gridsearch.cell_of(mv.pos[j], h, w)].set(True)
        return gridsearch.flood_fill(seed, narrow) & ~scene.grid

    grid, _ = _block_one_by_one(scene, holds, cells_of)
    use = jnp.any(grid != scene.grid)
    new = scene.with_grid(grid)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(use, a, b), new, scene), use


@functools.cache
def _corridor_scene_jit():
    return _scene_by_scene(_corridor_scene)


@functools.cache
def _any_holds_jit():
    return _anywhere(lambda sc, buffer: _holds_corridor(sc, buffer)[0])


def block_corridors(scenes: Scene, *, buffer: float = HOLD_BUFFER) -> Scene:
    """The scene to plan on among random walkers in one-cell corridors: those corridors
    blocked.

    In a corridor one cell wide (:func:`jaxabc.gridsearch.narrow_cells`) a random walker
    whose radius plus ``buffer`` is more than ``0.5 - scene.margin`` cannot be passed, and
    it may stay there a long time: a walk that turns at random often runs into the walls and
    goes nowhere. A route through such a corridor makes the vehicle wait, maybe until its
    time runs out. Here the corridor cells 4-connected to the walker's cell (the corridor it
    is in, or at the mouth of, with its own cell) are blocked, one walker after another, each
    only where the start and goal keep the margin and the goal stays reachable; so a plan
    takes another way where there is one. The walker stays in the scene's movers (it may
    come out into open water). Only the plan changes: execute it in the scene itself
    (:func:`jaxabc.simulate`).

    :func:`solve`, :func:`solve_batch` and :func:`size_config` call this for concrete scenes
    when ``config.block_corridors`` (the default; after :func:`block_trapped`), and the
    result describes the scene planned on: ``feasible`` and ``clearance`` also count the
    blocked cells, ``grid_length`` is the route round them. Call it yourself before your own
    ``jax.vmap``/``jit`` of :func:`solve`. A batch in which some scene has such a walker is
    searched scene by scene (up to one route search per walker).

    Args:
      scenes: a :class:`Scene` or a stacked batch (concrete arrays).
      buffer: the separation beyond a walker's radius that the vehicle keeps (the avoidance
        rules' ``AvoidParams.buffer``, default 0.1), cells.

    Returns:
      The scene (or batch) with those corridors blocked where that leaves a route, and the
      scene unchanged elsewhere.

    Examples:
      >>> import numpy as np, jaxabc
      >>> g = np.zeros((5, 9), bool); g[1:4, 2:7] = True; g[2, 2:7] = False  # a corridor
      >>> mv = jaxabc.Movers.random_walk([[4.5, 2.5]], radius=0.4)
      >>> sc = jaxabc.Scene.from_grid(g, (0.5, 2.5), (8.5, 2.5), movers=mv)
      >>> planned = jaxabc.block_corridors(sc)  # go round, north or south
      >>> bool(planned.grid[2, 4]), bool(planned.movers.mask[0])
      (True, True)
    """
    _check_concrete(scenes, "block_corridors")
    if (isinstance(buffer, (bool, np.bool_)) or not isinstance(buffer, (int, float, np.number))
            or not (math.isfinite(buffer) and buffer >= 0)):
        raise ValueError(f"buffer: must be a finite number >= 0, got {buffer!r}")
    mv = scenes.movers
    if not np.any(np.asarray(mv.mask) & np.asarray(mv.walk)):
        return scenes  # no random walker
    buf = jnp.float32(buffer)
    if not bool(_any_holds_jit()(scenes, buf)):
        return scenes  # the common case, without the route searches (or their compilation)
    return _corridor_scene_jit()(scenes, buf)[0]


def _plan_scene(scenes: Scene, config: Config) -> Scene:
    """``scenes`` as :func:`solve` plans on them: :func:`block_trapped` and
    :func:`block_corridors` when the config asks for them and the scenes are concrete."""
    if batching.is_traced(scenes):
        return scenes
    if config.block_trapped:
        scenes = block_trapped(scenes)
    if config.block_corridors:
        scenes = block_corridors(scenes)
    return scenes


def size_config(scenes: Scene, config: Config | None = None) -> Config:
    """The config with ``waypoints="auto"`` replaced by the ``K`` that :func:`solve` (one
    scene) or :func:`solve_batch` (a stacked batch: one ``K`` for all) would use.

    Use it before your own ``jax.vmap``/``jit`` of :func:`solve`, where ``K`` cannot depend
    on the traced scenes. A config with an integer ``waypoints`` is returned unchanged.

    Args:
      scenes: a :class:`Scene` or a stacked batch (concrete arrays).
      config: a :class:`Config`; default ``Config()``.

    Returns:
      A :class:`Config` with integer ``waypoints`` (and the seed window and tightening it was
      sized with).

    Examples:
      >>> import jax, jaxabc
      >>> batch = jaxabc.scenes.random_batch(jax.random.key(0), 4)
      >>> cfg = jaxabc.size_config(batch, jaxabc.Config(iterations=10))
      >>> cfg.waypoints
      8

      Then ``jax.vmap(lambda s, k: jaxabc.solve(s, key=k, config=cfg))(batch, keys)``
      returns waypoints of shape ``(4, 10, 2)``.
    """
    _check_scene(scenes)
    config = _check_config(config)
    return _size(_plan_scene(scenes, config), config)[0]


def _seed_args(seed, params, config: Config):
    """``(route, anchors)`` for the solve from :func:`_size`'s seed: the anchors were found
    with the config's ``penalty_buffer``, so they are reused only when the solve's is the
    same (concrete) number; otherwise the solve pulls the route again."""
    if seed is None:
        return None, None
    route, anchors = seed
    buf = params.penalty_buffer
    if batching.is_traced(buf) or float(buf) != float(config.penalty_buffer):
        anchors = None
    return route, anchors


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


def _check_config(config):
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise TypeError(f"config: expected a jaxabc.Config, got {type(config).__name__}")
    return config


def _check_params(params, config: Config) -> Params:
    """``params`` (default ``config.params``) as a Params of scalar arrays of fixed dtypes."""
    if params is None:
        return config.params
    if not isinstance(params, Params):
        raise TypeError(f"params: expected a jaxabc.Params (e.g. config.params), got "
                        f"{type(params).__name__}")
    if params.limit is None:
        params = params._replace(limit=config.abandon_limit)
    f = jnp.result_type(float)
    out = {}
    for name, v in params._asdict().items():
        if isinstance(v, (str, bytes, bool)) or v is None:
            raise TypeError(f"params.{name}: expected a number or a numeric array, got {v!r}")
        try:
            a = jnp.asarray(v, jnp.int32 if name == "limit" else f)
        except TypeError as e:
            raise TypeError(f"params.{name}: expected a number or a numeric array, got "
                            f"{v!r}") from e
        if a.shape != ():
            raise ValueError(f"params.{name}: expected a scalar, got shape {a.shape}; "
                             f"vmap over a Params.sweep(...) for many parameter sets")
        out[name] = a
    return Params(**out)


def _check_key(key, name="key", batch=None):
    """A typed (``jax.random.key``) or raw uint32 PRNG key; ``batch``: expected count."""
    if key is None:
        return None
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        raise TypeError(f"{name}: expected a JAX PRNG key such as jax.random.key({key}), "
                        f"got the integer {key!r}")
    if not hasattr(key, "dtype") or not hasattr(key, "shape"):
        raise TypeError(f"{name}: expected a JAX PRNG key (jax.random.key), got "
                        f"{type(key).__name__}")
    typed = jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
    lead = key.shape if typed else key.shape[:-1]
    if not typed and (key.dtype != jnp.uint32 or key.ndim < 1 or key.shape[-1] != 2):
        raise TypeError(f"{name}: expected a JAX PRNG key (jax.random.key), got an array of "
                        f"dtype {key.dtype} and shape {key.shape}")
    want = () if batch is None else (batch,)
    if tuple(lead) != want:
        what = "one key" if batch is None else f"{batch} keys, jax.random.split(key, {batch})"
        raise ValueError(f"{name}: expected {what}; got key shape {tuple(lead)}")
    return key


def solve(scene: Scene, *, key=None, config: Config | None = None,
          params: Params | None = None) -> Result:
    """Plans a short, smooth, collision-checked path for one scene (jit-compiled, vmappable).

    Args:
      scene: an unbatched :class:`Scene` (``vmap`` over a stacked batch for many).
      key: a JAX PRNG key; default ``jax.random.key(0)``.
      config: a :class:`Config`; default ``Config()``. Only ``config.structure`` is static:
        configs that differ in numbers alone share one compilation.
      params: the numbers (:class:`Params`); default ``config.params``. When given, they
        replace the config's numbers; traced, so ``jax.vmap`` over a ``Params.sweep(...)``
        solves many parameter sets in one call.

    Returns:
      A :class:`Result`. ``result.feasible`` is True only if ``result.path`` was certified
      to keep ``scene.margin`` from every blocked cell and the map border.

    Examples:
      >>> import jax, jaxabc
      >>> cfg = jaxabc.Config(iterations=20)
      >>> r = jaxabc.solve(jaxabc.scenes.paper(1), config=cfg)
      >>> r.path.shape[-1], bool(r.feasible)
      (2, True)
      >>> sweep = cfg.params.sweep(penalty_weight=jax.numpy.array([50.0, 200.0]))
      >>> rs = jax.vmap(lambda p: jaxabc.solve(jaxabc.scenes.paper(1), config=cfg,
      ...                                       params=p))(sweep)
      >>> rs.length.shape
      (2,)
    """
    _check_scene(scene)
    if scene.grid.ndim != 2:
        raise ValueError(f"scene: expected one scene with a (H, W) grid, got grid shape "
                         f"{scene.grid.shape}; use jax.vmap or solve_batch for batches")
    config = _check_config(config)
    scene = _plan_scene(scene, config)
    config, seed = _size(scene, config)
    params = _check_params(params, config)
    key = jax.random.key(0) if key is None else _check_key(key)
    route, anchors = _seed_args(seed, params, config)
    return _solve_jit()(scene, key, params, config.structure, _still_water(scene), route,
                      anchors)


def _solve_batch(scenes, keys, params, config, still=False):
    return jax.vmap(lambda s, k: _solve(s, k, params, config, still))(scenes, keys)


def _solve_batch_routed(batch, keys, params, config, still=False):
    """``_solve_batch`` with the seed routes that ``waypoints="auto"`` sizing computed (and
    their anchors, or ``None``)."""
    scenes, routes, anchors = batch
    if anchors is None:
        return jax.vmap(lambda s, r, k: _solve(s, k, params, config, still, r))(
            scenes, routes, keys)
    return jax.vmap(lambda s, r, a, k: _solve(s, k, params, config, still, r, a))(
        scenes, routes, anchors, keys)


def _route_one(scenes, i, buffer, crab, window, mode="length"):
    # Scene i's sdf is read from the batch's stack in place (its slice goes unused).
    return _route_and_anchors(batching.element(scenes, i), buffer, window, mode, crab,
                              scenes.sdf, i)


def _route_batch(scenes, keys, buffer, crab, window, mode="length"):
    del keys  # map_batch passes keys; the route search is deterministic

    def one(s):
        return _route_and_anchors(s, buffer, window, mode, crab)

    if jax.default_backend() == "cpu":  # several CPU devices (one: _size's map_indexed)
        # One scene after another: the searches are while loops (sweeps until the field
        # settles, a walk until the goal), and vmapped, every scene of a chunk would run as
        # many rounds as the slowest one, on arrays laid out for the batch. On 2 CPU cores
        # sizing 16 Berlin_1_256 scenes went from 18.1 to 7.7 ms per scene (no slower on
        # 20x20), with the same results bit for bit.
        return jax.lax.map(one, scenes)
    return jax.vmap(one)(scenes)


def solve_batch(scenes: Scene, keys=None, config: Config | None = None,
                params: Params | None = None, *, chunk: int | None = None, devices=None,
                progress: bool = False, threads: int | None = None) -> Result:
    """Solves a stacked batch of scenes (leading axis ``B``), one key per scene.

    Batches of any size run in chunks of one compiled size, each split across the local
    devices (:mod:`jaxabc.batching`); under an outer ``jit`` the batch is one vmapped solve.

    Args:
      scenes: a batched :class:`Scene` (``stack_scenes``).
      keys: ``(B,)`` keys; default ``jax.random.split(jax.random.key(0), B)``.
      config: a :class:`Config`.
      params: the numbers, shared by the batch (:class:`Params`); default ``config.params``.
      chunk: scenes per compiled call (across all devices); default
        ``batching.CHUNK_PER_DEVICE`` per device. Larger batches stream through chunks of
        this size, the last one padded, with results collected on the host.
      devices: ``None`` (all local devices), a count, or a list of devices; the batch axis
        of each chunk is sharded over them.
      progress: show a progress bar over the scenes (needs tqdm, ``jaxabc[progress]``).
      threads: on one device, up to this many chunks (of at most ``ceil(B / threads)``
        scenes) are solved at the same time from host threads
        (:func:`jaxabc.batching.map_batch`); default :func:`jaxabc.batching.default_threads`:
        the CPU cores of this process on the CPU (XLA runs one call of these programs on
        about one core), 1 on other backends. The chunks are vmapped batches of their own
        size, so the results can differ from ``threads=1`` in the last float32 digits, as
        with ``chunk``.

    Returns:
      A batched :class:`Result`; element ``b`` is the run of ``solve(scenes[b],
      key=keys[b])`` with the batch's ``K`` (``waypoints="auto"`` picks one ``K`` for the
      whole batch, that of the scene whose route needs the most waypoints): the same
      algorithm, key and numbers, but not bit-identical. XLA
      vectorises a batch differently from a single scene, so float32 results differ in the
      last digits, and since the colony's greedy choices compare costs, such a difference
      can steer a run a little elsewhere. Measured on 48 random 20x20 scenes with
      ``Config()``: 44 paths differ, no ``feasible`` flag differs, lengths agree within
      ``8e-4`` relative (median ``1e-6``); with the tests' small config, within ``3e-6``.
      ``tests/test_solve.py`` checks equal feasibility and lengths within ``1e-3``
      relative.

    Examples:
      >>> import jaxabc
      >>> batch = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
      >>> cfg = jaxabc.Config(num_sources=12, waypoints=6, iterations=40, polish=0)
      >>> r = jaxabc.solve_batch(batch, config=cfg)
      >>> r.length.shape, bool(r.feasible.all())
      ((3,), True)
    """
    _check_scene(scenes)
    if scenes.grid.ndim != 3:
        raise ValueError(f"scenes: expected a batch with grid shape (B, H, W), got "
                         f"{scenes.grid.shape}; use jaxabc.stack_scenes")
    b = scenes.grid.shape[0]
    if isinstance(keys, Config):
        raise TypeError("keys: got a Config; pass it by name, solve_batch(scenes, "
                        "config=cfg), or give the keys second")
    config = _check_config(config)
    if keys is None:
        keys = jax.random.split(jax.random.key(0), b)
    else:
        keys = _check_key(keys, "keys", batch=b)
    threads = batching.default_threads(threads)
    scenes = _plan_scene(scenes, config)
    config, seed = _size(scenes, config, keys, chunk, devices, threads)
    params = _check_params(params, config)
    static = (config.structure, _still_water(scenes))
    routes, anchors = _seed_args(seed, params, config)
    if routes is None:
        return batching.map_batch(_solve_batch, scenes, keys, shared=(params,), static=static,
                                  chunk=chunk, devices=devices, progress=progress,
                                  threads=threads)
    return batching.map_batch(_solve_batch_routed, (scenes, routes, anchors), keys,
                              shared=(params,), static=static, chunk=chunk, devices=devices,
                              progress=progress, threads=threads)
