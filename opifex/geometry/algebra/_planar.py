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


def _se2_hat(x: Float[Array, "3"]) -> Float[Array, "3 3"]:
    top = jnp.concatenate([x[2] * jnp.array(_J, x.dtype), x[:2, None]], axis=1)
    return jnp.concatenate([top, jnp.zeros((1, 3), x.dtype)], axis=0)


def _se2_vee(k: Float[Array, "3 3"]) -> Float[Array, "3"]:
    return jnp.stack([k[0, 2], k[1, 2], 0.5 * (k[1, 0] - k[0, 1])])


_v_rot2 = batched(rotation_matrix_2d, "()->(2,2)")
_v_angle = batched(_angle, "(2,2)->()")
_v_se2_homogeneous = batched(_se2_homogeneous, "(2,2),(2)->(3,3)")


class SO2Group(AbstractMatrixLieGroup):
    """Planar rotations; elements (..., 2, 2) matrices, tangent vectors (..., 1) angles
    (the one-element axis keeps the tangent a vector, as for every other group).  The log
    is atan2 of the first column, exact in (-pi, pi]; adjoint and Jacobians are 1 (SO(2) is
    abelian)."""

    matrix_dim: ClassVar[int] = 2
    tangent_dim: ClassVar[int] = 1
    space_dim: ClassVar[int] = 2

    def _exp(self, w):
        return rotation_matrix_2d(w[0])

    def _log(self, m):
        return _angle(m)[None]

    def _inverse(self, m):
        return m.T

    def _hat(self, w):
        return w[0] * jnp.array(_J, w.dtype)

    def _vee(self, m):
        return 0.5 * (m[1, 0] - m[0, 1])[None]

    def _adjoint(self, m):
        return jnp.ones((1, 1), m.dtype)

    def _left_jacobian(self, w):
        return jnp.ones((1, 1), w.dtype)

    def _left_jacobian_inverse(self, w):
        return jnp.ones((1, 1), w.dtype)

    def _apply(self, m, p):
        return m @ p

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
    (..., 3) as (v_x, v_y, w): translation part first, angle last.

    Kernels: exp [[R(w), V(w) v], [0, 1]] (Sola et al. 2018, eq. 156); log (V(w)^-1 t, w);
    adjoint [[R, (t_y, -t_x)], [0, 1]]; J_l = I + (1 - cos w)/w^2 ad + (w - sin w)/w^3 ad^2
    with ad the matrix of [xi, .], and its inverse I - ad/2 + (1/w^2 - cot(w/2)/(2w)) ad^2.
    """

    matrix_dim: ClassVar[int] = 3
    tangent_dim: ClassVar[int] = 3
    space_dim: ClassVar[int] = 2

    def _exp(self, w):
        return _se2_exp(w)

    def _log(self, m):
        return _se2_log(m)

    def _inverse(self, m):
        return _se2_inverse(m)

    def _hat(self, w):
        return _se2_hat(w)

    def _vee(self, m):
        return _se2_vee(m)

    def _adjoint(self, m):
        return _se2_adjoint(m)

    def _left_jacobian(self, w):
        return _se2_left_jacobian(w)

    def _left_jacobian_inverse(self, w):
        return _se2_left_jacobian_inverse(w)

    def _apply(self, m, p):
        return m[:2, :2] @ p + m[:2, 2]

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
