"""Coordinate systems and homogeneous transforms, batched and differentiable everywhere.

Every conversion takes points of shape `(..., d)` and returns `(..., d)`:

- polar `(r, theta)` for `(x, y)`, theta = atan2(y, x) in (-pi, pi];
- cylindrical `(rho, phi, z)` for `(x, y, z)`;
- spherical `(r, theta, phi)` for `(x, y, z)` in the physics convention (ISO 80000-2): theta
  is the polar angle from +z in [0, pi], phi the azimuth in (-pi, pi].

Angles come from `atan2`, never from `arccos(z / r)`: the latter loses half the digits near
the poles and needs an epsilon in `z / (r + 1e-10)` that biases every result.  At the origin
(and on the z axis for the azimuth) the angles are undefined; there they are 0 and their
derivatives are 0 rather than NaN (double-where), and the radius' derivative is 0 too, so a
loss that passes through the origin keeps finite gradients.

Homogeneous transforms follow the scale-rotate-translate order `T R S`: a point is scaled
first, then rotated, then translated.  With unit scale they are exactly the SE(2)/SE(3)
elements of `opifex.geometry.algebra`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._numerics import as_float_array, safe_sqrt
from .algebra import SO3Group
from .algebra._lie import batched
from .algebra._rotations import rotation_matrix_2d

__all__ = [
    "apply_homogeneous",
    "cartesian_to_cylindrical",
    "cartesian_to_polar",
    "cartesian_to_spherical",
    "cylindrical_to_cartesian",
    "homogeneous_transform_2d",
    "homogeneous_transform_3d",
    "polar_to_cartesian",
    "spherical_to_cartesian",
]


def _points(x: ArrayLike, d: int, name: str = "points") -> Array:
    a = as_float_array(x)
    if a.ndim < 1 or a.shape[-1] != d:
        raise ValueError(f"{name} must have shape (..., {d}), got shape {a.shape}")
    return a


def _hypot(a: Array, b: Array) -> Array:
    """sqrt(a^2 + b^2) with derivative 0 at (0, 0) instead of NaN."""
    return safe_sqrt(a * a + b * b)


def _atan2(y: Array, x: Array) -> Array:
    """atan2 whose value and derivative are 0 at (0, 0) (where atan2's derivative is 0/0)."""
    ok = (x != 0) | (y != 0)
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def _to_polar(p: Float[Array, "2"]) -> Float[Array, "2"]:
    return jnp.stack([_hypot(p[0], p[1]), _atan2(p[1], p[0])])


def _from_polar(q: Float[Array, "2"]) -> Float[Array, "2"]:
    r, t = q[0], q[1]
    return jnp.stack([r * jnp.cos(t), r * jnp.sin(t)])


def _to_cylindrical(p: Float[Array, "3"]) -> Float[Array, "3"]:
    return jnp.stack([_hypot(p[0], p[1]), _atan2(p[1], p[0]), p[2]])


def _from_cylindrical(q: Float[Array, "3"]) -> Float[Array, "3"]:
    rho, phi, z = q[0], q[1], q[2]
    return jnp.stack([rho * jnp.cos(phi), rho * jnp.sin(phi), z])


def _to_spherical(p: Float[Array, "3"]) -> Float[Array, "3"]:
    # theta = atan2(rho, z): full precision at the poles, where arccos(z / r) is flat
    rho = _hypot(p[0], p[1])
    r = _hypot(rho, p[2])
    return jnp.stack([r, _atan2(rho, p[2]), _atan2(p[1], p[0])])


def _from_spherical(q: Float[Array, "3"]) -> Float[Array, "3"]:
    r, theta, phi = q[0], q[1], q[2]
    s = jnp.sin(theta)
    return jnp.stack([r * s * jnp.cos(phi), r * s * jnp.sin(phi), r * jnp.cos(theta)])


_v_to_polar = batched(_to_polar, "(2)->(2)")
_v_from_polar = batched(_from_polar, "(2)->(2)")
_v_to_cyl = batched(_to_cylindrical, "(3)->(3)")
_v_from_cyl = batched(_from_cylindrical, "(3)->(3)")
_v_to_sph = batched(_to_spherical, "(3)->(3)")
_v_from_sph = batched(_from_spherical, "(3)->(3)")


def cartesian_to_polar(points: Float[ArrayLike, "... 2"]) -> Float[Array, "... 2"]:
    """`(x, y) -> (r, theta)` with theta = atan2(y, x) in (-pi, pi]; (0, 0) -> (0, 0)."""
    return _v_to_polar(_points(points, 2))


def polar_to_cartesian(coords: Float[ArrayLike, "... 2"]) -> Float[Array, "... 2"]:
    """`(r, theta) -> (r cos theta, r sin theta)`."""
    return _v_from_polar(_points(coords, 2, "coords"))


def cartesian_to_cylindrical(points: Float[ArrayLike, "... 3"]) -> Float[Array, "... 3"]:
    """`(x, y, z) -> (rho, phi, z)` with rho = hypot(x, y), phi = atan2(y, x)."""
    return _v_to_cyl(_points(points, 3))


def cylindrical_to_cartesian(coords: Float[ArrayLike, "... 3"]) -> Float[Array, "... 3"]:
    """`(rho, phi, z) -> (rho cos phi, rho sin phi, z)`."""
    return _v_from_cyl(_points(coords, 3, "coords"))


def cartesian_to_spherical(points: Float[ArrayLike, "... 3"]) -> Float[Array, "... 3"]:
    """`(x, y, z) -> (r, theta, phi)`: theta = atan2(hypot(x, y), z) in [0, pi] (polar
    angle), phi = atan2(y, x) (azimuth)."""
    return _v_to_sph(_points(points, 3))


def spherical_to_cartesian(coords: Float[ArrayLike, "... 3"]) -> Float[Array, "... 3"]:
    """`(r, theta, phi) -> (r sin theta cos phi, r sin theta sin phi, r cos theta)`."""
    return _v_from_sph(_points(coords, 3, "coords"))


# -- homogeneous transforms ----------------------------------------------------------------


def _trs(rotation: Array, translation: Array, scale: Array) -> Array:
    d = translation.shape[-1]
    linear = rotation * scale[None, :]  # R @ diag(s): scale first, then rotate
    top = jnp.concatenate([linear, translation[:, None]], axis=1)
    bottom = jnp.concatenate([jnp.zeros(d, linear.dtype), jnp.ones(1, linear.dtype)])
    return jnp.concatenate([top, bottom[None]], axis=0)


def _broadcast_vector(x: ArrayLike, d: int, name: str, default: float) -> Array:
    a = as_float_array(default if x is None else x)
    if a.ndim == 0:
        a = jnp.full((d,), a)
    if a.shape != (d,):
        raise ValueError(f"{name} must be a scalar or have shape ({d},), got shape {a.shape}")
    return a


def homogeneous_transform_2d(
    translation: Float[ArrayLike, "2"] | None = None,
    angle: Float[ArrayLike, ""] = 0.0,
    scale: Float[ArrayLike, "2"] | float | None = None,
) -> Float[Array, "3 3"]:
    """3x3 matrix of `p -> R(angle) diag(scale) p + translation` (scale, rotate, translate).

    With unit scale this is `SE2Group().from_rotation_translation(R(angle), translation)`.
    Every argument is differentiable.
    """
    t = _broadcast_vector(translation, 2, "translation", 0.0)
    s = _broadcast_vector(scale, 2, "scale", 1.0)
    a = as_float_array(angle)
    if a.shape != ():
        raise ValueError(f"angle must be a scalar, got shape {a.shape}")
    return _trs(rotation_matrix_2d(a), t, s)


def homogeneous_transform_3d(
    translation: Float[ArrayLike, "3"] | None = None,
    rotation: Float[ArrayLike, "3 3"] | Float[ArrayLike, "3"] | None = None,
    scale: Float[ArrayLike, "3"] | float | None = None,
) -> Float[Array, "4 4"]:
    """4x4 matrix of `p -> R diag(scale) p + translation` (scale, rotate, translate).

    `rotation` is a 3x3 rotation matrix or a rotation vector (axis times angle); None is the
    identity.  With unit scale this is an `SE3Group` element.
    """
    t = _broadcast_vector(translation, 3, "translation", 0.0)
    s = _broadcast_vector(scale, 3, "scale", 1.0)
    if rotation is None:
        r = jnp.eye(3, dtype=t.dtype)
    else:
        r = as_float_array(rotation)
        if r.shape == (3,):
            r = SO3Group().exp(r)
        elif r.shape != (3, 3):
            raise ValueError(
                f"rotation must be a (3, 3) matrix or a (3,) rotation vector, got shape {r.shape}"
            )
    return _trs(r, t, s)


def _apply(m: Array, p: Array) -> Array:
    d = p.shape[0]
    h = m[:d, :d] @ p + m[:d, d]
    # a projective bottom row divides by w; affine transforms have w = 1 exactly
    w = m[d, :d] @ p + m[d, d]
    return h / w


_apply_2d = batched(_apply, "(3,3),(2)->(2)")
_apply_3d = batched(_apply, "(4,4),(3)->(3)")


def apply_homogeneous(
    transform: Float[ArrayLike, "... k k"], points: Float[ArrayLike, "... d"]
) -> Float[Array, "... d"]:
    """Apply a (d+1)x(d+1) homogeneous transform to points `(..., d)` (d = 2 or 3).

    Batch shapes of transforms and points broadcast (one transform for many points, or one
    per point).  A general projective bottom row is honoured by dividing by w.
    """
    m = as_float_array(transform)
    p = as_float_array(points)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(f"points must have shape (..., 2) or (..., 3), got shape {p.shape}")
    d = p.shape[-1]
    if m.ndim < 2 or m.shape[-2:] != (d + 1, d + 1):
        raise ValueError(
            f"transform must have shape (..., {d + 1}, {d + 1}) for {d}D points, got {m.shape}"
        )
    return (_apply_2d if d == 2 else _apply_3d)(m, p)
