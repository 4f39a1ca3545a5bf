"""`AbstractManifold`: one-point Riemannian kernels and the batched public API, written once.

A manifold is embedded in R^ambient_dim: points are ambient vectors of shape `(ambient_dim,)`
and tangent vectors at a point are ambient vectors too (for the sphere, those orthogonal to
the point; for the Poincaré ball and R^n, every vector).  Subclasses implement kernels that
act on **one** point (`_exp(x, v)` with `x`, `v` of shape `(ambient_dim,)`); the public
methods here accept any leading batch dimensions, broadcast them against each other
explicitly (so strict rank promotion never trips), and lift the kernel with
`jnp.vectorize` under one `jax.jit` per (operation, shapes).
"""

from __future__ import annotations

import abc
import functools

import equinox as eqx
import jax
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from .._numerics import as_float_array, batched_call, core_ndims, eps, safe_sqrt


def taylor_threshold(dtype) -> float:
    """Squared-argument threshold below which the kernels switch to Taylor series.

    Every series used (sin t / t, t / sin t, tanh s / s, asinh q / q, ...) is kept to its
    t^2 term, whose truncation error is O(t^4); below t^2 = sqrt(eps) that error is O(eps),
    i.e. below rounding (float64: t < 1.2e-4, float32: t < 1.9e-2).
    """
    return eps(dtype) ** 0.5


# One jit per (kernel name, core signature, shapes): the manifold itself is a pytree
# argument (its radius or curvature are array leaves, `dim` is static in the treedef).
@functools.partial(jax.jit, static_argnums=(0, 1))
def _vectorized(name: str, signature: str, manifold: AbstractManifold, *args: Array) -> Array:
    return batched_call(getattr(manifold, name), signature, *args)


class AbstractManifold(eqx.Module):
    """A Riemannian manifold embedded in R^ambient_dim (abstract base).

    Concrete manifolds (final classes) implement the one-point kernels below and
    `sample_uniform`; the batched public methods are implemented here once.  All methods
    accept leading batch dimensions `(..., ambient_dim)` that broadcast against each other,
    keep the input dtype, and are safe under `jit`, `vmap` and `grad`.
    """

    dim: eqx.AbstractVar[int]

    # ---------------------------------------------------------------- abstract kernels
    @property
    @abc.abstractmethod
    def ambient_dim(self) -> int:
        """Length of the ambient coordinate vectors of points and tangent vectors."""

    @abc.abstractmethod
    def _exp(self, x: Float[Array, " n"], v: Float[Array, " n"]) -> Float[Array, " n"]:
        """Exponential map at one point."""

    @abc.abstractmethod
    def _log(self, x: Float[Array, " n"], y: Float[Array, " n"]) -> Float[Array, " n"]:
        """Logarithm (inverse of exp on the injectivity domain) at one point."""

    @abc.abstractmethod
    def _distance(self, x: Float[Array, " n"], y: Float[Array, " n"]) -> Float[Array, ""]:
        """Geodesic distance between two points."""

    @abc.abstractmethod
    def _inner(
        self, x: Float[Array, " n"], u: Float[Array, " n"], v: Float[Array, " n"]
    ) -> Float[Array, ""]:
        """Riemannian inner product g_x(u, v)."""

    @abc.abstractmethod
    def _project(self, x: Float[Array, " n"], v: Float[Array, " n"]) -> Float[Array, " n"]:
        """Orthogonal projection of an ambient vector onto the tangent space at x."""

    @abc.abstractmethod
    def _project_point(self, y: Float[Array, " n"]) -> Float[Array, " n"]:
        """A nearby point of the manifold for an ambient point."""

    @abc.abstractmethod
    def _retract(self, x: Float[Array, " n"], v: Float[Array, " n"]) -> Float[Array, " n"]:
        """A first-order retraction (agrees with exp to first order in v)."""

    @abc.abstractmethod
    def _transport(
        self, x: Float[Array, " n"], y: Float[Array, " n"], v: Float[Array, " n"]
    ) -> Float[Array, " n"]:
        """Parallel transport of v from T_x to T_y along the minimising geodesic."""

    @abc.abstractmethod
    def _egrad_to_rgrad(self, x: Float[Array, " n"], g: Float[Array, " n"]) -> Float[Array, " n"]:
        """Riemannian gradient from the Euclidean gradient of an extension of f."""

    @abc.abstractmethod
    def _tangent_basis(self, x: Float[Array, " n"]) -> Float[Array, "dim n"]:
        """`dim` tangent vectors at x, orthonormal in the metric g_x (rows)."""

    @abc.abstractmethod
    def _normal_to_tangent(
        self, x: Float[Array, " n"], xi: Float[Array, " n"]
    ) -> Float[Array, " n"]:
        """Map an ambient standard normal vector to a standard normal tangent vector at x
        (isotropic with unit variance in the metric g_x)."""

    @abc.abstractmethod
    def _violation(self, x: Float[Array, " n"]) -> Float[Array, ""]:
        """How far an ambient point is from satisfying the manifold's constraint (>= 0)."""

    @abc.abstractmethod
    def sample_uniform(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n_points n"]:
        """`n_points` random points (see each manifold for the distribution)."""

    # ---------------------------------------------------------------- batching plumbing
    def _call(self, name: str, signature: str, *args: ArrayLike) -> Array:
        arrays = [as_float_array(a) for a in args]
        for a, k in zip(arrays, core_ndims(signature), strict=True):
            if k and (a.ndim < k or a.shape[-1] != self.ambient_dim):
                raise ValueError(
                    f"{name.lstrip('_')}: arguments must have shape (..., {self.ambient_dim}) "
                    f"for a {type(self).__name__} in R^{self.ambient_dim}, got shape {a.shape}"
                )
        return _vectorized(name, signature, self, *arrays)

    # ---------------------------------------------------------------- public batched API
    def exp(
        self, x: Float[ArrayLike, "... n"], v: Float[ArrayLike, "... n"]
    ) -> Float[Array, "... n"]:
        """Exponential map exp_x(v): the point reached at time 1 along the geodesic from x
        with initial velocity v.  Shapes `(..., ambient_dim)`; finite derivatives at v = 0."""
        return self._call("_exp", "(n),(n)->(n)", x, v)

    def log(
        self, x: Float[ArrayLike, "... n"], y: Float[ArrayLike, "... n"]
    ) -> Float[Array, "... n"]:
        """Logarithm log_x(y): the tangent vector at x with exp_x(log_x(y)) = y and
        Riemannian norm distance(x, y).  Finite value and derivatives at y = x."""
        return self._call("_log", "(n),(n)->(n)", x, y)

    def distance(
        self, x: Float[ArrayLike, "... n"], y: Float[ArrayLike, "... n"]
    ) -> Float[Array, "..."]:
        """Geodesic distance, accurate to a few ulps relative even for tiny separations."""
        return self._call("_distance", "(n),(n)->()", x, y)

    def inner(
        self,
        x: Float[ArrayLike, "... n"],
        u: Float[ArrayLike, "... n"],
        v: Float[ArrayLike, "... n"],
    ) -> Float[Array, "..."]:
        """Riemannian inner product g_x(u, v) of tangent vectors u, v at x."""
        return self._call("_inner", "(n),(n),(n)->()", x, u, v)

    def norm(
        self, x: Float[ArrayLike, "... n"], v: Float[ArrayLike, "... n"]
    ) -> Float[Array, "..."]:
        """Riemannian norm sqrt(g_x(v, v)) (derivative 0 at v = 0)."""
        return safe_sqrt(self.inner(x, v, v))

    def project(
        self, x: Float[ArrayLike, "... n"], v: Float[ArrayLike, "... n"]
    ) -> Float[Array, "... n"]:
        """Orthogonal projection of an ambient vector v onto the tangent space at x."""
        return self._call("_project", "(n),(n)->(n)", x, v)

    def project_point(self, y: Float[ArrayLike, "... n"]) -> Float[Array, "... n"]:
        """Map an ambient point onto the manifold (nearest point where defined)."""
        return self._call("_project_point", "(n)->(n)", y)

    def retract(
        self, x: Float[ArrayLike, "... n"], v: Float[ArrayLike, "... n"]
    ) -> Float[Array, "... n"]:
        """A cheap first-order retraction R_x(v) = exp_x(v) + O(|v|^2)."""
        return self._call("_retract", "(n),(n)->(n)", x, v)

    def parallel_transport(
        self,
        x: Float[ArrayLike, "... n"],
        y: Float[ArrayLike, "... n"],
        v: Float[ArrayLike, "... n"],
    ) -> Float[Array, "... n"]:
        """Parallel transport of the tangent vector v at x to y along the minimising
        geodesic (closed form; an isometry T_x -> T_y)."""
        return self._call("_transport", "(n),(n),(n)->(n)", x, y, v)

    def geodesic(
        self,
        x: Float[ArrayLike, "... n"],
        y: Float[ArrayLike, "... n"],
        t: Float[ArrayLike, "..."],
    ) -> Float[Array, "... n"]:
        """Point at time t of the minimising geodesic from x (t = 0) to y (t = 1):
        exp_x(t log_x(y))."""
        return self._call("_geodesic", "(n),(n),()->(n)", x, y, t)

    def _geodesic(self, x, y, t):
        return self._exp(x, t * self._log(x, y))

    def egrad_to_rgrad(
        self, x: Float[ArrayLike, "... n"], g: Float[ArrayLike, "... n"]
    ) -> Float[Array, "... n"]:
        """Riemannian gradient at x from the Euclidean gradient g = jax.grad(f)(x): the
        tangent vector with `g_x(rgrad, v) = <g, v>` for every tangent v (Absil, Mahony &
        Sepulchre 2008, "Optimization Algorithms on Matrix Manifolds", eqs. 3.31, 3.37)."""
        return self._call("_egrad_to_rgrad", "(n),(n)->(n)", x, g)

    def tangent_basis(self, x: Float[ArrayLike, "... n"]) -> Float[Array, "... dim n"]:
        """`dim` tangent vectors at x (rows), orthonormal in the metric g_x."""
        return self._call("_tangent_basis", "(n)->(k,n)", x)

    def random_tangent(
        self, x: Float[ArrayLike, "... n"], key: PRNGKeyArray, scale: float = 1.0
    ) -> Float[Array, "... n"]:
        """Random tangent vectors at x: Gaussian, isotropic in the metric g_x, with standard
        deviation `scale` along every direction of an orthonormal basis (one per point)."""
        x = as_float_array(x)
        xi = scale * jax.random.normal(key, x.shape, x.dtype)
        return self._call("_normal_to_tangent", "(n),(n)->(n)", x, xi.astype(x.dtype))

    def belongs(
        self, x: Float[ArrayLike, "... n"], atol: float | None = None
    ) -> Bool[Array, "..."]:
        """Whether ambient points satisfy the manifold constraint to within `atol`
        (default: sqrt(eps) of the dtype, an absolute tolerance)."""
        x = as_float_array(x)
        viol = self._call("_violation", "(n)->()", x)
        if atol is None:
            atol = eps(x.dtype) ** 0.5
        return viol <= atol

    def constraint_violation(self, x: Float[ArrayLike, "... n"]) -> Float[Array, "..."]:
        """Distance of ambient points from the manifold's defining constraint (0 on it)."""
        return self._call("_violation", "(n)->()", x)
