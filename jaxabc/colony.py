"""Objective-agnostic, vectorised Artificial Bee Colony (the paper's traditional ABC, Eq. 2-6).

The whole colony is one array of ``S`` food sources of dimension ``D``; every phase is a pure
function of a :class:`ColonyState`, and :func:`run` drives them with one ``lax.scan``.

Semantics, per iteration:

* **Employed bees** (Eq. 3): each source ``i`` perturbs one uniformly drawn dimension ``j``
  towards or away from a partner ``k != i`` (drawn as ``i + U{1..S-1} mod S``, no rejection
  loop): ``v_ij = x_ij + phi (x_ij - x_kj)``, ``phi ~ U(-1, 1)``, clipped to the bounds.
  Greedy selection keeps the better of ``x_i`` and ``v_i``.
* **Onlooker bees** (Eq. 4-5): ``S`` onlookers each pick a source by roulette on the fitness
  ``1/(1+f)`` (``f >= 0``) or ``1+|f|`` (``f < 0``) and make the same kind of move from it.
  *Vectorised semantics:* all onlookers move from the sources as they stand after the employed
  phase (the sequential algorithm would let a later onlooker see an earlier one's update).
  When several onlookers pick the same source, the best of their candidates competes with it.
  A source's trial counter is reset when it improves, otherwise it grows by the number of
  onlookers that failed on it.
* **Scout bee** (Eq. 6): the source with the most trials is abandoned when its counter exceeds
  ``limit`` and replaced by a fresh one (uniform in the bounds unless a ``sampler`` is given).
  At most one scout per iteration, as in Karaboga's original ABC.
* The best source ever seen is kept in ``best_x`` / ``best_cost`` (monotone non-increasing).

Greedy selection compares costs, which is equivalent to comparing Eq. (4) fitness (a strictly
decreasing function of the cost) but does not lose resolution when ``1/(1+f)`` rounds. NaN
costs count as ``+inf`` everywhere.

Objectives that are cheap to re-evaluate after a one-coordinate change can supply an
:class:`Objective` with a ``partial`` evaluator; a plain ``f(x) -> cost`` works too.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class Objective(NamedTuple):
    """An objective for the colony.

    ``full(x) -> (cost, aux)`` evaluates sources ``x (S, D)``; ``partial(x_new, dims, aux)``
    re-evaluates sources of which only coordinate ``dims (S,)`` changed, given the ``aux``
    (any pytree with leading axis ``S``) of the sources they came from.
    """

    full: Callable[[jax.Array], tuple[jax.Array, Any]]
    partial: Callable[[jax.Array, jax.Array, Any], tuple[jax.Array, Any]]


def as_objective(f) -> Objective:
    """Wraps ``f(x (S, D)) -> (S,)`` as an :class:`Objective` (no incremental evaluation).

    Anything with ``full`` and ``partial`` evaluators (such as
    :func:`jaxabc.cost.path_objective`) is taken as it is.
    """
    if isinstance(f, Objective):
        return f
    if hasattr(f, "full") and hasattr(f, "partial"):
        return Objective(f.full, f.partial)

    def full(x):
        return f(x), jnp.zeros(x.shape[:1], x.dtype)

    def partial(x, dims, aux):
        del dims
        return full(x)

    return Objective(full, partial)


class Moves(NamedTuple):
    """How a bee perturbs a source.

    ``group`` consecutive coordinates move together (1 = the paper's single dimension; 2 =
    one 2-D waypoint), each with its own ``phi``. ``guide > 0`` adds the best-guided term of
    GABC (Zhu & Kwong 2010), ``psi (best_j - x_ij)`` with ``psi ~ U(0, guide)``; ``guide``
    may be a (traced) array, which turns the term on with that step size.
    """

    group: int = 1
    guide: float = 0.0


class ColonyState(NamedTuple):
    """Run state of the colony (a pytree)."""

    sources: jax.Array  # (S, D) float, food sources
    costs: jax.Array  # (S,) float, objective values (NaN mapped to +inf)
    aux: Any  # pytree with leading axis S: the objective's per-source cache
    trials: jax.Array  # (S,) int32, failed improvement attempts since the last improvement
    best_x: jax.Array  # (D,) float, best source found so far
    best_cost: jax.Array  # () float, its cost
    evaluations: jax.Array  # () int32, objective evaluations that the algorithm counts
    phase: Any = 0  # () int32, the next ask/tell round of :class:`ABC` (0 employed, 1 onlooker)


def fitness(costs):
    """Eq. (4): ``1/(1+f)`` for ``f >= 0``, ``1 + |f|`` for ``f < 0``; 0 for non-finite ``f``."""
    f = jnp.where(jnp.isfinite(costs), costs, 0.0)
    fit = jnp.where(f >= 0, 1.0 / (1.0 + f), 1.0 + jnp.abs(f))
    return jnp.where(jnp.isfinite(costs), fit, 0.0)


def roulette(fit, u):
    """Eq. (5): indices drawn with probability ``fit / sum(fit)`` by inverting the CDF at ``u``.

    Falls back to a uniform choice when no fitness is positive.
    """
    n = fit.shape[0]
    fit = jnp.where(jnp.sum(fit) > 0, fit, jnp.ones_like(fit))
    cdf = jnp.cumsum(fit)
    idx = jnp.searchsorted(cdf, u * cdf[-1], side="right")
    return jnp.minimum(idx, n - 1).astype(jnp.int32)


def clean(costs):
    """NaN costs mapped to ``+inf`` (how the colony ranks them)."""
    return jnp.where(jnp.isnan(costs), jnp.inf, costs)


_clean = clean


def _track_best(state: ColonyState) -> ColonyState:
    i = jnp.argmin(state.costs)
    better = state.costs[i] < state.best_cost
    return state._replace(
        best_x=jnp.where(better, state.sources[i], state.best_x),
        best_cost=jnp.where(better, state.costs[i], state.best_cost),
    )


def init(key, objective, lower, upper, num_sources: int, *, x0=None) -> ColonyState:
    """Initial colony: ``x0`` if given, else uniform sources in the bounds (Eq. 2).

    Args:
      key: a JAX PRNG key.
      objective: an :class:`Objective` or a plain ``f(x (S, D)) -> (S,)``.
      lower, upper: ``(D,)`` bounds.
      num_sources: ``S``.
      x0: optional ``(S, D)`` initial sources (clipped to the bounds).
    """
    objective = as_objective(objective)
    lower = jnp.asarray(lower)
    upper = jnp.asarray(upper)
    if x0 is None:
        u = jax.random.uniform(key, (num_sources, lower.shape[0]), lower.dtype)
        x0 = lower + (upper - lower) * u  # Eq. (2)
    x0 = jnp.clip(jnp.asarray(x0, lower.dtype), lower, upper)
    costs, aux = objective.full(x0)
    costs = _clean(costs)
    state = ColonyState(
        sources=x0, costs=costs, aux=aux,
        trials=jnp.zeros(x0.shape[0], jnp.int32),
        best_x=x0[0], best_cost=jnp.asarray(jnp.inf, costs.dtype),
        evaluations=jnp.asarray(x0.shape[0], jnp.int32),
    )
    return _track_best(state)


def _guided(moves: Moves) -> bool:
    """Whether the best-guided term is on: a number > 0, or an array (a traced step size)."""
    g = moves.guide
    return not isinstance(g, (int, float)) or g > 0


def _rows(moves: Moves) -> int:
    return 2 + 2 * moves.group if _guided(moves) else 2 + moves.group


def _neighbour(u, sources, base, lower, upper, best=None, moves: Moves | None = None):
    """Eq. (3) move from ``sources[base]``: one dimension (or group), partner ``k != base``.

    ``u (rows, n)`` are U(0, 1) numbers (one draw per phase is cheaper than several).

    Returns:
      ``(candidates (n, D), first_dim (n,), partner (n,))``.
    """
    moves = Moves() if moves is None else moves
    s, d = sources.shape
    g = moves.group
    n_groups = d // g
    first = jnp.minimum((u[0] * n_groups).astype(jnp.int32), n_groups - 1) * g
    # A partner other than the base source: an offset in 1..S-1, modulo S.
    off = 1 + jnp.minimum((u[1] * (s - 1)).astype(jnp.int32), s - 2)
    partner = (base + off) % s
    xb = sources[base]
    xk = sources[partner]
    rows = jnp.arange(base.shape[0])
    cand = xb
    for q in range(g):
        dims = first + q
        xij = jnp.take_along_axis(xb, dims[:, None], 1)[:, 0]
        xkj = jnp.take_along_axis(xk, dims[:, None], 1)[:, 0]
        phi = (2.0 * u[2 + q] - 1.0).astype(sources.dtype)
        vij = xij + phi * (xij - xkj)
        if _guided(moves) and best is not None:
            psi = (moves.guide * u[2 + g + q]).astype(sources.dtype)
            vij = vij + psi * (best[dims] - xij)
        vij = jnp.clip(vij, lower[dims], upper[dims])
        cand = cand.at[rows, dims].set(vij)
    return cand, first, partner


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _where(mask, a, b):
    def sel(x, y):
        m = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, x, y)
    return jax.tree_util.tree_map(sel, a, b)


def employed(state: ColonyState, key, objective, lower, upper,
             moves: Moves | None = None) -> ColonyState:
    """Employed-bee phase: one Eq. (3) move per source, then greedy selection."""
    moves = Moves() if moves is None else moves
    objective = as_objective(objective)
    s = state.sources.shape[0]
    base = jnp.arange(s)
    u = jax.random.uniform(key, (_rows(moves), s), state.sources.dtype)
    cand, dims, _ = _neighbour(u, state.sources, base, lower, upper, state.best_x, moves)
    c, aux = objective.partial(cand, dims, state.aux)
    c = _clean(c)
    better = c < state.costs
    state = state._replace(
        sources=jnp.where(better[:, None], cand, state.sources),
        costs=jnp.where(better, c, state.costs),
        aux=_where(better, aux, state.aux),
        trials=jnp.where(better, 0, state.trials + 1),
        evaluations=state.evaluations + s,
    )
    return _track_best(state)


def onlooker(state: ColonyState, key, objective, lower, upper,
             moves: Moves | None = None) -> ColonyState:
    """Onlooker phase: roulette (Eq. 5) on fitness (Eq. 4), Eq. (3) moves, greedy selection."""
    moves = Moves() if moves is None else moves
    objective = as_objective(objective)
    s = state.sources.shape[0]
    r = _rows(moves)
    u = jax.random.uniform(key, (r + 1, s), state.sources.dtype)
    choice = roulette(fitness(state.costs), u[r])
    cand, dims, _ = _neighbour(u[:r], state.sources, choice, lower, upper, state.best_x, moves)
    c, aux = objective.partial(cand, dims, _take(state.aux, choice))
    c = _clean(c)
    # Best candidate per chosen source (ties: lowest onlooker index).
    group_min = jax.ops.segment_min(c, choice, num_segments=s)
    is_min = c == group_min[choice]
    winner = jax.ops.segment_min(jnp.where(is_min, jnp.arange(s), s), choice, num_segments=s)
    has = winner < s
    w = jnp.minimum(winner, s - 1)
    better = has & (group_min < state.costs)
    tries = jax.ops.segment_sum(jnp.ones(s, jnp.int32), choice, num_segments=s)
    state = state._replace(
        sources=jnp.where(better[:, None], cand[w], state.sources),
        costs=jnp.where(better, group_min, state.costs),
        aux=_where(better, _take(aux, w), state.aux),
        trials=jnp.where(better, 0, state.trials + tries),
        evaluations=state.evaluations + s,
    )
    return _track_best(state)


def scout(state: ColonyState, key, objective, lower, upper, limit, sampler=None) -> ColonyState:
    """Scout phase (Eq. 6): abandon the most-tried source once its trials exceed ``limit``.

    Args:
      sampler: optional ``sampler(key, state) -> (D,)`` for the replacement source; default
        uniform in the bounds, Eq. (6).
    """
    objective = as_objective(objective)
    i = jnp.argmax(state.trials)
    fire = state.trials[i] > limit
    if sampler is None:
        u = jax.random.uniform(key, lower.shape, lower.dtype)
        new = lower + (upper - lower) * u  # Eq. (6)
    else:
        new = jnp.clip(sampler(key, state), lower, upper)
    c, aux = objective.full(new[None])
    c = _clean(c)
    mask = (jnp.arange(state.sources.shape[0]) == i) & fire
    state = state._replace(
        sources=jnp.where(mask[:, None], new[None], state.sources),
        costs=jnp.where(mask, c[0], state.costs),
        aux=_where(mask, jax.tree_util.tree_map(
            lambda a, b: jnp.broadcast_to(a, b.shape), aux, state.aux), state.aux),
        trials=jnp.where(mask, 0, state.trials),
        evaluations=state.evaluations + fire.astype(jnp.int32),
    )
    return _track_best(state)


def step(state: ColonyState, key, objective, lower, upper, limit, sampler=None,
         moves: Moves | None = None) -> ColonyState:
    """One ABC iteration: employed, onlooker, scout."""
    ke, ko, ks = jax.random.split(key, 3)
    state = employed(state, ke, objective, lower, upper, moves)
    state = onlooker(state, ko, objective, lower, upper, moves)
    return scout(state, ks, objective, lower, upper, limit, sampler)


def run(state: ColonyState, key, objective, lower, upper, *, iterations: int, limit,
        sampler=None, moves: Moves | None = None):
    """Runs ``iterations`` ABC steps with one ``lax.scan``.

    Returns:
      ``(final_state, history)`` where ``history (iterations,)`` is the best cost after each
      iteration.
    """
    objective = as_objective(objective)
    lower = jnp.asarray(lower)
    upper = jnp.asarray(upper)

    def body(st, k):
        st = step(st, k, objective, lower, upper, limit, sampler, moves)
        return st, st.best_cost

    return jax.lax.scan(body, state, jax.random.split(key, iterations))


class MinimizeResult(NamedTuple):
    x: jax.Array  # (D,) best source
    cost: jax.Array  # () its cost
    history: jax.Array  # (iterations,) best cost per iteration
    evaluations: jax.Array  # () int32
    state: ColonyState


def minimize(objective, lower, upper, key, *, num_sources: int = 32, iterations: int = 200,
             limit=None, x0=None, sampler=None, moves: Moves | None = None) -> MinimizeResult:
    """Minimises any objective over a box with the traditional ABC.

    Args:
      objective: ``f(x (S, D)) -> (S,)`` (vectorised over sources) or an :class:`Objective`.
      lower, upper: ``(D,)`` bounds.
      key: a JAX PRNG key.
      num_sources: colony size ``S`` (employed bees = onlookers = sources).
      iterations: number of ABC cycles.
      limit: trials before a source is abandoned; default ``S * D / 2``.
      x0: optional ``(S, D)`` initial sources; default Eq. (2).
      sampler: optional scout sampler ``sampler(key, state) -> (D,)``.
      moves: how bees perturb sources (:class:`Moves`); default the paper's Eq. (3).

    Returns:
      A :class:`MinimizeResult`.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxabc import colony
      >>> sphere = lambda x: jnp.sum((x - 1.0) ** 2, -1)
      >>> r = jax.jit(lambda k: colony.minimize(sphere, -5 * jnp.ones(3), 5 * jnp.ones(3), k,
      ...                                       iterations=300))(jax.random.key(0))
      >>> bool(r.cost < 1e-3)
      True
    """
    lower = jnp.asarray(lower, jnp.result_type(float))
    upper = jnp.asarray(upper, jnp.result_type(float))
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise ValueError(f"lower/upper: expected equal (D,) shapes, got {lower.shape}, "
                         f"{upper.shape}")
    if num_sources < 2:
        raise ValueError(f"num_sources: need at least 2 sources, got {num_sources}")
    if limit is None:
        limit = num_sources * lower.shape[0] // 2
    ki, kr = jax.random.split(key)
    state = init(ki, objective, lower, upper, num_sources, x0=x0)
    state, hist = run(state, kr, objective, lower, upper, iterations=iterations, limit=limit,
                      sampler=sampler, moves=moves)
    return MinimizeResult(state.best_x, state.best_cost, hist, state.evaluations, state)


# --------------------------------------------------------------------------------------------
# The colony as a strategy: init / ask / tell (the caller evaluates)
# --------------------------------------------------------------------------------------------


class ABCParams(NamedTuple):
    """The strategy's numbers (a pytree; traced, so they can be swept with ``vmap``)."""

    lower: jax.Array  # (D,) float, lower bounds
    upper: jax.Array  # (D,) float, upper bounds
    limit: jax.Array  # () int, trials before a source is abandoned (Eq. 6)
    guide: jax.Array  # () float, GABC step size ``C`` (used when ``ABC.guided``)


class Ask(NamedTuple):
    """Candidates that :meth:`ABC.ask` wants evaluated."""

    x: jax.Array  # (S, D) float, one move per bee, each from source `parent`
    parent: jax.Array  # (S,) int32, the source each candidate moved from
    dims: jax.Array  # (S,) int32, the first coordinate of the moved group
    scout: jax.Array  # (D,) float, the scout's fresh source (evaluate in full)


class Fitness(NamedTuple):
    """Evaluated candidates of an :class:`Ask`, for :meth:`ABC.tell`."""

    costs: jax.Array  # (S,) float, cost of `ask.x`
    aux: Any  # pytree with leading axis S (or None): the objective's cache for `ask.x`
    scout_cost: jax.Array  # () float, cost of `ask.scout`
    scout_aux: Any  # pytree, leading axis 1 (or None): the cache for `ask.scout`


def evaluate(objective, ask: Ask, state: ColonyState, *, scout: bool = True) -> Fitness:
    """Evaluates an :class:`Ask`: moves incrementally from their parents' caches (when the
    objective has a ``partial`` evaluator), the scout in full. ``scout=False`` skips the scout
    (for an employed round, where :meth:`ABC.tell` does not use it)."""
    objective = as_objective(objective)
    c, aux = objective.partial(ask.x, ask.dims, _take(state.aux, ask.parent))
    if not scout:
        return Fitness(c, aux, jnp.asarray(jnp.inf, c.dtype), None)
    sc, saux = objective.full(ask.scout[None])
    return Fitness(c, aux, sc[0], saux)


@dataclasses.dataclass(frozen=True)
class ABC:
    """The colony as an ask/tell strategy (evosax shape); the static settings live here.

    One ABC iteration is two ask/tell rounds: the employed bees (one Eq. 3 move per source),
    then the onlookers (roulette, Eq. 4-5) together with the scout (Eq. 6, at most one per
    iteration). ``state.phase`` says which round comes next. The caller evaluates the
    candidates, which lets an objective re-evaluate a move incrementally from its parent's
    cache (``Fitness.aux``); :func:`evaluate` does that for an :class:`Objective`.

    Semantics as :func:`step`, except that the scout's fresh source is drawn (by ``sampler``)
    before the onlookers move rather than after.

    Attributes:
      num_sources: ``S``.
      num_dims: ``D``.
      group: consecutive coordinates that move together (2: one 2-D waypoint).
      guided: add GABC's best-guided term with step size ``params.guide``.
      sampler: optional ``sampler(key, state, params) -> (D,)`` scout source; default uniform
        in the bounds.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxabc import colony
      >>> f = lambda x: jnp.sum((x - 1.0) ** 2, -1)
      >>> es = colony.ABC(num_sources=16, num_dims=3)
      >>> params = es.default_params(-5 * jnp.ones(3), 5 * jnp.ones(3))
      >>> def run(key):
      ...     k0, k1 = jax.random.split(key)
      ...     x0 = es.initial(k0, params)
      ...     state = es.init(k0, f(x0), x0, params)
      ...     def body(st, k):
      ...         ask = es.ask(k, st, params)
      ...         return es.tell(ask, colony.evaluate(f, ask, st), st, params), None
      ...     return jax.lax.scan(body, state, jax.random.split(k1, 400))[0]
      >>> bool(jax.jit(run)(jax.random.key(0)).best_cost < 1e-3)
      True
    """

    num_sources: int
    num_dims: int
    group: int = 1
    guided: bool = False
    sampler: Callable | None = None

    def __post_init__(self):
        for name, lo in (("num_sources", 2), ("num_dims", 1), ("group", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ValueError(f"ABC.{name}: expected an integer >= {lo}, got {v!r}")
        if self.num_dims % self.group:
            raise ValueError(f"ABC.group: {self.group} does not divide num_dims "
                             f"{self.num_dims}")

    @property
    def moves(self) -> Moves:
        return Moves(group=self.group, guide=1.0 if self.guided else 0.0)

    def default_params(self, lower, upper, *, limit=None, guide=1.5) -> ABCParams:
        """Bounds and numbers; ``limit`` defaults to ``S * D / 2``."""
        lower = jnp.asarray(lower, jnp.result_type(float))
        upper = jnp.asarray(upper, lower.dtype)
        if lower.shape != (self.num_dims,) or upper.shape != (self.num_dims,):
            raise ValueError(f"lower/upper: expected shape ({self.num_dims},), got "
                             f"{lower.shape}, {upper.shape}")
        limit = self.num_sources * self.num_dims // 2 if limit is None else limit
        return ABCParams(lower, upper, jnp.asarray(limit, jnp.int32),
                         jnp.asarray(guide, lower.dtype))

    def initial(self, key, params: ABCParams):
        """``(S, D)`` uniform sources in the bounds (Eq. 2), to evaluate and pass to
        :meth:`init`."""
        u = jax.random.uniform(key, (self.num_sources, self.num_dims), params.lower.dtype)
        return params.lower + (params.upper - params.lower) * u

    def init(self, key, costs, x, params: ABCParams, aux=None) -> ColonyState:
        """The colony of the evaluated sources ``x (S, D)`` with ``costs (S,)``."""
        del key
        x = jnp.clip(jnp.asarray(x, params.lower.dtype), params.lower, params.upper)
        aux = jnp.zeros(x.shape[:1], x.dtype) if aux is None else aux
        state = ColonyState(
            sources=x, costs=clean(costs), aux=aux,
            trials=jnp.zeros(x.shape[0], jnp.int32),
            best_x=x[0], best_cost=jnp.asarray(jnp.inf, x.dtype),
            evaluations=jnp.asarray(x.shape[0], jnp.int32),
            phase=jnp.asarray(0, jnp.int32))
        return _track_best(state)

    def ask(self, key, state: ColonyState, params: ABCParams) -> Ask:
        """Candidates of the next round: employed moves (phase 0) or onlooker moves and a
        scout source (phase 1)."""
        s = self.num_sources
        moves = Moves(group=self.group, guide=params.guide if self.guided else 0.0)
        r = _rows(moves)
        k_move, k_scout = jax.random.split(key)
        u = jax.random.uniform(k_move, (r + 1, s), state.sources.dtype)
        onlook = roulette(fitness(state.costs), u[r])
        parent = jnp.where(state.phase == 0, jnp.arange(s, dtype=jnp.int32), onlook)
        cand, dims, _ = _neighbour(u[:r], state.sources, parent, params.lower, params.upper,
                                   state.best_x, moves)
        if self.sampler is None:
            su = jax.random.uniform(k_scout, params.lower.shape, params.lower.dtype)
            new = params.lower + (params.upper - params.lower) * su  # Eq. (6)
        else:
            new = self.sampler(k_scout, state, params)
        return Ask(cand, parent, dims, jnp.clip(new, params.lower, params.upper))

    def tell(self, ask: Ask, fit: Fitness, state: ColonyState,
             params: ABCParams) -> ColonyState:
        """Greedy selection of the round's moves (the best move per source competes with it),
        then, after the onlooker round, the scout."""
        s = self.num_sources
        c = clean(fit.costs)
        aux = jnp.zeros(c.shape, state.sources.dtype) if fit.aux is None else fit.aux
        choice = ask.parent
        # Best candidate per parent (ties: lowest bee index). In the employed round every
        # source is the parent of exactly one move, which makes this the plain greedy step.
        group_min = jax.ops.segment_min(c, choice, num_segments=s)
        is_min = c == group_min[choice]
        winner = jax.ops.segment_min(jnp.where(is_min, jnp.arange(s), s), choice,
                                     num_segments=s)
        has = winner < s
        w = jnp.minimum(winner, s - 1)
        better = has & (group_min < state.costs)
        tries = jax.ops.segment_sum(jnp.ones(s, jnp.int32), choice, num_segments=s)
        state = state._replace(
            sources=jnp.where(better[:, None], ask.x[w], state.sources),
            costs=jnp.where(better, group_min, state.costs),
            aux=_where(better, _take(aux, w), state.aux),
            trials=jnp.where(better, 0, state.trials + tries),
            evaluations=state.evaluations + s,
        )
        state = _track_best(state)
        # Scout (Eq. 6), after the onlookers only.
        i = jnp.argmax(state.trials)
        fire = (state.phase == 1) & (state.trials[i] > params.limit)
        mask = (jnp.arange(s) == i) & fire
        sc = clean(fit.scout_cost)
        saux = (jax.tree_util.tree_map(lambda a: a[:1], state.aux) if fit.scout_aux is None
                else fit.scout_aux)
        state = state._replace(
            sources=jnp.where(mask[:, None], ask.scout[None], state.sources),
            costs=jnp.where(mask, sc, state.costs),
            aux=_where(mask, jax.tree_util.tree_map(
                lambda a, b: jnp.broadcast_to(a, b.shape), saux, state.aux), state.aux),
            trials=jnp.where(mask, 0, state.trials),
            evaluations=state.evaluations + fire.astype(jnp.int32),
            phase=1 - state.phase,
        )
        return _track_best(state)


def optimize(strategy: ABC, objective, state: ColonyState, key, params: ABCParams, *,
             iterations: int):
    """Runs ``iterations`` ABC iterations (two ask/tell rounds each) with one ``lax.scan``,
    from a ``state`` at phase 0 (as :meth:`ABC.init` gives).

    Returns:
      ``(final_state, history)``; ``history (iterations,)`` is the best cost after each.
    """
    objective = as_objective(objective)

    def body(st, k):
        # Round 0 is the employed bees, round 1 the onlookers and the scout (state.phase
        # alternates in step with this loop).
        for rnd, kk in enumerate(jax.random.split(k)):
            ask = strategy.ask(kk, st, params)
            st = strategy.tell(ask, evaluate(objective, ask, st, scout=rnd == 1), st, params)
        return st, st.best_cost

    return jax.lax.scan(body, state, jax.random.split(key, iterations))
