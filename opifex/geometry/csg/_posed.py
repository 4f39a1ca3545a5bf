"""Rigid motions and uniform scaling of any geometry (primitive or CSG tree).

Both are exact: a rigid motion and a uniform scaling map the boundary to the boundary and
scale distances by 1 and |s| respectively, so `Posed` and `Scaled` keep an exact SDF exact and
a bound a bound.  Their parameters (rotation matrix, translation, factor) are array leaves and
can be fitted.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from .._base import AbstractGeometry, BoundarySample, MeasureEstimate
from .._numerics import as_float_array
from .._validation import check_shape, finite, is_traced, positive
from ..algebra import rotation_matrix_2d, so3_exp


def _as_rotation(rotation: ArrayLike) -> Array:
    """Accept an angle (2D), a rotation vector (3D) or a rotation matrix."""
    r = as_float_array(rotation)
    if r.shape == ():
        return rotation_matrix_2d(r)
    if r.shape == (3,):
        return so3_exp(r)
    if is_traced(r) and r.ndim == 2 and r.shape[0] == r.shape[1]:
        # concrete matrices get a ValueError in Posed.__check_init__; traced ones fail at run
        # time instead of silently distorting distances
        tol = 1e-4 if r.dtype == jnp.float32 else 1e-8
        gram_error = jnp.max(jnp.abs(r.T @ r - jnp.eye(r.shape[0], dtype=r.dtype)))
        r = eqx.error_if(
            r,
            (gram_error > tol) | (jnp.linalg.det(r) <= 0),
            "Posed rotation must be a proper rotation matrix (orthonormal, det +1)",
        )
    return r


class Posed(AbstractGeometry):
    """`shape` moved by the rigid motion x -> rotation @ x + translation.

    `rotation` may be given as an angle in radians (2D), a rotation vector (3D, angle times
    unit axis) or a `(dim, dim)` rotation matrix; it is stored as the matrix.
    """

    shape: AbstractGeometry
    rotation: Float[Array, "dim dim"] = eqx.field(converter=_as_rotation)
    translation: Float[Array, " dim"] = eqx.field(converter=finite("translation"))

    def __check_init__(self):
        d = self.shape.dim
        check_shape(self.rotation, (d, d), "Posed rotation")
        check_shape(self.translation, (d,), "Posed translation")
        if not is_traced(self.rotation):
            r = np.asarray(self.rotation, dtype=np.float64)
            tol = 1e-5 if self.rotation.dtype == jnp.float32 else 1e-9
            if not np.allclose(r.T @ r, np.eye(d), atol=tol) or np.linalg.det(r) <= 0:
                raise ValueError(
                    "Posed rotation must be a proper rotation matrix (orthonormal, det +1)"
                )

    @property
    def dim(self) -> int:
        return self.shape.dim

    @property
    def _piecewise_boundary(self) -> bool:
        return self.shape._piecewise_boundary

    def _to_local(self, x):
        # R^T y written as a sum of scaled rows: a short reduction, unrolled (see `vsum`)
        y = x - self.translation
        return sum(self.rotation[j] * y[j] for j in range(self.dim))

    def _to_world(self, p):
        if p.ndim == 1:
            return self.rotation @ p + self.translation
        return p @ self.rotation.T + self.translation[None, :]

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        b = self.shape.bounds
        bits = jnp.asarray(list(itertools.product((0, 1), repeat=self.dim)), b.dtype)
        corners = self._to_world(b[None, :, 0] + bits * (b[None, :, 1] - b[None, :, 0]))
        return jnp.stack([corners.min(0), corners.max(0)], -1)

    def _sdf(self, x):
        return self.shape._sdf(self._to_local(x))

    def _leaf_sdfs(self, x):
        return self.shape._leaf_sdfs(self._to_local(x))

    # a rigid motion preserves every measure
    @property
    def measure(self) -> Float[Array, ""]:
        return self.shape.measure

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return self.shape.boundary_measure

    def _measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        return self.shape._measure_estimate(n, key)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        return self.shape._boundary_measure_estimate(n, key)

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray) -> BoundarySample:
        s = self.shape._boundary_quadrature(n, key)
        return BoundarySample(self._to_world(s.points), s.normals @ self.rotation.T, s.weights)

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return self._to_world(self.shape._sample_interior(n, key))

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        p, nrm, meas = self.shape._boundary_pieces(m, key)
        return self._to_world(p), nrm @ self.rotation.T, meas


class Scaled(AbstractGeometry):
    """`shape` scaled about the origin by `factor > 0`: SDF(x) = factor * SDF_shape(x / factor)."""

    shape: AbstractGeometry
    factor: Float[Array, ""] = eqx.field(converter=positive("factor"))

    def __check_init__(self):
        check_shape(self.factor, (), "Scaled factor")

    @property
    def dim(self) -> int:
        return self.shape.dim

    @property
    def _piecewise_boundary(self) -> bool:
        return self.shape._piecewise_boundary

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return self.factor * self.shape.bounds

    def _sdf(self, x):
        return self.factor * self.shape._sdf(x / self.factor)

    def _leaf_sdfs(self, x):
        return self.factor * self.shape._leaf_sdfs(x / self.factor)

    # a scaling by s multiplies volumes by s^dim and boundary measures by s^(dim - 1)
    @property
    def measure(self) -> Float[Array, ""]:
        return self.factor**self.dim * self.shape.measure

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return self.factor ** (self.dim - 1) * self.shape.boundary_measure

    def _measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        value, stderr = self.shape._measure_estimate(n, key)
        return MeasureEstimate(self.factor**self.dim * value, self.factor**self.dim * stderr)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        value, stderr = self.shape._boundary_measure_estimate(n, key)
        s = self.factor ** (self.dim - 1)
        return MeasureEstimate(s * value, s * stderr)

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray) -> BoundarySample:
        s = self.shape._boundary_quadrature(n, key)
        return BoundarySample(
            self.factor * s.points, s.normals, s.weights * self.factor ** (self.dim - 1)
        )

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return self.factor * self.shape._sample_interior(n, key)

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        p, nrm, meas = self.shape._boundary_pieces(m, key)
        return self.factor * p, nrm, meas * self.factor ** (self.dim - 1)


def posed(
    shape: AbstractGeometry, rotation: ArrayLike | None = None, translation: ArrayLike | None = None
) -> Posed:
    """Move `shape` rigidly (`rotation` as in `Posed`, default identity; translation default 0)."""
    d = shape.dim
    dtype = shape.bounds.dtype
    if rotation is None:
        rotation = jnp.eye(d, dtype=dtype)
    if translation is None:
        translation = jnp.zeros(d, dtype)
    return Posed(shape, rotation, translation)


def translate(shape: AbstractGeometry, offset: ArrayLike) -> Posed:
    """`shape` translated by `offset`."""
    return posed(shape, translation=offset)


def rotate(shape: AbstractGeometry, rotation: ArrayLike) -> Posed:
    """`shape` rotated about the origin (angle in 2D, rotation vector or matrix in 3D)."""
    return posed(shape, rotation=rotation)


def scaled(shape: AbstractGeometry, factor: ArrayLike) -> Scaled:
    """`shape` scaled about the origin by `factor > 0`."""
    return Scaled(shape, factor)
