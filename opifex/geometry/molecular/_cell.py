"""Periodic cells: general triclinic lattices, fractional coordinates, wrapping, minimum image.

Rows of `lattice_vectors` are the lattice vectors a_1, a_2, a_3 (the convention of ASE and
most MD codes): a Cartesian point is x = f @ L for fractional coordinates f.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, safe_norm
from .._validation import is_traced


def _as_lattice(x: ArrayLike) -> Array:
    lat = as_float_array(x)
    if is_traced(lat) and lat.ndim == 2 and lat.shape[0] == lat.shape[1]:
        # concrete lattices get a ValueError in __check_init__; traced ones fail at run time
        scale = jnp.prod(safe_norm(lat))
        lat = eqx.error_if(
            lat,
            ~(jnp.abs(jnp.linalg.det(lat)) > 1e-10 * scale),
            "PeriodicCell lattice_vectors are singular (the cell has zero volume)",
        )
    return lat


class PeriodicCell(eqx.Module):
    """A periodic cell spanned by the rows of `lattice_vectors` (shape (d, d), d = 2 or 3).

    Left-handed lattices (negative determinant) are accepted: `volume` is |det L| and every
    operation works in fractional coordinates, which do not care about handedness.  Singular
    lattices (zero volume, or not finite) raise `ValueError` at construction.
    """

    lattice_vectors: Float[Array, "d d"] = eqx.field(converter=_as_lattice)

    def __check_init__(self):
        shape = jnp.shape(self.lattice_vectors)
        if shape not in ((2, 2), (3, 3)):
            raise ValueError(
                f"PeriodicCell lattice_vectors must have shape (3, 3) or (2, 2) with one "
                f"lattice vector per row, got shape {shape}"
            )
        if not is_traced(self.lattice_vectors):
            lat = np.asarray(self.lattice_vectors, np.float64)
            if not np.all(np.isfinite(lat)):
                raise ValueError("PeriodicCell lattice_vectors must be finite")
            scale = np.prod(np.linalg.norm(lat, axis=1))
            if scale == 0 or abs(np.linalg.det(lat)) <= 1e-10 * scale:
                raise ValueError(
                    "PeriodicCell lattice_vectors are singular (the cell has zero volume): "
                    f"det = {np.linalg.det(lat):.3g}"
                )

    @property
    def dim(self) -> int:
        return self.lattice_vectors.shape[-1]

    @property
    def volume(self) -> Float[Array, ""]:
        """|det L| (area in 2D); differentiable and jit-safe."""
        return jnp.abs(jnp.linalg.det(self.lattice_vectors))

    @property
    def reciprocal_vectors(self) -> Float[Array, "d d"]:
        """Rows b_j with a_i . b_j = 2 pi delta_ij (the crystallographer's 2 pi convention)."""
        return 2 * jnp.pi * jnp.linalg.inv(self.lattice_vectors).T

    @property
    def perpendicular_widths(self) -> Float[Array, " d"]:
        """Distance between opposite faces along each reciprocal direction: 2 pi / |b_j|.

        A sphere of radius r fits in the cell without touching its own images iff
        2 r < min(perpendicular_widths).
        """
        return 2 * jnp.pi / safe_norm(self.reciprocal_vectors)

    def to_fractional(self, x: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Fractional coordinates f with x = f @ L."""
        x = as_float_array(x)
        return jnp.linalg.solve(self.lattice_vectors.T, x.reshape(-1, self.dim).T).T.reshape(
            x.shape
        )

    def to_cartesian(self, f: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Cartesian coordinates f @ L."""
        return as_float_array(f) @ self.lattice_vectors

    def wrap_coordinates(self, x: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Map points into the cell: fractional coordinates in [0, 1).  Idempotent."""
        f = self.to_fractional(x)
        # Snap to the nearest integer within a few ulps first: a point on a face comes back
        # from to_fractional as -5e-17 or 1 - 1e-16, which would otherwise wrap to the
        # opposite face and back on every call (not idempotent).
        nearest = jnp.round(f)
        tol = 16 * jnp.finfo(f.dtype).eps * jnp.maximum(1.0, jnp.abs(f))
        f = jnp.where(jnp.abs(f - nearest) <= tol, nearest, f)
        f = f - jnp.floor(f)
        return self.to_cartesian(f)

    def minimum_image(self, displacement: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """The shortest lattice translate of each displacement vector.

        Rounding the fractional coordinates gives the nearest image only for orthogonal
        cells; here the rounded image and its 3^d neighbours are compared, which is exact for
        any cell whose lattice is reduced enough that the nearest image is within one cell of
        the rounded one (true for Niggli/Minkowski-reduced cells and mild skews).
        """
        d = as_float_array(displacement)
        f = self.to_fractional(d)
        base = self.to_cartesian(f - jnp.round(f))
        shifts = jnp.asarray(list(itertools.product((-1, 0, 1), repeat=self.dim)), d.dtype)
        offsets = shifts @ self.lattice_vectors  # (3^d, d)

        def nearest(v):
            candidates = v[None, :] + offsets
            return candidates[jnp.argmin(safe_norm(candidates))]

        flat = base.reshape(-1, self.dim)
        return jax.vmap(nearest)(flat).reshape(d.shape)

    def minimum_image_distance(
        self, a: Float[ArrayLike, "... d"], b: Float[ArrayLike, "... d"]
    ) -> Float[Array, "..."]:
        """Distance between a and the nearest periodic image of b."""
        return safe_norm(self.minimum_image(as_float_array(b) - as_float_array(a)))
