"""Rotation-matrix builders used by posed shapes (the full groups live beside this file)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._numerics import eps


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

    R = I + a K + b K^2 with a = sin(t)/t and b = (1 - cos t)/t^2; near t = 0 both use their
    Taylor series (a = 1 - t^2/6, b = 1/2 - t^2/24) so value and gradient are finite at the
    identity.
    """
    theta_sq = jnp.dot(rotvec, rotvec)
    small = theta_sq < jnp.sqrt(eps(rotvec.dtype))
    safe_sq = jnp.where(small, 1.0, theta_sq)
    theta = jnp.sqrt(safe_sq)
    a = jnp.where(small, 1.0 - theta_sq / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta_sq / 24.0, (1.0 - jnp.cos(theta)) / safe_sq)
    k = hat3(rotvec)
    return jnp.eye(3, dtype=rotvec.dtype) + a * k + b * (k @ k)
