"""One kernel-integral layer of a graph neural operator (Li et al. 2020).

The layer is

    v'(x) = sigma( W v(x) + b + (1/|N(x)|) sum_{y in N(x)} kappa_phi(e(x, y)) v(y) )

(Li, Kovachki, Azizzadenesheli, Liu, Bhattacharya, Stuart, Anandkumar, "Neural operator:
graph kernel network for partial differential equations", arXiv:2003.03485, Sec. 3: the
update v_{t+1} = sigma(W v_t + K v_t) with the kernel integral K v(x) = int kappa(x, y) v(y)
dy estimated by the average over the sampled neighbourhood N(x), a Monte-Carlo / Nystrom
estimate of the integral).

The kernel network kappa_phi maps an edge's features to an h x h matrix.  As in the paper's
kernel network, it is an MLP whose last layer is linear:

    kappa_phi(e) = sum_r phi_r(e) A_r + C,    phi = MLP(e) in R^r,

with A (r, h, h) and C (h, h) learned.  The h x h matrix of every edge is never formed: by
linearity the neighbourhood sum is aggregated first,

    sum_y w_y kappa(e_y) v(y) = sum_r A_r^T [sum_y w_y phi_r(e_y) v(y)] + C^T sum_y w_y v(y),

so one layer stores an (e, r, h) outer product instead of (e, h, h) matrices (r = the
kernel network's last width, 16 by default against h = 64) and costs O(e r h + n r h^2).  The
result is identical to materialising the kernel matrices (tested against a dense NumPy loop).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float, Int

from opifex.geometry._validation import check_int


@functools.partial(jax.jit, static_argnums=(1, 2))
def _lecun_normals(key: Array, shapes: tuple[tuple[int, ...], ...], dtype) -> list[Array]:
    # LeCun normal, variance 1 / fan_in with fan_in = shape[-2] * ... (all but the output
    # axis): keeps activations O(1) through the layers (LeCun, Bottou, Orr, Mueller,
    # "Efficient BackProp", 1998, Sec. 4.6).  One jitted draw for all of a module's weights:
    # drawing each shape eagerly compiles the sampler once per shape (~0.3 s each).
    # one flat draw, then slices: a sampler per shape compiles several times slower
    sizes = [math.prod(shape) for shape in shapes]
    flat = jax.random.normal(key, (sum(sizes),), dtype)
    out, start = [], 0
    for shape, size in zip(shapes, sizes, strict=True):
        w = flat[start : start + size].reshape(shape) / math.sqrt(math.prod(shape[:-1]))
        out.append(w)
        start += size
    return out


def _normals(rngs: nnx.Rngs, shapes, dtype) -> list[nnx.Param]:
    shapes = tuple(tuple(int(d) for d in s) for s in shapes)
    return [nnx.Param(x) for x in _lecun_normals(rngs.params(), shapes, jnp.dtype(dtype))]


def _zeros(shape: tuple[int, ...], dtype) -> nnx.Param:
    return nnx.Param(jnp.zeros(shape, dtype))


def check_width(value, name: str) -> int:
    """A positive Python int (a layer width), or ValueError naming the argument."""
    return check_int(value, name)


class KernelIntegralLayer(nnx.Module):
    """v -> sigma(W v + b + neighbourhood average of kappa_phi(e) v) on one graph.

    Args:
        hidden_dim: width h of the node features v.
        edge_dim: number k of edge features the kernel is conditioned on.
        rngs: `nnx.Rngs` for the initial weights.
        kernel_hidden: widths of the kernel MLP's hidden layers; the last one is the rank r
            of the kernel expansion kappa(e) = sum_r phi_r(e) A_r + C.
        activation: sigma, applied after W v + K v and after every kernel MLP layer.
        param_dtype: dtype of the weights (computation runs in the inputs' dtype).
    """

    def __init__(
        self,
        hidden_dim: int,
        edge_dim: int,
        rngs: nnx.Rngs,
        *,
        kernel_hidden: Sequence[int] = (32, 16),
        activation: Callable[[Array], Array] = nnx.gelu,
        param_dtype=jnp.float32,
    ):
        h = check_width(hidden_dim, "hidden_dim")
        k = check_width(edge_dim, "edge_dim")
        widths = _kernel_widths(kernel_hidden)
        self.hidden_dim, self.edge_dim, self.activation = h, k, activation
        sizes = (k, *widths)
        r = widths[-1]
        mlp = list(itertools.pairwise(sizes))
        # A (r, h, h) has fan-in r h: the r terms of sum_r phi_r A_r v add to an O(1) message
        w, a, c, *kernel_w = _normals(rngs, [(h, h), (r, h, h), (h, h), *mlp], param_dtype)
        self.w, self.b = w, _zeros((h,), param_dtype)
        self.kernel_w = nnx.List(kernel_w)
        self.kernel_b = nnx.List([_zeros((c,), param_dtype) for c in sizes[1:]])
        self.kernel_a, self.kernel_c = a, c

    def kernel_features(self, edge_features: Float[Array, "e k"]) -> Float[Array, "e r"]:
        """phi(e): the kernel MLP up to its last (activated) hidden layer."""
        z = edge_features
        for w, b in zip(self.kernel_w, self.kernel_b, strict=True):
            z = self.activation(z @ w[...].astype(z.dtype) + b[...].astype(z.dtype)[None, :])
        return z

    def kernel_matrices(self, edge_features: Float[Array, "e k"]) -> Float[Array, "e h h"]:
        """kappa_phi(e) as explicit (h_in, h_out) matrices (for inspection; O(e h^2) memory).

        The message along an edge y -> x is `v(y) @ kappa[e]`.
        """
        phi = self.kernel_features(edge_features)
        a, c = self.kernel_a[...].astype(phi.dtype), self.kernel_c[...].astype(phi.dtype)
        return jnp.einsum("er,rio->eio", phi, a) + c[None]

    def __call__(
        self,
        v: Float[Array, "n h"],
        senders: Int[Array, " e"],
        receivers: Int[Array, " e"],
        edge_features: Float[Array, "e k"],
        edge_weight: Float[Array, " e"],
    ) -> Float[Array, "n h"]:
        """One update of one graph.

        Args:
            v: node features (n, h).
            senders, receivers: edge endpoints y -> x, (e,) each.
            edge_features: (e, k).
            edge_weight: (e,) quadrature weight of each edge, 1 / |N(receiver)| for real
                edges and 0 for padding (so padded edges contribute nothing).

        Returns:
            The updated node features (n, h).
        """
        n, dtype = v.shape[0], v.dtype
        phi = self.kernel_features(edge_features) * edge_weight[:, None]  # (e, r)
        v_send = v[senders]  # (e, h)
        # aggregate before applying A (linearity; see the module docstring)
        s_r = jax.ops.segment_sum(phi[:, :, None] * v_send[:, None, :], receivers, n)
        s_0 = jax.ops.segment_sum(edge_weight[:, None] * v_send, receivers, n)
        a, c = self.kernel_a[...].astype(dtype), self.kernel_c[...].astype(dtype)
        integral = jnp.einsum("nri,rio->no", s_r, a) + s_0 @ c
        local = v @ self.w[...].astype(dtype) + self.b[...].astype(dtype)[None, :]
        return self.activation(local + integral)


def _kernel_widths(kernel_hidden) -> tuple[int, ...]:
    widths = (kernel_hidden,) if isinstance(kernel_hidden, int) else tuple(kernel_hidden)
    if len(widths) == 0:
        raise ValueError("kernel_hidden must name at least one width, got ()")
    for wd in widths:
        check_width(wd, "kernel_hidden entries")
    return widths
