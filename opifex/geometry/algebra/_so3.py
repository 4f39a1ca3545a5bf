"""`SO3Group`: 3D rotations as 3x3 matrices, with an exact log at every angle up to pi."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, default_float, safe_normalize
from .._validation import check_value
from ._lie import (
    AbstractMatrixLieGroup,
    as_element,
    as_vector,
    batched,
    inverse_jacobian_coefficient,
    rotation_coefficients,
    scale_vector,
    small_angle,
)
from ._rotations import hat3, so3_exp

_NEWTON_STEPS = 8  # scaled Newton polar iteration: quadratic, 8 steps reach any cond < 1e12


def _vee3(k: Float[Array, "3 3"]) -> Float[Array, "3"]:
    # the antisymmetric part, so that vee(hat(w)) == w and noise in a near-skew matrix averages
    return 0.5 * jnp.stack([k[2, 1] - k[1, 2], k[0, 2] - k[2, 0], k[1, 0] - k[0, 1]])


def _quaternion_from_matrix(r: Float[Array, "3 3"]) -> Float[Array, "4"]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix by Shepperd's method.

    S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1 (1978): of the
    four algebraically equal formulas, use the one whose square root has the largest argument
    (always >= 1, since the four arguments sum to 4).  Near pi this keeps the rotation axis
    exact where the trace formula `w = sqrt(1 + tr R) / 2` loses every digit.  Only the chosen
    branch is evaluated, and its square-root argument is >= 1, so gradients are finite.
    """
    r00, r11, r22 = r[0, 0], r[1, 1], r[2, 2]
    args = jnp.stack(
        [1.0 + r00 + r11 + r22, 1.0 + r00 - r11 - r22, 1.0 - r00 + r11 - r22, 1.0 - r00 - r11 + r22]
    )
    best = jnp.argmax(args)
    d21, d02, d10 = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    s01, s02, s12 = r[0, 1] + r[1, 0], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1]
    candidates = [
        jnp.stack([args[0], d21, d02, d10]),
        jnp.stack([d21, args[1], s01, s02]),
        jnp.stack([d02, s01, args[2], s12]),
        jnp.stack([d10, s02, s12, args[3]]),
    ]
    # a chain of selects rather than a gather: it vectorises over a batch far better
    q, arg = candidates[3], args[3]
    for i in (2, 1, 0):
        q = jnp.where(best == i, candidates[i], q)
        arg = jnp.where(best == i, args[i], arg)
    q = q / (2.0 * jnp.sqrt(arg))
    # q and -q are the same rotation; w >= 0 picks the one whose log has angle <= pi
    return jnp.where(q[0] < 0, -q, q)


def _matrix_from_quaternion(q: Float[Array, "4"]) -> Float[Array, "3 3"]:
    """Rotation matrix of a quaternion (w, x, y, z), normalised first (any nonzero q)."""
    w, x, y, z = safe_normalize(q)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def _log_quaternion(q: Float[Array, "4"]) -> Float[Array, "3"]:
    """Rotation vector of a unit quaternion with w >= 0: angle 2 atan2(|v|, w), axis v/|v|.

    atan2 is well conditioned at every angle, unlike arccos((tr R - 1)/2), which loses half the
    digits near 0 and all of them near pi.  Near |v| = 0 the factor 2 atan2(s, w)/s takes its
    series 2/w (1 - s^2/(3 w^2)) so the gradient at the identity is finite.
    """
    w, v = q[0], q[1:]
    s_sq = jnp.dot(v, v)
    tiny = small_angle(s_sq, 0.5)
    s = jnp.sqrt(jnp.where(tiny, 1.0, s_sq))
    # w ~ 1 wherever the series is used; elsewhere (w = 0 at pi) it must not see 1/0
    w_series = jnp.where(tiny, w, 1.0)
    series = 2.0 / w_series * (1.0 - s_sq / (3.0 * w_series * w_series))
    factor = jnp.where(tiny, series, 2.0 * jnp.arctan2(s, w) / s)
    return factor * v


def _log(r: Float[Array, "3 3"]) -> Float[Array, "3"]:
    return _log_quaternion(_quaternion_from_matrix(r))


def _left_jacobian(w: Float[Array, "3"]) -> Float[Array, "3 3"]:
    # Barfoot (2017) eq. 7.77: J_l = I + (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2
    _, b, c = rotation_coefficients(jnp.dot(w, w))
    k = hat3(w)
    return jnp.eye(3, dtype=w.dtype) + b * k + c * (k @ k)


def _left_jacobian_inverse(w: Float[Array, "3"]) -> Float[Array, "3 3"]:
    # Barfoot (2017) eq. 7.77: J_l^-1 = I - K/2 + (1/t^2 - (1 + cos t)/(2 t sin t)) K^2
    d = inverse_jacobian_coefficient(jnp.dot(w, w))
    k = hat3(w)
    return jnp.eye(3, dtype=w.dtype) - 0.5 * k + d * (k @ k)


def _nearest_rotation(m: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    """Orthogonal polar factor of m by Higham's scaled Newton iteration.

    N. J. Higham, "Computing the polar decomposition with applications", SIAM J. Sci. Stat.
    Comput. 7 (1986): X <- (g X + X^-T / g) / 2 with g = sqrt(|X^-1|_F / |X|_F).  The polar
    factor is the Frobenius-nearest orthogonal matrix, and a rotation when det m > 0.  Unlike
    an SVD, whose derivative divides by differences of singular values (all equal for a
    near-rotation), the iteration is smooth, so gradients through the projection are finite.
    """

    def step(x, _):
        x_inv = jnp.linalg.inv(x)
        g = jnp.sqrt(jnp.sqrt(jnp.sum(x_inv * x_inv)) / jnp.sqrt(jnp.sum(x * x)))
        return 0.5 * (g * x + x_inv.T / g), None

    x, _ = jax.lax.scan(step, m, None, length=_NEWTON_STEPS)
    return x


def _shoemake(u: Float[Array, "3"]) -> Float[Array, "4"]:
    """Haar-uniform unit quaternion from three uniforms (K. Shoemake, "Uniform random
    rotations", Graphics Gems III, 1992): (w, x, y, z) on S^3 with the uniform measure."""
    a, b = jnp.sqrt(1.0 - u[0]), jnp.sqrt(u[0])
    t1, t2 = 2.0 * jnp.pi * u[1], 2.0 * jnp.pi * u[2]
    return jnp.stack([b * jnp.cos(t2), a * jnp.sin(t1), a * jnp.cos(t1), b * jnp.sin(t2)])


_v_quat = batched(lambda r: safe_normalize(_quaternion_from_matrix(r)), "(3,3)->(4)")
_v_from_quat = batched(_matrix_from_quaternion, "(4)->(3,3)")
_v_nearest = batched(_nearest_rotation, "(3,3)->(3,3)")
_v_shoemake = jax.vmap(_shoemake)


class SO3Group(AbstractMatrixLieGroup):
    """The rotation group SO(3); elements are (..., 3, 3) rotation matrices, tangent vectors
    (..., 3) rotation vectors (axis times angle).

    `log` is exact at every angle in [0, pi], including pi itself (the axis comes from
    Shepperd's quaternion branch, not from the vanishing antisymmetric part), and both `exp`
    and `log` have finite gradients at the identity.  Quaternions are (w, x, y, z).

    Kernels: exp is Rodrigues' formula; log goes through the quaternion; the adjoint is R;
    the Jacobians are Barfoot (2017) eq. 7.77: J_l = I + (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2
    and J_l^-1 = I - K/2 + (1/t^2 - cot(t/2)/(2t)) K^2.
    """

    matrix_dim: ClassVar[int] = 3
    tangent_dim: ClassVar[int] = 3
    space_dim: ClassVar[int] = 3

    def _exp(self, w):
        return so3_exp(w)

    def _log(self, m):
        return _log(m)

    def _inverse(self, m):
        return m.T

    def _hat(self, w):
        return hat3(w)

    def _vee(self, m):
        return _vee3(m)

    def _adjoint(self, m):
        return m  # R exp(w) R^T == exp(R w)

    def _left_jacobian(self, w):
        return _left_jacobian(w)

    def _left_jacobian_inverse(self, w):
        return _left_jacobian_inverse(w)

    def _apply(self, m, p):
        return m @ p

    def sample_uniform(self, n_samples: int, key: Array, dtype=None) -> Float[Array, "s 3 3"]:
        """`n_samples` Haar-uniform rotations (Shoemake's uniform quaternions)."""
        u = jax.random.uniform(key, (n_samples, 3), dtype=dtype or default_float())
        return _v_from_quat(_v_shoemake(u))

    # -- conversions ---------------------------------------------------------------------

    def from_quaternion(self, quaternion: Float[Array, "... 4"]) -> Float[Array, "... 3 3"]:
        """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
        return _v_from_quat(as_vector(quaternion, 4, "quaternion"))

    def as_quaternion(self, element: Float[Array, "... 3 3"]) -> Float[Array, "... 4"]:
        """Unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
        return _v_quat(as_element(element, 3, "element"))

    def from_axis_angle(self, axis: Float[Array, "... 3"], angle: ArrayLike) -> Array:
        """Rotation by `angle` about `axis` (normalised first)."""
        axis = safe_normalize(as_vector(axis, 3, "axis"))
        return self.exp(scale_vector(axis, as_float_array(angle)))

    def as_axis_angle(self, element: Float[Array, "... 3 3"]) -> tuple[Array, Array]:
        """(unit axis, angle in [0, pi]); the axis is e_x at the identity."""
        w = self.log(element)
        angle = jnp.sqrt(jnp.sum(w * w, axis=-1))
        return safe_normalize(w), angle

    def project(self, matrix: Float[Array, "... 3 3"]) -> Float[Array, "... 3 3"]:
        """The Frobenius-nearest rotation to a matrix with positive determinant.

        Meant for near-rotations that drifted (after integration or a solver step); a matrix
        with det <= 0 has no nearby rotation and is rejected (ValueError, or a runtime error
        under jit).  Differentiable, with finite gradients at rotations.
        """
        m = as_element(matrix, 3, "matrix")
        m = check_value(
            m, lambda a: jnp.linalg.det(a) > 0, "matrix", "a matrix with positive determinant"
        )
        return _v_nearest(m)
