"""Gradient polish: a few optax steps on the colony's best polygon.

The path cost (:mod:`jaxabc.cost`) is differentiable in the waypoints, so once the colony has
found the right corridor, gradient descent can pull its best polygon tight around the
corners faster than further random moves. The polish minimises the same cost as the colony,
with a denser obstacle penalty (``samples`` per segment, so that the gradient cannot slip a
corner between two penalty samples), by Adam with a cosine-decayed step, projected onto the
search box after every step; it returns the cheapest iterate it saw (under the colony's own
cost). The planner then treats the polished polygon as one more candidate: it is certified
and smoothed like the colony's, and if it is not certified the colony's polygon stands.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def polish(cost_fn, x0, lower, upper, *, steps: int, learning_rate=0.03):
    """``steps`` projected Adam steps on ``cost_fn`` from ``x0``; the best iterate.

    Args:
      cost_fn: differentiable ``f(x (D,)) -> ()`` that is minimised.
      x0: ``(D,)`` start (the colony's best source).
      lower, upper: ``(D,)`` box the iterates are clipped to.
      steps: number of gradient steps (static), ``>= 1``.
      learning_rate: Adam's initial step (cells; may be traced), cosine-decayed to 0.

    Returns:
      ``(x (D,), cost ())``: of the iterates whose cost was evaluated (``x0`` and the
      first ``steps - 1`` steps), the cheapest.

    Examples:
      >>> import jax.numpy as jnp
      >>> from jaxabc import polish
      >>> f = lambda x: jnp.sum((x - 1.0) ** 2)
      >>> x, c = polish.polish(f, jnp.zeros(2), -5 * jnp.ones(2), 5 * jnp.ones(2), steps=100)
      >>> bool(c < 1e-3)
      True
    """
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps: expected an integer >= 1, got {steps!r}")
    opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps))
    value_and_grad = jax.value_and_grad(cost_fn)

    def clean(c):
        return jnp.where(jnp.isnan(c), jnp.inf, c)

    def body(carry, _):
        x, state, best_x, best_c = carry
        c, g = value_and_grad(x)
        c = clean(c)
        better = c < best_c  # the cost of x, before this step moves it
        best_x, best_c = jnp.where(better, x, best_x), jnp.where(better, c, best_c)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        u, state = opt.update(g, state, x)
        x = jnp.clip(optax.apply_updates(x, u), lower, upper)
        return (x, state, best_x, best_c), None

    init = (x0, opt.init(x0), x0, jnp.asarray(jnp.inf, x0.dtype))
    (_, _, x, c), _ = jax.lax.scan(body, init, None, length=steps)
    return x, c
