"""A union of many balls as one vectorised node (atoms, particles, exclusion spheres).

A binary `union` tree of n balls would be n nested Python nodes: the SDF would be traced and
compiled as n separate kernels.  `BallUnion` keeps the centres and radii as two array leaves
and reduces over them, so the cost grows with the data, not with the compile.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractGeometry, no_closed_form
from .._numerics import safe_norm, safe_normalize, vmin
from .._validation import finite, positive
from ..sampling import (
    bounding_box_interior,
    csg_boundary_measure_estimate,
    csg_boundary_quadrature,
    csg_measure_estimate,
)
from ..shapes._ball import unit_ball_volume


class BallUnion(AbstractGeometry):
    """Union of balls with `centers` (n, dim) and `radii` (n,) (or one radius for all).

    SDF: min_i(|x - c_i| - r_i), exact outside the union and a 1-Lipschitz bound inside (as
    for any union).  Boundary sampling treats all spheres as one leaf (a sphere chosen in
    proportion to its area, then a uniform point on it) and keeps the points not inside
    another ball, so overlapping atoms are not double counted.
    """

    centers: Float[Array, "n dim"] = eqx.field(converter=finite("centers"))
    radii: Float[Array, " n"] = eqx.field(converter=positive("radii"))

    def __check_init__(self):
        shape = jnp.shape(self.centers)
        if len(shape) != 2 or shape[1] not in (2, 3) or shape[0] < 1:
            raise ValueError(f"BallUnion centers must have shape (n, 2) or (n, 3), got {shape}")
        if jnp.shape(self.radii) not in ((), (shape[0],)):
            raise ValueError(
                f"BallUnion radii must be a scalar or have shape ({shape[0]},), "
                f"got shape {jnp.shape(self.radii)}"
            )

    @property
    def dim(self) -> int:
        return self.centers.shape[-1]

    @property
    def _piecewise_boundary(self) -> bool:
        return True

    def _radii(self) -> Float[Array, " n"]:
        return jnp.broadcast_to(self.radii, self.centers.shape[:1])

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        r = self._radii()[:, None]
        return jnp.stack([jnp.min(self.centers - r, 0), jnp.max(self.centers + r, 0)], -1)

    def _sdf(self, x):
        return vmin(safe_norm(x[None, :] - self.centers) - self._radii())

    def _sphere_areas(self) -> Float[Array, " n"]:
        d = self.dim
        return d * unit_ball_volume(d) * self._radii() ** (d - 1)

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        k_ball, k_dir = jax.random.split(key)
        areas = self._sphere_areas()
        ball = jax.random.categorical(k_ball, jnp.log(jax.lax.stop_gradient(areas)), shape=(m,))
        dirs = safe_normalize(jax.random.normal(k_dir, (m, self.dim), self.centers.dtype))
        points = self.centers[ball] + self._radii()[ball][:, None] * dirs
        return points, dirs, jnp.full((m,), jnp.sum(areas))

    def _leaf_sdfs(self, x):
        return self._sdf(x)[None]  # one leaf: its candidates come as one block

    @property
    def measure(self) -> Float[Array, ""]:
        raise no_closed_form(self, "area / volume", "measure_estimate")

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        raise no_closed_form(self, "boundary measure", "boundary_measure_estimate")

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray):
        return csg_boundary_quadrature(self, n, key)

    def _measure_estimate(self, n: int, key: PRNGKeyArray):
        return csg_measure_estimate(self, n, key)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray):
        return csg_boundary_measure_estimate(self, n, key)

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)
