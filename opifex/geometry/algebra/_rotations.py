"""Rotation-matrix builders used by posed shapes and molecules (the groups live beside them)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._lie import rotation_coefficients


def rotation_matrix_2d(angle: Float[Array, ""]) -> Float[Array, "2 2"]:
    """Counter-clockwise rotation by `angle` radians."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def hat3(w: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Skew-symmetric matrix with hat3(w) @ v == cross(w, v)."""
    z = jnp.zeros_like(w[0])
    return jnp.stack(
        [jnp.stack([z, -w[2], w[1]]), jnp.stack([w[2], z, -w[0]]), jnp.stack([-w[1], w[0], z])]
    )


def so3_exp(rotvec: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Rotation by |rotvec| about rotvec/|rotvec| (Rodrigues' formula).

    R = I + a K + b K^2 with a = sin(t)/t and b = (1 - cos t)/t^2 (Barfoot, "State Estimation
    for Robotics", 2017, eq. 7.14); `rotation_coefficients` switches to their Taylor series
    near t = 0 so value and gradient are finite at the identity.  With K^2 = w w^T - t^2 I this
    is (1 - b t^2) I + a K + b w w^T, written elementwise: a batched 3x3 matmul is several
    times slower than the equivalent broadcasts on CPU.
    """
    theta_sq = jnp.dot(rotvec, rotvec)
    a, b, _ = rotation_coefficients(theta_sq)
    eye = jnp.eye(3, dtype=rotvec.dtype)
    outer = rotvec[:, None] * rotvec[None, :]
    return (1.0 - b * theta_sq) * eye + a * hat3(rotvec) + b * outer
