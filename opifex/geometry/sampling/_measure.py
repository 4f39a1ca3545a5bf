"""Monte-Carlo area / volume and boundary measure of geometries without a closed form.

Each estimator is one batch of `n` independent proposals (no rejection loop, so the result is
differentiable where stated) and returns the mean of `n` i.i.d. terms with the standard error
std(terms) / sqrt(n).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, PRNGKeyArray

from .._numerics import vsum
from ._pieces import boundary_candidates


def _mean_and_stderr(terms: Array):
    from .._base import MeasureEstimate

    n = terms.shape[0]
    mean = jnp.mean(terms)
    # the unbiased sample variance; n >= 2 is guaranteed by the callers' minimum
    var = jnp.sum((terms - mean) ** 2) / max(n - 1, 1)
    return MeasureEstimate(mean, jnp.sqrt(var / n))


def _at_least_two(n: int) -> int:
    return max(n, 2)


def csg_measure_estimate(geometry, n: int, key: PRNGKeyArray):
    """Area / volume of a sharp CSG tree by the divergence theorem on its boundary.

    |Omega| = (1/dim) * integral over the boundary of (x - c) . n dS for any point c (the
    divergence of (x - c) / dim is 1); c is the centre of the bounding box, which keeps the
    terms small.  The boundary integral is estimated on `n` proposals uniform on the leaves'
    boundaries, of which the kept ones (on the result's boundary, coincident pieces once)
    contribute total_leaf_measure * (x - c) . n / dim.

    Gradient: the Hadamard shape derivative d|Omega| = integral of V . n dS, V the boundary's
    velocity, estimated on the same points: the proposals are reparameterised points of their
    leaves, so d x_k / d theta is the velocity of the piece they lie on (its tangential part
    does not matter once dotted with n).  It enters as a term of value zero.
    """
    n = _at_least_two(n)
    c = boundary_candidates(geometry, n, key)
    x = jax.lax.stop_gradient(c.points)
    nu = jax.lax.stop_gradient(c.normals)
    centre = jax.lax.stop_gradient(jnp.mean(geometry.bounds, axis=1))
    weight = c.keep.astype(x.dtype) * c.total
    terms = weight * vsum((x - centre[None, :]) * nu) / geometry.dim
    estimate = _mean_and_stderr(terms)
    velocity = jnp.mean(weight * vsum((c.points - x) * nu))  # zero; carries the gradient
    return estimate._replace(value=estimate.value + velocity)


def csg_boundary_measure_estimate(geometry, n: int, key: PRNGKeyArray):
    """Boundary measure of a sharp CSG tree: total leaf measure times the kept fraction of `n`
    proposals on the leaves' boundaries (no gradient)."""
    n = _at_least_two(n)
    c = jax.lax.stop_gradient(boundary_candidates(geometry, n, key))
    return _mean_and_stderr(c.keep.astype(c.points.dtype) * c.total)


def box_measure_estimate(geometry, n: int, key: PRNGKeyArray):
    """Area / volume of any geometry from `n` uniform points in its bounding box (no
    gradient): box measure times the fraction inside."""
    n = _at_least_two(n)
    bounds = jax.lax.stop_gradient(geometry.bounds)
    lo, hi = bounds[:, 0], bounds[:, 1]
    x = jax.random.uniform(key, (n, geometry.dim), bounds.dtype, lo[None, :], hi[None, :])
    inside = jax.lax.stop_gradient(jax.vmap(geometry._sdf)(x) <= 0)
    return _mean_and_stderr(inside.astype(bounds.dtype) * jnp.prod(hi - lo))


def band_boundary_measure_estimate(geometry, n: int, key: PRNGKeyArray, rel_width: float = 1e-2):
    """Boundary measure of any SDF by the coarea formula (for smooth blends, no gradient).

    integral over |d| < w of |grad d| dx = integral_{-w}^{w} |{d = t}| dt, so the mean of
    V_box |grad d| 1[|d| < w] / (2w) over `n` uniform points in the padded bounding box
    estimates the average measure of the level sets |t| < w, w = rel_width times the box
    diagonal.  That average equals the zero level set's measure up to O(w^2) (a 2D offset
    curve's length is linear in t).
    """
    n = _at_least_two(n)
    bounds = jax.lax.stop_gradient(geometry.bounds)
    lo, hi = bounds[:, 0], bounds[:, 1]
    width = rel_width * jnp.sqrt(jnp.sum((hi - lo) ** 2))
    lo, hi = lo - width, hi + width
    x = jax.random.uniform(key, (n, geometry.dim), bounds.dtype, lo[None, :], hi[None, :])
    d, g = jax.vmap(jax.value_and_grad(geometry._sdf))(x)
    gnorm = jnp.sqrt(vsum(g * g))
    terms = jnp.where(jnp.abs(d) < width, gnorm, 0.0) * jnp.prod(hi - lo) / (2 * width)
    return _mean_and_stderr(jax.lax.stop_gradient(terms))
