"""`TangentSpace`: the tangent space T_x M of a manifold at a base point, with a basis."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, eps
from .._validation import is_traced
from ._base import AbstractManifold


class TangentSpace(eqx.Module):
    """The tangent space of `manifold` at `base_point` (shape `(ambient_dim,)` or batched
    `(..., ambient_dim)`): projection, the metric, and coordinates in an orthonormal basis.

    The basis is `manifold.tangent_basis(base_point)`: `dim` ambient vectors, orthonormal in
    the Riemannian metric at the base point.  `to_coordinates` and `from_coordinates` are
    inverse isometries between the tangent space and R^dim with its dot product.

    Args:
        manifold: any `AbstractManifold`.
        base_point: a point of the manifold, `(..., ambient_dim)`.  A concrete base point off
            the manifold (constraint violated by more than 1e3 * sqrt(eps)) raises
            `ValueError`.
    """

    manifold: AbstractManifold
    base_point: Float[Array, "... n"] = eqx.field(converter=as_float_array)

    def __check_init__(self):
        if not isinstance(self.manifold, AbstractManifold):
            raise ValueError(
                f"manifold must be an AbstractManifold, got {type(self.manifold).__name__}"
            )
        n = self.manifold.ambient_dim
        if self.base_point.ndim == 0 or self.base_point.shape[-1] != n:
            raise ValueError(
                f"base_point must have shape (..., {n}) for {type(self.manifold).__name__}"
                f"(dim={self.manifold.dim}), got shape {self.base_point.shape}"
            )
        if not is_traced(self.base_point):
            viol = np.asarray(self.manifold.constraint_violation(self.base_point))
            limit = 1e3 * np.sqrt(eps(self.base_point.dtype))
            if np.any(viol > limit):
                raise ValueError(
                    f"base_point must lie on the manifold, but its constraint is violated by "
                    f"up to {viol.max():.3g} (tolerance {limit:.1e})"
                )

    @property
    def dim(self) -> int:
        """Dimension of the tangent space (the manifold's intrinsic dimension)."""
        return self.manifold.dim

    @property
    def basis(self) -> Float[Array, "... dim n"]:
        """Orthonormal basis (rows) in ambient coordinates, `(..., dim, ambient_dim)`."""
        return self.manifold.tangent_basis(self.base_point)

    def project(self, v: Float[ArrayLike, "... n"]) -> Float[Array, "... n"]:
        """Orthogonal projection of ambient vectors onto this tangent space."""
        return self.manifold.project(self.base_point, v)

    def inner(
        self, u: Float[ArrayLike, "... n"], v: Float[ArrayLike, "... n"]
    ) -> Float[Array, "..."]:
        """The Riemannian inner product at the base point."""
        return self.manifold.inner(self.base_point, u, v)

    def norm(self, v: Float[ArrayLike, "... n"]) -> Float[Array, "..."]:
        """The Riemannian norm at the base point."""
        return self.manifold.norm(self.base_point, v)

    def to_coordinates(self, v: Float[ArrayLike, "... n"]) -> Float[Array, "... dim"]:
        """Coordinates c_i = g_x(e_i, v) of (the tangent part of) v in the basis e."""
        v = as_float_array(v)
        e = self.basis
        x = self.base_point
        # inner(x, e_i, v) for all i at once: put the basis index in a batch axis.
        return self.manifold.inner(x[..., None, :], e, v[..., None, :])

    def from_coordinates(self, coords: Float[ArrayLike, "... dim"]) -> Float[Array, "... n"]:
        """The tangent vector sum_i c_i e_i with coordinates `coords`."""
        coords = as_float_array(coords)
        if coords.ndim == 0 or coords.shape[-1] != self.dim:
            raise ValueError(f"coords must have shape (..., {self.dim}), got shape {coords.shape}")
        basis = self.basis
        batch = jnp.broadcast_shapes(coords.shape[:-1], basis.shape[:-2])
        coords = jnp.broadcast_to(coords, (*batch, self.dim))
        basis = jnp.broadcast_to(basis, (*batch, *basis.shape[-2:]))
        return jnp.sum(coords[..., :, None] * basis, axis=-2)

    def exp(self, v: Float[ArrayLike, "... n"]) -> Float[Array, "... n"]:
        """exp at the base point."""
        return self.manifold.exp(self.base_point, v)

    def log(self, y: Float[ArrayLike, "... n"]) -> Float[Array, "... n"]:
        """log at the base point."""
        return self.manifold.log(self.base_point, y)
