"""`SO2Group` and `SE2Group`: rotations and rigid motions of the plane, as matrices."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, default_float
from ._lie import (
    AbstractMatrixLieGroup,
    as_element,
    as_vector,
    batched,
    inverse_jacobian_coefficient,
    rotation_coefficients,
    small_angle,
)
from ._rotations import rotation_matrix_2d

_J = ((0.0, -1.0), (1.0, 0.0))  # the generator of SO(2): rotation by +90 degrees


def _angle(r: Float[Array, "2 2"]) -> Float[Array, ""]:
    # atan2 of the first column: exact at every angle in (-pi, pi], unlike arccos(tr/2)
    return jnp.arctan2(r[1, 0], r[0, 0])


def _half_cot(theta: Float[Array, ""]) -> Float[Array, ""]:
    """(t/2) cot(t/2), the diagonal of the inverse SE(2) V matrix; series 1 - t^2/12 - t^4/720
    (from x cot x = 1 - x^2/3 - x^4/45) near 0, where the closed form is 0/0."""
    sq = theta * theta
    small = small_angle(sq, 0.25)
    h = 0.5 * jnp.where(small, 1.0, theta)
    return jnp.where(small, 1.0 - sq / 12.0 - sq * sq / 720.0, h * jnp.cos(h) / jnp.sin(h))


def _se2_exp(xi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    # Sola et al. (2018), eq. 156: t = V(w) v with V = [[sin w/w, -(1-cos w)/w], [..., ...]]
    v, w = xi[:2], xi[2]
    a, b, _ = rotation_coefficients(w * w)
    c = w * b  # (1 - cos w)/w
    t = jnp.stack([a * v[0] - c * v[1], c * v[0] + a * v[1]])
    return _se2_homogeneous(rotation_matrix_2d(w), t)


def _se2_log(m: Float[Array, "3 3"]) -> Float[Array, "3"]:
    # V^-1 = [[h, w/2], [-w/2, h]] with h = (w/2) cot(w/2): the inverse of [[a, -c], [c, a]]
    # divided out with a^2 + c^2 = 4 sin^2(w/2)/w^2, finite up to |w| = pi
    w = _angle(m[:2, :2])
    t = m[:2, 2]
    h = _half_cot(w)
    v = jnp.stack([h * t[0] + 0.5 * w * t[1], -0.5 * w * t[0] + h * t[1]])
    return jnp.concatenate([v, w[None]])


def _se2_homogeneous(r: Float[Array, "2 2"], t: Float[Array, "2"]) -> Float[Array, "3 3"]:
    bottom = jnp.array([0.0, 0.0, 1.0], r.dtype)
    return jnp.concatenate([jnp.concatenate([r, t[:, None]], axis=1), bottom[None]], axis=0)


def _se2_inverse(m: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    r_t = m[:2, :2].T
    return _se2_homogeneous(r_t, -r_t @ m[:2, 2])


def _se2_ad_matrix(xi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Matrix of [xi, .] on (v, w) coordinates: [[w J, -J v], [0, 0]]."""
    v, w = xi[:2], xi[2]
    z = jnp.zeros_like(w)
    return jnp.stack([jnp.stack([z, -w, v[1]]), jnp.stack([w, z, -v[0]]), jnp.stack([z, z, z])])


def _se2_left_jacobian(xi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    # J_l = sum_n ad^n/(n+1)!; ad^3 = -w^2 ad for SE(2), so the series sums to the SO(3)
    # coefficients: I + (1 - cos w)/w^2 ad + (w - sin w)/w^3 ad^2 (cf. Barfoot 2017, 7.77)
    ad = _se2_ad_matrix(xi)
    _, b, c = rotation_coefficients(xi[2] * xi[2])
    return jnp.eye(3, dtype=xi.dtype) + b * ad + c * (ad @ ad)


def _se2_left_jacobian_inverse(xi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    # the same identity ad^3 = -w^2 ad makes the SO(3) inverse formula valid here
    ad = _se2_ad_matrix(xi)
    d = inverse_jacobian_coefficient(xi[2] * xi[2])
    return jnp.eye(3, dtype=xi.dtype) - 0.5 * ad + d * (ad @ ad)


def _se2_adjoint(m: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    # T exp(xi) T^-1 = exp(Ad xi) with Ad = [[R, -J t], [0, 1]] = [[R, (t_y, -t_x)], [0, 1]]
    r, t = m[:2, :2], m[:2, 2]
    col = jnp.stack([t[1], -t[0]])
    top = jnp.concatenate([r, col[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 1.0]], m.dtype)], axis=0)


_v_so2_exp = batched(lambda w: rotation_matrix_2d(w[0]), "(1)->(2,2)")
_v_so2_log = batched(lambda r: _angle(r)[None], "(2,2)->(1)")
_v_rot2 = batched(rotation_matrix_2d, "()->(2,2)")
_v_angle = batched(_angle, "(2,2)->()")
_v_apply2 = batched(lambda r, p: r @ p, "(2,2),(2)->(2)")
_v_so2_hat = batched(lambda w: w[0] * jnp.array(_J, w.dtype), "(1)->(2,2)")
_v_so2_vee = batched(lambda k: 0.5 * (k[1, 0] - k[0, 1])[None], "(2,2)->(1)")
_v_se2_exp = batched(_se2_exp, "(3)->(3,3)")
_v_se2_log = batched(_se2_log, "(3,3)->(3)")
_v_se2_inverse = batched(_se2_inverse, "(3,3)->(3,3)")
_v_se2_adjoint = batched(_se2_adjoint, "(3,3)->(3,3)")
_v_se2_jl = batched(_se2_left_jacobian, "(3)->(3,3)")
_v_se2_jl_inv = batched(_se2_left_jacobian_inverse, "(3)->(3,3)")
_v_se2_homogeneous = batched(_se2_homogeneous, "(2,2),(2)->(3,3)")
_v_se2_apply = batched(lambda m, p: m[:2, :2] @ p + m[:2, 2], "(3,3),(2)->(2)")


def _se2_hat(x: Float[Array, "3"]) -> Float[Array, "3 3"]:
    top = jnp.concatenate([x[2] * jnp.array(_J, x.dtype), x[:2, None]], axis=1)
    return jnp.concatenate([top, jnp.zeros((1, 3), x.dtype)], axis=0)


def _se2_vee(k: Float[Array, "3 3"]) -> Float[Array, "3"]:
    return jnp.stack([k[0, 2], k[1, 2], 0.5 * (k[1, 0] - k[0, 1])])


_v_se2_hat = batched(_se2_hat, "(3)->(3,3)")
_v_se2_vee = batched(_se2_vee, "(3,3)->(3)")


def _ones(shape: tuple[int, ...], dtype) -> Array:
    return jnp.ones((*shape, 1, 1), dtype)


class SO2Group(AbstractMatrixLieGroup):
    """Planar rotations; elements (..., 2, 2) matrices, tangent vectors (..., 1) angles
    (the one-element axis keeps the tangent a vector, as for every other group)."""

    matrix_dim: ClassVar[int] = 2
    tangent_dim: ClassVar[int] = 1
    space_dim: ClassVar[int] = 2

    def exp(self, tangent: Float[Array, "... 1"]) -> Float[Array, "... 2 2"]:
        """Counter-clockwise rotation by the angle."""
        return _v_so2_exp(as_vector(tangent, 1, "tangent"))

    def log(self, element: Float[Array, "... 2 2"]) -> Float[Array, "... 1"]:
        """Angle in (-pi, pi] by atan2."""
        return _v_so2_log(as_element(element, 2, "element"))

    def inverse(self, element: Float[Array, "... 2 2"]) -> Float[Array, "... 2 2"]:
        """R^T."""
        return jnp.swapaxes(as_element(element, 2, "element"), -1, -2)

    def hat(self, tangent: Float[Array, "... 1"]) -> Float[Array, "... 2 2"]:
        """[[0, -w], [w, 0]]."""
        return _v_so2_hat(as_vector(tangent, 1, "tangent"))

    def vee(self, algebra: Float[Array, "... 2 2"]) -> Float[Array, "... 1"]:
        """Inverse of `hat` (of the antisymmetric part)."""
        return _v_so2_vee(as_element(algebra, 2, "algebra"))

    def adjoint(self, element: Float[Array, "... 2 2"]) -> Float[Array, "... 1 1"]:
        """1: SO(2) is abelian."""
        e = as_element(element, 2, "element")
        return _ones(e.shape[:-2], e.dtype)

    def left_jacobian(self, tangent: Float[Array, "... 1"]) -> Float[Array, "... 1 1"]:
        """1: SO(2) is abelian."""
        w = as_vector(tangent, 1, "tangent")
        return _ones(w.shape[:-1], w.dtype)

    def left_jacobian_inverse(self, tangent: Float[Array, "... 1"]) -> Float[Array, "... 1 1"]:
        """1: SO(2) is abelian."""
        return self.left_jacobian(tangent)

    def apply_transformation(
        self, element: Float[Array, "... 2 2"], points: Float[Array, "... 2"]
    ) -> Float[Array, "... 2"]:
        """R @ p for each point (batch shapes broadcast)."""
        return _v_apply2(as_element(element, 2, "element"), as_vector(points, 2, "points"))

    def sample_uniform(self, n_samples: int, key: Array, dtype=None) -> Float[Array, "s 2 2"]:
        """Haar-uniform rotations: angles uniform in [-pi, pi)."""
        dtype = dtype or default_float()
        return _v_rot2(jax.random.uniform(key, (n_samples,), dtype, -jnp.pi, jnp.pi))

    def from_angle(self, angle: ArrayLike) -> Float[Array, "... 2 2"]:
        """Rotation matrices for an array of angles (no trailing axis)."""
        return _v_rot2(as_float_array(angle))

    def as_angle(self, element: Float[Array, "... 2 2"]) -> Float[Array, "..."]:
        """Angles in (-pi, pi] (no trailing axis)."""
        return _v_angle(as_element(element, 2, "element"))


class SE2Group(AbstractMatrixLieGroup):
    """Rigid motions of the plane; elements (..., 3, 3) homogeneous matrices, tangent vectors
    (..., 3) as (v_x, v_y, w): translation part first, angle last."""

    matrix_dim: ClassVar[int] = 3
    tangent_dim: ClassVar[int] = 3
    space_dim: ClassVar[int] = 2

    def exp(self, tangent: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
        """[[R(w), V(w) v], [0, 1]] (Sola et al. 2018, eq. 156)."""
        return _v_se2_exp(as_vector(tangent, 3, "tangent"))

    def log(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 3"]:
        """(V(w)^-1 t, w) with w in (-pi, pi]."""
        return _v_se2_log(as_element(element, 3, "element"))

    def inverse(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 3 3"]:
        """[[R^T, -R^T t], [0, 1]]."""
        return _v_se2_inverse(as_element(element, 3, "element"))

    def hat(self, tangent: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
        """[[w J, v], [0, 0]]."""
        return _v_se2_hat(as_vector(tangent, 3, "tangent"))

    def vee(self, algebra: Float[Array, "... 3 3"]) -> Float[Array, "... 3"]:
        """Inverse of `hat`."""
        return _v_se2_vee(as_element(algebra, 3, "algebra"))

    def adjoint(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 3 3"]:
        """[[R, (t_y, -t_x)], [0, 1]]."""
        return _v_se2_adjoint(as_element(element, 3, "element"))

    def left_jacobian(self, tangent: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
        """I + (1 - cos w)/w^2 ad + (w - sin w)/w^3 ad^2 with ad the matrix of [xi, .]."""
        return _v_se2_jl(as_vector(tangent, 3, "tangent"))

    def left_jacobian_inverse(self, tangent: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
        """I - ad/2 + (1/w^2 - cot(w/2)/(2w)) ad^2."""
        return _v_se2_jl_inv(as_vector(tangent, 3, "tangent"))

    def apply_transformation(
        self, element: Float[Array, "... 3 3"], points: Float[Array, "... 2"]
    ) -> Float[Array, "... 2"]:
        """R @ p + t for each point (batch shapes broadcast)."""
        return _v_se2_apply(as_element(element, 3, "element"), as_vector(points, 2, "points"))

    def sample_uniform(
        self, n_samples: int, key: Array, dtype=None, translation_scale: float = 1.0
    ) -> Float[Array, "s 3 3"]:
        """Uniform angles with translations uniform in [-scale, scale]^2 (SE(2) is not compact,
        so there is no uniform probability measure; this is Haar times a uniform box)."""
        dtype = dtype or default_float()
        k_rot, k_trans = jax.random.split(key)
        r = SO2Group().sample_uniform(n_samples, k_rot, dtype=dtype)
        t = jax.random.uniform(
            k_trans, (n_samples, 2), dtype, -translation_scale, translation_scale
        )
        return _v_se2_homogeneous(r, t)

    def from_rotation_translation(
        self, rotation: Float[Array, "... 2 2"], translation: Float[Array, "... 2"]
    ) -> Float[Array, "... 3 3"]:
        """[[R, t], [0, 1]] (batch shapes broadcast)."""
        return _v_se2_homogeneous(
            as_element(rotation, 2, "rotation"), as_vector(translation, 2, "translation")
        )

    def rotation(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 2 2"]:
        """The rotation block R."""
        return as_element(element, 3, "element")[..., :2, :2]

    def translation(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 2"]:
        """The translation column t."""
        return as_element(element, 3, "element")[..., :2, 2]
