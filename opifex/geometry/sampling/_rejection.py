"""Exact rejection sampling with static output shapes.

`rejection_fill` runs rounds of `m` proposals inside `lax.while_loop` until `n` have been
accepted, so the output is always exactly `n` accepted samples (never padded with points that
failed the test).  Proposals must be independent and identically distributed across their
positions; then keeping the first accepted ones of the last round is unbiased and the result
is an exact draw from the proposal distribution conditioned on acceptance.  (An earlier
version shuffled each round instead; `jax.random.permutation` is a sort and cost 90% of the
sampling time on CPU.)  If the acceptance rate is so low that
`max_rounds` rounds do not fill the buffer, an `equinox.EquinoxRuntimeError` names the shortfall.

The samplers here are not reverse-differentiable in the geometry's parameters (their points
are `stop_gradient`-ed): use a primitive's reparameterised sampler when you need gradients of
boundary integrals with respect to shape parameters.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._numerics import eps, vsum
from ._pieces import boundary_candidates

MAX_ROUNDS = 2000
MIN_PROPOSALS = 1024


def rejection_fill(
    key: PRNGKeyArray,
    n: int,
    m: int,
    dim: int,
    dtype,
    propose: Callable[[PRNGKeyArray], tuple[Array, Array, Array]],
    what: str,
    max_rounds: int = MAX_ROUNDS,
) -> tuple[Float[Array, "n dim"], Float[Array, ""]]:
    """Draw `n` accepted points; return them and the mean per-round sum of `stat`.

    `propose(key) -> (points (m, dim), accept (m,) bool, stat (m,))`.  The returned statistic
    is `sum(stat)` averaged over the rounds that ran (used for Monte-Carlo measure estimates).
    """

    def cond(state):
        _, _, count, rounds, _ = state
        return (count < n) & (rounds < max_rounds)

    def body(state):
        key, buf, count, rounds, stat_sum = state
        key, k_prop = jax.random.split(key)
        points, accept, stat = propose(k_prop)
        accepted = accept.astype(jnp.int32)
        slot = count + jnp.cumsum(accepted) - 1
        slot = jnp.where(accept & (slot < n), slot, n)  # n is out of range: dropped
        buf = buf.at[slot].set(points, mode="drop")
        count = jnp.minimum(count + jnp.sum(accepted), n).astype(jnp.int32)
        return key, buf, count, rounds + 1, stat_sum + jnp.sum(stat)

    init = (
        key,
        jnp.zeros((n, dim), dtype),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(0.0, dtype),
    )
    _, buf, count, rounds, stat_sum = jax.lax.while_loop(cond, body, init)
    buf = eqx.error_if(
        buf,
        count < n,
        f"rejection sampling of {what} accepted fewer than the requested points within "
        f"{max_rounds} rounds: the region looks empty or of zero measure",
    )
    return buf, stat_sum / jnp.maximum(rounds, 1)


def csg_boundary_quadrature(
    geometry,
    n: int,
    key: PRNGKeyArray,
    leaf_mask: tuple[bool, ...] | None = None,
    predicate: Callable[[Array], Array] | None = None,
    what: str = "CSG boundary points",
):
    """Uniform boundary sampling of a CSG tree from its primitives' boundaries.

    Rounds of proposals uniform on the union of the leaves' boundaries (`boundary_candidates`)
    are kept when they lie on the whole tree's boundary, on a piece not shared from the
    opposite side and owned by their leaf (each coincident piece counted once, by its first
    leaf; see `opifex.geometry.sampling._pieces`), until `n` are kept.  Normals are the
    tree's outward normals (so a hole's normals point into the hole).  Weights are equal and
    sum to the Monte-Carlo estimate (total leaf measure) x (kept fraction).
    """
    from .._base import BoundarySample

    m = max(n, MIN_PROPOSALS)
    dtype = geometry.bounds.dtype

    def propose(k):
        c = jax.lax.stop_gradient(boundary_candidates(geometry, m, k, leaf_mask, predicate))
        return c.points, c.keep, c.keep * (c.total / m)

    points, measure = rejection_fill(key, n, m, geometry.dim, dtype, propose, what)
    points = jax.lax.stop_gradient(points)
    # the tree's normals with live parameters (the owning leaf's oriented normal wherever the
    # boundary is smooth; at corners the average of the one-sided ones)
    normals = jax.vmap(geometry._normal)(points)
    return BoundarySample(points, normals, jnp.full((n,), measure / n))


def bounding_box_interior(geometry, n: int, key: PRNGKeyArray) -> Float[Array, "n dim"]:
    """Uniform interior sampling by rejection from the axis-aligned bounding box."""
    return bounding_box_interior_with_measure(geometry, n, key)[0]


def bounding_box_interior_with_measure(geometry, n: int, key: PRNGKeyArray):
    """As `bounding_box_interior`, also returning the Monte-Carlo area/volume estimate."""
    bounds = jax.lax.stop_gradient(geometry.bounds)
    lo, hi = bounds[:, 0], bounds[:, 1]
    box_measure = jnp.prod(hi - lo)
    m = max(2 * n, MIN_PROPOSALS)

    def propose(k):
        points = jax.random.uniform(k, (m, geometry.dim), bounds.dtype, lo[None, :], hi[None, :])
        inside = jax.vmap(geometry._sdf)(points) <= 0
        return points, inside, inside * (box_measure / m)

    return rejection_fill(key, n, m, geometry.dim, bounds.dtype, propose, "interior points")


def band_boundary_quadrature(geometry, n: int, key: PRNGKeyArray, rel_width: float = 1e-3):
    """Uniform boundary sampling of any SDF by the coarea formula (for smooth blends).

    Points uniform in the bounding box are kept in the band |d| < w (w = rel_width times the
    box diagonal), thinned with probability |grad d| (a band of SDF width 2w is 2w/|grad d|
    thick, so without thinning regions where |grad d| < 1 would be over-sampled), and
    projected onto d = 0 by three Newton steps x <- x - d grad d / |grad d|^2.  The result is
    uniform up to O((curvature * w)^2); the weights sum to the coarea estimate
    V_box * mean(|grad d| 1[|d| < w]) / (2 w).
    """
    from .._base import BoundarySample

    bounds = jax.lax.stop_gradient(geometry.bounds)
    lo, hi = bounds[:, 0], bounds[:, 1]
    width = rel_width * jnp.sqrt(jnp.sum((hi - lo) ** 2))
    lo, hi = lo - width, hi + width
    box_measure = jnp.prod(hi - lo)
    m = max(8 * n, 4 * MIN_PROPOSALS)
    value_and_grad = jax.vmap(jax.value_and_grad(geometry._sdf))

    def propose(k):
        k_pos, k_thin = jax.random.split(k)
        points = jax.random.uniform(
            k_pos, (m, geometry.dim), bounds.dtype, lo[None, :], hi[None, :]
        )
        d, g = value_and_grad(points)
        gnorm = jnp.minimum(jnp.sqrt(vsum(g * g)), 1.0)
        band = jnp.abs(d) < width
        accept = band & (jax.random.uniform(k_thin, (m,), bounds.dtype) < gnorm)
        for _ in range(3):
            d, g = value_and_grad(points)
            g2 = jnp.maximum(vsum(g * g, keepdims=True), eps(bounds.dtype))
            points = points - d[:, None] * g / g2
        stat = jnp.where(band, gnorm, 0.0) * box_measure / (2 * width * m)
        # nothing differentiable may leave the while_loop (reverse mode cannot cross it)
        return jax.lax.stop_gradient((points, accept, stat))

    points, measure = rejection_fill(
        key, n, m, geometry.dim, bounds.dtype, propose, "boundary points (band sampler)"
    )
    points = jax.lax.stop_gradient(points)
    normals = jax.vmap(geometry._normal)(points)
    return BoundarySample(points, normals, jnp.full((n,), measure / n))
