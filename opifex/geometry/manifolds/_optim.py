"""Riemannian SGD and Adam as optax `GradientTransformation`s over products of manifolds.

`manifolds` is a pytree with the structure of the parameters: each leaf is an
`AbstractManifold` (the parameter leaf is a batch of points of it, shape
`(..., ambient_dim)`, i.e. a product of copies) or `None` (an unconstrained Euclidean leaf,
updated exactly as optax's `sgd` / `adam` would).  The gradients handed to `update` are the
Euclidean ones from `jax.grad`; they are converted with `egrad_to_rgrad`.

Updates and rounding: optax applies `params + updates`, so for a manifold leaf the
transformation computes the new point x' = project_point(exp_x(step)) (or of the retraction)
itself and returns `updates = x' - x`.  `optax.apply_updates` then rebuilds x' up to one
rounding of x + (x' - x), i.e. within |x| * eps of the manifold (float64: ~2e-16 for a unit
sphere).  Because every step re-projects, that error never accumulates over iterations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, ArrayLike, Int

from ._base import AbstractManifold

ScalarOrSchedule = float | ArrayLike | Callable[[Array], Array]


def _is_factor(m) -> bool:
    return m is None or isinstance(m, AbstractManifold)


def _split(manifolds, tree, what: str) -> tuple[list, list, Any]:
    """Manifold leaves, the matching leaves of `tree`, and the treedef of `manifolds`."""
    m_leaves, m_def = jax.tree_util.tree_flatten(manifolds, is_leaf=_is_factor)
    for m in m_leaves:
        if not _is_factor(m):
            raise ValueError(
                "manifolds must be a pytree whose leaves are AbstractManifold instances or "
                f"None, got a leaf of type {type(m).__name__}"
            )
    try:
        leaves = m_def.flatten_up_to(tree)
    except (ValueError, TypeError) as err:
        raise ValueError(
            f"manifolds must have the pytree structure of the {what} (one manifold or None "
            f"per array leaf): {err}"
        ) from err
    for m, x in zip(m_leaves, leaves, strict=True):
        if m is not None and (jnp.ndim(x) == 0 or jnp.shape(x)[-1] != m.ambient_dim):
            raise ValueError(
                f"a {what} leaf of shape {jnp.shape(x)} cannot hold points of "
                f"{type(m).__name__}(dim={m.dim}): its last axis must be {m.ambient_dim}"
            )
    return m_leaves, leaves, m_def


def _learning_rate(learning_rate: ScalarOrSchedule, count: Array) -> Array:
    return learning_rate(count) if callable(learning_rate) else jnp.asarray(learning_rate)


def _move(m: AbstractManifold, x: Array, step: Array, retraction: bool) -> Array:
    """The new point after a step, re-projected onto the manifold (see module docstring)."""
    y = m.retract(x, step) if retraction else m.exp(x, step)
    return m.project_point(y)


def _carry(m: AbstractManifold, x: Array, y: Array, v: Array, retraction: bool) -> Array:
    """Move a tangent vector (a momentum) from x to y: parallel transport, or with
    `retraction=True` the projection vector transport (Absil et al. 2008, Sec. 8.1.3)."""
    return m.project(y, v) if retraction else m.parallel_transport(x, y, v)


def _check_params(params, name: str):
    if params is None:
        raise ValueError(f"{name}.update needs params (the current points) to be passed")


class RiemannianSGDState(NamedTuple):
    """State of `riemannian_sgd`: the step count and the momentum (tangent at the params;
    `None` without momentum)."""

    count: Int[Array, ""]
    momentum: Any


def riemannian_sgd(
    learning_rate: ScalarOrSchedule,
    manifolds: Any,
    momentum: float | None = None,
    retraction: bool = False,
) -> optax.GradientTransformation:
    """Riemannian gradient descent x <- exp_x(-lr * b) with heavy-ball momentum
    b <- momentum * P(b) + rgrad, P the parallel transport along the previous step.

    Bonnabel 2013, "Stochastic gradient descent on Riemannian manifolds", IEEE TAC 58(9),
    eq. 2; momentum transported as in Bécigneul & Ganea 2019, "Riemannian Adaptive
    Optimization Methods" (ICLR), Sec. 3 (the beta_2 = 0 case of their Algorithm).

    Args:
        learning_rate: a scalar or an optax schedule `count -> lr`.
        manifolds: pytree matching the params, a manifold or `None` per leaf.
        momentum: heavy-ball coefficient in [0, 1), or `None` for plain gradient descent.
        retraction: use each manifold's cheap `retract` and projection transport instead of
            `exp` and parallel transport (first order; the same fixed points).

    Returns:
        An `optax.GradientTransformation`; `update(grads, state, params)` needs `params`.
    """
    if momentum is not None and not 0.0 <= float(momentum) < 1.0:
        raise ValueError(f"momentum must be None or in [0, 1), got {momentum!r}")

    def init(params):
        _split(manifolds, params, "params")
        buf = None if momentum is None else jax.tree_util.tree_map(jnp.zeros_like, params)
        return RiemannianSGDState(jnp.zeros([], jnp.int32), buf)

    def update(grads, state, params=None):
        _check_params(params, "riemannian_sgd")
        ms, xs, treedef = _split(manifolds, params, "params")
        gs = treedef.flatten_up_to(grads)
        bufs = [None] * len(xs) if momentum is None else treedef.flatten_up_to(state.momentum)
        lr = _learning_rate(learning_rate, state.count)
        updates, new_bufs = [], []
        for m, x, g, b in zip(ms, xs, gs, bufs, strict=True):
            rg = g if m is None else m.egrad_to_rgrad(x, g)
            direction = rg if b is None else jnp.asarray(momentum, x.dtype) * b + rg
            step = -lr.astype(x.dtype) * direction
            if m is None:
                updates.append(step)
                new_bufs.append(direction)
            else:
                y = _move(m, x, step, retraction)
                updates.append(y - x)
                new_bufs.append(None if b is None else _carry(m, x, y, direction, retraction))
        new_state = RiemannianSGDState(
            optax.safe_int32_increment(state.count),
            None if momentum is None else treedef.unflatten(new_bufs),
        )
        return treedef.unflatten(updates), new_state

    return optax.GradientTransformation(init, update)


class RiemannianAdamState(NamedTuple):
    """State of `riemannian_adam`: step count, first moment (tangent at the params), second
    moment (one scalar per manifold point; per coordinate for `None` leaves) and, with
    `amsgrad`, its running maximum."""

    count: Int[Array, ""]
    mu: Any
    nu: Any
    nu_max: Any


def riemannian_adam(
    learning_rate: ScalarOrSchedule,
    manifolds: Any,
    b1: float = 0.9,
    b2: float = 0.999,
    eps: float = 1e-8,
    amsgrad: bool = False,
    retraction: bool = False,
) -> optax.GradientTransformation:
    """Riemannian Adam (RADAM; with `amsgrad=True`, RAMSGRAD).

    For each manifold factor (each point of a manifold leaf): m <- b1 P(m) + (1 - b1) g and
    v <- b2 v + (1 - b2) |g|_x^2 with g the Riemannian gradient and |.|_x the Riemannian
    norm, then x <- exp_x(-lr m_hat / (sqrt(v_hat) + eps)) with Adam's bias corrections
    m_hat = m/(1 - b1^t), v_hat = v/(1 - b2^t); P parallel-transports m along the step
    (Bécigneul & Ganea 2019, "Riemannian Adaptive Optimization Methods", ICLR, Algorithm 1
    and Sec. 4; Kingma & Ba 2015 for the bias correction).  `None` leaves get optax's
    per-coordinate Adam.

    Args:
        learning_rate: a scalar or an optax schedule `count -> lr`.
        manifolds: pytree matching the params, a manifold or `None` per leaf.
        b1, b2: moment decay rates in [0, 1).
        eps: added to sqrt(v_hat) (> 0 keeps the first step finite when g = 0).
        amsgrad: use the running maximum of v_hat (RAMSGRAD; the maximum is taken of the
            bias-corrected moment, as in `optax.amsgrad`).
        retraction: use `retract` and projection transport instead of exp and parallel
            transport.

    Returns:
        An `optax.GradientTransformation`; `update(grads, state, params)` needs `params`.
    """
    for name, value in (("b1", b1), ("b2", b2)):
        if not 0.0 <= float(value) < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    if not float(eps) >= 0.0:
        raise ValueError(f"eps must be >= 0, got {eps!r}")

    def init(params):
        ms, xs, treedef = _split(manifolds, params, "params")
        mu = jax.tree_util.tree_map(jnp.zeros_like, params)
        # Second moments: per coordinate for Euclidean leaves, per point for manifold ones.
        nu = [jnp.zeros_like(x if m is None else x[..., 0]) for m, x in zip(ms, xs, strict=True)]
        nu = treedef.unflatten(nu)
        return RiemannianAdamState(jnp.zeros([], jnp.int32), mu, nu, nu if amsgrad else None)

    def update(grads, state, params=None):
        _check_params(params, "riemannian_adam")
        ms, xs, treedef = _split(manifolds, params, "params")
        gs = treedef.flatten_up_to(grads)
        mus, nus = treedef.flatten_up_to(state.mu), treedef.flatten_up_to(state.nu)
        maxes = treedef.flatten_up_to(state.nu_max) if amsgrad else [None] * len(xs)
        count = optax.safe_int32_increment(state.count)
        lr = _learning_rate(learning_rate, state.count)
        out = {"updates": [], "mu": [], "nu": [], "nu_max": []}
        for m, x, g, mu, nu, nu_max in zip(ms, xs, gs, mus, nus, maxes, strict=True):
            dt = x.dtype
            t = count.astype(dt)
            rg = g if m is None else m.egrad_to_rgrad(x, g)
            sq = rg * rg if m is None else m.inner(x, rg, rg)
            mu = jnp.asarray(b1, dt) * mu + jnp.asarray(1.0 - b1, dt) * rg
            nu = jnp.asarray(b2, dt) * nu + jnp.asarray(1.0 - b2, dt) * sq
            mu_hat = mu / (1.0 - jnp.asarray(b1, dt) ** t)
            nu_hat = nu / (1.0 - jnp.asarray(b2, dt) ** t)
            if amsgrad:
                # running maximum of the bias-corrected moment, as optax.amsgrad does
                nu_max = jnp.maximum(nu_max, nu_hat)
                nu_hat = nu_max
            scale = 1.0 / (jnp.sqrt(nu_hat) + jnp.asarray(eps, dt))
            if m is not None:
                scale = scale[..., None]
            step = -lr.astype(dt) * scale * mu_hat
            if m is None:
                out["updates"].append(step)
                out["mu"].append(mu)
            else:
                y = _move(m, x, step, retraction)
                out["updates"].append(y - x)
                out["mu"].append(_carry(m, x, y, mu, retraction))
            out["nu"].append(nu)
            out["nu_max"].append(nu_max)
        new_state = RiemannianAdamState(
            count,
            treedef.unflatten(out["mu"]),
            treedef.unflatten(out["nu"]),
            treedef.unflatten(out["nu_max"]) if amsgrad else None,
        )
        return treedef.unflatten(out["updates"]), new_state

    return optax.GradientTransformation(init, update)
