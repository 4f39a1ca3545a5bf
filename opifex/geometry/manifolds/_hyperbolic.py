"""`HyperbolicManifold`: hyperbolic space H^dim of curvature -c in the Poincaré ball model.

Points are x in R^dim with c |x|^2 < 1; the metric is conformal, g_x = lambda_x^2 I with
lambda_x = 2 / (1 - c |x|^2).  Möbius addition, exp, log and parallel transport follow
Ganea, Bécigneul & Hofmann 2018, "Hyperbolic Neural Networks" (NeurIPS), Sec. 2.2-2.3
(Möbius addition, Lemma 2 for exp/log, the gyration form of parallel transport) and Ungar
2008, "Analytic Hyperbolic Geometry and Albert Einstein's Special Theory of Relativity",
Ch. 3 (gyrations).  Every formula is rewritten in terms of y - x and a = 1 - c|x|^2 so that
nothing cancels at small separations (see each kernel).

Boundary: points are kept at Euclidean norm <= (1 - eps^(1/3)) / sqrt(c) (float64:
1 - 6e-6, float32: 1 - 4.9e-3), where 1 - c|x|^2 still has ~2/3 of the significant digits;
`exp`, `retract` and `project_point` clip to that radius, and the conformal factors of points
given beyond it are clamped to its value, so every operation stays finite.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from .._numerics import as_float_array, eps, safe_norm, vdot
from .._validation import check_int, check_shape, check_value
from ._base import AbstractManifold, taylor_threshold


def _negative(x: ArrayLike) -> Array:
    return check_value(as_float_array(x), lambda a: a < 0, "curvature", "negative")


def boundary_margin(dtype) -> float:
    """Relative margin eps^(1/3) kept between points and the ball's boundary."""
    return eps(dtype) ** (1.0 / 3.0)


class HyperbolicManifold(AbstractManifold):
    """Hyperbolic space of constant sectional curvature `curvature` (< 0) as the Poincaré
    ball {x in R^dim : |x| < 1/sqrt(c)}, c = -curvature.

    Tangent vectors are any vectors of R^dim; the metric is `lambda_x^2 <u, v>` with
    lambda_x = 2/(1 - c|x|^2), so Euclidean lengths shrink towards the boundary.  See the
    module docstring for the boundary convention.

    Args:
        dim: dimension of the ball (>= 1).
        curvature: negative scalar, default -1 (an array leaf).
    """

    dim: int = eqx.field(static=True)
    curvature: Float[Array, ""] = eqx.field(converter=_negative, default=-1.0)

    def __check_init__(self):
        check_int(self.dim, "dim")
        check_shape(self.curvature, (), "HyperbolicManifold curvature")

    @property
    def ambient_dim(self) -> int:
        return self.dim

    @property
    def c(self) -> Float[Array, ""]:
        """The positive curvature magnitude c = -curvature."""
        return -self.curvature

    # ---------------------------------------------------------------- helpers
    def _c(self, x: Array) -> Array:
        return -self.curvature.astype(x.dtype)

    def _a(self, x: Array) -> Array:
        """1 - c|x|^2 = 2/lambda_x, clamped at its value on the clipping radius."""
        m = boundary_margin(x.dtype)
        return jnp.maximum(1.0 - self._c(x) * vdot(x, x), m * (2.0 - m))

    def _mobius_add(self, x: Array, y: Array) -> Array:
        # x (+) y = ((1 + 2c<x,y> + c|y|^2) x + (1 - c|x|^2) y) / (1 + 2c<x,y> + c^2|x|^2|y|^2)
        # (Ganea et al. 2018, Sec. 2.2; Ungar 2008, Ch. 3).
        c = self._c(x)
        xy, x2, y2 = vdot(x, y), vdot(x, x), vdot(y, y)
        num = (1.0 + 2.0 * c * xy + c * y2) * x + (1.0 - c * x2) * y
        return num / (1.0 + 2.0 * c * xy + c * c * x2 * y2)

    def _gyration(self, u: Array, w: Array, z: Array) -> Array:
        # gyr[u, w] z = -(u (+) w) (+) (u (+) (w (+) z)) in closed form (Ungar 2008, Ch. 3;
        # the c-scaled version follows from gyr_c[u, w] = gyr_1[sqrt(c) u, sqrt(c) w]).
        c = self._c(u)
        uw, uz, wz = vdot(u, w), vdot(u, z), vdot(w, z)
        u2, w2 = vdot(u, u), vdot(w, w)
        a = -c * c * uz * w2 + c * wz + 2.0 * c * c * uw * wz
        b = -c * c * wz * u2 - c * uz
        d = 1.0 + 2.0 * c * uw + c * c * u2 * w2
        return z + 2.0 * (a * u + b * w) / d

    # ---------------------------------------------------------------- kernels
    def _distance(self, x, y):
        # cosh d = 1 + 2c|x - y|^2 / ((1 - c|x|^2)(1 - c|y|^2)) (e.g. Nickel & Kiela 2017,
        # NeurIPS, eq. 1); with cosh d - 1 = 2 sinh^2(d/2) this is
        # d = (2/sqrt c) asinh(sqrt(c)|x - y| / sqrt(a_x a_y)): no arccosh(1 + tiny), no
        # cancellation, full relative accuracy at tiny separations.
        c = self._c(x)
        q = jnp.sqrt(c) * safe_norm(y - x) / jnp.sqrt(self._a(x) * self._a(y))
        return 2.0 / jnp.sqrt(c) * jnp.arcsinh(q)

    def _log(self, x, y):
        # log_x(y) = (2/(sqrt(c) lambda_x)) artanh(sqrt(c)|w|) w/|w|, w = (-x) (+) y
        # (Ganea et al. 2018, Lemma 2).  With delta = y - x, a = 1 - c|x|^2, b = 1 - c|y|^2:
        # the numerator of w is N = a delta - c|delta|^2 x, its denominator is
        # D = c|delta|^2 + a b, |N| = |delta| sqrt(D), and the length is d/lambda_x, giving
        # log = a (asinh q / q) N / sqrt(a b D), q = sqrt(c)|delta|/sqrt(a b), smooth at y = x.
        c = self._c(x)
        delta = y - x
        n2 = vdot(delta, delta)
        a, b = self._a(x), self._a(y)
        q2 = c * n2 / (a * b)
        small = q2 < taylor_threshold(x.dtype)
        q = jnp.sqrt(jnp.where(small, 1.0, q2))
        ratio = jnp.where(small, 1.0 - q2 / 6.0, jnp.arcsinh(q) / q)
        num = a * delta - (c * n2) * x
        return (a * ratio / jnp.sqrt(a * b * (c * n2 + a * b))) * num

    def _exp(self, x, v):
        # exp_x(v) = x (+) (tanh(sqrt(c) lambda_x |v| / 2) v / (sqrt(c)|v|)) (Ganea et al.
        # 2018, Lemma 2) = x (+) (tanh(s)/s) v / a with s^2 = c|v|^2 / a^2.
        c = self._c(x)
        a = self._a(x)
        s2 = c * vdot(v, v) / (a * a)
        small = s2 < taylor_threshold(x.dtype)
        s = jnp.sqrt(jnp.where(small, 1.0, s2))
        ratio = jnp.where(small, 1.0 - s2 / 3.0, jnp.tanh(s) / s)
        return self._project_point(self._mobius_add(x, (ratio / a) * v))

    def _inner(self, x, u, v):
        lam = 2.0 / self._a(x)
        return lam * lam * vdot(u, v)

    def _project(self, x, v):
        return v

    def _project_point(self, y):
        r_max = (1.0 - boundary_margin(y.dtype)) / jnp.sqrt(self._c(y))
        norm = safe_norm(y)
        out = norm > r_max
        return jnp.where(out, y * (r_max / jnp.where(out, norm, 1.0)), y)

    def _retract(self, x, v):
        # x + v agrees with exp_x(v) to first order (T_x is all of R^dim); clipping keeps it
        # in the ball (the update of Nickel & Kiela 2017, eq. 5).
        return self._project_point(x + v)

    def _transport(self, x, y, v):
        # P_{x->y}(v) = (lambda_x / lambda_y) gyr[y, -x] v (Ganea et al. 2018, Sec. 2.3).
        return (self._a(y) / self._a(x)) * self._gyration(y, -x, v)

    def _egrad_to_rgrad(self, x, g):
        # g_x = lambda_x^2 I, so rgrad = g / lambda_x^2 (Nickel & Kiela 2017, eq. 4).
        half_a = 0.5 * self._a(x)
        return half_a * half_a * g

    def _tangent_basis(self, x):
        return (0.5 * self._a(x)) * jnp.eye(self.dim, dtype=x.dtype)

    def _normal_to_tangent(self, x, xi):
        return (0.5 * self._a(x)) * xi

    def _violation(self, x):
        r_max = (1.0 - boundary_margin(x.dtype)) / jnp.sqrt(self._c(x))
        return jnp.maximum(safe_norm(x) - r_max, 0.0)

    # ---------------------------------------------------------------- sampling
    def sample_uniform(
        self, n_points: int, key: PRNGKeyArray, scale: float = 1.0
    ) -> Float[Array, "n_points dim"]:
        """`n_points` draws of the wrapped normal distribution at the origin.

        Hyperbolic space has infinite volume, so no uniform distribution exists.  This draws
        v ~ N(0, scale^2 I) in the metric of T_0 (Euclidean standard deviation scale/2, since
        lambda_0 = 2) and returns exp_0(v) (Nagano et al. 2019, ICML, "A Wrapped Normal
        Distribution on Hyperbolic Space", in the Poincaré chart).  The geodesic distance to
        the origin is therefore scale * chi(dim) distributed and the law is rotation
        invariant.  Returns shape `(n_points, dim)` in the curvature's dtype.
        """
        return _wrapped_normal(self, check_int(n_points, "n_points"), key, scale)


@functools.partial(jax.jit, static_argnums=1)
def _wrapped_normal(manifold: HyperbolicManifold, n: int, key: PRNGKeyArray, scale) -> Array:
    dtype = manifold.curvature.dtype
    v = (0.5 * jnp.asarray(scale, dtype)) * jax.random.normal(key, (n, manifold.dim), dtype)
    zero = jnp.zeros(manifold.dim, dtype)
    return jax.vmap(manifold._exp, in_axes=(None, 0))(zero, v)
