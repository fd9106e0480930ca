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
that keeps the static margin. Constant-velocity movers are extrapolated, except a trapped one
(:func:`jaxabc.movers.trapped`, :func:`shuttles`), predicted shuttling between the ends of its
short segment; a random walker may turn
at any moment, so it may be anywhere within ``speed * t`` of where it is now (``worst_case``;
along the four compass directions, so within ``|dx| + |dy| <= speed * t``, ``compass``).
If the worst predicted separation after the rule falls below ``buffer``, the candidate action
(every speed - fast, nominal, slow, stop, back - on the track or stepping aside to either side)
that keeps ``buffer`` and makes the most progress acts instead, or, if none does, the one with
the largest predicted separation, less :data:`W_CERTAIN` times its shortfall below ``buffer``
from the constant-velocity movers alone (their approach is certain, a walker's worst case only
possible). The paper's rules use only the times to the conflict point,
which cannot see a mover that is already on the vehicle's line, a bend of the path ahead, or a
random walker that turns; the check covers all three.

**Patience.** A vehicle that has made no progress along its path for ``patience`` while a
trapped mover (whose motion is known, to the step: it is held for a step at each turn) is near
stops listening to the paper's rule about the trapped movers, has to keep only
``patient_buffer`` from them (``buffer`` from every other mover), and predicts at
``patient_samples`` instants instead of ``samples``: a mover shuttling in the only passage
otherwise held it up for ever. It stays patient, its progress not counted, until no trapped
mover is near, so that it does not fall back to the coarser prediction and the larger buffer
half-way past.

**Corridor.** Stepping aside never leaves the static margin: for each arc length along the
path the largest clear offset to either side is tabulated once per path, and the vehicle's
position is kept inside it: the offset it steers for is clipped to the corridor, as the
prediction clips it. It steps aside along the path's normal smoothed over ``aside_offset`` of
arc length (``NORMAL_WINDOW``), so its position moves continuously round sharp bends.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance
from jaxabc import currents as _cur
from jaxabc import movers as _mov

RULES = ("keep", "slow", "stop", "speed", "aside", "back", "timed")
KEEP, SLOW, STOP, SPEED, ASIDE, BACK = range(6)
TIMED = 6  # a step of a timed pass of trapped movers (AvoidParams.timed_pass, jaxabc.hindsight)
_PRIORITY = np.array([0, 2, 5, 1, 3, 4])  # by code: stop > back > aside > slow > speed > keep
_FASTER = 0.05  # the vehicle counts as faster than a mover ahead by this much speed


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
    horizon: float = 3.0  # time over which an action's closest approach is predicted (3.0,
    #                       not 2.0, since a walker that closes in slowly on a vehicle waiting
    #                       stepped aside is then seen in time to back off; tuned on
    #                       TUNING_SEEDS, seeds 200-499 and the density-0.28 seeds 500-599)
    commit: float = 0.3  # how long an action is held before an escape manoeuvre may follow
    buffer: float = 0.1  # predicted worst-case separation beyond a mover's radius that is safe
    samples: int = 13  # time samples of the prediction over the horizon
    worst_case: bool = True  # a random walker may be anywhere it can reach (else 5 headings)
    back_factor: float = -1.0  # speed factor when backing off along the path (tuned on
    #                            TUNING_SEEDS: -0.5 let random walkers catch the vehicle)
    bounce: bool = False  # with worst_case: constant-velocity movers are predicted reversing
    #                       at obstacles as they do (default: straight on; on the tuning
    #                       scenes the exact prediction made the vehicle wait longer)
    bounce_step: float = 0.1  # time step of that prediction (and the shuttle_hold of a
    #                           prediction made outside a simulation)
    compass: bool = True  # with worst_case: a walker moves along the four compass directions,
    #                       so where it can be is a square turned 45 degrees (|dx| + |dy| <=
    #                       speed * t), not the disc of radius speed * t (False)
    patience: float = 3.0  # after this long without progress along the path (PROGRESS), with
    #                        a trapped mover near, the paper's rule no longer sees the trapped
    #                        movers: the prediction alone decides how to pass them (inf:
    #                        never) ...
    patient_buffer: float = 0.02  # ... keeping this much instead of buffer (their motion is
    #                               known: jaxabc.movers.trapped) ...
    patient_samples: int = 61  # ... and predicting at this many instants over the horizon
    #                            (0: samples). Between two instants the bound gives away up
    #                            to half of what both parties move, about 0.2 cells with 13
    #                            samples: more than a pass by a mover that all but fills a
    #                            passage leaves (tuning seeds 540 and 1113)
    shuttle_hold: float | None = None  # how long a trapped mover is predicted to be held
    #                            where it turns (jaxabc.movers.advance holds it for one step;
    #                            None: the simulation's dt, exact; bounce_step where no
    #                            simulation sets it)
    timed_pass: bool = False  # pass trapped movers by a table of the states that get by them
    #                           in time (jaxabc.hindsight.pass_table), computed once before
    #                           the rollouts; near random walkers the rules check the move,
    #                           and they act where the table has no good next state


class Rollout(NamedTuple):
    """One simulated execution (a pytree; vmapped rollouts carry a leading axis).

    Row ``i`` of the per-step fields is step ``i`` (time ``(i + 1) dt``): the movers have made
    step ``i``'s move (:func:`reset` makes step 0's, each :func:`step` the next one's at its
    end), the vehicle decided its action seeing them where ``movers[i]`` has them, and moved
    to ``usv[i]``. ``collided`` and ``min_separation`` compare ``usv[i]`` with ``movers[i]``,
    row by row (as :mod:`jaxabc.hindsight` does), so a check on the returned arrays gives the
    same answer.
    """

    usv: jax.Array  # (T, 2) vehicle positions after each step
    movers: jax.Array  # (T, M, 2) mover positions in each step (frozen after arrival)
    rule: jax.Array  # (T,) int32 rule in force during the step (see RULES)
    speed: jax.Array  # (T,) speed factor reached after the step (1 = nominal), rate-limited
    #                   towards the action's factor at the acceleration limit
    reached: jax.Array  # () bool, ended within GOAL_TOLERANCE of scene.goal
    collided: jax.Array  # () bool, separation below a mover's radius at a step up to arrival
    arrival_time: jax.Array  # () time of arrival (inf if not reached)
    min_separation: jax.Array  # () smallest vehicle-mover distance minus that mover's radius
    min_clearance: jax.Array  # () smallest clearance from the static obstacles (capped at 2)


GOAL_TOLERANCE = 1e-3  # cells: a path must end this close to scene.goal; reached = this close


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
    faster = v_usv > v_along + _FASTER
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
    bk = params.back_factor
    acts = [(KEEP, 1.0, 0.0), (SLOW, sl, 0.0), (STOP, 0.0, 0.0), (SPEED, f, 0.0),
            (BACK, bk, 0.0)]
    for side in (1.0, -1.0):
        acts += [(ASIDE, f, side), (ASIDE, 1.0, side), (ASIDE, sl, side), (ASIDE, 0.0, side),
                 (BACK, bk, side)]
    codes, ks, sides = (np.array(c) for c in zip(*acts, strict=True))
    return codes.astype(np.int32), ks.astype(np.float32), sides.astype(np.float32)


def _action_factor(code, params: AvoidParams):
    return jnp.select([code == SLOW, code == STOP, code == SPEED, code == ASIDE, code == BACK],
                      [params.slow_factor, 0.0, params.fast_factor, params.fast_factor,
                       params.back_factor],
                      1.0)


def _fallbacks(params: AvoidParams):
    """Indices into :func:`_actions` of the escape manoeuvres the prediction may switch to
    after an action's commitment time: stop or back off (on the track or stepping aside),
    and run ahead fast (on the track or stepping aside)."""
    _, ks, _ = _actions(params)
    return np.nonzero((ks <= 0.0) | (ks >= params.fast_factor))[0]


class Vehicle(NamedTuple):
    """The vehicle as the rules see it at one step."""

    p: jax.Array  # (2,) position
    e: jax.Array  # (2,) unit direction of the path at its arc length
    s_nom: jax.Array  # () nominal speed over ground along e (the current included)
    k: jax.Array  # () speed factor now (1 = nominal)
    sigma: jax.Array  # () arc length along the path
    offset: jax.Array  # () lateral offset steered for, left positive (p: clipped to the corridor)
    v0: jax.Array  # () through-water speed of the vehicle


class MoverView(NamedTuple):
    """The movers as the rules see them at one step (``(M,)``-leading arrays)."""

    pos: jax.Array  # (M, 2) positions
    vel: jax.Array  # (M, 2) velocities
    radius: jax.Array  # (M,) disc radii
    live: jax.Array  # (M,) bool, the ones that count
    walk: jax.Array  # (M,) bool, random walkers (may turn at any moment)
    speed: jax.Array  # (M,) random-walk speeds
    # (M, 2, 2) the two ends of a trapped mover's segment (jaxabc.movers.trapped: it shuttles
    # between them for ever), NaN for the other movers; None: no mover is known trapped
    shuttle: jax.Array | None = None


def separations(track, vehicle: Vehicle, movers: MoverView, params: AvoidParams):
    """Worst predicted approach (minus radius) of each candidate action over the horizon.

    Each candidate action is held for ``commit`` time and then followed by the best of the
    escape manoeuvres of :func:`_fallbacks` for the rest of the ``horizon``: an action counts as
    safe when *some* way out remains after it, not only when it is safe to hold forever. The
    vehicle is extrapolated *along its path* (a :class:`Corridor`, or any
    ``track(sigma, offset) -> (x, y)`` on arrays of one shape) with the speed factors reached
    at the acceleration limit, stepping aside at
    ``aside_speed`` up to ``aside_offset`` (or drifting back to the track). Constant-velocity
    movers are extrapolated. A random walker turns at random times, so with ``worst_case`` it
    may be anywhere within ``speed * t`` of where it is now (a disc that grows with time);
    otherwise it keeps its heading or turns now to one of the four compass directions and the
    closest of those five futures counts. Between two time samples the separation is bounded
    from below by the two sampled values and how far both parties can move in between, so a fast
    pass between samples is not missed. Only the vehicle's ``sigma, offset, k, s_nom, v0`` and
    the movers' fields are read.

    Returns:
      ``(A,)`` separations for the actions of :func:`_actions` (``inf`` with no live mover).
    """
    tau_np, tau, qx, qy, reduce = _tracks(track, vehicle, params)
    return reduce(_approach(qx, qy, tau_np, tau, track, movers, params))


def _split_separations(track, vehicle: Vehicle, movers: MoverView, params: AvoidParams,
                       patient=False, index=None):
    """``(separations, the same over the constant-velocity movers alone)``, from one
    prediction: each action's best way out from all the movers, and from the
    constant-velocity ones on their own. A ``patient`` vehicle (:func:`_patient`) has to keep
    only ``patient_buffer`` from the trapped movers, so their separation counts ``buffer -
    patient_buffer`` more (per mover, before the best way out is taken). With ``index`` (as
    :func:`separation_of`) two ``()`` values for that action alone."""
    tau_np, tau, qx, qy, reduce = _tracks(track, vehicle, params, index)
    bonus = None
    if movers.shuttle is not None:
        trapped = _shuttling(movers.shuttle) & ~movers.walk
        bonus = jnp.where(trapped & patient, params.buffer - params.patient_buffer, 0.0)
    got = _approach(qx, qy, tau_np, tau, track, movers, params, groups=(None, ~movers.walk),
                    bonus=bonus)
    return tuple(reduce(g) if index is None else reduce(g)[0] for g in got)


def separation_of(track, vehicle: Vehicle, movers: MoverView, index, params: AvoidParams):
    """Entry ``index`` (an index into :func:`_actions`, traced) of :func:`separations`,
    computed for that one action alone (about ``1 / A`` of the work; the same arithmetic, so
    the same value up to floating-point noise).

    Returns:
      ``()`` the worst predicted approach of that action (``inf`` with no live mover).
    """
    tau_np, tau, qx, qy, reduce = _tracks(track, vehicle, params, index)
    return reduce(_approach(qx, qy, tau_np, tau, track, movers, params))[0]


def _tracks(track, vehicle: Vehicle, params: AvoidParams, index=None, action=None):
    """The vehicle's predicted positions for :func:`separations`: every (action, fallback)
    pair, or with ``index`` (into :func:`_actions`, traced) that action's fallbacks alone, or
    with ``action`` (``(speed factor, side)``, traced) those of that action.

    The distance along the path depends only on the action's speed factor (few distinct
    values) and the fallback's (three), the lateral offset only on the action's side (three)
    and the fallback's (three); the positions are computed on the grid of those four (the path
    looked up once per distinct distance, the rest by broadcasting), which holds every pair.

    Returns:
      ``(tau_np, tau, qx, qy, reduce)``: the sample times (NumPy and ``(n_tau,)``), the
      positions on the grid, each ``(n_tau, G)``, and ``reduce``, which maps a ``(G,)`` worst
      approach per grid point to the ``(A,)`` worst over each action's fallbacks (``(1,)``
      for one action).
    """
    sigma, offset, k_now, s_nom, v0 = (vehicle.sigma, vehicle.offset, vehicle.k, vehicle.s_nom,
                                       vehicle.v0)
    _, ks, sides = _actions(params)
    fb = _fallbacks(params)
    n_tau = params.samples
    dt = params.horizon / (n_tau - 1)
    tau_np = dt * np.arange(n_tau)
    tau = jnp.asarray(tau_np, jnp.float32)
    rate = params.accel / jnp.maximum(v0, 1e-6)  # of the speed factor, per unit time
    # Speed factor and lateral offset per time sample, action and fallback: rate-limited
    # towards the action's values until ``commit``, then towards the fallback's.
    tc = jnp.minimum(tau, params.commit)[:, None, None]  # (n_tau, 1, 1)
    t2 = jnp.maximum(tau - params.commit, 0.0)[:, None, None]

    def ramp(x0, first, then, r):
        xc = x0 + jnp.clip(first - x0, -r * tc, r * tc)
        return xc + jnp.clip(then - xc, -r * t2, r * t2)

    kf, kf_idx = np.unique(ks[fb], return_inverse=True)
    sf, sf_idx = np.unique(sides[fb], return_inverse=True)
    if action is not None:  # one action of any speed factor and side
        ka, ka_idx = jnp.reshape(action[0], (1,)), np.zeros(1, np.int64)
        sa, sa_idx = jnp.reshape(action[1], (1,)), np.zeros(1, np.int64)
    elif index is not None:  # one action: a single speed factor and side
        ka, ka_idx = jnp.asarray(ks)[index][None], np.zeros(1, np.int64)
        sa, sa_idx = jnp.asarray(sides)[index][None], np.zeros(1, np.int64)
    else:
        ka, ka_idx = np.unique(ks, return_inverse=True)
        sa, sa_idx = np.unique(sides, return_inverse=True)
    k = ramp(k_now, ka[:, None], kf[None, :], rate)  # (n_tau, speeds, fallback speeds)
    off = ramp(offset, params.aside_offset * sa[:, None], params.aside_offset * sf[None],
               params.aside_speed)  # (n_tau, sides, fallback sides)
    dist = jnp.concatenate([jnp.zeros((1,) + k.shape[1:]),
                            jnp.cumsum(0.5 * (k[1:] + k[:-1]) * s_nom * dt, 0)], 0)
    if isinstance(track, Corridor):
        qx, qy = track.track_product(sigma + dist, off)
    else:
        grid = (n_tau, k.shape[1], off.shape[1], k.shape[2], off.shape[2])
        qx, qy = track(jnp.broadcast_to((sigma + dist)[:, :, None, :, None], grid),
                       jnp.broadcast_to(off[:, None, :, None, :], grid))
    g = qx.shape[1:]  # (speeds, sides, fallback speeds, fallback sides)
    # Joined from slices along the first axis longer than 1: XLA then computes the positions
    # once instead of again in every use below (per mover, per sample pair).
    lead = next((n for n in g if n > 1), 1)
    qx, qy = (jnp.concatenate([a.reshape(n_tau, lead, -1)[:, i] for i in range(lead)], 1)
              for a in (qx, qy))
    ka_idx, sa_idx = ka_idx.reshape(-1), sa_idx.reshape(-1)
    kf_idx, sf_idx = kf_idx.reshape(-1), sf_idx.reshape(-1)
    every = len(set(zip(kf_idx.tolist(), sf_idx.tolist(), strict=True))) == g[2] * g[3]

    def reduce(w):
        if every:  # the fallbacks are the whole (speed, side) grid: the worst over it
            best = jnp.max(w.reshape(g[0] * g[1], g[2] * g[3]), 1)
            return _take(best, ka_idx * g[1] + sa_idx)
        pairs = ((ka_idx[:, None] * g[1] + sa_idx[:, None]) * g[2] + kf_idx[None]) * g[3]
        return jnp.max(w[pairs + sf_idx[None]], 1)

    return tau_np, tau, qx, qy, reduce


def _take(x, idx):
    """``x[idx]`` for a 1-d ``x`` and a static index array, as slices (see :func:`_expand`)."""
    return _expand(x[None], np.asarray(idx))[0]


def _approach(qx, qy, tau_np, tau, track, movers: MoverView, params: AvoidParams,
              groups=None, bonus=None):
    """Worst approach (minus radius) of the movers to the vehicle's predicted positions
    ``qx, qy`` (``(n_tau, P)``) over the samples and between them (:func:`separations`),
    each mover's plus its ``bonus`` (``(M,)``, default 0).

    Returns:
      ``(P,)`` (``inf`` with no live mover); with ``groups`` (a tuple of ``(M,)`` masks, None
      for all), a tuple of ``(P,)``: the worst approach of each group's movers.
    """
    m, vm, radius, live = movers.pos, movers.vel, movers.radius, movers.live
    walk, speed = movers.walk, movers.speed
    dt = params.horizon / (params.samples - 1)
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
    if (params.worst_case and params.bounce and isinstance(track, Corridor)
            and track.padded is not None):
        # Constant-velocity movers reverse at obstacles (jaxabc.movers.advance): their
        # predicted centres follow that motion, stepped at bounce_step and interpolated.
        bx, by = _bounce_centres(m, vm, radius, track.padded, tau_np, params.bounce_step)
        cxt = jnp.where(walk[None], m[None, :, 0], bx)[:, :, None]  # (n_tau, M, 1)
        cyt = jnp.where(walk[None], m[None, :, 1], by)[:, :, None]
    else:
        cxt = mx[col] + t3 * hx[col]
        cyt = my[col] + t3 * hy[col]
        if params.worst_case and movers.shuttle is not None:
            # A trapped mover turns back at the ends of its short segment within a few
            # steps: predicted moving on along its line, it seemed to clear a passage that it
            # was about to sweep again (collisions on the tuning scenes).
            sx, sy, on = _shuttle_centres(m, vm, movers.shuttle, tau, _hold(params))
            cxt = jnp.where(on[None, :, None], sx[:, :, None], cxt)
            cyt = jnp.where(on[None, :, None], sy[:, :, None], cyt)
    dx = qx[:, None] - cxt
    dy = qy[:, None] - cyt
    if params.worst_case and params.compass:
        sep = _diamond_distance(dx, dy, t3 * grow[col]) - rad[col]  # (n_tau, M*H, A*F)
    else:
        sep = jnp.sqrt(dx * dx + dy * dy) - rad[col] - t3 * grow[col]  # (n_tau, M*H, A*F)
    # Lower bound between samples: (s_i + s_{i+1} - |dq| - |dm|) / 2.
    ddx, ddy = jnp.diff(qx, axis=0), jnp.diff(qy, axis=0)
    dq = jnp.sqrt(ddx * ddx + ddy * ddy)[:, None]
    dm = dt * (jnp.sqrt(hx * hx + hy * hy) + grow)[col]
    between = 0.5 * (sep[1:] + sep[:-1] - dq - dm)
    sep = jnp.minimum(_lead_min(sep), _lead_min(between))  # (M*H, A*F)
    sep = jnp.where(ok[col], sep, jnp.inf)

    def per_hypothesis(a):  # (M,) -> (M * H, 1)
        return (a if params.worst_case else jnp.repeat(a, 5))[col]

    if bonus is not None:
        sep = sep + per_hypothesis(bonus)
    if groups is not None:
        return tuple(_lead_min(sep if g is None else jnp.where(per_hypothesis(g), sep, jnp.inf))
                     for g in groups)
    return _lead_min(sep)


def _hold(params: AvoidParams) -> float:
    """How long a trapped mover is predicted to be held where it turns:
    ``params.shuttle_hold``, or ``bounce_step`` where it is None (a simulation's
    :class:`Env` sets it to its ``dt``)."""
    return params.bounce_step if params.shuttle_hold is None else params.shuttle_hold


def _lead_min(x):
    """``jnp.min(x, 0)`` as a chain of elementwise minima: XLA on CPU fuses a reduction over
    the leading axis into the elementwise work that produces ``x`` and then runs it several
    times slower (not vectorised)."""
    return functools.reduce(jnp.minimum, [x[i] for i in range(x.shape[0])])


def _shuttling(ends):
    """``(M,)`` bool: the movers that :class:`MoverView`'s ``shuttle`` ends (``(M, 2, 2)``,
    NaN for the others) mark as trapped."""
    return jnp.all(jnp.isfinite(ends), (1, 2))


def _shuttle_centres(m, vm, ends, tau, hold=0.0):
    """Where trapped movers are at times ``tau`` (``(n,)``, from now) as they shuttle between
    the ends of their segments (``ends (M, 2, 2)``, NaN for movers that are not trapped) at
    their speed, from the mover's place and heading now. :func:`jaxabc.movers.advance` holds a
    mover for one step where it turns (it reverses instead of moving): ``hold``, the
    simulation's time step, is spent at each end (0: a triangle wave, which drifts by a step
    per turn).

    Returns:
      ``(x, y, trapped)``: ``(n, M)`` each, and ``(M,)`` bool.
    """
    a, b = ends[:, 0], ends[:, 1]
    on = _shuttling(ends)
    a = jnp.where(on[:, None], a, m)
    b = jnp.where(on[:, None], b, m)
    seg = b - a
    length = jnp.sqrt(jnp.sum(seg * seg, -1))
    e = seg / jnp.maximum(length, 1e-9)[:, None]
    s0 = jnp.clip(jnp.sum((m - a) * e, -1), 0.0, length)  # (M,) where it is on the segment
    v = jnp.sum(vm * e, -1)  # signed speed along the segment
    speed = jnp.maximum(jnp.abs(v), 1e-9)
    # Phase in time: a -> b over [0, T), held at b over [T, T + hold), b -> a, held at a.
    t_run = length / speed
    phase0 = jnp.where(v >= 0, s0 / speed, t_run + hold + (length - s0) / speed)
    u = jnp.mod(phase0[None] + tau[:, None], 2.0 * (t_run + hold)[None])  # (n, M)
    back = u - t_run[None] - hold
    s = jnp.where(u < t_run[None], u * speed[None],
                  jnp.where(back < 0.0, length[None],
                            jnp.clip(length[None] - back * speed[None], 0.0, length[None])))
    s = jnp.where(length[None] > 1e-6, s, 0.0)
    x = a[None, :, 0] + s * e[None, :, 0]
    y = a[None, :, 1] + s * e[None, :, 1]
    return x, y, on


def _bounce_centres(m, vm, radius, padded, tau, step):
    """Where movers at constant velocity are at times ``tau`` (``(n,)``, from 0) if they
    reverse as :func:`jaxabc.movers.advance` makes them (when the next position, ``step``
    later, would come within their radius of a blocked cell or the border).

    Returns:
      ``(x, y)``, each ``(n, M)``.
    """
    h, w = (int(s) - 2 * clearance.PAD for s in padded.shape)
    n = int(np.ceil(float(tau[-1]) / step - 1e-6)) if isinstance(tau, np.ndarray) else None
    if n is None:
        raise TypeError("tau: expected a NumPy array (static sample times)")

    def move(c, _):
        p, v = c
        nxt = p + v * step
        blocked = clearance.point_clearance(nxt, padded, h, w) < radius
        v = jnp.where(blocked[:, None], -v, v)
        p = jnp.where(blocked[:, None], p, nxt)
        return (p, v), p

    _, ps = jax.lax.scan(move, (m, vm), None, length=n)
    ps = jnp.concatenate([m[None], ps], 0)  # (n + 1, M, 2) at times 0, step, ...
    x = tau / step
    i0 = np.minimum(np.floor(x + 1e-6).astype(np.int64), n)
    i1 = np.minimum(i0 + 1, n)
    f = jnp.asarray(np.clip(x - i0, 0.0, 1.0), m.dtype)[:, None, None]
    q = ps[i0] + f * (ps[i1] - ps[i0])
    return q[..., 0], q[..., 1]


def _diamond_distance(dx, dy, reach):
    """Distance from the points ``(dx, dy)`` (relative to a centre) to the square
    ``|x| + |y| <= reach`` (where a walker moving in the four compass directions at a speed
    ``v`` can be after a time ``reach / v``); the Euclidean distance when ``reach = 0``."""
    a, b = jnp.abs(dx), jnp.abs(dy)
    lo, hi = jnp.minimum(a, b), jnp.maximum(a, b)
    # Past the corner on the long axis: distance to the corner; else to the edge.
    corner = jnp.sqrt(jnp.maximum(hi - reach, 0.0) ** 2 + lo * lo)
    edge = jnp.maximum(a + b - reach, 0.0) * (1.0 / math.sqrt(2.0))
    return jnp.where(hi - lo >= reach, corner, edge)


def predicted_separation(track, sigma, offset, k_now, s_nom, v0, m, vm, radius, live, walk,
                         speed, params: AvoidParams):
    """:func:`separations` with the vehicle's and movers' fields as positional arguments
    (kept for existing callers)."""
    return separations(track, Vehicle(None, None, s_nom, k_now, sigma, offset, v0),
                       MoverView(m, vm, radius, live, walk, speed), params)


# Scores of the candidate actions in :func:`choose`: a safe action always beats an unsafe one
# (SAFE_BONUS); among safe ones, speed first, then separation beyond the buffer (counted up to
# MARGIN_CAP), then staying on the track, then sticking to the previous action; among unsafe
# ones, the largest separation (sticking to the previous action breaks near-ties).
SAFE_BONUS = 10.0
# Among unsafe actions, the shortfall below ``buffer`` of the separation from the
# constant-velocity movers alone (whose motion is known, so the approach is certain) counts
# this many times more than the worst case over all: no action is safe from a random walker's
# worst case, but one that runs into a mover whose path is known is the worse choice (it
# drove vehicles into trapped movers on the tuning scenes).
W_CERTAIN = 10.0
W_MARGIN = 0.3
MARGIN_CAP = 0.5
W_SIDE = 0.1
ALLOW_BONUS = 5.0  # choose(allow=...): a preferred safe action beats any other safe one
W_STICK = 0.2
W_STICK_UNSAFE = 0.02


class Observation(NamedTuple):
    """What the vehicle sees at a step (the policy's input)."""

    vehicle: Vehicle
    movers: MoverView  # live = every unmasked mover
    room_left: jax.Array  # () bool, stepping aside fully to the left keeps the static margin
    room_right: jax.Array  # () bool, same to the right
    prev: jax.Array  # () int32 index into _actions of the previous step's action
    # () time since the vehicle last got PROGRESS further along the path than ever before,
    # progress made while it was patient not counted (step; None: not tracked, as if it had
    # just made progress)
    waited: jax.Array | None = None
    t: jax.Array | None = None  # () time since the start (None: not tracked)


class Action(NamedTuple):
    """What the policy commands for a step."""

    rule: jax.Array  # () int32 code recorded for the step (see RULES)
    target: jax.Array  # () speed factor to approach at the acceleration limit
    side: jax.Array  # () lateral target: +1 aside to the left, -1 to the right, 0 the track
    index: jax.Array  # () int32 index into _actions (-> Observation.prev of the next step)


def near_mask(obs: Observation, params: AvoidParams):
    """``(M,)`` live movers within the safety distance of the vehicle."""
    d = jnp.sqrt(jnp.sum((obs.movers.pos - obs.vehicle.p) ** 2, -1))
    return obs.movers.live & (d < params.safe_distance)


def _patient(mv: MoverView, p, params: AvoidParams, waited):
    """``()`` bool: the vehicle at ``p`` has ``waited`` (time without progress along the path,
    :class:`Observation`) longer than ``patience``, and a live trapped mover (``mv.shuttle``:
    its motion is known) is within ``safe_distance``. False when ``waited`` or ``mv.shuttle``
    is None. While it is patient its progress does not count (:func:`step`), so it stays
    patient until no trapped mover is near."""
    if waited is None or mv.shuttle is None:
        return jnp.asarray(False)
    d = jnp.sqrt(jnp.sum((mv.pos - p) ** 2, -1))
    trapped = mv.live & _shuttling(mv.shuttle) & (d < params.safe_distance)
    return (waited > params.patience) & jnp.any(trapped)


def _patient_params(env) -> AvoidParams | None:
    """The numbers a patient vehicle (:func:`_patient`) of ``env`` predicts with:
    ``patient_samples`` time samples instead of ``samples``; None when that is no other
    prediction (the same count, or ``patient_samples`` 0) or no vehicle can be patient (no
    trapped mover: ``env.shuttle`` is None)."""
    params = env.params
    n = params.patient_samples
    if n in (0, params.samples) or env.shuttle is None:
        return None
    return params._replace(samples=n)


def _is_patient(obs: Observation, params: AvoidParams):
    """``()`` bool: the vehicle of ``obs`` is patient (:func:`_patient`)."""
    return _patient(obs.movers, obs.vehicle.p, params, obs.waited)


def _rule_live(mv: MoverView, p, params: AvoidParams, patient=False):
    """The movers the paper's rule (:func:`decide`) reasons about, for a vehicle at ``p``: the
    live ones, less the trapped movers (``mv.shuttle``) more than ``stop_distance`` beyond
    their radius, and less every trapped mover when ``patient`` (:func:`_patient`). The
    rule's conflict point and times assume a mover that keeps its velocity; for one that
    turns back every few steps on a short segment it kept saying "stop" for ever although
    going on was predicted safe (tuning seed 689 at density 0.28: 88 % of rollouts timed
    out). Closer than that the rule counts them again: ignored there
    too, the vehicle ran into one on tuning seed 122 (approaching it at speed). But a vehicle
    that made no progress for a while was held up by the rule beside a trapped mover in a
    passage, backing off and stopping as it shuttled, while the prediction found a safe way
    past (tuning seed 1268: 94 % of rollouts timed out). The prediction always counts them."""
    if mv.shuttle is None:
        return mv.live
    far = jnp.sqrt(jnp.sum((mv.pos - p) ** 2, -1)) - mv.radius > params.stop_distance
    return mv.live & ~(_shuttling(mv.shuttle) & (far | patient))


def _paper_rule(obs: Observation, params: AvoidParams):
    """The paper's rule (:func:`decide`) for an observation, seeing the movers of
    :func:`_rule_live`, and whether the vehicle is patient (:func:`_patient`).

    Returns:
      ``(rule, side, patient)``.
    """
    veh, mv = obs.vehicle, obs.movers
    patient = _is_patient(obs, params)
    rule, side = decide(veh.p, veh.e, veh.k * veh.s_nom, mv.pos, mv.vel, mv.radius,
                        _rule_live(mv, veh.p, params, patient), obs.room_left,
                        obs.room_right, params)
    return rule, side, patient


def choose(obs: Observation, track, params: AvoidParams, allow=None) -> Action:
    """The paper's rule, checked against the predicted closest approach.

    The rule of :func:`decide` acts if its predicted separation (with a way out after it,
    :func:`separations`) keeps ``buffer``. Otherwise, among the candidate actions
    that keep ``buffer``, the one that makes the most progress along the path acts (ties
    broken towards more separation, staying on the track, and the previous step's action, so
    the vehicle sticks to a manoeuvre instead of dithering); if none does, the one with the
    largest predicted separation. The code of the action taken is what the rollout records.
    A patient vehicle (:func:`_patient`) has to keep only ``patient_buffer`` from the
    trapped movers (``buffer`` from the others, :func:`_split_separations`), and its rule
    does not see the trapped movers (:func:`_rule_live`). ``allow``: ``(A,)`` bool, the
    candidate actions preferred among the safe ones (:data:`ALLOW_BONUS`; the rule acts only
    if its action is one of them, or none of the safe ones is).
    """
    veh, mv = obs.vehicle, obs.movers
    rule, side, patient = _paper_rule(obs, params)
    buffer = params.buffer
    near = near_mask(obs, params)
    sep, sep_cv = _split_separations(track, veh, mv._replace(live=near), params, patient)
    codes, ks, sides = (jnp.asarray(a) for a in _actions(params))
    default_k = _action_factor(codes, params)
    match = (codes == rule) & (ks == default_k) & (sides == jnp.where(rule == ASIDE, side, 0.0))
    rule_idx = jnp.argmax(jnp.where(match, sep, -jnp.inf))
    safe = sep >= buffer
    preferred = 0.0
    if allow is not None:
        preferred = jnp.where(allow, ALLOW_BONUS, 0.0)
    is_prev = jnp.arange(codes.shape[0]) == obs.prev
    score = jnp.where(
        safe,
        SAFE_BONUS + preferred + ks + W_MARGIN * jnp.minimum(sep - buffer, MARGIN_CAP)
        - W_SIDE * jnp.abs(sides) + W_STICK * is_prev,
        sep + W_STICK_UNSAFE * is_prev
        + W_CERTAIN * jnp.minimum(sep_cv - buffer, 0.0))
    best = jnp.argmax(score)
    ok = safe[rule_idx]
    if allow is not None:
        ok = ok & (allow[rule_idx] | ~jnp.any(safe & allow))
    return Action(jnp.where(ok, rule, codes[best]).astype(jnp.int32),
                  jnp.where(ok, _action_factor(rule, params), ks[best]),
                  jnp.where(ok, jnp.where(rule == ASIDE, side, 0.0), sides[best]),
                  jnp.where(ok, rule_idx, best).astype(jnp.int32))


def rule_check(obs: Observation, track, params: AvoidParams):
    """The first half of :func:`choose`: the paper's rule and whether it keeps ``buffer``,
    with the prediction computed for that rule's action alone (:func:`separation_of`).

    Returns:
      ``(action, ok)``: where ``ok``, ``action`` is what :func:`choose` returns (the rule acts);
      otherwise :func:`choose` has to weigh every candidate action.
    """
    veh, mv = obs.vehicle, obs.movers
    rule, side, patient = _paper_rule(obs, params)
    side = jnp.where(rule == ASIDE, side, 0.0)
    codes, ks, sides = (jnp.asarray(a) for a in _actions(params))
    # The one candidate action with the rule's code, default speed factor and side.
    match = (codes == rule) & (ks == _action_factor(codes, params)) & (sides == side)
    idx = jnp.argmax(match).astype(jnp.int32)
    sep, _ = _split_separations(track, veh, mv._replace(live=near_mask(obs, params)), params,
                                patient, idx)
    dtype = veh.s_nom.dtype
    act = Action(rule.astype(jnp.int32), _action_factor(rule, params).astype(dtype),
                 side.astype(dtype), idx)
    return act, sep >= params.buffer


def checked_choose(obs: Observation, track, params: AvoidParams) -> Action:
    """:func:`choose`, computing the prediction of every candidate action only when the
    rule's own action does not keep ``buffer`` (:func:`rule_check`)."""
    act, ok = rule_check(obs, track, params)
    return jax.lax.cond(ok, lambda o: act, lambda o: choose(o, track, params), obs)


def decide_safe(p, e, s_nom, k_now, m, vm, radius, live, walk, speed, room_left, room_right,
                track, sigma, offset, v0, prev, params: AvoidParams):
    """:func:`choose` with the observation's fields as positional arguments (kept for
    existing callers).

    Returns:
      ``(rule, speed_factor, side, action_index)``.
    """
    obs = Observation(Vehicle(p, e, s_nom, k_now, sigma, offset, v0),
                      MoverView(m, vm, radius, live, walk, speed), room_left, room_right, prev)
    return tuple(choose(obs, track, params))


def _keep(dtype):
    """The action when nothing is near: keep going on the track (what :func:`choose` returns
    then, without computing the prediction)."""
    return Action(jnp.asarray(KEEP, jnp.int32), jnp.asarray(1.0, dtype),
                  jnp.asarray(0.0, dtype), jnp.asarray(0, jnp.int32))


# --------------------------------------------------------------------------------------------
# simulate() in parts: the corridor, the environment (reset / observe / step), the policies, a
# scan that stops when done, and the summary.
# --------------------------------------------------------------------------------------------

CORRIDOR_SAMPLES = 20  # corridor samples per cell of (H + W): n_s = 20 (H + W) along the path
CORRIDOR_LEVELS = 9  # lateral offsets tabulated per side, up to aside_offset
# The normals a vehicle steps aside along are the path's, averaged over this many cells of arc
# length either side (in units of aside_offset) and interpolated between the corridor's
# samples, so that an offset position moves continuously along the path: with the path's own
# normal, an offset position on the outer side of a sharp bend jumped by up to offset x turn
# angle when the arc length crossed the bend's vertex.
NORMAL_WINDOW = 1.0
CHUNK = 50  # simulation steps between checks for arrival
DEFAULT_CROSSINGS = 4  # default steps: enough time to sail (H + W) this many times at unit speed
ARRIVE_SIGMA = 1e-4  # arrived: this close to the path's end along it ...
ARRIVE_OFFSET = 1e-3  # ... and this close to the track
ROOM_FULL_TOL = 1e-3  # room to step aside counts as full within this of aside_offset
PROGRESS = 0.25  # cells along the path beyond the last mark that count as progress (patience)
_CHUNK = CHUNK  # old name


def _along(path, cum, sigma):
    """Point and unit tangent at arc length ``sigma`` of a polyline."""
    m = path.shape[0]
    i = jnp.clip(jnp.searchsorted(cum, sigma, side="right") - 1, 0, m - 2)
    seg = path[i + 1] - path[i]
    ln = jnp.maximum(cum[i + 1] - cum[i], 1e-9)
    t = jnp.clip((sigma - cum[i]) / ln, 0.0, 1.0)
    return path[i] + t * seg, seg / ln


class Corridor(NamedTuple):
    """The path and the water around it that keeps the static margin (built once per path by
    :func:`corridor`; it does not depend on the key, so vmapped rollouts share it)."""

    path: jax.Array  # (P, 2) the planned path
    cum: jax.Array  # (P,) arc length at each vertex
    gx: jax.Array  # (n_s,) x of the path at n_s evenly spaced arc lengths
    gy: jax.Array  # (n_s,) y
    nx: jax.Array  # (n_s,) x of the left normal there (the path's, smoothed: NORMAL_WINDOW)
    ny: jax.Array  # (n_s,) y
    room_l: jax.Array  # (n_s,) how far the vehicle may step to the left, every offset in
    #                    between keeping the static margin (multiples of aside_offset / 9)
    room_r: jax.Array  # (n_s,) same to the right
    padded: jax.Array | None = None  # clearance.pad_blocked(grid): where the movers bounce

    @property
    def total(self):
        """Length of the path."""
        return self.cum[-1]

    def along(self, sig):
        """Point and unit tangent of the path at arc length ``sig`` (a scalar)."""
        return _along(self.path, self.cum, sig)

    def normal(self, sig):
        """The left normal the vehicle steps aside along at arc length ``sig`` (any shape):
        the samples' smoothed normals, interpolated. Returns ``(nx, ny)``."""
        i0, i1, f = self.sample(sig)
        return (self.nx[i0] + f * (self.nx[i1] - self.nx[i0]),
                self.ny[i0] + f * (self.ny[i1] - self.ny[i0]))

    def pose(self, sig, off):
        """Position at arc length ``sig`` and lateral offset ``off`` (scalars): the exact point
        of the path, moved ``off`` along :meth:`normal`."""
        b, _ = self.along(sig)
        nx, ny = self.normal(sig)
        return b + off * jnp.stack([nx, ny])

    def position(self, sig, off):
        """Where the vehicle is at arc length ``sig`` steering for offset ``off`` (scalars):
        :meth:`pose` of ``off`` clipped to the corridor (:meth:`clip`)."""
        return self.pose(sig, self.clip(sig, off))

    def sample(self, sig):
        """Corridor samples around arc length ``sig`` (any shape): ``(i0, i1, fraction)``."""
        n_s = self.gx.shape[0]
        x = jnp.clip(sig / jnp.maximum(self.total, 1e-9), 0.0, 1.0) * (n_s - 1)
        i0 = jnp.floor(x).astype(jnp.int32)
        return i0, jnp.minimum(i0 + 1, n_s - 1), x - i0

    def room(self, sig):
        """Room ``(left, right)`` at ``sig``: the narrower of the two samples around it."""
        i0, i1, _ = self.sample(sig)
        return (jnp.minimum(self.room_l[i0], self.room_l[i1]),
                jnp.minimum(self.room_r[i0], self.room_r[i1]))

    def clip(self, sig, off):
        """``off`` kept inside the corridor at ``sig``."""
        left, right = self.room(sig)
        return jnp.clip(off, -right, left)

    def track(self, sig, off):
        """Predicted position ``(x, y)`` at arc length ``sig`` and lateral offset ``off`` (any
        shape), interpolated on the corridor's samples and kept inside the corridor."""
        i0, i1, f = self.sample(sig)
        o = self.clip(sig, off)
        nx, ny = self.normal(sig)
        return (self.gx[i0] + f * (self.gx[i1] - self.gx[i0]) + o * nx,
                self.gy[i0] + f * (self.gy[i1] - self.gy[i0]) + o * ny)

    def _samples_at(self, sig):
        """``(x, y, nx, ny, left, right)`` of :meth:`track` before the offset, at ``sig`` (any
        shape), with one lookup of every table per sample index (the tables side by side)."""
        i0, i1, f = self.sample(sig)
        tab = jnp.stack([self.gx, self.gy, self.nx, self.ny, self.room_l, self.room_r], -1)
        a, b = tab[i0], tab[i1]
        return (a[..., 0] + f * (b[..., 0] - a[..., 0]), a[..., 1] + f * (b[..., 1] - a[..., 1]),
                a[..., 2] + f * (b[..., 2] - a[..., 2]), a[..., 3] + f * (b[..., 3] - a[..., 3]),
                jnp.minimum(a[..., 4], b[..., 4]),
                jnp.minimum(a[..., 5], b[..., 5]))

    def track_grid(self, sig, off, si, oi):
        """``track(sig[:, si], off[:, oi])`` for ``(n, a, f)`` and ``(n, b, f)`` arrays and
        static index arrays ``si, oi`` (``(p,)``), with the path looked up once per ``sig``.

        Returns:
          ``(x, y)``, each ``(n, p, f)``.
        """
        bx, by, nx, ny, left, right = (_expand(v, si) for v in self._samples_at(sig))
        o = jnp.clip(_expand(off, oi), -right, left)
        return bx + o * nx, by + o * ny

    def track_product(self, sig, off):
        """``track`` on every combination of ``sig (n, a, b)`` and ``off (n, c, d)``, with the
        path looked up once per ``sig``.

        Returns:
          ``(x, y)``, each ``(n, a, c, b, d)``: the position at ``sig[:, i, j]`` and
          ``off[:, k, l]`` at ``[:, i, k, j, l]``.
        """
        bx, by, nx, ny, left, right = (v[:, :, None, :, None] for v in self._samples_at(sig))
        o = jnp.clip(off[:, None, :, None, :], -right, left)
        return bx + o * nx, by + o * ny


def _expand(x, idx):
    """``x[:, idx]`` for a static index array, built from slices and broadcasts of runs of
    consecutive or repeated indices (XLA runs those far faster than a gather)."""
    parts, i = [], 0
    while i < len(idx):
        j = i + 1
        if j < len(idx) and idx[j] == idx[i]:
            while j < len(idx) and idx[j] == idx[i]:
                j += 1
            part = x[:, idx[i]:idx[i] + 1]
            parts.append(jnp.broadcast_to(part, part.shape[:1] + (j - i,) + part.shape[2:]))
        else:
            while j < len(idx) and idx[j] == idx[j - 1] + 1:
                j += 1
            parts.append(x[:, idx[i]:idx[j - 1] + 1])
        i = j
    return jnp.concatenate(parts, 1) if len(parts) > 1 else parts[0]


def corridor(scene, path, params: AvoidParams) -> Corridor:
    """The :class:`Corridor` of ``path`` in ``scene`` for stepping aside up to
    ``params.aside_offset``: at each of ``n_s = 20 (H + W)`` arc lengths, how far the vehicle
    may step to either side with every offset in between keeping ``scene.margin``."""
    h, w = scene.grid.shape[-2:]
    padded = clearance.pad_blocked(scene.grid)
    seg = jnp.sqrt(jnp.sum(jnp.diff(path, axis=0) ** 2, -1))
    cum = jnp.concatenate([jnp.zeros(1, seg.dtype), jnp.cumsum(seg)])
    n_s = CORRIDOR_SAMPLES * (h + w)
    levels = jnp.linspace(0.0, params.aside_offset, CORRIDOR_LEVELS + 1)[1:]
    sig_grid = jnp.linspace(0.0, cum[-1], n_s)
    g_base, g_e = jax.vmap(lambda sg: _along(path, cum, sg))(sig_grid)
    g_n = _smooth_normals(g_e, cum[-1], params.aside_offset * NORMAL_WINDOW)
    lr = jnp.array([1.0, -1.0])
    pts = (g_base[:, None, None] + (lr[:, None] * levels[None])[None, :, :, None]
           * g_n[:, None, None])  # (n_s, 2, L, 2)
    clear_run = jnp.cumprod(clearance.point_clearance(pts, padded, h, w) >= scene.margin, -1)
    room_tab = jnp.sum(clear_run, -1) * (levels[0])  # (n_s, 2): room left, room right
    return Corridor(path, cum, g_base[:, 0], g_base[:, 1], g_n[:, 0], g_n[:, 1],
                    room_tab[:, 0], room_tab[:, 1], padded)


def _smooth_normals(e, total, window):
    """Left unit normals of the mean of the unit tangents ``e (n_s, 2)`` (evenly spaced over
    arc length ``total``) within ``window`` of arc length either side of each sample; the
    sample's own normal where that mean is (nearly) zero (a hairpin)."""
    n_s = e.shape[0]
    ds = total / jnp.maximum(n_s - 1, 1)
    h = jnp.floor(window / jnp.maximum(ds, 1e-9)).astype(jnp.int32)
    h = jnp.clip(h, 0, n_s)
    c = jnp.concatenate([jnp.zeros((1, 2), e.dtype), jnp.cumsum(e, 0)])
    j = jnp.arange(n_s)
    lo, hi = jnp.maximum(j - h, 0), jnp.minimum(j + h, n_s - 1) + 1
    m = c[hi] - c[lo]
    norm = jnp.sqrt(jnp.sum(m * m, -1, keepdims=True))
    t = jnp.where(norm > 1e-3 * (hi - lo)[:, None], m / jnp.maximum(norm, 1e-30), e)
    return jnp.stack([-t[:, 1], t[:, 0]], -1)


class Env(NamedTuple):
    """Everything a rollout reads that does not change from step to step."""

    corridor: Corridor
    movers: _mov.Movers  # the scene's movers (radius, speed, kinds, mask)
    padded: jax.Array  # clearance.pad_blocked(scene.grid)
    current: jax.Array  # (H, W, 2) scene.current
    v0: jax.Array  # () scene.usv_speed
    margin: jax.Array  # () scene.margin
    dt: float  # time step (static)
    shape: tuple  # (H, W) (static)
    params: AvoidParams  # (static)
    # (M, 2, 2) trapped movers' segment ends, NaN for the others (MoverView.shuttle)
    shuttle: jax.Array | None = None
    passes: object | None = None  # jaxabc.hindsight.PassTable of the timed pass, or None

    def clear_at(self, q):
        """Clearance of points ``q (..., 2)`` from the static obstacles (capped at 2)."""
        return clearance.point_clearance(q, self.padded, *self.shape)


def make_env(scene, path, *, dt: float = 0.1, params: AvoidParams | None = None) -> Env:
    """The :class:`Env` of a scene and a path (validated: see :func:`simulate`)."""
    params = AvoidParams() if params is None else params
    return _env(scene, _check(scene, path, dt, 1, params), dt, params,
                shuttles(scene, dt=dt))


def _env(scene, path, dt, params, shuttle, passes=None) -> Env:
    """``shuttle``: :func:`shuttles` of the scene, or ``None`` (no mover predicted shuttling).
    A ``params.shuttle_hold`` of None becomes ``dt``: :func:`jaxabc.movers.advance` holds a
    trapped mover for one step where it turns."""
    if params.shuttle_hold is None:
        params = params._replace(shuttle_hold=float(dt))
    return Env(corridor(scene, path, params), scene.movers, clearance.pad_blocked(scene.grid),
               scene.current, scene.usv_speed, scene.margin, float(dt),
               tuple(int(s) for s in scene.grid.shape[-2:]), params, shuttle, passes)


def shuttles(scene, *, dt: float = 0.1):
    """``(M, 2, 2)``: the segment ends of the scene's trapped movers
    (:func:`jaxabc.movers.trapped`, with the simulation's ``dt``), NaN for the other movers:
    what the rules predict those movers by (:class:`MoverView`'s ``shuttle``).

    Examples:
      >>> import numpy as np, jaxabc
      >>> g = np.ones((3, 5), bool); g[1, 1:4] = False  # a closed channel, x in [1, 4]
      >>> mv = jaxabc.Movers.constant_velocity([[2.5, 1.5]], [[0.5, 0.0]], radius=0.4)
      >>> ends = shuttles(jaxabc.Scene.from_grid(g, (1.5, 1.5), (3.5, 1.5), movers=mv))
      >>> [round(float(x), 2) for x in ends[0, :, 0]]
      [1.4, 3.6]
    """
    return _shuttle_ends(scene.movers, scene.grid, float(dt))


@functools.partial(jax.jit, static_argnums=2)
def _shuttle_ends(movers, grid, dt):
    # jitted: called outside a jit, trapped's scan would compile again for every scene
    ends, trapped = _mov.trapped(movers, grid, dt=dt)
    return jnp.where(trapped[:, None, None], ends, jnp.nan)


class EnvState(NamedTuple):
    """The state of a rollout between steps. Within a step the movers move first and the
    vehicle then reacts to what it sees, so ``pos, vel`` already hold the movers of the next
    step (:func:`reset` makes step 0's move)."""

    sigma: jax.Array  # () arc length along the path
    offset: jax.Array  # () lateral offset steered for (left positive; the vehicle is at it
    #                    clipped to the corridor, Corridor.clip)
    k: jax.Array  # () speed factor
    pos: jax.Array  # (M, 2) movers
    vel: jax.Array  # (M, 2)
    t: jax.Array  # () time
    arrived: jax.Array  # () time of arrival or inf
    prev: jax.Array  # () int32 index of the last candidate action taken
    mark: jax.Array  # () the arc length of the last progress (PROGRESS beyond the one before)
    since: jax.Array  # () the time of that progress


_State = EnvState  # old name


class Frame(NamedTuple):
    """What one step records (the per-step rows of a :class:`Rollout`)."""

    usv: jax.Array  # (2,) vehicle position after the step
    movers: jax.Array  # (M, 2) mover positions during the step
    rule: jax.Array  # () int32 rule in force
    speed: jax.Array  # () speed factor after the step


def observe(state: EnvState, env: Env) -> Observation:
    """The policy's :class:`Observation` of a state."""
    c, mv = env.corridor, env.movers
    _, e = c.along(state.sigma)
    p = c.position(state.sigma, state.offset)
    s_nom = _ground_speed(p, e, env, 1.0)
    s_nom = jnp.where(jnp.isfinite(s_nom), jnp.maximum(s_nom, 0.0), 0.0)
    left, right = c.room(state.sigma)
    full = env.params.aside_offset - ROOM_FULL_TOL
    return Observation(Vehicle(p, e, s_nom, state.k, state.sigma, state.offset, env.v0),
                       MoverView(state.pos, state.vel, mv.radius, mv.mask, mv.walk, mv.speed,
                                 env.shuttle),
                       left >= full, right >= full, state.prev, state.t - state.since,
                       state.t)


def _ground_speed(p, e, env: Env, factor):
    """Speed over ground along ``e`` at ``p`` at ``factor`` times the through-water speed."""
    c = _cur.current_at(p, env.current)
    s, _, _ = _cur.motion(e, c, factor * env.v0)
    return s


def rules_policy(obs: Observation, env: Env) -> Action:
    """The avoidance rules (:func:`choose`); the prediction is skipped when no mover is within
    the safety distance (the rules then keep going on the track). With a timed pass
    (``env.passes``, ``AvoidParams.timed_pass``) its move acts where it may
    (:func:`_timed_action`)."""
    if obs.movers.pos.shape[0] == 0:
        return _keep(obs.vehicle.s_nom.dtype)
    dtype = obs.vehicle.s_nom.dtype
    params, fine = env.params, _patient_params(env)

    def act(o):
        if fine is None:
            return checked_choose(o, env.corridor, params)
        return jax.lax.cond(_is_patient(o, params), lambda o: choose(o, env.corridor, fine),
                            lambda o: checked_choose(o, env.corridor, params), o)

    def rules(o):
        return jax.lax.cond(jnp.any(near_mask(o, params)), act, lambda o: _keep(dtype), o)

    if env.passes is None:
        return rules(obs)
    use, timed, mixed = _timed_action(obs, env)
    clear = jax.lax.cond(mixed, lambda o: _timed_move_safe(o, timed, env),
                         lambda o: jnp.asarray(False), obs)
    use, mixed = use | (mixed & clear), mixed & ~clear
    branch = jnp.where(use, 0, jnp.where(mixed, 1, 2))
    return jax.lax.switch(branch, [lambda o: timed, lambda o: _timed_rules(o, env), rules], obs)


def _timed_move_safe(obs: Observation, act: Action, env: Env):
    """``()`` bool: the timed pass's move ``act`` keeps ``buffer`` from the random walkers
    within ``safe_distance``, as :func:`separations` predicts it (held for ``commit``, then
    the best way out); the constant-velocity movers are the pass's affair. (Predicting it
    against every mover near, as a patient vehicle would, rejected most of the pass's moves
    near a walker on tuning seed 1076, whose movers it then timed out among.)"""
    params, mv = env.params, obs.movers
    live = near_mask(obs, params) & mv.walk
    tau_np, tau, qx, qy, reduce = _tracks(env.corridor, obs.vehicle, params,
                                          action=(act.target, act.side))
    sep = reduce(_approach(qx, qy, tau_np, tau, env.corridor, mv._replace(live=live),
                           params))[0]
    return sep >= params.buffer


def _timed_action(obs: Observation, env: Env):
    """``(use, action, mixed)``: the timed pass's move (:func:`jaxabc.hindsight.pass_action`,
    code ``TIMED``) and whether it acts: the vehicle is in the window of ``env.passes`` with
    a good next state and no random walker within ``safe_distance``; ``mixed``: the same
    with a walker near (then the move acts if it is predicted safe, :func:`_timed_move_safe`,
    and :func:`_timed_rules` otherwise). The move is exact: its speed factor and offset are
    at most one step's change away (the vehicle steering for an offset inside the corridor).
    """
    from jaxabc import hindsight as _hs

    veh, mv, params = obs.vehicle, obs.movers, env.params
    here = env.corridor.clip(veh.sigma, veh.offset)
    step_i = jnp.round(obs.t / env.dt).astype(jnp.int32)
    ok, target, off_to = _hs.pass_action(env.passes, veh.sigma, here, veh.k, step_i)
    # Steering for an offset outside the corridor (after stepping aside where it narrows),
    # the vehicle cannot reach the pass's offset in a step: the rules act until it can.
    ok = ok & (jnp.abs(veh.offset - here) < 1e-3)
    walker = jnp.any(near_mask(obs, params) & mv.walk)
    dtype = veh.s_nom.dtype
    act = Action(jnp.asarray(TIMED, jnp.int32), target.astype(dtype),
                 (off_to / params.aside_offset).astype(dtype), obs.prev.astype(jnp.int32))
    return ok & ~walker, act, ok & walker


def _timed_rules(obs: Observation, env: Env) -> Action:
    """The rules for a vehicle on a timed pass with a random walker near: as a patient one
    (:func:`_patient`: ``patient_buffer`` from the trapped movers, which its rule does not
    see, and the finer prediction), preferring among the safe candidate actions those whose
    next state is a good one of the pass (:func:`jaxabc.hindsight.is_good`), so that the pass
    can go on. Where no action is safe, the least bad acts, as for :func:`choose`: leaving
    the pass may cost time, a walker's approach a collision."""
    from jaxabc import hindsight as _hs

    params, c, veh = env.params, env.corridor, obs.vehicle
    _, ks, sides = _actions(params)
    k2, off2 = _toward(veh.k, veh.offset, ks, sides, env)
    sig2 = jnp.clip(veh.sigma + k2 * veh.s_nom * env.dt, 0.0, c.total)
    step_i = jnp.round(obs.t / env.dt).astype(jnp.int32)
    allow = _hs.is_good(env.passes, sig2, c.clip(sig2, off2), k2, step_i)
    fine = _patient_params(env)
    patient = obs._replace(waited=jnp.asarray(jnp.inf, veh.s_nom.dtype))
    return choose(patient, c, params if fine is None else fine, allow=allow)


def blind_policy(obs: Observation, env: Env) -> Action:
    """Follows the path at the nominal speed whatever the movers do."""
    return _keep(obs.vehicle.s_nom.dtype)


def reset(key, scene, env: Env) -> tuple[Observation, EnvState]:
    """The first state (the vehicle at the path's start, the movers after step 0's move with
    ``key``) and its observation."""
    dtype = env.corridor.path.dtype
    pos, vel = _mov.advance(scene.movers.pos, scene.movers.vel, env.movers, key, env.dt,
                            env.padded, *env.shape)
    st = EnvState(jnp.asarray(0.0, dtype), jnp.asarray(0.0, dtype), jnp.asarray(1.0, dtype),
                  pos, vel, jnp.asarray(0.0, dtype), jnp.asarray(jnp.inf, dtype),
                  jnp.asarray(0, jnp.int32), jnp.asarray(0.0, dtype), jnp.asarray(0.0, dtype))
    return observe(st, env), st


def _toward(k, offset, target, side, env: Env):
    """The speed factor and the steered offset after a step from ``k, offset`` towards the
    speed factor ``target`` and the lateral target ``side * aside_offset``, at the
    acceleration and lateral-speed limits (as :func:`step` moves; any shapes)."""
    params = env.params
    dk = params.accel * env.dt / jnp.maximum(env.v0, 1e-6)
    lat = params.aside_speed * env.dt
    return (k + jnp.clip(target - k, -dk, dk),
            offset + jnp.clip(side * params.aside_offset - offset, -lat, lat))


def step(key, state: EnvState, action: Action, env: Env):
    """One step: the vehicle carries out ``action`` (at the acceleration and lateral-speed
    limits, its offset clipped to the corridor, never into the static margin), then the
    movers make the next step's move with ``key``. Once the vehicle has arrived nothing
    moves any more. The vehicle moves the whole step at the speed factor it reaches at the
    step's end (the prediction of :func:`separations` integrates the ramp instead, so while
    the vehicle speeds up it is ``dt / 2`` times the change ahead of it; docs/algorithm.md).

    Returns:
      ``(observation, state, frame)``.
    """
    c, params, dt = env.corridor, env.params, env.dt
    st = state
    total = c.total
    _, e = c.along(st.sigma)
    here = c.clip(st.sigma, st.offset)  # the offset the vehicle is at
    p = c.pose(st.sigma, here)
    s_nom = _ground_speed(p, e, env, 1.0)
    s_nom = jnp.where(jnp.isfinite(s_nom), jnp.maximum(s_nom, 0.0), 0.0)  # as observed
    s_fast = _ground_speed(p, e, env, params.fast_factor)
    s_fast = jnp.where(jnp.isfinite(s_fast), jnp.maximum(s_fast, s_nom), s_nom)
    arrived = jnp.isfinite(st.arrived)
    rule = jnp.where(arrived, KEEP, action.rule)
    target = jnp.where(arrived, 1.0, action.target)
    # Lateral motion: step aside, or drift back to the track; never into the margin.
    k_new, off_new = _toward(st.k, st.offset, target, action.side, env)
    lat = params.aside_speed * dt
    speed_ground = jnp.where(k_new > 1.0, s_nom + (k_new - 1.0) / (params.fast_factor - 1.0)
                             * (s_fast - s_nom), k_new * s_nom)
    sigma_new = jnp.clip(st.sigma + speed_ground * dt, 0.0, total)
    # The offset kept in the state is the one the vehicle steers for; where the corridor is
    # narrower, the vehicle is at the corridor's edge (Corridor.clip), as the prediction has
    # it (Corridor.track). Before, the clipped offset was carried on, and where the corridor
    # narrowed faster than aside_speed the vehicle was held in place while it moved back
    # towards its track; the prediction modelled neither, and a patient vehicle passing a
    # trapped mover 0.02 clear was pulled into it so (see docs/algorithm.md).
    back = here - jnp.clip(here, -lat, lat)  # one step from where it is towards the track
    # Off the track, keep the static margin: if the offset position is not clear, move
    # back towards the track instead (no jumps), and if even that is not clear, hold the
    # position along the track while returning.
    ok1 = env.clear_at(c.position(sigma_new, off_new)) >= env.margin
    ok2 = env.clear_at(c.position(sigma_new, back)) >= env.margin
    off_new = jnp.where(ok1, off_new, back)
    sigma_new = jnp.where(ok1 | ok2, sigma_new, st.sigma)
    sigma_new = jnp.where(arrived, total, sigma_new)
    t_new = st.t + dt
    done = (sigma_new >= total - ARRIVE_SIGMA) & (jnp.abs(off_new) < ARRIVE_OFFSET)
    arrived_t = jnp.where(arrived, st.arrived, jnp.where(done, t_new, jnp.inf))
    q = c.position(sigma_new, off_new)
    q = jnp.where(jnp.isfinite(arrived_t), c.path[-1], q)
    # The movers' next move, unless the mission is over.
    pos, vel = _mov.advance(st.pos, st.vel, env.movers, key, dt, env.padded, *env.shape)
    over = jnp.isfinite(arrived_t)
    pos = jnp.where(over, st.pos, pos)
    vel = jnp.where(over, st.vel, vel)
    # While the vehicle is patient (a trapped mover near after waiting), its progress does
    # not count: it stays patient until it has left the trapped movers behind.
    mv = env.movers
    held = _patient(MoverView(st.pos, st.vel, mv.radius, mv.mask, mv.walk, mv.speed,
                              env.shuttle), p, params, st.t - st.since)
    gain = (sigma_new > st.mark + PROGRESS) & ~held
    new = EnvState(sigma_new, off_new, k_new, pos, vel, t_new, arrived_t,
                   action.index.astype(jnp.int32), jnp.where(gain, sigma_new, st.mark),
                   jnp.where(gain, t_new, st.since))
    # The mission is over once the vehicle has arrived: everything stays as it was.
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(arrived, a, b), st, new)
    frame = Frame(q, st.pos, jnp.where(arrived, KEEP, rule).astype(jnp.int32),
                  jnp.where(arrived, st.k, k_new))
    return observe(new, env), new, frame


def scan_until(f, init, xs, *, chunk: int, done):
    """``lax.scan(f, init, xs)`` in chunks of ``chunk`` steps that stops after the chunk in
    which ``done(carry)`` became true (vmapped: once it is true for every element).

    Returns:
      ``(carry, ys, n)``: the final carry, the stacked outputs (rows from ``n`` on were not
      run and hold zeros) and ``n``, the number of steps run (whole chunks, at most the
      length of ``xs``).
    """
    steps = jax.tree_util.tree_leaves(xs)[0].shape[0]
    chunk = min(chunk, steps)
    n_chunks = -(-steps // chunk)
    pad = n_chunks * chunk - steps
    xs = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]), xs)
    x0 = jax.tree_util.tree_map(lambda a: a[0], xs)
    y_shape = jax.eval_shape(lambda c, x: f(c, x)[1], init, x0)
    bufs = jax.tree_util.tree_map(lambda s: jnp.zeros((n_chunks * chunk,) + s.shape, s.dtype),
                                  y_shape)

    def more(carry):
        c, i, _ = carry
        return (i < n_chunks) & ~done(c)

    def run_chunk(carry):
        c, i, bufs = carry
        part = jax.tree_util.tree_map(lambda a: jax.lax.dynamic_slice_in_dim(a, i * chunk,
                                                                             chunk), xs)
        c, outs = jax.lax.scan(f, c, part)
        bufs = jax.tree_util.tree_map(
            lambda b, o: jax.lax.dynamic_update_slice_in_dim(b, o, i * chunk, 0), bufs, outs)
        return c, i + 1, bufs

    final, i, ys = jax.lax.while_loop(more, run_chunk, (init, jnp.asarray(0, jnp.int32), bufs))
    ys = jax.tree_util.tree_map(lambda a: a[:steps], ys)
    return final, ys, jnp.minimum(i * chunk, steps)


def summarize(final: EnvState, frames: Frame, n_run, env: Env, goal) -> Rollout:
    """The :class:`Rollout` of a run: rows from ``n_run`` on (not simulated, the mission being
    over) repeat the final state; separations count up to and including the arrival step."""
    c, mv, dt = env.corridor, env.movers, env.dt
    steps = frames.rule.shape[0]
    ran = jnp.arange(steps) < n_run
    usv = jnp.where(ran[:, None], frames.usv, c.path[-1])
    mpos = jnp.where(ran[:, None, None], frames.movers, final.pos)
    rule = jnp.where(ran, frames.rule, KEEP)
    k = jnp.where(ran, frames.speed, final.k)
    t_steps = dt * (jnp.arange(steps) + 1)
    underway = t_steps <= final.arrived + 0.5 * dt
    if mv.pos.shape[0] > 0:
        sep = jnp.sqrt(jnp.sum((usv[:, None, :] - mpos) ** 2, -1)) - mv.radius
        sep = jnp.where(mv.mask[None] & underway[:, None], sep, jnp.inf)
        min_sep = jnp.min(sep)
    else:
        min_sep = jnp.asarray(jnp.inf, usv.dtype)
    at_goal = jnp.sqrt(jnp.sum((usv[-1] - goal) ** 2)) <= GOAL_TOLERANCE
    return Rollout(
        usv=usv, movers=mpos, rule=rule, speed=k,
        reached=jnp.isfinite(final.arrived) & at_goal, collided=min_sep < 0,
        arrival_time=final.arrived, min_separation=min_sep,
        min_clearance=jnp.min(env.clear_at(usv)),
    )


def _is_concrete(x):
    return not isinstance(x, jax.core.Tracer)


def check_simulate_args(scene, result, *, dt: float = 0.1, steps: int | None = None,
                        params: AvoidParams | None = None):
    """Validates the arguments of :func:`simulate` (in Python, before anything is traced).

    Returns the path as an array; raises the ``ValueError`` that :func:`simulate` would, naming
    the argument (``scene``, ``result``, ``dt``, ``steps`` or ``params``).

    Examples:
      >>> import numpy as np, jaxabc
      >>> sc = jaxabc.Scene.from_grid(np.zeros((4, 8), bool), (1.0, 2.0), (7.0, 2.0))
      >>> check_simulate_args(sc, [[1.0, 2.0], [7.0, 2.0]]).shape
      (2, 2)
      >>> check_simulate_args(sc, [[1.0, 2.0], [7.0, 2.0]], dt=0)
      Traceback (most recent call last):
      ...
      ValueError: dt: must be a finite number > 0, got 0
    """
    return _check(scene, result, dt, steps, AvoidParams() if params is None else params)


def _check(scene, path, dt, steps, params):
    """Validates simulate's arguments in Python; returns the path as an array."""
    if not hasattr(scene, "grid") or not hasattr(scene, "movers"):
        raise ValueError(f"scene: expected a jaxabc.Scene, got {type(scene).__name__}")
    if np.ndim(scene.grid) != 2:
        raise ValueError(f"scene: expected an unbatched Scene (grid (H, W)), got grid shape "
                         f"{np.shape(scene.grid)}; vmap over a batch, or index one scene")
    h, w = np.shape(scene.grid)
    if np.shape(scene.current) != (h, w, 2):
        raise ValueError(f"scene: current has shape {np.shape(scene.current)}, expected "
                         f"{(h, w, 2)} for grid {(h, w)}")
    m = np.shape(scene.movers.pos)
    if len(m) != 2 or m[1] != 2 or any(np.shape(a) != m[:1] for a in (
            scene.movers.radius, scene.movers.speed, scene.movers.turn_time,
            scene.movers.walk, scene.movers.mask)) or np.shape(scene.movers.vel) != m:
        raise ValueError(f"scene: movers' fields disagree in shape (pos {m}); expected an "
                         "unbatched Movers with (M, 2) pos/vel and (M,) others")
    if not isinstance(dt, (int, float, np.integer, np.floating)) or isinstance(dt, bool):
        raise ValueError(f"dt: expected a Python number > 0 (static), got {dt!r}")
    if not (math.isfinite(float(dt)) and float(dt) > 0):
        raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)):
            raise ValueError(f"steps: expected an integer >= 1, got {steps!r}")
        if int(steps) < 1:
            raise ValueError(f"steps: must be >= 1, got {steps!r}")
    if not isinstance(params, AvoidParams):
        raise ValueError(f"params: expected an AvoidParams, got {type(params).__name__}")
    if params.samples < 2 or not params.horizon > 0:
        raise ValueError(f"params: need samples >= 2 and horizon > 0, got samples="
                         f"{params.samples}, horizon={params.horizon}")
    if not params.fast_factor > 1.0:
        raise ValueError(f"params: fast_factor must be > 1, got {params.fast_factor}")
    if (isinstance(params.patient_samples, bool)
            or not isinstance(params.patient_samples, (int, np.integer))
            or params.patient_samples == 1 or params.patient_samples < 0):
        raise ValueError(f"params: patient_samples must be 0 or an integer >= 2, got "
                         f"{params.patient_samples!r}")
    hold = params.shuttle_hold
    if hold is not None and (isinstance(hold, bool)
                             or not isinstance(hold, (int, float, np.integer, np.floating))
                             or not 0 <= hold < math.inf):
        raise ValueError(f"params: shuttle_hold must be None (the simulation's dt) or a "
                         f"finite number >= 0, got {hold!r}")
    if not params.patience >= 0 or not params.patient_buffer >= 0:
        raise ValueError(f"params: need patience >= 0 (inf: never patient) and patient_buffer "
                         f">= 0, got patience={params.patience}, "
                         f"patient_buffer={params.patient_buffer}")
    path = path.path if hasattr(path, "path") else path
    if not hasattr(path, "shape"):
        path = np.asarray(path, np.float32)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2:
        raise ValueError(f"result: expected a path of shape (P, 2) with P >= 2 (or a Result), "
                         f"got shape {tuple(path.shape)}")
    if _is_concrete(path) and _is_concrete(scene.goal) and _is_concrete(scene.start):
        pa = np.asarray(path, np.float64)
        if not np.all(np.isfinite(pa)):
            raise ValueError("result: the path has non-finite points")
        for name, i, want in (("start", 0, scene.start), ("goal", -1, scene.goal)):
            gap = float(np.linalg.norm(pa[i] - np.asarray(want, np.float64)))
            if not gap <= GOAL_TOLERANCE:
                raise ValueError(f"result: the path {'starts' if i == 0 else 'ends'} at "
                                 f"{tuple(pa[i].round(4))}, {gap:.3g} from scene.{name} "
                                 f"{tuple(np.asarray(want).round(4))} (tolerance "
                                 f"{GOAL_TOLERANCE})")
    return jnp.asarray(path)


def default_steps(scene, dt: float) -> int:
    """Default step count: ``4 (H + W) / dt``, time for a vehicle of unit speed to cross the
    map twice."""
    h, w = np.shape(scene.grid)[-2:]
    return int(round(DEFAULT_CROSSINGS * (h + w) / dt))


def _pass_table(scene, result, dt, steps, params):
    """:func:`jaxabc.hindsight.pass_table` for ``params.timed_pass``, which needs a concrete
    scene and path (it is computed on the host before the rollouts)."""
    from jaxabc import hindsight as _hs

    path = getattr(result, "path", result)
    if not all(_is_concrete(a) for a in jax.tree_util.tree_leaves((scene, path))):
        raise ValueError("params: timed_pass needs a concrete scene and path (its table is "
                         "computed before the rollouts); vmap over keys, not scenes")
    return _hs.pass_table(scene, path, dt=dt, steps=steps, params=params)


def simulate(scene, result, *, key, dt: float = 0.1, steps: int | None = None,
             rules: bool = True, params: AvoidParams | None = None) -> Rollout:
    """Simulates the vehicle following a planned path among the scene's movers.

    Args:
      scene: an unbatched :class:`jaxabc.Scene` (its movers, current and speed).
      result: a :class:`jaxabc.Result` (its ``path``) or a path array ``(P, 2)``, ``P >= 2``,
        from ``scene.start`` to ``scene.goal`` (within ``GOAL_TOLERANCE``; checked when the
        path is concrete).
      key: PRNG key for the movers' random walk; ``jax.vmap`` over keys for Monte Carlo.
      dt: time step, a finite Python number > 0 (static).
      steps: number of steps, an integer >= 1 (static); default ``4 (H + W) / dt``, enough
        for a vehicle of unit speed to cross the map twice.
      rules: apply the avoidance rules (``False``: follow the path blindly).
      params: :class:`AvoidParams`. With ``timed_pass``, the table of
        :func:`jaxabc.hindsight.pass_table` is computed first (the scene and path must be
        concrete: vmap over keys, not scenes), and the vehicle passes trapped movers by it.

    The mission ends when the vehicle arrives: from then on nothing moves, and the remaining
    rows of the trajectories repeat the final state. Steps run in chunks of ``CHUNK`` and stop
    after the chunk of arrival, so a single rollout costs what its mission takes, and a
    vmapped batch what its slowest rollout takes (:func:`simulate_batch` does not wait for
    the slowest). Under a vmap every branch of the policy runs at every step: in a scene with
    a trapped mover that includes the patient vehicle's finer prediction (``patient_samples``),
    which :func:`simulate_batch` computes only for the rollouts that need it.
    ``reached`` is True when the vehicle arrived at the path's end and ended within
    ``GOAL_TOLERANCE`` of ``scene.goal``.

    Raises:
      ValueError: a batched scene, a path of the wrong shape or not from start to goal, bad
        ``dt``, ``steps`` or ``params``.

    Returns:
      A :class:`Rollout`.

    Examples:
      >>> import jax, numpy as np, jaxabc
      >>> mv = jaxabc.Movers.constant_velocity([[6.0, 2.0]], [[-0.5, 0.0]])
      >>> sc = jaxabc.Scene.from_grid(np.zeros((4, 8), bool), (1.0, 2.0), (7.0, 2.0), movers=mv)
      >>> run = jaxabc.simulate(sc, np.array([[1.0, 2.0], [7.0, 2.0]]), key=jax.random.key(0))
      >>> bool(run.reached), bool(run.collided)
      (True, False)
    """
    params = AvoidParams() if params is None else params
    _check(scene, result, dt, steps, params)
    steps = default_steps(scene, dt) if steps is None else int(steps)
    env = make_env(scene, result, dt=dt, params=params)
    if params.timed_pass and rules:
        env = env._replace(passes=_pass_table(scene, result, dt, steps, params))
    policy = rules_policy if rules else blind_policy
    keys = jax.random.split(key, steps)
    obs, st = reset(keys[0], scene, env)
    # Step i's movers move with keys[i]: reset made step 0's move, step i makes step i + 1's.
    nxt = jnp.concatenate([keys[1:], keys[-1:]])

    def tick(carry, k):
        obs, st = carry
        obs, st, frame = step(k, st, policy(obs, env), env)
        return (obs, st), frame

    (_, final), frames, n_run = scan_until(tick, (obs, st), nxt, chunk=CHUNK,
                                           done=lambda c: jnp.isfinite(c[1].arrived))
    return summarize(final, frames, n_run, env, scene.goal)


# --------------------------------------------------------------------------------------------
# Many rollouts: a pool of slots that never waits for the slowest rollout
# --------------------------------------------------------------------------------------------


NEAREST = 2  # slots with at most this many movers near get a prediction over those alone


def _only_near(obs: Observation, near, k: int) -> Observation:
    """``obs`` with the movers cut down to the first ``k`` near ones (in their order; exact for
    :func:`choose` when at most ``k`` are near: the others count for nothing there)."""
    idx = jnp.nonzero(near, size=k, fill_value=0)[0]
    valid = jnp.arange(k) < jnp.sum(near)
    mv = MoverView(*(None if a is None else a[idx] for a in obs.movers))
    return obs._replace(movers=mv._replace(live=mv.live & valid & near[idx]))


def _gathered(fn, need, src, out, group: int):
    """``out`` with rows ``i`` where ``need[i]`` replaced by ``fn(row i of src)``, computing
    ``fn`` (vmapped) ``group`` rows at a time for the needed rows alone."""
    n = jnp.sum(need)

    def run(out):
        order = jnp.argsort(~need, stable=True)  # the rows that need it first

        def body(carry):
            i, out = carry
            idx = jax.lax.dynamic_slice_in_dim(order, i * group, group)
            got = jax.vmap(fn)(jax.tree_util.tree_map(lambda a: a[idx], src))
            valid = i * group + jnp.arange(group) < n
            return i + 1, jax.tree_util.tree_map(
                lambda a, g: a.at[idx].set(jnp.where(
                    valid.reshape((-1,) + (1,) * (g.ndim - 1)), g, a[idx])), out, got)

        return jax.lax.while_loop(lambda c: c[0] * group < n, body,
                                  (jnp.asarray(0, jnp.int32), out))[1]

    # Most steps of most slots need nothing: then not even the ordering is computed.
    return jax.lax.cond(n > 0, run, lambda out: out, out)


def _grouped_rules(obs: Observation, busy, env: Env, group: int) -> Action:
    """:func:`rules_policy` for a batch of slots, computing the prediction only where it is
    needed. The slots that are ``busy`` and have at most ``NEAREST`` movers within the safety
    distance check the rule's own action first (:func:`rule_check`, over those movers alone:
    all a step needs when the rule keeps ``buffer``); the slots where it does not, and those
    with more movers near, get the prediction of every candidate action (:func:`choose`);
    both ``group`` slots at a time, gathered. The rest keep going (what the rules do then)."""
    s = busy.shape[0]
    dtype = obs.vehicle.s_nom.dtype
    params, fine = env.params, _patient_params(env)
    near = jax.vmap(lambda o: near_mask(o, params))(obs)  # (S, M)
    count = jnp.where(busy, jnp.sum(near, -1), 0)
    acts = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (s,) + a.shape), _keep(dtype))
    m = obs.movers.pos.shape[1]
    k = min(NEAREST, m)
    if fine is not None:
        # Patient slots: the finer prediction of every candidate action.
        slow = (count > 0) & jax.vmap(lambda o: _is_patient(o, params))(obs)
        acts = _gathered(lambda o: choose(o, env.corridor, fine), slow, obs, acts, group)
        count = jnp.where(slow, 0, count)
    few = (count > 0) & (count <= k)
    cut = (obs, near)

    def cut_obs(src):
        o, nr = src
        return _only_near(o, nr, k) if k < m else o

    def first(src):
        return rule_check(cut_obs(src), env.corridor, env.params)

    acts, ok = _gathered(first, few, cut, (acts, jnp.zeros(s, bool)), group)

    def full(src):
        return choose(cut_obs(src), env.corridor, env.params)

    acts = _gathered(full, few & ~ok, cut, acts, group)
    if k < m:
        acts = _gathered(lambda o: choose(o, env.corridor, env.params), count > k, obs, acts,
                         group)
    return acts


@functools.partial(jax.jit, static_argnames=("dt", "params"))
def _pool_reset(scene, path, keys, obs, st, fresh, shuttle, *, dt, params):
    env = _env(scene, path, dt, params, shuttle)
    o2, s2 = jax.vmap(lambda k: reset(k, scene, env))(keys)

    def pick(new, old):
        return jnp.where(fresh.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)

    return (jax.tree_util.tree_map(pick, o2, obs), jax.tree_util.tree_map(pick, s2, st))


@functools.partial(jax.jit, static_argnames=("dt", "params", "rules", "chunk", "group"))
def _pool_chunk(scene, path, step_keys, ids, t0, obs, st, low, shuttle, passes, *, dt, params,
                rules, chunk, group):
    """``chunk`` steps of the pool; ``low`` carries each slot's smallest separation and
    clearance so far over the rows of its rollout (what :func:`summarize` takes the minimum
    of: separations up to arrival, clearances of every row)."""
    env = _env(scene, path, dt, params, shuttle, passes)
    busy0 = ids >= 0
    steps = step_keys.shape[1] - chunk  # (see simulate_batch)
    rows = jnp.clip(t0[:, None] + jnp.arange(chunk), 0, step_keys.shape[1] - 1)
    ks = step_keys[jnp.maximum(ids, 0)[:, None], rows]  # (S, chunk)
    mv = env.movers

    def tick(carry, x):
        obs, st, (msep, mclr) = carry
        k, i = x
        if rules and mv.pos.shape[0] > 0:
            going = busy0 & ~jnp.isfinite(st.arrived)
            if passes is None:
                act = _grouped_rules(obs, going, env, group)
            else:
                use, timed, mixed = jax.vmap(lambda o: _timed_action(o, env))(obs)
                use, mixed = use & going, mixed & going
                clear = _gathered(lambda src: _timed_move_safe(*src, env), mixed,
                                  (obs, timed), jnp.zeros_like(mixed), group)
                use, mixed = use | (mixed & clear), mixed & ~clear
                act = _grouped_rules(obs, going & ~use & ~mixed, env, group)
                act = jax.tree_util.tree_map(lambda a, b: jnp.where(use, a, b), timed, act)
                act = _gathered(lambda o: _timed_rules(o, env), mixed, obs, act, group)
        else:
            act = jax.vmap(lambda o: blind_policy(o, env))(obs)
        obs2, st2, frame = jax.vmap(lambda k, s, a: step(k, s, a, env))(k, st, act)
        row = (t0 + i) < steps  # rows past the last step are not part of the rollout
        if mv.pos.shape[0] > 0:
            underway = row & ~jnp.isfinite(st.arrived)  # this step is at or before arrival
            sep = jnp.sqrt(jnp.sum((frame.usv[:, None, :] - frame.movers) ** 2, -1)) - mv.radius
            sep = jnp.where(mv.mask[None] & underway[:, None], sep, jnp.inf)
            msep = jnp.minimum(msep, jnp.min(sep, -1))
        mclr = jnp.minimum(mclr, jnp.where(row, env.clear_at(frame.usv), jnp.inf))
        return (obs2, st2, (msep, mclr)), frame

    (obs, st, low), frames = jax.lax.scan(tick, (obs, st, low), (ks.T, jnp.arange(chunk)))
    return obs, st, low, jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), frames)


@functools.partial(jax.jit, static_argnames=("dt", "params"))
def _pool_finish(scene, path, arrived, last, clear_low, n_run, steps, *, dt, params):
    """``reached`` and ``min_clearance`` of the pool's rollouts (as :func:`summarize` has
    them: the rows from ``n_run`` on hold the path's end)."""
    env = _env(scene, path, dt, params, None)
    end = env.corridor.path[-1]
    last = jnp.where((n_run < steps)[:, None], end, last)
    at_goal = jnp.sqrt(jnp.sum((last - scene.goal) ** 2, -1)) <= GOAL_TOLERANCE
    clear = jnp.where(n_run < steps, jnp.minimum(clear_low, env.clear_at(end)), clear_low)
    return jnp.isfinite(arrived) & at_goal, clear


def simulate_batch(scene, result, keys, *, dt: float = 0.1, steps: int | None = None,
                   rules: bool = True, params: AvoidParams | None = None, slots: int = 128,
                   chunk: int = 100, group: int = 16, progress: bool = False,
                   threads: int | None = None, _passes=None) -> Rollout:
    """Many rollouts of :func:`simulate`, one per key, without waiting for the slowest.

    The rollouts run in a pool of ``slots`` jitted in lock-step, ``chunk`` steps at a time;
    after each chunk the rollouts that have arrived (or used up ``steps``) leave the pool and
    waiting ones take their slots, so a long tail of slow rollouts costs only its own steps.
    Within a step, the rules' prediction is computed only for the slots that have a mover
    within the safety distance (``group`` at a time); the others keep going, as the rules do
    then. The host loop runs the chunks; nothing here is traced by the caller.

    Args:
      scene, result, dt, steps, rules, params: as for :func:`simulate`.
      keys: ``(N,)`` PRNG keys, one per rollout (``jax.random.split(key, N)``).
      slots: rollouts simulated side by side (rounded up to a multiple of ``group``).
      chunk: steps between refills of the pool.
      group: slots whose prediction is computed together.
      progress: show a progress bar over the rollouts (:func:`jaxabc.progress.bar`).
      threads: split the keys into this many parts, each run by its own pool from its own
        host thread at the same time (default: the CPU cores of this process on the CPU, 1
        elsewhere). XLA runs one pool's steps on about one core; on 2 cores 1000 rollouts of
        ``scenes.paper_movers(3)`` took 2.8 s instead of 5.0 s (``paper_movers(1)``: 2.6 s
        instead of 3.9 s), with the same rollouts.

    Returns:
      A :class:`Rollout` with a leading axis ``N``: row ``b`` is what
      ``simulate(scene, result, key=keys[b], ...)`` returns (same steps, same random walks;
      floating-point results may differ in the last bits, the batch being computed in a
      different order).

    Examples:
      >>> import jax, numpy as np, jaxabc
      >>> mv = jaxabc.Movers.random_walk([[4.0, 2.5]], step=0.3)
      >>> sc = jaxabc.Scene.from_grid(np.zeros((4, 8), bool), (1.0, 2.0), (7.0, 2.0), movers=mv)
      >>> runs = jaxabc.simulate_batch(sc, np.array([[1.0, 2.0], [7.0, 2.0]]),
      ...                              jax.random.split(jax.random.key(0), 3), slots=2)
      >>> runs.usv.shape, bool(runs.collided.any())
      ((3, 480, 2), False)
    """
    from jaxabc import progress as _progress

    params = AvoidParams() if params is None else params
    path = _check(scene, result, dt, steps, params)
    steps = default_steps(scene, dt) if steps is None else int(steps)
    keys = jnp.asarray(keys)
    from jaxabc import batching

    threads = batching.default_threads(threads)
    passes = _passes
    if threads > 1 and keys.ndim == 1 and keys.shape[0] >= 2:
        if passes is None and params.timed_pass and rules:
            passes = _pass_table(scene, path, dt, steps, params)  # once for every pool
            if passes is None:  # nothing to time: the pools need not look again
                params = params._replace(timed_pass=False)
        return _threaded_rollouts(scene, path, keys, threads, progress, dict(
            dt=dt, steps=steps, rules=rules, params=params, slots=slots, chunk=chunk,
            group=group, _passes=passes))
    if not jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) or keys.ndim != 1:
        raise ValueError(f"keys: expected a 1-d array of PRNG keys (jax.random.split(key, n)),"
                         f" got dtype {keys.dtype} and shape {keys.shape}")
    for name, v in (("slots", slots), ("chunk", chunk), ("group", group)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
    n = keys.shape[0]
    group = int(min(group, slots, max(n, 1)))
    s = -(-int(min(slots, max(n, 1))) // group) * group
    chunk = int(min(chunk, steps))
    split = jax.vmap(lambda k: jax.random.split(k, steps))(keys)  # (N, steps)
    # Step i's movers move with split[i]: reset makes step 0's move, step i makes step i + 1's.
    step_keys = jnp.concatenate([split[:, 1:], jnp.repeat(split[:, -1:], chunk + 1, 1)], 1)
    m = scene.movers.pos.shape[0]
    dtype = np.float32
    usv = np.zeros((n, steps, 2), dtype)
    mov = np.zeros((n, steps, m, 2), dtype)
    rule = np.zeros((n, steps), np.int32)
    speed = np.zeros((n, steps), dtype)
    n_run = np.zeros(n, np.int32)
    ids = np.full(s, -1, np.int64)
    t0 = np.zeros(s, np.int64)
    pending = 0
    first = split[:, 0]
    # The trapped movers' segments, found once for the whole pool; without a trapped mover
    # the programs are built without the shuttling prediction (the same result; it costs
    # about a tenth of the rollouts' time where it is computed).
    shuttle = shuttles(scene, dt=dt)
    shuttle = shuttle if bool(np.any(np.isfinite(np.asarray(shuttle)))) else None
    if passes is None and params.timed_pass and rules:
        passes = _pass_table(scene, path, dt, steps, params)
    kw = dict(dt=float(dt), params=params)
    o0, s0 = jax.vmap(lambda k: reset(k, scene, _env(scene, path, dt, params, shuttle)))(
        jnp.repeat(first[:1], s))
    obs, st = o0, s0
    finals = {name: np.zeros((n,) + a.shape[1:], a.dtype)
              for name, a in zip(EnvState._fields, st, strict=True)}
    inf = np.full(s, np.inf, dtype)
    low = (jnp.asarray(inf), jnp.asarray(inf))  # each slot's smallest separation, clearance
    min_sep = np.full(n, np.inf, dtype)
    min_clear = np.full(n, np.inf, dtype)
    with _progress.bar(n, enabled=progress, desc="rollouts", unit="rollout") as bar:
        while True:
            free = np.nonzero(ids < 0)[0][: n - pending]
            if free.size:
                new = np.arange(pending, pending + free.size)
                fresh = np.zeros(s, bool)
                fresh[free] = True
                ids[free], t0[free] = new, 0
                pending += free.size
                kk = first[np.maximum(ids, 0)]
                obs, st = _pool_reset(scene, path, kk, obs, st, jnp.asarray(fresh), shuttle,
                                      **kw)
                low = tuple(jnp.where(jnp.asarray(fresh), jnp.inf, a) for a in low)
            busy = ids >= 0
            if not busy.any():
                break
            obs, st, low, fr = _pool_chunk(scene, path, step_keys, jnp.asarray(ids),
                                           jnp.asarray(t0), obs, st, low, shuttle,
                                           passes, rules=bool(rules),
                                           chunk=chunk, group=group, **kw)
            fr = jax.tree_util.tree_map(np.asarray, fr)
            b = np.nonzero(busy)[0]
            r = t0[b, None] + np.arange(chunk)
            ok = r < steps
            bi, ci = np.nonzero(ok)
            dst, row = ids[b][bi], r[bi, ci]
            usv[dst, row] = fr.usv[b[bi], ci]
            mov[dst, row] = fr.movers[b[bi], ci]
            rule[dst, row] = fr.rule[b[bi], ci]
            speed[dst, row] = fr.speed[b[bi], ci]
            t0[b] += chunk
            arrived = np.isfinite(np.asarray(st.arrived))
            done = b[arrived[b] | (t0[b] >= steps)]
            if done.size:
                for name, a in zip(EnvState._fields, st, strict=True):
                    finals[name][ids[done]] = np.asarray(a)[done]
                n_run[ids[done]] = np.minimum(t0[done], steps)
                min_sep[ids[done]] = np.asarray(low[0])[done]
                min_clear[ids[done]] = np.asarray(low[1])[done]
                ids[done] = -1
                bar.update(int(done.size))
    # The rows from n_run on were not simulated (the mission was over): they repeat the final
    # state, as summarize() has them.
    end = np.asarray(path[-1], dtype)
    for b in np.nonzero(n_run < steps)[0]:
        r0 = n_run[b]
        usv[b, r0:] = end
        mov[b, r0:] = finals["pos"][b]
        rule[b, r0:] = KEEP
        speed[b, r0:] = finals["k"][b]
    reached, min_clear = _pool_finish(scene, path, finals["arrived"], usv[:, -1], min_clear,
                                      n_run, steps, **kw)
    return Rollout(usv=jnp.asarray(usv), movers=jnp.asarray(mov), rule=jnp.asarray(rule),
                   speed=jnp.asarray(speed), reached=reached,
                   collided=jnp.asarray(min_sep < 0), arrival_time=jnp.asarray(finals["arrived"]),
                   min_separation=jnp.asarray(min_sep), min_clearance=min_clear)


def _threaded_rollouts(scene, path, keys, threads, progress, kw):
    """:func:`simulate_batch` on ``threads`` contiguous parts of ``keys``, one pool per host
    thread, joined in key order."""
    from concurrent.futures import ThreadPoolExecutor

    from jaxabc import progress as _progress

    n = keys.shape[0]
    size = -(-n // min(threads, n))
    # Parts of one size (the last padded with its last key, the extra rollouts dropped), so
    # that every pool has the same shapes and one compilation serves all.
    padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], -n % size, 0)])
    parts = [padded[i:i + size] for i in range(0, n, size)]
    with _progress.bar(n, enabled=progress, desc="rollouts", unit="rollout") as bar:
        def run(i):
            out = simulate_batch(scene, path, parts[i], threads=1, **kw)
            bar.update(min(size, n - i * size))
            return out

        with ThreadPoolExecutor(len(parts)) as ex:
            outs = list(ex.map(run, range(len(parts))))
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, 0)[:n], *outs)
