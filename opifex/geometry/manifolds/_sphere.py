"""`SphericalManifold`: the round sphere S^dim of radius r in R^(dim+1).

Formulas (unit sphere, scaled by r): Absil, Mahony & Sepulchre 2008, "Optimization
Algorithms on Matrix Manifolds", Sec. 3.6 and Example 5.4.1 (projection, exp); do Carmo
1992, "Riemannian Geometry", Ch. 3 (geodesics are great circles).  Angles come from the
atan2 form theta = 2 atan2(|x - y|, |x + y|) (Kahan, "Mindless" notes 2006, Sec. 12), which
keeps full relative accuracy at tiny and near-antipodal separations where arccos(<x, y>)
collapses (arccos(1 - 1e-17) == 0 in float64).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._numerics import eps, safe_norm, safe_normalize, vdot
from .._validation import check_int, check_shape, positive
from ._base import AbstractManifold, taylor_threshold


def householder_complement(u: Float[Array, " n"]) -> Float[Array, "m n"]:
    """n - 1 orthonormal rows spanning the complement of the unit vector `u`.

    Rows 1..n-1 of the Householder reflection H = I - 2 w w^T / |w|^2 with
    w = u + sign(u_0) e_0, which maps u to -sign(u_0) e_0 (Golub & Van Loan 2013, "Matrix
    Computations", Sec. 5.1.2); the sign choice keeps |w|^2 = 2 (1 + |u_0|) >= 2, so there is
    no cancellation.  The frame flips across u_0 = 0 (a rotation within the complement).
    """
    n = u.shape[-1]
    sign = jnp.where(u[0] >= 0, 1.0, -1.0).astype(u.dtype)
    w = u.at[0].add(sign)
    h = jnp.eye(n, dtype=u.dtype) - (2.0 / vdot(w, w)) * (w[:, None] * w[None, :])
    return h[1:]


class SphericalManifold(AbstractManifold):
    """The sphere {x in R^(dim+1) : |x| = radius} with the metric induced from R^(dim+1).

    Points and tangent vectors are ambient vectors of shape `(..., dim + 1)`; a tangent
    vector at x is orthogonal to x.

    Conventions at the cut locus (antipode y = -x, where the minimising geodesic is not
    unique): `log(x, -x)` is the vector of length pi * radius along the first tangent basis
    vector at x (`tangent_basis(x)[0]`), and `parallel_transport(x, -x, v)` transports along
    that same great circle, so `exp(x, log(x, -x)) == -x` and both stay finite.

    Args:
        dim: intrinsic dimension (>= 1): `dim=2` is the ordinary 2-sphere in R^3.
        radius: positive scalar (an array leaf, so it can be differentiated).

    Example: `SphericalManifold(dim=2).sample_uniform(n_points=100, key=key)` has shape
    `(100, 3)` and unit norms.
    """

    dim: int = eqx.field(static=True)
    radius: Float[Array, ""] = eqx.field(converter=positive("radius"), default=1.0)

    def __check_init__(self):
        check_int(self.dim, "dim")
        check_shape(self.radius, (), "SphericalManifold radius")

    @property
    def ambient_dim(self) -> int:
        return self.dim + 1

    def _r(self, x: Array) -> Array:
        return self.radius.astype(x.dtype)

    def _unit(self, x: Array) -> Array:
        return x / self._r(x)

    # ---------------------------------------------------------------- kernels
    def _distance(self, x, y):
        # Chord and anti-chord: |x - y| = 2 r sin(theta/2), |x + y| = 2 r cos(theta/2).
        return self._r(x) * 2.0 * jnp.arctan2(safe_norm(x - y), safe_norm(x + y))

    def _frame(self, x, y):
        """Angle theta, the tangent part u = proj_x(y) (|u| = r sin theta), its norm and
        the unit initial direction e of the minimising geodesic from x to y."""
        r = self._r(x)
        xh = x / r
        theta = 2.0 * jnp.arctan2(safe_norm(x - y), safe_norm(x + y))
        near = vdot(x, y) >= 0
        # proj_x(y) = proj_x(y - x) = proj_x(y + x); the difference that is small is the one
        # computed without cancellation (y - x near x, y + x near the antipode).
        w = jnp.where(near, y - x, y + x)
        u = w - vdot(xh, w) * xh
        s = safe_norm(u)
        # Below a few ulps of r the direction of u is rounding noise: at (numerically) the
        # antipode fall back to the documented fixed direction.
        antipodal = (~near) & (s <= 8.0 * eps(x.dtype) * r)
        e = jnp.where(antipodal, householder_complement(xh)[0], u / jnp.where(s > 0, s, 1.0))
        return theta, near, u, e

    def _log(self, x, y):
        theta, _, u, e = self._frame(x, y)
        # |log| = r theta and |u| = r sin theta: log = (theta / sin theta) u, whose Taylor
        # series 1 + theta^2/6 keeps value and derivative smooth at y = x.
        small = theta * theta < taylor_threshold(x.dtype)
        return jnp.where(small, (1.0 + theta * theta / 6.0) * u, self._r(x) * theta * e)

    def _exp(self, x, v):
        # exp_x(v) = cos(|v|/r) x + r sin(|v|/r) v/|v|  (Absil et al. 2008, Ex. 5.4.1).
        v = self._project(x, v)
        r = self._r(x)
        t2 = vdot(v, v) / (r * r)
        small = t2 < taylor_threshold(x.dtype)
        t = jnp.sqrt(jnp.where(small, 1.0, t2))
        cos_t = jnp.where(small, 1.0 - t2 / 2.0, jnp.cos(t))
        sinc_t = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
        return cos_t * x + sinc_t * v

    def _inner(self, x, u, v):
        return vdot(u, v)

    def _project(self, x, v):
        xh = self._unit(x)
        return v - vdot(xh, v) * xh

    def _project_point(self, y):
        return self._r(y) * safe_normalize(y)

    def _retract(self, x, v):
        # Projective retraction R_x(v) = r (x + v)/|x + v| (Absil et al. 2008, Ex. 4.1.1).
        return self._r(x) * safe_normalize(x + v)

    def _transport(self, x, y, v):
        # Along the great circle gamma(t) = r (cos t xh + sin t e): the component of v on e
        # turns into gamma'(theta)/r = -sin(theta) xh + cos(theta) e; the rest is unchanged
        # (do Carmo 1992, Ch. 3; Edelman, Arias & Smith 1998, SIAM J. Matrix Anal. Appl.
        # 20(2), eq. 2.68 with a rank-one geodesic direction).
        xh = self._unit(x)
        v = v - vdot(xh, v) * xh
        theta, near, u, e = self._frame(x, y)
        c = jnp.cos(theta)
        # Near x, write sin(theta) e = u/r and (cos - 1)/sin^2 = -1/(1 + cos): no division by
        # |u|, so the derivative at y = x is finite.  Near the antipode 1 + cos -> 0 and the
        # unit-direction form is used instead.
        uh = u / self._r(x)
        pt_near = v - vdot(uh, v) * (uh / jnp.where(near, 1.0 + c, 1.0) + xh)
        pt_far = v + vdot(e, v) * ((c - 1.0) * e - jnp.sin(theta) * xh)
        return jnp.where(near, pt_near, pt_far)

    def _egrad_to_rgrad(self, x, g):
        return self._project(x, g)

    def _tangent_basis(self, x):
        return householder_complement(safe_normalize(x))

    def _normal_to_tangent(self, x, xi):
        return self._project(x, xi)

    def _violation(self, x):
        return jnp.abs(safe_norm(x) - self._r(x))

    # ---------------------------------------------------------------- sampling
    def sample_uniform(self, n_points: int, key: PRNGKeyArray) -> Float[Array, "n_points n"]:
        """`n_points` points uniform w.r.t. the Riemannian volume (surface measure).

        An isotropic Gaussian vector normalised to length `radius` is uniform on the sphere
        (Muller 1959, Commun. ACM 2(4), 19).  Returns shape `(n_points, dim + 1)` in the
        radius' dtype.
        """
        n = check_int(n_points, "n_points")
        g = jax.random.normal(key, (n, self.ambient_dim), self.radius.dtype)
        return self.radius * safe_normalize(g)
