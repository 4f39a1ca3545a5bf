"""Graph neural operator: forward and forward+backward time and compiled memory on radius
graphs from 1k to 100k edges, against the dense-adjacency version a user might write.

System: N nodes uniform in a periodic cube at density 1, cutoff 1.684 so that the mean
degree is 4/3 pi r^3 ~ 20; E ~ 20 N directed edges from `radius_graph`.  float32, hidden 64,
3 kernel-integral layers, kernel MLP widths (32, 16), edge features [d, dx, dy, dz], sum
readout.  The forward+backward pass is the gradient of the readout with respect to all
weights.  Memory is XLA's own account of the compiled executable
(`jit(f).lower(...).compile().memory_analysis()`: temporaries + arguments + outputs), so it
is the peak the program needs on this backend, not a sampled RSS.

Dense peer: the same operator written with an n x n adjacency (messages for every pair,
(n, n, hidden), masked by the adjacency and averaged) -- run where n^2 x hidden fits.  The
two are compared node by node (the operator without its readout): the largest difference
over all nodes relative to the largest output.

Run: python benchmarks/bench_gno.py [--edges 1000 3000 ...]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import RESULTS_DIR, atomic_write_text, machine_info, time_interleaved
from flax import nnx

from opifex.geometry import PeriodicCell, radius_graph
from opifex.neural.operators.graph import GraphNeuralOperator

DENSITY, DEGREE = 1.0, 20.0
CUTOFF = (3 * DEGREE / (4 * math.pi * DENSITY)) ** (1 / 3)
HIDDEN, LAYERS, KERNEL = 64, 3, (32, 16)
DENSE_MAX_NODES = 1600  # (n, n, 64) float32 messages: 650 MB at this size


def _graph(n_edges_target: int, seed: int = 0):
    n = max(8, round(n_edges_target / DEGREE))
    box = (n / DENSITY) ** (1 / 3)
    pos = jnp.asarray(np.random.default_rng(seed).uniform(0, box, (n, 3)), jnp.float32)
    g = radius_graph(pos, CUTOFF, cell=PeriodicCell(jnp.asarray(box * np.eye(3), jnp.float32)))
    feats = jnp.concatenate([g.distances[:, None], g.displacements], axis=1)
    nodes = jnp.asarray(np.random.default_rng(seed + 1).normal(size=(n, 1)), jnp.float32)
    return nodes, jnp.stack([g.senders, g.receivers], axis=1), feats


def _dense_peer(model: GraphNeuralOperator, per_node: bool = False):
    """The operator on a dense adjacency: (n, n, 4) edge features, (n, n, h) messages; the
    summed readout, or with `per_node` every node's output (for the comparison)."""

    def apply(params, nodes, adjacency, pair_features):
        m = nnx.merge(*params)
        v = nodes @ m.lift_w[...] + m.lift_b[...][None, :]
        deg = jnp.sum(adjacency, axis=1, keepdims=True)
        w = adjacency / jnp.maximum(deg, 1.0)  # row x: 1/|N(x)| on its neighbours
        for layer in m.layers:
            n = v.shape[0]
            phi = layer.kernel_features(pair_features.reshape(n * n, -1)).reshape(n, n, -1)
            t = jnp.einsum("yi,rio->yro", v, layer.kernel_a[...])
            msg = jnp.einsum("xyr,yro->xyo", phi, t) + (v @ layer.kernel_c[...])[None, :, :]
            integral = jnp.sum(w[:, :, None] * msg, axis=1)
            v = layer.activation(v @ layer.w[...] + layer.b[...][None, :] + integral)
        out = v @ m.proj_w[...] + m.proj_b[...][None, :]
        return out if per_node else jnp.sum(out, axis=0)

    return apply


def _dense_inputs(nodes, edges, feats):
    n = nodes.shape[0]
    adjacency = jnp.zeros((n, n), jnp.float32).at[edges[:, 1], edges[:, 0]].add(1.0)
    pair = jnp.zeros((n, n, feats.shape[1]), jnp.float32).at[edges[:, 1], edges[:, 0]].set(feats)
    return nodes, adjacency, pair


def _compiled(fn, *args):
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    ma = compiled.memory_analysis()
    mem = ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
    return compiled, t_compile, mem


def _bench_one(target: int, reps: int) -> dict:
    """One graph size: compile, memory and best-of-`reps` times (ours and dense)."""
    nodes, edges, feats = _graph(target)
    model = GraphNeuralOperator(
        1, HIDDEN, LAYERS, 4, nnx.Rngs(0), kernel_hidden=KERNEL, readout="sum"
    )
    graphdef, params = nnx.split(model)

    def fwd(params, nodes, edges, feats):
        return nnx.merge(graphdef, params)(nodes, edges, feats)

    def fwd_bwd(params, nodes, edges, feats):
        return jax.grad(lambda p: fwd(p, nodes, edges, feats)[0])(params)

    f_c, f_compile, f_mem = _compiled(fwd, params, nodes, edges, feats)
    b_c, b_compile, b_mem = _compiled(fwd_bwd, params, nodes, edges, feats)
    args = (params, nodes, edges, feats)
    fns = {
        "fwd": lambda: jax.block_until_ready(f_c(*args)),
        "fwd_bwd": lambda: jax.block_until_ready(b_c(*args)),
    }
    n = nodes.shape[0]
    row = {
        "n_nodes": n,
        "n_edges": int(edges.shape[0]),
        "mean_degree": edges.shape[0] / n,
        "compile_fwd_s": f_compile,
        "compile_fwd_bwd_s": b_compile,
        "mem_fwd_bytes": f_mem,
        "mem_fwd_bwd_bytes": b_mem,
    }
    if n <= DENSE_MAX_NODES:
        dense = _dense_peer(model)
        d_args = ((graphdef, params), *_dense_inputs(nodes, edges, feats))
        d_c, d_compile, d_mem = _compiled(dense, *d_args)
        fns["dense_fwd"] = lambda: jax.block_until_ready(d_c(*d_args))

        # compared node by node (the summed readout is one float32 number per graph, equal
        # to the last bit or not by chance): the operator without its readout, both ways
        def per_node(p, nodes, edges, feats):
            m = nnx.merge(graphdef, p)
            m.readout = None
            return m(nodes, edges, feats)

        ours = jax.jit(per_node)(*args)
        theirs = jax.jit(_dense_peer(model, per_node=True))(*d_args)
        row["dense_rel_err"] = float(jnp.max(jnp.abs(ours - theirs)) / jnp.max(jnp.abs(ours)))
        row["dense_compile_s"] = d_compile
        row["mem_dense_fwd_bytes"] = d_mem
    for fn in fns.values():
        fn()  # warm up outside the timed calls
    times = time_interleaved(fns, reps)
    row["fwd_s"] = times["fwd"]["best_s"]
    row["fwd_bwd_s"] = times["fwd_bwd"]["best_s"]
    if "dense_fwd" in times:
        row["dense_fwd_s"] = times["dense_fwd"]["best_s"]
    return row


def bench(sizes: list[int], reps: int) -> list[dict]:
    rows = []
    for target in sizes:
        row = _bench_one(target, reps)
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _mb(x):
    return "-" if x is None else f"{x / 1e6:.1f}"


def _ms(x):
    return "-" if x is None else f"{x * 1e3:.2f}"


def _line(r: dict) -> str:
    dense = r.get("dense_fwd_s")
    ratio_t = f"{dense / r['fwd_s']:.1f}x" if dense else "-"
    dmem = r.get("mem_dense_fwd_bytes")
    ratio_m = f"{dmem / r['mem_fwd_bytes']:.1f}x" if dmem else "-"
    err = f"{r['dense_rel_err']:.1e}" if "dense_rel_err" in r else "-"
    return (
        f"| {r['n_nodes']:>5} | {r['n_edges']:>6} | {r['mean_degree']:.1f} | "
        f"{_ms(r['fwd_s'])} | {_ms(r['fwd_bwd_s'])} | "
        f"{r['compile_fwd_s']:.2f} / {r['compile_fwd_bwd_s']:.2f} | "
        f"{_mb(r['mem_fwd_bytes'])} | {_mb(r['mem_fwd_bwd_bytes'])} | "
        f"{_ms(dense)} | {_mb(dmem)} | {ratio_t} | {ratio_m} | {err} |"
    )


HEADER = (
    "| nodes | edges | degree | fwd ms | fwd+bwd ms | compile fwd / fwd+bwd s | fwd MB | "
    "fwd+bwd MB | dense fwd ms | dense fwd MB | dense / ours time | dense / ours memory | "
    "max rel diff |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _slope(xs, ys) -> float:
    if len(xs) < 2:
        return float("nan")
    return float(np.polyfit(np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float)), 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--edges", type=int, nargs="+", default=[1000, 3000, 10000, 30000, 100000])
    parser.add_argument("--reps", type=int, default=3)
    args = parser.parse_args()
    info = machine_info()
    print(HEADER)
    rows = bench(args.edges, args.reps)
    e = [r["n_edges"] for r in rows]
    slopes = {
        "mem_fwd": _slope(e, [r["mem_fwd_bytes"] for r in rows]),
        "mem_fwd_bwd": _slope(e, [r["mem_fwd_bwd_bytes"] for r in rows]),
        "time_fwd": _slope(e, [r["fwd_s"] for r in rows]),
        "time_fwd_bwd": _slope(e, [r["fwd_bwd_s"] for r in rows]),
    }
    summary = ", ".join(f"{k} {v:.2f}" for k, v in slopes.items())
    print(f"\nlog-log slopes over edges (1 = linear): {summary}")
    atomic_write_text(
        RESULTS_DIR / "gno.json",
        json.dumps({"machine": info, "rows": rows, "loglog_slopes": slopes}, indent=2),
    )
    md = [
        "## Graph neural operator (radius graphs, hidden 64, 3 layers, float32)",
        "",
        HEADER,
        *[_line(r) for r in rows],
        "",
        f"Log-log slopes against edges (1 = linear): {summary}.  Memory is XLA's compiled "
        "memory analysis (temporaries + arguments + outputs).  "
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs, "
        f"backend {info.get('jax_backend')}, load {info.get('load_avg_1m')}.",
        "",
    ]
    atomic_write_text(RESULTS_DIR / "gno.md", "\n".join(md))


if __name__ == "__main__":
    main()
