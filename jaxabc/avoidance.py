"""Executing a plan among moving obstacles: the paper's avoidance rules in a time-stepped,
vmappable simulation (§3.2.3, Eq. 11-16, Figs. 4-5).

The vehicle follows the planned path at ``scene.usv_speed`` through the water, with the
heading correction of :mod:`jaxabc.currents` (so the current changes its speed over ground),
while the movers move (:func:`jaxabc.movers.advance`). Every step, for each mover within the
safety distance, the rules look at

* the conflict point ``P`` of the mover's ray (Eq. 11) and the vehicle's line ``L_st`` to its
  local target (Eq. 8), Eq. (12);
* the times each party needs to reach ``P`` with acceleration, Eq. (13)-(16);
* whether the mover is to the side, ahead in the same direction, or ahead coming towards us,

and pick one action per step (highest priority first):

=========  ===============================================================================
code       rule
=========  ===============================================================================
0 keep     nothing within the safety distance, or the same speed as a mover ahead
1 slow     a crossing mover reaches ``P`` first (``t_obs < t_usv``): decelerate in advance
2 stop     a crossing mover reaches ``P`` first and is very close; or a slower mover ahead
           in the same direction with no room to pass (Fig. 5, case 2)
3 speed    the vehicle reaches ``P`` first (``t_usv < t_obs``), or a mover closes in from
           the side or behind: accelerate out of its way
4 aside    a slower mover ahead with room to pass (Fig. 5, case 3), or a mover coming
           head-on: step aside onto a parallel track, accelerating past
5 back     a mover coming head-on with no room to step aside: back off along the path
=========  ===============================================================================

Once no rule asks for it, the vehicle returns to its track and its nominal speed.

**Safety check.** Before a rule acts, its outcome is predicted over ``horizon``
(:func:`predicted_separation`): the vehicle holds the rule's action for ``commit`` and then takes
the best of a few escape manoeuvres (stop or back off, on the track or stepping aside; or run
ahead fast), at the acceleration and lateral-speed limits, inside the corridor around the path
that keeps the static margin. Constant-velocity movers are extrapolated; a random walker may turn
at any moment, so it may be anywhere within ``speed * t`` of where it is now (``worst_case``).
If the worst predicted separation after the rule falls below ``buffer``, the candidate action
(every speed - fast, nominal, slow, stop, back - on the track or stepping aside to either side)
that keeps ``buffer`` and makes the most progress acts instead, or, if none does, the one with
the largest predicted separation. The paper's rules use only the times to the conflict point,
which cannot see a mover that is already on the vehicle's line, a bend of the path ahead, or a
random walker that turns; the check covers all three.

**Corridor.** Stepping aside never leaves the static margin: for each arc length along the
path the largest clear offset to either side is tabulated once per path, and the vehicle's
lateral offset is kept inside it (where it narrows faster than the vehicle can move back to its
track, the vehicle waits while moving back).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance
from jaxabc import currents as _cur
from jaxabc import movers as _mov

RULES = ("keep", "slow", "stop", "speed", "aside", "back")
KEEP, SLOW, STOP, SPEED, ASIDE, BACK = range(6)
_PRIORITY = np.array([0, 2, 5, 1, 3, 4])  # by code: stop > back > aside > slow > speed > keep


class AvoidParams(NamedTuple):
    """Numbers of the avoidance rules (static)."""

    safe_distance: float = 2.0  # movers closer than this (cells) are considered
    stop_distance: float = 1.0  # a crossing mover this close and first at P: stop
    lane: float = 0.6  # extra half-width beyond the mover's radius of the vehicle's lane
    slow_factor: float = 0.4  # speed fraction when decelerating
    fast_factor: float = 1.5  # speed fraction when accelerating (through-water limit)
    accel: float = 2.0  # a_USV of Eq. (13), cells per unit time squared
    aside_offset: float = 0.9  # how far to step aside (cells)
    aside_speed: float = 0.8  # lateral speed while stepping aside / returning
    lookahead: float = 3.0  # local target of L_st: this far ahead along the path
    same_direction: float = 0.7  # cos of the angle for "same" / "opposite" direction
    horizon: float = 2.0  # time over which an action's closest approach is predicted
    commit: float = 0.3  # how long an action is held before an escape manoeuvre may follow
    buffer: float = 0.1  # predicted worst-case separation beyond a mover's radius that is safe
    samples: int = 13  # time samples of the prediction over the horizon
    worst_case: bool = True  # a random walker may be anywhere it can reach (else 5 headings)


class Rollout(NamedTuple):
    """One simulated execution (a pytree; vmapped rollouts carry a leading axis)."""

    usv: jax.Array  # (T, 2) vehicle positions after each step
    movers: jax.Array  # (T, M, 2) mover positions after each step (frozen after arrival)
    rule: jax.Array  # (T,) int32 rule that acted (see RULES)
    speed: jax.Array  # (T,) speed factor commanded (1 = nominal)
    reached: jax.Array  # () bool, arrived at the goal
    collided: jax.Array  # () bool, separation below a mover's radius at a step before arrival
    arrival_time: jax.Array  # () time of arrival (inf if not reached)
    min_separation: jax.Array  # () smallest vehicle-mover distance minus that mover's radius
    min_clearance: jax.Array  # () smallest clearance from the static obstacles


def _along(path, cum, sigma):
    """Point and unit tangent at arc length ``sigma`` of a polyline."""
    m = path.shape[0]
    i = jnp.clip(jnp.searchsorted(cum, sigma, side="right") - 1, 0, m - 2)
    seg = path[i + 1] - path[i]
    ln = jnp.maximum(cum[i + 1] - cum[i], 1e-9)
    t = jnp.clip((sigma - cum[i]) / ln, 0.0, 1.0)
    return path[i] + t * seg, seg / ln


def time_to_point(s, v, a):
    """Eq. (13)/(14): time to cover ``s`` from speed ``v`` with acceleration ``a`` (a=0 ok)."""
    # (sqrt(2as + v^2) - v) / a, rearranged so that it stays accurate as a -> 0 (and equals
    # s / v at a = 0) instead of cancelling catastrophically in float32.
    v = jnp.maximum(v, 1e-6)
    return 2 * s / (jnp.sqrt(jnp.maximum(2 * a * s + v * v, 0.0)) + v)


def conflict_point(p, e, m, vm):
    """Eq. (11)-(12): where the mover's ray ``m + beta * vm/|vm|`` meets the vehicle's line
    ``p + alpha * e`` (both ahead: ``alpha, beta >= 0``).

    Written with cross products instead of slopes (``tan theta_obs``, ``k_st``), which are
    undefined for vertical motion.

    Returns:
      ``(P, S_usv, S_obs, valid)``; Eq. (15)-(16) distances from each party to ``P``.
    """
    speed = jnp.sqrt(jnp.sum(vm * vm, -1))
    u = vm / jnp.maximum(speed, 1e-9)[..., None]

    def cross(a, b):
        return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

    rel = m - p
    den = cross(e, u)
    ok = jnp.abs(den) > 1e-6
    safe = jnp.where(ok, den, 1.0)
    alpha = cross(rel, u) / safe
    beta = cross(rel, e) / safe
    valid = ok & (alpha >= 0) & (beta >= 0) & (speed > 1e-6)
    pt = p + alpha[..., None] * e
    s_usv = jnp.sqrt(jnp.sum((p - pt) ** 2, -1))  # Eq. (16)
    s_obs = jnp.sqrt(jnp.sum((m - pt) ** 2, -1))  # Eq. (15)
    return pt, s_usv, s_obs, valid


def decide(p, e, v_usv, m, vm, radius, live, room_left, room_right, params: AvoidParams):
    """The rules for one step.

    Args:
      p, e: vehicle position and unit direction of travel.
      v_usv: its current speed over ground.
      m, vm, radius, live: ``(M, ...)`` mover positions, velocities, radii, mask.
      room_left, room_right: whether stepping aside to that side keeps the static margin.

    Returns:
      ``(rule, side)``: the rule code and, for ``aside``, +1 (left) or -1 (right).
    """
    rel = m - p
    d = jnp.sqrt(jnp.sum(rel * rel, -1))
    near = live & (d < params.safe_distance)
    vms = jnp.sqrt(jnp.sum(vm * vm, -1))
    ahead_dist = rel @ e
    lateral = rel[..., 0] * e[1] * -1 + rel[..., 1] * e[0]  # > 0: mover on the left
    ahead = ahead_dist > 0
    in_lane = jnp.abs(lateral) < radius + params.lane
    along = (vm @ e) / jnp.maximum(vms, 1e-9)
    same = ahead & in_lane & (along > params.same_direction) & (vms > 1e-6)
    head_on = ahead & in_lane & (along < -params.same_direction) & (vms > 1e-6)
    _, s_usv, s_obs, crossing = conflict_point(p, e, m, vm)
    t_usv = time_to_point(s_usv, v_usv, params.accel)  # Eq. (13)
    t_obs = time_to_point(s_obs, vms, 0.0)  # Eq. (14), movers do not accelerate
    closing = jnp.sum(vm * -rel, -1) > 0  # mover moves towards the vehicle
    side = jnp.where(lateral > 0, -1.0, 1.0)  # away from the mover

    room_away = jnp.where(side > 0, room_left, room_right)
    v_along = vms * along
    faster = v_usv > v_along + 0.05
    rule = jnp.full(m.shape[:1], KEEP, jnp.int32)
    # Same direction ahead (Fig. 5): equal speed -> keep; faster -> pass if room, else stop.
    rule = jnp.where(same & faster, jnp.where(room_away, ASIDE, STOP), rule)
    # Head-on: step aside, or back off when boxed in.
    rule = jnp.where(head_on, jnp.where(room_away, ASIDE, BACK), rule)
    # Crossing from the left or right (Fig. 4).
    obs_first = t_obs < t_usv
    cross_rule = jnp.where(obs_first, jnp.where(d < params.stop_distance, STOP, SLOW), SPEED)
    rule = jnp.where(~same & ~head_on & crossing & ahead, cross_rule, rule)
    # A mover closing in from the side or from behind: get out of its way.
    rule = jnp.where(~same & ~head_on & ~(crossing & ahead) & closing, SPEED, rule)
    rule = jnp.where(near, rule, KEEP)
    pr = jnp.where(near, jnp.asarray(_PRIORITY)[rule], -1)
    worst = jnp.argmax(pr)
    chosen = jnp.where(jnp.any(near), rule[worst], KEEP)
    return chosen, side[worst]


# Candidate actions for the safety check: (rule code, speed factor, lateral side): every speed
# (fast, nominal, slow, stop, back) with the vehicle returning to its track or stepping aside to
# either side.
def _actions(params: AvoidParams):
    f, sl = params.fast_factor, params.slow_factor
    acts = [(KEEP, 1.0, 0.0), (SLOW, sl, 0.0), (STOP, 0.0, 0.0), (SPEED, f, 0.0),
            (BACK, -0.5, 0.0)]
    for side in (1.0, -1.0):
        acts += [(ASIDE, f, side), (ASIDE, 1.0, side), (ASIDE, sl, side), (ASIDE, 0.0, side),
                 (BACK, -0.5, side)]
    codes, ks, sides = (np.array(c) for c in zip(*acts, strict=True))
    return codes.astype(np.int32), ks.astype(np.float32), sides.astype(np.float32)


def _action_factor(code, params: AvoidParams):
    return jnp.select([code == SLOW, code == STOP, code == SPEED, code == ASIDE, code == BACK],
                      [params.slow_factor, 0.0, params.fast_factor, params.fast_factor, -0.5],
                      1.0)


def _fallbacks(params: AvoidParams):
    """Indices into :func:`_actions` of the escape manoeuvres the prediction may switch to
    after an action's commitment time: stop or back off (on the track or stepping aside),
    and run ahead fast (on the track or stepping aside)."""
    _, ks, _ = _actions(params)
    return np.nonzero((ks <= 0.0) | (ks >= params.fast_factor))[0]


def predicted_separation(track, sigma, offset, k_now, s_nom, v0, m, vm, radius, live, walk,
                         speed, params: AvoidParams):
    """Worst predicted approach (minus radius) of each candidate action over the horizon.

    Each candidate action is held for ``commit`` time and then followed by the best of the
    escape manoeuvres of :func:`_fallbacks` for the rest of the ``horizon``: an action counts as
    safe when *some* way out remains after it, not only when it is safe to hold forever. The
    vehicle is extrapolated *along its path* (``track(sigma, offset) -> (x, y)``, arrays of any
    shape) with the speed factors reached at the acceleration limit, stepping aside at
    ``aside_speed`` up to ``aside_offset`` (or drifting back to the track). Constant-velocity
    movers are extrapolated. A random walker turns at random times, so with ``worst_case`` it
    may be anywhere within ``speed * t`` of where it is now (a disc that grows with time);
    otherwise it keeps its heading or turns now to one of the four compass directions and the
    closest of those five futures counts. Between two time samples the separation is bounded
    from below by the two sampled values and how far both parties can move in between, so a fast
    pass between samples is not missed.

    Returns:
      ``(A,)`` separations for the actions of :func:`_actions`.
    """
    _, ks, sides = _actions(params)
    fb = _fallbacks(params)
    n_a, n_f, n_tau = ks.shape[0], fb.shape[0], params.samples
    dt = params.horizon / (n_tau - 1)
    tau = dt * jnp.arange(n_tau)
    rate = params.accel / jnp.maximum(v0, 1e-6)  # of the speed factor, per unit time
    # Speed factor and lateral offset per time sample, action and fallback: rate-limited
    # towards the action's values until ``commit``, then towards the fallback's.
    tc = jnp.minimum(tau, params.commit)[:, None]  # (n_tau, 1)
    t2 = jnp.maximum(tau - params.commit, 0.0)[:, None]

    def ramp(x0, first, then, r):
        xc = x0 + jnp.clip(first - x0, -r * tc, r * tc)
        return xc + jnp.clip(then - xc, -r * t2, r * t2)

    # (action, fallback) pairs flattened onto the last axis (long trailing axes vectorise).
    ka, kf = np.repeat(ks, n_f), np.tile(ks[fb], n_a)
    sa, sf = np.repeat(sides, n_f), np.tile(sides[fb], n_a)
    k = ramp(k_now, ka, kf, rate)  # (n_tau, A * F)
    off = ramp(offset, params.aside_offset * sa, params.aside_offset * sf, params.aside_speed)
    dist = jnp.concatenate([jnp.zeros((1, n_a * n_f)),
                            jnp.cumsum(0.5 * (k[1:] + k[:-1]) * s_nom * dt, 0)], 0)
    qx, qy = track(sigma + dist, off)  # (n_tau, A * F) each
    # Movers' hypotheses on a middle axis: (M * H, 1); x and y kept apart.
    if params.worst_case:
        hx = jnp.where(walk, 0.0, vm[:, 0])  # (M,)
        hy = jnp.where(walk, 0.0, vm[:, 1])
        grow = jnp.where(walk, speed, 0.0)
        mx, my, rad, ok = m[:, 0], m[:, 1], radius, live
    else:
        cx = jnp.array([1.0, 0.0, -1.0, 0.0])
        cy = jnp.array([0.0, 1.0, 0.0, -1.0])
        hx = jnp.concatenate([vm[:, :1], cx[None] * speed[:, None]], 1)  # (M, 5)
        hy = jnp.concatenate([vm[:, 1:], cy[None] * speed[:, None]], 1)
        hx = jnp.where(walk[:, None], hx, vm[:, :1]).reshape(-1)
        hy = jnp.where(walk[:, None], hy, vm[:, 1:]).reshape(-1)
        grow = jnp.zeros(hx.shape)

        def rep(a):
            return jnp.repeat(a, 5)

        mx, my, rad, ok = rep(m[:, 0]), rep(m[:, 1]), rep(radius), rep(live)
    col = (slice(None), None)  # (M*H,) -> (M*H, 1)
    t3 = tau[:, None, None]
    dx = qx[:, None] - (mx[col] + t3 * hx[col])
    dy = qy[:, None] - (my[col] + t3 * hy[col])
    sep = jnp.sqrt(dx * dx + dy * dy) - rad[col] - t3 * grow[col]  # (n_tau, M*H, A*F)
    # Lower bound between samples: (s_i + s_{i+1} - |dq| - |dm|) / 2.
    ddx, ddy = jnp.diff(qx, axis=0), jnp.diff(qy, axis=0)
    dq = jnp.sqrt(ddx * ddx + ddy * ddy)[:, None]
    dm = dt * (jnp.sqrt(hx * hx + hy * hy) + grow)[col]
    between = 0.5 * (sep[1:] + sep[:-1] - dq - dm)
    sep = jnp.minimum(jnp.min(sep, 0), jnp.min(between, 0))  # (M*H, A*F)
    sep = jnp.where(ok[col], sep, jnp.inf)
    worst = jnp.min(sep, 0).reshape(n_a, n_f)
    return jnp.max(worst, 1)


def decide_safe(p, e, s_nom, k_now, m, vm, radius, live, walk, speed, room_left, room_right,
                track, sigma, offset, v0, prev, params: AvoidParams):
    """The paper's rule, checked against the predicted closest approach.

    The rule of :func:`decide` acts if its predicted separation (with a way out after it,
    :func:`predicted_separation`) keeps ``buffer``. Otherwise, among the candidate actions
    that keep ``buffer``, the one that makes the most progress along the path acts (ties
    broken towards more separation, staying on the track, and the previous step's action, so
    the vehicle sticks to a manoeuvre instead of dithering); if none does, the one with the
    largest predicted separation. The code of the action taken is what the rollout records.

    Returns:
      ``(rule, speed_factor, side, action_index)``.
    """
    rule, side = decide(p, e, k_now * s_nom, m, vm, radius, live, room_left, room_right,
                        params)
    near = live & (jnp.sqrt(jnp.sum((m - p) ** 2, -1)) < params.safe_distance)
    sep = predicted_separation(track, sigma, offset, k_now, s_nom, v0, m, vm, radius, near,
                               walk, speed, params)
    codes, ks, sides = (jnp.asarray(a) for a in _actions(params))
    default_k = _action_factor(codes, params)
    match = (codes == rule) & (ks == default_k) & (sides == jnp.where(rule == ASIDE, side, 0.0))
    rule_idx = jnp.argmax(jnp.where(match, sep, -jnp.inf))
    safe = sep >= params.buffer
    is_prev = jnp.arange(codes.shape[0]) == prev
    score = jnp.where(
        safe,
        10.0 + ks + 0.3 * jnp.minimum(sep - params.buffer, 0.5) - 0.1 * jnp.abs(sides)
        + 0.2 * is_prev,
        sep + 0.02 * is_prev)
    best = jnp.argmax(score)
    ok = safe[rule_idx]
    return (jnp.where(ok, rule, codes[best]),
            jnp.where(ok, _action_factor(rule, params), ks[best]),
            jnp.where(ok, jnp.where(rule == ASIDE, side, 0.0), sides[best]),
            jnp.where(ok, rule_idx, best))


_CHUNK = 50  # simulation steps between checks for arrival


class _State(NamedTuple):
    sigma: jax.Array  # () arc length along the path
    offset: jax.Array  # () lateral offset (left positive)
    k: jax.Array  # () speed factor
    pos: jax.Array  # (M, 2) movers
    vel: jax.Array  # (M, 2)
    t: jax.Array  # () time
    arrived: jax.Array  # () time of arrival or inf
    prev: jax.Array  # () int32 index of the last candidate action taken


def simulate(scene, result, *, key, dt: float = 0.1, steps: int | None = None,
             rules: bool = True, params: AvoidParams | None = None) -> Rollout:
    """Simulates the vehicle following a planned path among the scene's movers.

    Args:
      scene: an unbatched :class:`jaxabc.Scene` (its movers, current and speed).
      result: a :class:`jaxabc.Result` (its ``path``) or a path array ``(M, 2)``.
      key: PRNG key for the movers' random walk; ``jax.vmap`` over keys for Monte Carlo.
      dt: time step.
      steps: number of steps (static); default ``4 (H + W) / dt``, enough for a vehicle of
        unit speed to cross the map twice.
      rules: apply the avoidance rules (``False``: follow the path blindly).
      params: :class:`AvoidParams`.

    The mission ends when the vehicle arrives: from then on nothing moves, and the remaining
    rows of the trajectories repeat the final state. Steps run in chunks of 50 and stop after
    the chunk of arrival, so a single rollout costs what its mission takes, and a vmapped
    batch what its slowest rollout takes.

    Returns:
      A :class:`Rollout`.
    """
    params = AvoidParams() if params is None else params
    if params.samples < 2 or not params.horizon > 0:
        raise ValueError(f"params: need samples >= 2 and horizon > 0, got samples="
                         f"{params.samples}, horizon={params.horizon}")
    path = result.path if hasattr(result, "path") else jnp.asarray(result)
    h, w = scene.grid.shape[-2:]
    if steps is None:
        steps = int(round(4 * (h + w) / dt))
    if int(steps) < 1:
        raise ValueError(f"steps: must be >= 1, got {steps!r}")
    steps = int(steps)
    padded = clearance.pad_blocked(scene.grid)
    seg = jnp.sqrt(jnp.sum(jnp.diff(path, axis=0) ** 2, -1))
    cum = jnp.concatenate([jnp.zeros(1, seg.dtype), jnp.cumsum(seg)])
    total = cum[-1]
    mv = scene.movers
    v0 = scene.usv_speed

    def clear_at(q):
        return clearance.point_clearance(q, padded, h, w)

    # The corridor around the path: at each of n_s arc lengths, how far the vehicle may step
    # to the left / right with every offset in between keeping the static margin. Computed
    # once per path (it does not depend on the key, so vmapped rollouts share it).
    n_s = 20 * (h + w)
    levels = jnp.linspace(0.0, params.aside_offset, 10)[1:]
    sig_grid = jnp.linspace(0.0, total, n_s)
    g_base, g_e = jax.vmap(lambda sg: _along(path, cum, sg))(sig_grid)
    g_n = jnp.stack([-g_e[:, 1], g_e[:, 0]], -1)
    lr = jnp.array([1.0, -1.0])
    pts = (g_base[:, None, None] + (lr[:, None] * levels[None])[None, :, :, None]
           * g_n[:, None, None])  # (n_s, 2, L, 2)
    clear_run = jnp.cumprod(clear_at(pts) >= scene.margin, -1)
    room_tab = jnp.sum(clear_run, -1) * (levels[0])  # (n_s, 2): room left, room right

    # Per column (x/y, left/right) so that lookups with many indices stay vectorised.
    room_l, room_r = room_tab[:, 0], room_tab[:, 1]
    gx, gy, nx, ny = g_base[:, 0], g_base[:, 1], g_n[:, 0], g_n[:, 1]

    def sample(sig):
        """Corridor samples around arc length ``sig`` (any shape): ``(i0, i1, fraction)``."""
        x = jnp.clip(sig / jnp.maximum(total, 1e-9), 0.0, 1.0) * (n_s - 1)
        i0 = jnp.floor(x).astype(jnp.int32)
        return i0, jnp.minimum(i0 + 1, n_s - 1), x - i0

    def room(sig):
        """Room ``(left, right)`` at ``sig``: the narrower of the two samples around it."""
        i0, i1, _ = sample(sig)
        return jnp.minimum(room_l[i0], room_l[i1]), jnp.minimum(room_r[i0], room_r[i1])

    def clip_off(sig, off):
        """``off`` kept inside the corridor at ``sig``."""
        left, right = room(sig)
        return jnp.clip(off, -right, left)

    def track(sig, off):
        """Predicted position ``(x, y)`` at arc length ``sig`` and lateral offset ``off`` (any
        shape), interpolated on the corridor's samples and kept inside the corridor."""
        i0, i1, f = sample(sig)
        o = clip_off(sig, off)
        return (gx[i0] + f * (gx[i1] - gx[i0]) + o * nx[i0],
                gy[i0] + f * (gy[i1] - gy[i0]) + o * ny[i0])

    def body(st: _State, k):
        pos, vel = _mov.advance(st.pos, st.vel, mv, k, dt, padded, h, w)
        base, e = _along(path, cum, st.sigma)
        n = jnp.stack([-e[1], e[0]])
        p = base + st.offset * n
        c = _cur.current_at(p, scene.current)
        s_nom, _, _ = _cur.motion(e, c, v0)
        s_nom = jnp.where(jnp.isfinite(s_nom), jnp.maximum(s_nom, 0.0), 0.0)
        s_fast, _, _ = _cur.motion(e, c, params.fast_factor * v0)
        s_fast = jnp.where(jnp.isfinite(s_fast), jnp.maximum(s_fast, s_nom), s_nom)
        arrived = jnp.isfinite(st.arrived)
        if rules and mv.pos.shape[0] > 0:
            left, right = room(st.sigma)
            full = params.aside_offset - 1e-3

            rule, target, side, act = decide_safe(
                p, e, s_nom, st.k, pos, vel, mv.radius, mv.mask, mv.walk, mv.speed,
                left >= full, right >= full, track, st.sigma, st.offset, v0,
                st.prev, params)
        else:
            rule, target, side = jnp.asarray(KEEP), jnp.asarray(1.0), jnp.asarray(0.0)
            act = jnp.asarray(0)
        rule = jnp.where(arrived, KEEP, rule)
        target = jnp.where(arrived, 1.0, target)
        dk = params.accel * dt / jnp.maximum(v0, 1e-6)
        k_new = st.k + jnp.clip(target - st.k, -dk, dk)
        # Lateral motion: step aside, or drift back to the track; never into the margin.
        lat_target = side * params.aside_offset
        step = params.aside_speed * dt
        off_new = st.offset + jnp.clip(lat_target - st.offset, -step, step)
        speed_ground = jnp.where(k_new > 1.0, s_nom + (k_new - 1.0) / (params.fast_factor - 1.0)
                                 * (s_fast - s_nom), k_new * s_nom)
        sigma_new = jnp.clip(st.sigma + speed_ground * dt, 0.0, total)
        back = st.offset - jnp.clip(st.offset, -step, step)  # one step towards the track
        # Stay inside the corridor; where it narrows faster than the vehicle can move back
        # towards its track, wait there while moving back.
        off_in = clip_off(sigma_new, off_new)
        squeezed = jnp.abs(off_in - st.offset) > step + 1e-6
        sigma_new = jnp.where(squeezed, st.sigma, sigma_new)
        off_new = jnp.where(squeezed, back, off_in)
        # Off the track, keep the static margin: if the offset position is not clear, move
        # back towards the track instead (no jumps), and if even that is not clear, hold the
        # position along the track while returning.

        def pos_at(sig, off):
            b, ee = _along(path, cum, sig)
            return b + off * jnp.stack([-ee[1], ee[0]])

        ok1 = clear_at(pos_at(sigma_new, off_new)) >= scene.margin
        ok2 = clear_at(pos_at(sigma_new, back)) >= scene.margin
        off_new = jnp.where(ok1, off_new, back)
        sigma_new = jnp.where(ok1 | ok2, sigma_new, st.sigma)
        sigma_new = jnp.where(arrived, total, sigma_new)
        base_new, e_new = _along(path, cum, sigma_new)
        n_new = jnp.stack([-e_new[1], e_new[0]])
        t_new = st.t + dt
        done = (sigma_new >= total - 1e-4) & (jnp.abs(off_new) < 1e-3)
        arrived_t = jnp.where(arrived, st.arrived, jnp.where(done, t_new, jnp.inf))
        q = base_new + off_new * n_new
        q = jnp.where(jnp.isfinite(arrived_t), path[-1], q)
        new = _State(sigma_new, off_new, k_new, pos, vel, t_new, arrived_t,
                     act.astype(jnp.int32))
        # The mission is over once the vehicle has arrived: everything stays as it was.
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(arrived, a, b), st, new)
        return new, (q, jnp.where(arrived, st.pos, pos),
                     jnp.where(arrived, KEEP, rule).astype(jnp.int32),
                     jnp.where(arrived, st.k, k_new))

    init = _State(jnp.asarray(0.0, path.dtype), jnp.asarray(0.0, path.dtype),
                  jnp.asarray(1.0, path.dtype), mv.pos, mv.vel, jnp.asarray(0.0, path.dtype),
                  jnp.asarray(jnp.inf, path.dtype), jnp.asarray(0, jnp.int32))
    # Steps run in chunks, and stop after the chunk in which the vehicle arrives (vmapped,
    # once every rollout has arrived); the rows not simulated hold the frozen final state,
    # exactly what further steps would have produced.
    chunk = min(_CHUNK, steps)
    n_chunks = -(-steps // chunk)
    keys = jax.random.split(key, steps)
    keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], n_chunks * chunk - steps, 0)])
    m_count = mv.pos.shape[0]
    bufs = (jnp.zeros((n_chunks * chunk, 2), path.dtype),
            jnp.zeros((n_chunks * chunk, m_count, 2), path.dtype),
            jnp.zeros((n_chunks * chunk,), jnp.int32),
            jnp.zeros((n_chunks * chunk,), path.dtype))

    def more(carry):
        st, i, _ = carry
        return (i < n_chunks) & ~jnp.isfinite(st.arrived)

    def run_chunk(carry):
        st, i, bufs = carry
        st, outs = jax.lax.scan(body, st, jax.lax.dynamic_slice_in_dim(keys, i * chunk, chunk))
        bufs = tuple(jax.lax.dynamic_update_slice_in_dim(b, o, i * chunk, 0)
                     for b, o in zip(bufs, outs, strict=True))
        return st, i + 1, bufs

    final, done, (usv, mpos, rule, k) = jax.lax.while_loop(
        more, run_chunk, (init, jnp.asarray(0, jnp.int32), bufs))
    ran = jnp.arange(n_chunks * chunk) < done * chunk
    usv = jnp.where(ran[:, None], usv, path[-1])[:steps]
    mpos = jnp.where(ran[:, None, None], mpos, final.pos)[:steps]
    rule = jnp.where(ran, rule, KEEP)[:steps]
    k = jnp.where(ran, k, final.k)[:steps]
    # The mission ends on arrival: separations count up to and including that step.
    t_steps = dt * (jnp.arange(steps) + 1)
    underway = t_steps <= final.arrived + 0.5 * dt
    if mv.pos.shape[0] > 0:
        sep = jnp.sqrt(jnp.sum((usv[:, None, :] - mpos) ** 2, -1)) - mv.radius
        sep = jnp.where(mv.mask[None] & underway[:, None], sep, jnp.inf)
        min_sep = jnp.min(sep)
    else:
        min_sep = jnp.asarray(jnp.inf, path.dtype)
    return Rollout(
        usv=usv, movers=mpos, rule=rule, speed=k,
        reached=jnp.isfinite(final.arrived), collided=min_sep < 0,
        arrival_time=final.arrived, min_separation=min_sep,
        min_clearance=jnp.min(clear_at(usv)),
    )
