"""`AbstractMatrixLieGroup`: the interface every matrix Lie group here implements, plus the
series coefficients the closed-form exp maps and Jacobians share.

Group elements are plain matrices (as the guide uses them), so a group object carries no data:
`SO3Group()` is a namespace of operations with a uniform, batched signature.  Elements have
shape `(..., n, n)` and tangent vectors `(..., k)`; every operation broadcasts over the leading
dimensions through `batched`, a jitted `jnp.vectorize` of a one-element kernel.

Conventions (those of jaxlie and of Sola et al., "A micro Lie theory for state estimation in
robotics", 2018): `exp` maps a tangent vector to a group element, `compose(a, b) = a @ b`,
right perturbations `a @ exp(d)`, translation-first tangents for SE(n) (`(rho, omega)`), the
adjoint `Ad(a)` with `a @ exp(d) @ a^-1 == exp(Ad(a) @ d)`, the left Jacobian `J_l(w)` with
`exp(w + d) ~= exp(J_l(w) @ d) @ exp(w)` and the right Jacobian `J_r(w) = J_l(-w)`.
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, batched_call, eps


def as_element(x: ArrayLike, n: int, name: str) -> Array:
    """A float array of shape (..., n, n), or a ValueError naming the argument."""
    a = as_float_array(x)
    if a.ndim < 2 or a.shape[-2:] != (n, n):
        raise ValueError(f"{name} must have shape (..., {n}, {n}), got shape {a.shape}")
    return a


def as_vector(x: ArrayLike, k: int, name: str) -> Array:
    """A float array of shape (..., k), or a ValueError naming the argument."""
    a = as_float_array(x)
    if a.ndim < 1 or a.shape[-1] != k:
        raise ValueError(f"{name} must have shape (..., {k}), got shape {a.shape}")
    return a


def batched(kernel: Callable, signature: str) -> Callable:
    """`batched_call` of a fixed kernel, jitted once per shape (an eager call is then one
    dispatch instead of one per primitive; inside an outer jit the wrapper vanishes)."""
    return jax.jit(functools.partial(batched_call, kernel, signature))


def small_angle(theta_sq: Array, power: float) -> Array:
    """Whether `theta^2` is below `eps^power`, the switch to a Taylor branch.

    The power is chosen per coefficient: where a closed form cancels like `theta - sin(theta)`
    its relative error is about eps / theta^2, so the series must take over earlier.
    """
    return theta_sq < eps(theta_sq.dtype) ** power


def rotation_coefficients(theta_sq: Array) -> tuple[Array, Array, Array]:
    """`sin(t)/t`, `(1 - cos t)/t^2` and `(t - sin t)/t^3` for `t = sqrt(theta_sq)`.

    These are the coefficients of K and K^2 in Rodrigues' formula and in the SO(3) left
    Jacobian (Barfoot, "State Estimation for Robotics", 2017, eqs. 7.14 and 7.77).  The second
    is evaluated as `2 sin^2(t/2) / t^2`, which has no cancellation; the third cancels, so it
    switches to its series earlier.  Values and gradients are finite at t = 0.
    """
    tiny = small_angle(theta_sq, 0.5)
    small = small_angle(theta_sq, 0.25)
    safe_sq = jnp.where(tiny, 1.0, theta_sq)
    t = jnp.sqrt(safe_sq)
    half_sinc = jnp.sin(0.5 * t) / (0.5 * t)
    a = jnp.where(tiny, 1.0 - theta_sq / 6.0, jnp.sin(t) / t)
    b = jnp.where(tiny, 0.5 - theta_sq / 24.0, 0.5 * half_sinc * half_sinc)
    safe_sq_c = jnp.where(small, 1.0, theta_sq)
    tc = jnp.sqrt(safe_sq_c)
    c = jnp.where(
        small,
        1.0 / 6.0 - theta_sq / 120.0 + theta_sq * theta_sq / 5040.0,
        (tc - jnp.sin(tc)) / (safe_sq_c * tc),
    )
    return a, b, c


def inverse_jacobian_coefficient(theta_sq: Array) -> Array:
    """`1/t^2 - cot(t/2) / (2 t)`, the K^2 coefficient of the inverse SO(3) left Jacobian.

    Barfoot (2017) eq. 7.77 writes it as `1/t^2 - (1 + cos t)/(2 t sin t)`; with
    `(1 + cos t)/sin t = cot(t/2)` it stays finite at t = pi (where it is 1/pi^2).  Series near
    0: 1/12 + t^2/720 + t^4/30240.
    """
    small = small_angle(theta_sq, 0.25)
    safe_sq = jnp.where(small, 1.0, theta_sq)
    t = jnp.sqrt(safe_sq)
    closed = 1.0 / safe_sq - 0.5 * jnp.cos(0.5 * t) / (jnp.sin(0.5 * t) * t)
    series = 1.0 / 12.0 + theta_sq / 720.0 + theta_sq * theta_sq / 30240.0
    return jnp.where(small, series, closed)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _call_kernel(name: str, signature: str, group: AbstractMatrixLieGroup, *args: Array) -> Array:
    # one jit per (kernel, shapes); a group object has no leaves, so it is all treedef
    return batched_call(getattr(group, name), signature, *args)


class AbstractMatrixLieGroup(eqx.Module):
    """A matrix Lie group acting on points in R^`space_dim`.

    Subclasses fix `matrix_dim` (elements are `(..., matrix_dim, matrix_dim)`),
    `tangent_dim` (tangent vectors are `(..., tangent_dim)`) and `space_dim`, and implement
    the one-element kernels below in closed form (`_exp(w)` for one `(tangent_dim,)` vector,
    and so on).  The batched public methods are written here once: they check shapes, broadcast
    leading dimensions and lift the kernel under one `jax.jit` per operation and shape.
    """

    matrix_dim: ClassVar[int]
    tangent_dim: ClassVar[int]
    space_dim: ClassVar[int]

    # -- abstract one-element kernels, closed form per group -------------------------------

    @abc.abstractmethod
    def _exp(self, w: Float[Array, " k"]) -> Float[Array, "n n"]:
        """Exponential map of one tangent vector."""

    @abc.abstractmethod
    def _log(self, m: Float[Array, "n n"]) -> Float[Array, " k"]:
        """Principal logarithm of one element."""

    @abc.abstractmethod
    def _inverse(self, m: Float[Array, "n n"]) -> Float[Array, "n n"]:
        """Inverse of one element in closed form (no matrix inversion)."""

    @abc.abstractmethod
    def _hat(self, w: Float[Array, " k"]) -> Float[Array, "n n"]:
        """Lie algebra matrix of one tangent vector."""

    @abc.abstractmethod
    def _vee(self, m: Float[Array, "n n"]) -> Float[Array, " k"]:
        """Tangent vector of one Lie algebra matrix (inverse of `_hat`)."""

    @abc.abstractmethod
    def _adjoint(self, m: Float[Array, "n n"]) -> Float[Array, "k k"]:
        """Adjoint matrix of one element."""

    @abc.abstractmethod
    def _left_jacobian(self, w: Float[Array, " k"]) -> Float[Array, "k k"]:
        """Left Jacobian at one tangent vector."""

    @abc.abstractmethod
    def _left_jacobian_inverse(self, w: Float[Array, " k"]) -> Float[Array, "k k"]:
        """Inverse left Jacobian at one tangent vector."""

    @abc.abstractmethod
    def _apply(self, m: Float[Array, "n n"], p: Float[Array, " d"]) -> Float[Array, " d"]:
        """Action of one element on one point of R^space_dim."""

    @abc.abstractmethod
    def sample_uniform(self, n_samples: int, key: Array, dtype=None) -> Float[Array, "s n n"]:
        """`n_samples` random elements (Haar-uniform where the group is compact)."""

    # -- the batched public API, once for every group --------------------------------------

    def _element(self, x: ArrayLike, name: str) -> Array:
        return as_element(x, self.matrix_dim, name)

    def _tangent(self, x: ArrayLike, name: str = "tangent") -> Array:
        return as_vector(x, self.tangent_dim, name)

    def exp(self, tangent: Float[ArrayLike, "... k"]) -> Float[Array, "... n n"]:
        """Exponential map: tangent vectors `(..., k)` -> elements `(..., n, n)`."""
        return _call_kernel("_exp", "(k)->(n,n)", self, self._tangent(tangent))

    def log(self, element: Float[ArrayLike, "... n n"]) -> Float[Array, "... k"]:
        """Principal logarithm: elements -> tangent vectors."""
        return _call_kernel("_log", "(n,n)->(k)", self, self._element(element, "element"))

    def inverse(self, element: Float[ArrayLike, "... n n"]) -> Float[Array, "... n n"]:
        """Group inverse in closed form (no matrix inversion)."""
        return _call_kernel("_inverse", "(n,n)->(n,n)", self, self._element(element, "element"))

    def hat(self, tangent: Float[ArrayLike, "... k"]) -> Float[Array, "... n n"]:
        """Tangent vector -> Lie algebra matrix."""
        return _call_kernel("_hat", "(k)->(n,n)", self, self._tangent(tangent))

    def vee(self, algebra: Float[ArrayLike, "... n n"]) -> Float[Array, "... k"]:
        """Lie algebra matrix -> tangent vector (inverse of `hat`)."""
        return _call_kernel("_vee", "(n,n)->(k)", self, self._element(algebra, "algebra"))

    def adjoint(self, element: Float[ArrayLike, "... n n"]) -> Float[Array, "... k k"]:
        """`Ad(a)` with `a @ exp(d) @ inverse(a) == exp(Ad(a) @ d)`."""
        return _call_kernel("_adjoint", "(n,n)->(k,k)", self, self._element(element, "element"))

    def left_jacobian(self, tangent: Float[ArrayLike, "... k"]) -> Float[Array, "... k k"]:
        """`J_l(w)` with `exp(w + d) ~= exp(J_l(w) @ d) @ exp(w)` to first order in d."""
        return _call_kernel("_left_jacobian", "(k)->(k,k)", self, self._tangent(tangent))

    def left_jacobian_inverse(self, tangent: Float[ArrayLike, "... k"]) -> Array:
        """Inverse of `left_jacobian`, in closed form."""
        return _call_kernel("_left_jacobian_inverse", "(k)->(k,k)", self, self._tangent(tangent))

    def apply_transformation(
        self, element: Float[ArrayLike, "... n n"], points: Float[ArrayLike, "... d"]
    ) -> Float[Array, "... d"]:
        """Act on points `(..., space_dim)`; element and point batch shapes broadcast."""
        m = self._element(element, "element")
        p = as_vector(points, self.space_dim, "points")
        return _call_kernel("_apply", "(n,n),(d)->(d)", self, m, p)

    def identity(self, batch_shape: tuple[int, ...] = (), dtype=None) -> Array:
        """The identity element, broadcast to `batch_shape`."""
        eye = jnp.eye(self.matrix_dim, dtype=dtype or as_float_array(0.0).dtype)
        return jnp.broadcast_to(eye, (*batch_shape, self.matrix_dim, self.matrix_dim))

    def compose(self, a: Float[Array, "... n n"], b: Float[Array, "... n n"]) -> Array:
        """The group product `a b` (apply b first, then a)."""
        a = as_element(a, self.matrix_dim, "a")
        return compose_matrices(a, as_element(b, self.matrix_dim, "b"))

    def between(self, a: Float[Array, "... n n"], b: Float[Array, "... n n"]) -> Array:
        """`inverse(a) b`: the element taking a to b by right multiplication."""
        return compose_matrices(self.inverse(a), as_element(b, self.matrix_dim, "b"))

    def right_jacobian(self, tangent: Float[Array, "... k"]) -> Float[Array, "... k k"]:
        """`J_r(w) = J_l(-w)`: `exp(w + d) ~= exp(w) @ exp(J_r(w) @ d)`."""
        return self.left_jacobian(-as_vector(tangent, self.tangent_dim, "tangent"))

    def right_jacobian_inverse(self, tangent: Float[Array, "... k"]) -> Array:
        """Inverse of `right_jacobian`."""
        return self.left_jacobian_inverse(-as_vector(tangent, self.tangent_dim, "tangent"))

    def interpolate(
        self, a: Float[Array, "... n n"], b: Float[Array, "... n n"], t: ArrayLike
    ) -> Float[Array, "... n n"]:
        """Point at fraction `t` of the geodesic from a (t=0) to b (t=1): `a exp(t log(a^-1 b))`.

        For SO(3) this is spherical linear interpolation (slerp) of the rotations; `t` may be
        an array broadcasting against the batch shape.
        """
        a = as_element(a, self.matrix_dim, "a")
        delta = self.log(self.between(a, b))
        return compose_matrices(a, self.exp(scale_vector(delta, as_float_array(t))))


scale_vector = batched(lambda v, s: s * v, "(k),()->(k)")
compose_matrices = batched(jnp.matmul, "(n,n),(n,n)->(n,n)")
