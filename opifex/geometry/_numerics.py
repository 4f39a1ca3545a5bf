"""Safe numerics shared by every geometry kernel.

Each helper keeps both the value and its derivative finite at the singular point of the
operation it wraps (the "double where" trick: the unsafe branch is fed a harmless input so its
derivative never produces NaN that `jnp.where` would then multiply by zero and keep).
"""

from __future__ import annotations

import re
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def eps(dtype) -> float:
    """Machine epsilon of a floating dtype (float32: 1.2e-7, float64: 2.2e-16)."""
    return float(jnp.finfo(dtype).eps)


def default_float():
    """The default floating dtype: float64 under `jax_enable_x64`, float32 otherwise."""
    return jnp.result_type(float)


def as_float_array(x: ArrayLike) -> Array:
    """Convert to a floating JAX array; integers become the default float dtype."""
    arr = jnp.asarray(x)
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        arr = arr.astype(default_float())
    return arr


# XLA on CPU lowers a reduction over a short minor axis (the coordinates of a point once a
# one-point kernel is vmapped) to a slow loop: summing the 2 coordinates of 10^6 points costs
# 2.5 ms as `jnp.sum(x, -1)` and 0.2 ms written as `x[..., 0] + x[..., 1]`.  Kernels therefore
# reduce short axes through these helpers, which unroll up to `_UNROLL` terms.
_UNROLL = 8


def _reduce_last(op, reducer, x: Array, keepdims: bool) -> Array:
    n = x.shape[-1]
    if n <= _UNROLL:
        out = x[..., 0]
        for i in range(1, n):
            out = op(out, x[..., i])
    else:
        out = reducer(x, axis=-1)
    return out[..., None] if keepdims else out


def vsum(x: Array, keepdims: bool = False) -> Array:
    """Sum over the last axis (unrolled when short)."""
    return _reduce_last(jnp.add, jnp.sum, x, keepdims)


def _tied_extremum(op, at_least):
    """Unrolled max/min over the last axis whose derivative is shared equally among tied
    entries, as `jnp.max` does.  A plain chain of pairwise `maximum`s splits ties 1/4, 1/4,
    1/2, which tilted the normal at a 3D box corner to (1, 1, 2)/sqrt(6).

    The tie mask compares the inputs with each other (entry i wins if it is `at_least` every
    entry), never with the recomputed extremum: under jit, XLA's fused max need not compare
    equal to any input, which made the mask empty and the derivative 0/0.
    """

    @jax.custom_jvp
    def extremum(x):
        return _reduce_last(op, None, x, False)

    @extremum.defjvp
    def _jvp(primals, tangents):
        (x,), (t,) = primals, tangents
        n = x.shape[-1]
        wins = []
        for i in range(n):
            win = x[..., i] == x[..., i]  # False only for NaN
            for j in range(n):
                if j != i:
                    win = win & at_least(x[..., i], x[..., j])
            wins.append(win)
        hit = jnp.stack(wins, axis=-1).astype(x.dtype)
        count = jnp.maximum(vsum(hit), 1.0)
        return extremum(x), vsum(hit * t) / count

    return extremum


_tied_max = _tied_extremum(jnp.maximum, jnp.greater_equal)
_tied_min = _tied_extremum(jnp.minimum, jnp.less_equal)


def vmax(x: Array, keepdims: bool = False) -> Array:
    """Maximum over the last axis (unrolled when short; ties share the derivative)."""
    out = _tied_max(x) if x.shape[-1] <= _UNROLL else jnp.max(x, axis=-1)
    return out[..., None] if keepdims else out


def vmin(x: Array, keepdims: bool = False) -> Array:
    """Minimum over the last axis (unrolled when short; ties share the derivative)."""
    out = _tied_min(x) if x.shape[-1] <= _UNROLL else jnp.min(x, axis=-1)
    return out[..., None] if keepdims else out


def vdot(a: Array, b: Array) -> Array:
    """Dot product over the last axis (unrolled when short)."""
    return vsum(a * b)


def safe_sqrt(x: Array) -> Array:
    """sqrt with value and derivative 0 (not inf) at x <= 0 (double where); NaN stays NaN."""
    ok = ~(x <= 0)
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def core_ndims(signature: str) -> list[int]:
    """Core ranks of the inputs of a `jnp.vectorize` signature: "(n,n),(d)->(d)" -> [2, 1]."""
    inputs = signature.split("->")[0]
    return [len([d for d in dims.split(",") if d]) for dims in re.findall(r"\(([^)]*)\)", inputs)]


def batched_call(kernel: Callable, signature: str, *args: Array) -> Array:
    """Apply a one-item kernel to arrays with leading batch dimensions.

    `jnp.vectorize` does the lifting; the batch dimensions of the arguments are broadcast to a
    common shape explicitly first, so mixed ranks (one transform, many points) also work under
    `jax_numpy_rank_promotion="raise"`.
    """
    core = core_ndims(signature)
    batch = jnp.broadcast_shapes(*[a.shape[: a.ndim - k] for a, k in zip(args, core, strict=True)])
    args = [
        jnp.broadcast_to(a, batch + a.shape[a.ndim - k :]) for a, k in zip(args, core, strict=True)
    ]
    return jnp.vectorize(kernel, signature=signature)(*args)


def safe_norm(x: Float[Array, "... d"], axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm whose gradient at the zero vector is zero instead of NaN.

    A vector with a NaN component has norm NaN (the zero-vector branch must not hide it).
    """
    if axis != -1 and axis != x.ndim - 1:
        x = jnp.moveaxis(x, axis, -1)
    sq = vsum(x * x, keepdims=True)
    nonzero = ~(sq <= jnp.finfo(sq.dtype).tiny)  # NaN compares False: kept on the sqrt branch
    norm = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)
    return norm if keepdims else norm[..., 0]


def safe_normalize(x: Float[Array, "... d"], fallback: ArrayLike | None = None) -> Array:
    """Unit vector along `x`; at (or numerically at) zero, return `fallback` (default e_0).

    The fallback keeps normals *unit and finite* at centres of balls, box centres and other
    points where the signed distance has a zero (sub)gradient.  NaN components give NaN.
    """
    norm = safe_norm(x, keepdims=True)
    if fallback is None:
        fallback = jnp.zeros(x.shape[-1], x.dtype).at[0].set(1.0)
    ok = ~(norm <= 0)
    return jnp.where(ok, x / jnp.where(ok, norm, 1.0), jnp.broadcast_to(fallback, x.shape))


def safe_div(num: Array, den: Array) -> Array:
    """`num / den` with 0 where `den == 0` (finite value and gradient); NaN stays NaN."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), num * 0.0)


def orthonormal_frame(n: Float[Array, "3"]) -> tuple[Array, Array]:
    """Two unit vectors completing the unit vector `n` to a right-handed orthonormal basis.

    Branch-free construction of Duff et al., "Building an Orthonormal Basis, Revisited"
    (JCGT 6(1), 2017); smooth everywhere except across the plane n_z = 0 where the sign flips,
    which only rotates the frame about `n` (harmless for sampling and distances).
    """
    sign = jnp.where(n[2] >= 0, 1.0, -1.0).astype(n.dtype)
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    e1 = jnp.stack([1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]])
    e2 = jnp.stack([b, sign + n[1] * n[1] * a, -n[1]])
    return e1, e2


def bisection_steps(dtype) -> int:
    """Bisection steps that shrink an O(1) bracket to the dtype's resolution."""
    return 54 if jnp.finfo(dtype).bits >= 64 else 26


def bisect_increasing(f, lo: Array, hi: Array, steps: int) -> Array:
    """Root of a function that is negative before it and positive after, on [lo, hi].

    Fixed-step bisection (no data-dependent control flow, so it vmaps and jits); callers
    stop gradients through it and recover derivatives by the envelope theorem or one Newton
    step with live parameters (implicit function theorem).
    """

    def body(_, bracket):
        a, b = bracket
        mid = 0.5 * (a + b)
        neg = f(mid) < 0
        return jnp.where(neg, mid, a), jnp.where(neg, b, mid)

    a, b = jax.lax.fori_loop(0, steps, body, (lo, hi))
    return 0.5 * (a + b)
