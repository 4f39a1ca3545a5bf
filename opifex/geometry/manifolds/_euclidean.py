"""`EuclideanManifold`: flat R^dim as a Riemannian manifold (the identity factor of products)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._numerics import default_float, safe_norm, vdot
from .._validation import check_int
from ._base import AbstractManifold


class EuclideanManifold(AbstractManifold):
    """R^dim with the standard inner product: exp_x(v) = x + v, log_x(y) = y - x, parallel
    transport is the identity and the Riemannian gradient is the Euclidean one.

    Args:
        dim: dimension (>= 1).
    """

    dim: int = eqx.field(static=True)

    def __check_init__(self):
        check_int(self.dim, "dim")

    @property
    def ambient_dim(self) -> int:
        return self.dim

    def _exp(self, x, v):
        return x + v

    def _log(self, x, y):
        return y - x

    def _distance(self, x, y):
        return safe_norm(y - x)

    def _inner(self, x, u, v):
        return vdot(u, v)

    def _project(self, x, v):
        return v

    def _project_point(self, y):
        return y

    def _retract(self, x, v):
        return x + v

    def _transport(self, x, y, v):
        return v

    def _egrad_to_rgrad(self, x, g):
        return g

    def _tangent_basis(self, x):
        return jnp.eye(self.dim, dtype=x.dtype)

    def _normal_to_tangent(self, x, xi):
        return xi

    def _violation(self, x):
        return jnp.zeros((), x.dtype)

    def sample_uniform(
        self, n_points: int, key: PRNGKeyArray, scale: float = 1.0
    ) -> Float[Array, "n_points dim"]:
        """`n_points` draws of N(0, scale^2 I) (R^dim has infinite volume, so no uniform law
        exists; this matches `HyperbolicManifold.sample_uniform`'s Gaussian convention).
        Returns shape `(n_points, dim)` in the default float dtype."""
        n = check_int(n_points, "n_points")
        return scale * jax.random.normal(key, (n, self.dim), default_float())
