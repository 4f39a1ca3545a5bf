"""`SE3Group`: rigid motions of R^3 as 4x4 homogeneous matrices."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._numerics import default_float
from ._lie import (
    AbstractMatrixLieGroup,
    as_element,
    as_vector,
    batched,
    rotation_coefficients,
    small_angle,
)
from ._rotations import hat3, so3_exp
from ._so3 import SO3Group, _left_jacobian, _left_jacobian_inverse, _log as _log_so3


def _homogeneous(r: Float[Array, "3 3"], t: Float[Array, "3"]) -> Float[Array, "4 4"]:
    bottom = jnp.concatenate([jnp.zeros(3, r.dtype), jnp.ones(1, r.dtype)])
    return jnp.concatenate([jnp.concatenate([r, t[:, None]], axis=1), bottom[None]], axis=0)


def _exp(xi: Float[Array, "6"]) -> Float[Array, "4 4"]:
    # Barfoot (2017) eq. 7.83: T = [[R, J_l(phi) rho], [0, 1]] for xi = (rho, phi)
    rho, phi = xi[:3], xi[3:]
    return _homogeneous(so3_exp(phi), _left_jacobian(phi) @ rho)


def _log(t_mat: Float[Array, "4 4"]) -> Float[Array, "6"]:
    # inverse of _exp: phi = log(R), rho = J_l(phi)^-1 t (Barfoot 2017, eq. 7.84)
    phi = _log_so3(t_mat[:3, :3])
    return jnp.concatenate([_left_jacobian_inverse(phi) @ t_mat[:3, 3], phi])


def _q_coefficients(theta_sq: Array) -> tuple[Array, Array, Array]:
    """The three angle functions of Barfoot's Q(rho, phi) (2017, eq. 7.86):

    c1 = (t - sin t)/t^3, c2 = (t^2 + 2 cos t - 2)/(2 t^4), c3 = (2t - 3 sin t + t cos t)/(2 t^5).
    The last two cancel to O(t^4) and O(t^5), so their series (derived by expanding sin and
    cos to t^9) take over below t^2 = eps^(1/6): 1/24 - t^2/720 + t^4/40320 and
    1/120 - t^2/2520 + t^4/120960.
    """
    _, _, c1 = rotation_coefficients(theta_sq)
    small = small_angle(theta_sq, 1.0 / 6.0)
    sq = jnp.where(small, 1.0, theta_sq)
    t = jnp.sqrt(sq)
    s, c = jnp.sin(t), jnp.cos(t)
    c2 = jnp.where(
        small,
        1.0 / 24.0 - theta_sq / 720.0 + theta_sq * theta_sq / 40320.0,
        (sq + 2.0 * c - 2.0) / (2.0 * sq * sq),
    )
    c3 = jnp.where(
        small,
        1.0 / 120.0 - theta_sq / 2520.0 + theta_sq * theta_sq / 120960.0,
        (2.0 * t - 3.0 * s + t * c) / (2.0 * sq * sq * t),
    )
    return c1, c2, c3


def _q_matrix(rho: Float[Array, "3"], phi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Barfoot (2017) eq. 7.86, the off-diagonal block of the SE(3) left Jacobian."""
    c1, c2, c3 = _q_coefficients(jnp.dot(phi, phi))
    p, r = hat3(phi), hat3(rho)
    pr, rp, prp = p @ r, r @ p, p @ r @ p
    return (
        0.5 * r
        + c1 * (pr + rp + prp)
        + c2 * (p @ pr + rp @ p - 3.0 * prp)
        + c3 * (prp @ p + p @ prp)
    )


def _left_jacobian6(xi: Float[Array, "6"]) -> Float[Array, "6 6"]:
    rho, phi = xi[:3], xi[3:]
    j = _left_jacobian(phi)
    z = jnp.zeros((3, 3), xi.dtype)
    return jnp.block([[j, _q_matrix(rho, phi)], [z, j]])


def _left_jacobian6_inverse(xi: Float[Array, "6"]) -> Float[Array, "6 6"]:
    # block inverse of [[J, Q], [0, J]]: [[J^-1, -J^-1 Q J^-1], [0, J^-1]] (Barfoot eq. 7.95)
    rho, phi = xi[:3], xi[3:]
    j_inv = _left_jacobian_inverse(phi)
    z = jnp.zeros((3, 3), xi.dtype)
    return jnp.block([[j_inv, -j_inv @ _q_matrix(rho, phi) @ j_inv], [z, j_inv]])


def _inverse(t_mat: Float[Array, "4 4"]) -> Float[Array, "4 4"]:
    r_t = t_mat[:3, :3].T
    return _homogeneous(r_t, -r_t @ t_mat[:3, 3])


def _adjoint(t_mat: Float[Array, "4 4"]) -> Float[Array, "6 6"]:
    # Barfoot (2017) eq. 7.50 for xi = (rho, phi): [[R, t^ R], [0, R]]
    r, t = t_mat[:3, :3], t_mat[:3, 3]
    return jnp.block([[r, hat3(t) @ r], [jnp.zeros((3, 3), r.dtype), r]])


def _hat(xi: Float[Array, "6"]) -> Float[Array, "4 4"]:
    return jnp.concatenate(
        [jnp.concatenate([hat3(xi[3:]), xi[:3, None]], axis=1), jnp.zeros((1, 4), xi.dtype)]
    )


def _vee(m: Float[Array, "4 4"]) -> Float[Array, "6"]:
    k = m[:3, :3]
    w = 0.5 * jnp.stack([k[2, 1] - k[1, 2], k[0, 2] - k[2, 0], k[1, 0] - k[0, 1]])
    return jnp.concatenate([m[:3, 3], w])


_v_homogeneous = batched(_homogeneous, "(3,3),(3)->(4,4)")


class SE3Group(AbstractMatrixLieGroup):
    """Rigid motions of R^3; elements are (..., 4, 4) homogeneous matrices [[R, t], [0, 1]],
    tangent vectors (..., 6) twists (rho, phi): translation part first, rotation vector last
    (the order jaxlie and Barfoot use).

    Kernels (Barfoot 2017): exp [[exp(phi), J_l(phi) rho], [0, 1]] (eq. 7.83); log
    (J_l(phi)^-1 t, log R); adjoint [[R, t^ R], [0, R]] (eq. 7.50); left Jacobian
    [[J_l(phi), Q(rho, phi)], [0, J_l(phi)]] (eqs. 7.85-7.86) and its block inverse.
    """

    matrix_dim: ClassVar[int] = 4
    tangent_dim: ClassVar[int] = 6
    space_dim: ClassVar[int] = 3

    def _exp(self, w):
        return _exp(w)

    def _log(self, m):
        return _log(m)

    def _inverse(self, m):
        return _inverse(m)

    def _hat(self, w):
        return _hat(w)

    def _vee(self, m):
        return _vee(m)

    def _adjoint(self, m):
        return _adjoint(m)

    def _left_jacobian(self, w):
        return _left_jacobian6(w)

    def _left_jacobian_inverse(self, w):
        return _left_jacobian6_inverse(w)

    def _apply(self, m, p):
        return m[:3, :3] @ p + m[:3, 3]

    def sample_uniform(
        self, n_samples: int, key: Array, dtype=None, translation_scale: float = 1.0
    ) -> Float[Array, "s 4 4"]:
        """Haar-uniform rotations with translations uniform in [-scale, scale]^3.

        SE(3) is not compact, so it has no uniform probability measure; this is the product
        of the Haar measure on SO(3) and a uniform box (jaxlie makes the same choice).
        """
        dtype = dtype or default_float()
        k_rot, k_trans = jax.random.split(key)
        r = SO3Group().sample_uniform(n_samples, k_rot, dtype=dtype)
        t = jax.random.uniform(
            k_trans, (n_samples, 3), dtype, -translation_scale, translation_scale
        )
        return _v_homogeneous(r, t)

    def from_rotation_translation(
        self, rotation: Float[Array, "... 3 3"], translation: Float[Array, "... 3"]
    ) -> Float[Array, "... 4 4"]:
        """[[R, t], [0, 1]] (batch shapes broadcast)."""
        return _v_homogeneous(
            as_element(rotation, 3, "rotation"), as_vector(translation, 3, "translation")
        )

    def rotation(self, element: Float[Array, "... 4 4"]) -> Float[Array, "... 3 3"]:
        """The rotation block R."""
        return as_element(element, 4, "element")[..., :3, :3]

    def translation(self, element: Float[Array, "... 4 4"]) -> Float[Array, "... 3"]:
        """The translation column t."""
        return as_element(element, 4, "element")[..., :3, 3]
