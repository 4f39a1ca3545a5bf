"""`AbstractGeometry`: the single-point kernels and the batched public API, written once.

Every geometry implements a handful of private kernels that act on **one point**
(`_sdf(x)` with `x` of shape `(dim,)`) or on a whole static-size sample (`_boundary_quadrature`).
The public methods accept points of shape `(..., dim)`, flatten, `vmap` the kernel and restore
the batch shape, so one rule serves `shape.distance(pt)`, `shape.contains(points)` and
`shape.distance(x[..., :2])` alike, under `jit`, `vmap` and `grad`.

Sign convention: negative inside, zero on the boundary, positive outside, and
`contains(x) == (distance(x) <= 0)` (the boundary counts as inside).
"""

from __future__ import annotations

import abc
import functools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from ._numerics import as_float_array, safe_normalize
from ._validation import check_int


class BoundarySample(NamedTuple):
    """Boundary quadrature: `sum(weights * f(points))` estimates the integral of f over the
    boundary, and `sum(weights)` the boundary measure (arc length in 2D, area in 3D)."""

    points: Float[Array, "n dim"]
    normals: Float[Array, "n dim"]
    weights: Float[Array, " n"]


class MeasureEstimate(NamedTuple):
    """A measure (area, volume, perimeter, surface area) and its standard error.

    `stderr` is 0 where `value` is exact (primitives, and rigid motions, scalings and tags of
    them); otherwise `value` is an unbiased Monte-Carlo estimate and `stderr` the sample
    standard deviation of its terms over sqrt(n), so `value +- 3 stderr` covers the truth
    with probability about 0.997.
    """

    value: Float[Array, ""]
    stderr: Float[Array, ""]


def _check_points(geometry: AbstractGeometry, x: ArrayLike) -> Array:
    x = as_float_array(x)
    if x.ndim == 0 or x.shape[-1] != geometry.dim:
        raise ValueError(
            f"points must have shape (..., {geometry.dim}) for a {geometry.dim}D "
            f"{type(geometry).__name__}, got shape {tuple(x.shape)}"
        )
    return x


def _check_n_points(n_points) -> int:
    return check_int(n_points, "n_points")


# Plain `jax.jit` (not `eqx.filter_jit`): every leaf of a geometry is an array (converters
# guarantee it), and jax.jit's C++ dispatch costs ~10 us per call where filter_jit's Python
# partitioning costs ~100-200 us, which was as much as evaluating 10^6 points.
@jax.jit
def _distance(geometry: AbstractGeometry, x: Array) -> Array:
    flat = x.reshape(-1, geometry.dim)
    return jax.vmap(geometry._sdf)(flat).reshape(x.shape[:-1])


@jax.jit
def _normal(geometry: AbstractGeometry, x: Array) -> Array:
    flat = x.reshape(-1, geometry.dim)
    return jax.vmap(geometry._normal)(flat).reshape(x.shape)


@functools.partial(jax.jit, static_argnums=1)
def _quadrature(geometry: AbstractGeometry, n_points: int, key: PRNGKeyArray) -> BoundarySample:
    return geometry._boundary_quadrature(n_points, key)


@functools.partial(jax.jit, static_argnums=1)
def _measure_estimate(geometry: AbstractGeometry, n: int, key: PRNGKeyArray) -> MeasureEstimate:
    return geometry._measure_estimate(n, key)


@functools.partial(jax.jit, static_argnums=1)
def _boundary_measure_estimate(
    geometry: AbstractGeometry, n: int, key: PRNGKeyArray
) -> MeasureEstimate:
    return geometry._boundary_measure_estimate(n, key)


@functools.partial(jax.jit, static_argnums=1)
def _interior(geometry: AbstractGeometry, n_points: int, key: PRNGKeyArray) -> Array:
    return geometry._sample_interior(n_points, key)


class AbstractGeometry(eqx.Module):
    """A region of R^dim described by an exact (or bounded) signed distance function.

    Subclasses implement the one-point kernel `_sdf`, the axis-aligned `bounds`, and the two
    samplers; everything public is implemented here once and never overridden.
    """

    # ---------------------------------------------------------------- abstract kernels
    @property
    @abc.abstractmethod
    def dim(self) -> int:
        """Ambient dimension (2 or 3); a static Python int."""

    @property
    @abc.abstractmethod
    def bounds(self) -> Float[Array, "dim 2"]:
        """Axis-aligned bounding box: row i is `(min_i, max_i)`. Always contains the shape."""

    @abc.abstractmethod
    def _sdf(self, x: Float[Array, " dim"]) -> Float[Array, ""]:
        """Signed distance at one point."""

    @abc.abstractmethod
    def _boundary_quadrature(self, n: int, key: PRNGKeyArray) -> BoundarySample:
        """Exactly `n` boundary points, uniform in boundary measure, with normals and weights."""

    @abc.abstractmethod
    def _sample_interior(self, n: int, key: PRNGKeyArray) -> Float[Array, "n dim"]:
        """Exactly `n` points uniform in area / volume."""

    @abc.abstractmethod
    def _boundary_pieces(
        self, m: int, key: PRNGKeyArray
    ) -> tuple[Float[Array, "k dim"], Float[Array, "k dim"], Float[Array, " k"]]:
        """Candidates for CSG boundary sampling: `m` uniform points on the boundary of every
        primitive leaf below this node, with the leaf's outward normals, each tagged with the
        measure of its leaf."""

    @property
    @abc.abstractmethod
    def _piecewise_boundary(self) -> bool:
        """Static: whether the boundary is made of primitive boundaries (sharp CSG of
        primitives, possibly posed/scaled), so `_boundary_pieces` can supply candidates."""

    @abc.abstractmethod
    def _leaf_sdfs(self, x: Float[Array, " dim"]) -> Float[Array, " k"]:
        """The oriented signed distance of every primitive leaf at one point, in the order of
        `_boundary_pieces`: each leaf's SDF times -1 for every subtracted operand above it, so
        its gradient on the result's boundary is the result's outward normal there.  Used to
        find, for a boundary point, every leaf whose boundary carries it (the coincident-piece
        rule of `opifex.geometry.sampling`)."""

    @property
    @abc.abstractmethod
    def measure(self) -> Float[Array, ""]:
        """Exact area (2D) or volume (3D); differentiable in the parameters.

        Primitives and rigid motions, scalings and tags of them have it in closed form.  So do
        2D sharp CSG trees whose leaves are all `Rectangle`, `Polygon` or `Circle` (under any
        `Posed`, `Scaled`, `Tagged`): Green's theorem, area = (1/2) closed integral of
        (x dy - y dx), integrated exactly over the leaves' boundary pieces cut where other
        leaves meet them and kept by the coincident-piece rule (`csg._planar_measure`); its
        gradient is the exact shape derivative.  Any other CSG result raises `ValueError`:
        its measure has no closed form here, and a Monte-Carlo number returned as if exact
        would be a plausible wrong answer; use `measure_estimate(n_points, key)`, which
        returns the value with its standard error.
        """

    @property
    @abc.abstractmethod
    def boundary_measure(self) -> Float[Array, ""]:
        """Exact perimeter (2D) or surface area (3D), where `measure` is exact (other CSG
        results raise and point to `boundary_measure_estimate`)."""

    @abc.abstractmethod
    def _measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        """Area / volume with its standard error from `n` samples (exact: stderr 0)."""

    @abc.abstractmethod
    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        """Boundary measure with its standard error from `n` samples (exact: stderr 0)."""

    # ---------------------------------------------------------------- kernels built on _sdf
    def _normal(self, x: Float[Array, " dim"]) -> Float[Array, " dim"]:
        """Outward unit normal at one point: the normalised gradient of the SDF (NaN where
        the distance is NaN: a face picked by a comparison with NaN is no normal)."""
        d, g = jax.value_and_grad(self._sdf)(x)
        return jnp.where(jnp.isnan(d), jnp.nan, safe_normalize(g))

    # ---------------------------------------------------------------- public batched API
    def distance(self, x: Float[ArrayLike, "... dim"]) -> Float[Array, "..."]:
        """Signed distance at points of shape `(..., dim)`; returns shape `(...)`.

        Negative inside, zero on the boundary, positive outside.
        """
        return _distance(self, _check_points(self, x))

    def contains(self, x: Float[ArrayLike, "... dim"]) -> Bool[Array, "..."]:
        """Whether points of shape `(..., dim)` lie in the closed region (boundary included)."""
        return self.distance(x) <= 0

    def compute_normal(self, x: Float[ArrayLike, "... dim"]) -> Float[Array, "... dim"]:
        """Outward unit normal (normalised SDF gradient) at points `(..., dim)`.

        Finite and unit everywhere: where the gradient vanishes (a ball's centre) it falls back
        to the first coordinate axis; at corners and seams it is the normalised average of the
        one-sided gradients.
        """
        return _normal(self, _check_points(self, x))

    def sample_boundary(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n_points dim"]:
        """`n_points` points uniform with respect to arc length (2D) or surface area (3D)."""
        return self.boundary_quadrature(n_points, key).points

    def boundary_quadrature(self, n_points: int, key: PRNGKeyArray) -> BoundarySample:
        """Uniform boundary points with outward normals and equal weights summing to the
        boundary measure (exact for primitives, a Monte-Carlo estimate for CSG results)."""
        return _quadrature(self, _check_n_points(n_points), key)

    def sample_interior(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n_points dim"]:
        """`n_points` points uniform with respect to area (2D) or volume (3D)."""
        return _interior(self, _check_n_points(n_points), key)

    def measure_estimate(self, n_points: int, key: PRNGKeyArray) -> MeasureEstimate:
        """Area (2D) or volume (3D) with its standard error, for any geometry.

        Exact (stderr 0) where `measure` is.  For sharp CSG trees of primitives it is the
        divergence theorem, |Omega| = (1/dim) * integral over the boundary of (x - c) . n,
        evaluated on `n_points` uniform proposals on the leaves' boundaries, of which those on
        the result's boundary count (each coincident piece once).  Its gradient with respect
        to the parameters is the Hadamard shape derivative, the integral of the boundary's
        normal velocity (estimated on the same points), so a design objective can
        differentiate the area of a CSG domain.  Smooth blends fall back to uniform points in
        the bounding box (no gradient).
        """
        return _measure_estimate(self, _check_n_points(n_points), key)

    def boundary_measure_estimate(self, n_points: int, key: PRNGKeyArray) -> MeasureEstimate:
        """Perimeter (2D) or surface area (3D) with its standard error, for any geometry.

        Exact (stderr 0) where `boundary_measure` is; for CSG results the fraction of
        `n_points` proposals on the leaves' boundaries that lie on the result's boundary
        (each coincident piece counted once) times the leaves' total measure, and for smooth
        blends the coarea band estimate.  Not differentiable for CSG results.
        """
        return _boundary_measure_estimate(self, _check_n_points(n_points), key)

    # ---------------------------------------------------------------- CSG operators
    def __or__(self, other: AbstractGeometry) -> AbstractGeometry:
        from .csg import union

        return union(self, other)

    def __and__(self, other: AbstractGeometry) -> AbstractGeometry:
        from .csg import intersection

        return intersection(self, other)

    def __sub__(self, other: AbstractGeometry) -> AbstractGeometry:
        from .csg import difference

        return difference(self, other)


class AbstractPrimitive(AbstractGeometry):
    """A primitive shape: exact SDF, exact measures and a reparameterised boundary sampler.

    Subclasses implement `_boundary_point(key) -> (point, normal, weight)`: one point uniform
    on the boundary written as a differentiable function of the parameters and the noise drawn
    from `key`, and its one-sample quadrature weight (value: the boundary measure).  Boundaries
    made of several pieces (faces, caps) pick the piece with stopped-gradient probabilities
    and put the piece measure's derivative into the weight (`piece_choice`); a point that
    jumped between pieces as a parameter moved would make gradients of boundary integrals
    biased (measured: d/dw of the integral of |x|^2 over a 1 x 2 rectangle came out 3.83
    instead of 4.5 before this).
    """

    @abc.abstractmethod
    def _boundary_point(
        self, key: PRNGKeyArray
    ) -> tuple[Float[Array, " dim"], Float[Array, " dim"], Float[Array, ""]]:
        """One uniform boundary point, its outward unit normal and its one-sample weight."""

    @property
    def _piecewise_boundary(self) -> bool:
        return True

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray) -> BoundarySample:
        points, normals, weights = jax.vmap(self._boundary_point)(jax.random.split(key, n))
        return BoundarySample(points, normals, weights / n)

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        points, normals, _ = jax.vmap(self._boundary_point)(jax.random.split(key, m))
        return points, normals, jnp.full((m,), self.boundary_measure)

    def _leaf_sdfs(self, x):
        return self._sdf(x)[None]

    def _measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        return MeasureEstimate(self.measure, jnp.zeros_like(self.measure))

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray) -> MeasureEstimate:
        return MeasureEstimate(self.boundary_measure, jnp.zeros_like(self.boundary_measure))


def no_closed_form(geometry: AbstractGeometry, what: str, estimator: str) -> ValueError:
    """The error a CSG result raises for `measure` / `boundary_measure`."""
    return ValueError(
        f"the {what} of this {type(geometry).__name__} has no closed form (primitives, rigid "
        "motions, scalings and tags of them, and 2D sharp CSG trees of rectangles, polygons "
        f"and circles have one); use {estimator}(n_points, key), which returns the "
        "Monte-Carlo value with its standard error"
    )


def piece_choice(u: Float[Array, ""], measures: Float[Array, " k"]) -> tuple[Array, Array]:
    """Pick piece `k` with probability measures[k] / sum(measures) from a uniform `u`.

    Returns the index and the one-sample quadrature weight sum(m) * m_k / m_k evaluated with
    stopped gradients in the selection: its value is the total measure, its gradient carries
    d m_k, which is what makes reparameterised boundary integrals unbiased.
    """
    fixed = jax.lax.stop_gradient(measures)
    cum = jnp.cumsum(fixed)
    k = jnp.minimum(jnp.searchsorted(cum, u * cum[-1], side="right"), measures.shape[0] - 1)
    return k, cum[-1] * measures[k] / fixed[k]
