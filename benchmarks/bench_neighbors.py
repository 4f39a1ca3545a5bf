"""Neighbour-list construction: opifex `radius_graph` against a dense O(N^2) JAX search and,
when installed, matscipy's and ASE's neighbour lists, side by side in one run.

System: N atoms uniform in a periodic cube at reduced density 0.8 (a Lennard-Jones liquid's
density; uniform positions have the same pair count per atom as the liquid to within its
structure), cutoff 2.5 sigma, float64 positions for the CPU peers and float32 for JAX.

Timed separately for opifex: the host-side allocation (`allocate_radius_graph`, which sizes
bins and edge capacity) and the jitted update with a fixed spec (best of several calls after
compile), plus compile time.  All methods must report the same number of directed pairs.

Run: python benchmarks/bench_neighbors.py [--sizes 1000 2000 ...]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import RESULTS_DIR, atomic_write_text, machine_info, time_calls

from opifex.geometry import PeriodicCell, allocate_radius_graph, radius_graph

DENSITY, CUTOFF = 0.8, 2.5
DENSE_MAX = 8000  # the dense peer needs N^2 work; beyond this it is skipped


def _system(n: int, seed: int = 0):
    box = (n / DENSITY) ** (1 / 3)
    pos = np.random.default_rng(seed).uniform(0, box, (n, 3))
    return pos, box


def _dense_peer(n: int, box: float, capacity: int):
    """The all-pairs search a user would write in JAX: minimum image in a cube, N^2 mask in
    row blocks (to bound memory), then `nonzero` into a static capacity."""
    block = 500
    rows = math.ceil(n / block)

    @jax.jit
    def run(pos):
        padded = jnp.pad(pos, ((0, rows * block - n), (0, 0)), constant_values=jnp.inf)

        def one_block(b):
            p = jax.lax.dynamic_slice_in_dim(padded, b * block, block)
            d = pos[None, :, :] - p[:, None, :]
            d = d - box * jnp.round(d / box)
            r2 = jnp.sum(d * d, axis=-1)
            return (r2 < CUTOFF**2) & (r2 > 0)

        mask = jax.lax.map(one_block, jnp.arange(rows)).reshape(rows * block, n)[:n]
        i, j = jnp.nonzero(mask, size=capacity, fill_value=0)
        return i, j, jnp.sum(mask)

    return run


def bench(sizes: list[int]) -> list[dict]:
    try:
        from matscipy.neighbours import neighbour_list as matscipy_nl
    except ImportError:
        matscipy_nl = None
    try:
        from ase.neighborlist import neighbor_list as ase_nl
    except ImportError:
        ase_nl = None
    rows = []
    for n in sizes:
        pos64, box = _system(n)
        pos = jnp.asarray(pos64, jnp.float32)
        cell = PeriodicCell(jnp.asarray(box * np.eye(3), jnp.float32))
        t0 = time.perf_counter()
        spec = allocate_radius_graph(pos, CUTOFF, cell=cell)
        alloc = time.perf_counter() - t0
        update = jax.jit(lambda p, c, spec=spec: radius_graph(p, CUTOFF, cell=c, spec=spec))
        t0 = time.perf_counter()
        g = update(pos, cell)
        jax.block_until_ready(g)
        first = time.perf_counter() - t0
        ours = time_calls(lambda f=update, a=(pos, cell): jax.block_until_ready(f(*a)), 5)
        row = {
            "n_atoms": n,
            "pairs": int(g.n_edges),
            "overflow": bool(g.overflow),
            "method": spec.method,
            "opifex_alloc_s": alloc,
            "opifex_first_call_s": first,
            "opifex_update_s": ours["best_s"],
        }
        if n <= DENSE_MAX:
            dense = _dense_peer(n, box, spec.capacity)
            t0 = time.perf_counter()
            out = jax.block_until_ready(dense(pos))
            row["dense_first_call_s"] = time.perf_counter() - t0
            row["dense_pairs"] = int(out[2])
            row["dense_s"] = time_calls(lambda f=dense, p=pos: jax.block_until_ready(f(p)), 3)[
                "best_s"
            ]
        if matscipy_nl is not None:

            def ms(pos64=pos64, box=box):
                return matscipy_nl(
                    "ij", positions=pos64, cell=box * np.eye(3), pbc=[True] * 3, cutoff=CUTOFF
                )

            row["matscipy_pairs"] = len(ms()[0])
            row["matscipy_s"] = time_calls(ms, 5)["best_s"]
        if ase_nl is not None and n <= 16000:
            from ase import Atoms

            atoms = Atoms(f"Ar{n}", positions=pos64, cell=box * np.eye(3), pbc=True)
            row["ase_pairs"] = len(ase_nl("i", atoms, CUTOFF))
            row["ase_s"] = time_calls(lambda atoms=atoms: ase_nl("ij", atoms, CUTOFF), 2)["best_s"]
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _fmt(x, unit=1e3, digits=2):
    return "-" if x is None else f"{x * unit:.{digits}f}"


def _line(r: dict) -> str:
    dense, ms, ase = r.get("dense_s"), r.get("matscipy_s"), r.get("ase_s")
    ratio_dense = f"{dense / r['opifex_update_s']:.1f}x" if dense else "-"
    ratio_ms = f"{r['opifex_update_s'] / ms:.2f}" if ms else "-"
    pairs_ok = all(
        r.get(k, r["pairs"]) == r["pairs"] for k in ("dense_pairs", "matscipy_pairs", "ase_pairs")
    )
    return (
        f"| {r['n_atoms']:>6} | {r['pairs']:>9} | {'yes' if pairs_ok else 'NO'} | "
        f"{_fmt(r['opifex_alloc_s'])} | {_fmt(r['opifex_update_s'])} | "
        f"{_fmt(r['opifex_first_call_s'], 1, 2)} | {_fmt(dense)} | {_fmt(ms)} | {_fmt(ase)} | "
        f"{ratio_dense} | {ratio_ms} |"
    )


HEADER = (
    "| N | pairs | all agree | opifex alloc ms | opifex update ms | opifex first call s | "
    "dense JAX ms | matscipy ms | ASE ms | dense / opifex | opifex / matscipy |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[1000, 2000, 4000, 8000, 16000, 32000]
    )
    args = parser.parse_args()
    info = machine_info()
    print(HEADER)
    rows = bench(args.sizes)
    ns = np.array([r["n_atoms"] for r in rows], float)
    ts = np.array([r["opifex_update_s"] for r in rows])
    slope = float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(rows) > 1 else float("nan")
    print(f"\nopifex update scaling exponent (log-log fit over N): {slope:.2f} (1 = linear)")
    RESULTS_DIR.mkdir(exist_ok=True)
    atomic_write_text(
        RESULTS_DIR / "neighbors.json",
        json.dumps({"machine": info, "rows": rows, "scaling_exponent": slope}, indent=2),
    )
    md = [
        "## Neighbour lists (periodic cube, density 0.8, cutoff 2.5)",
        "",
        HEADER,
        *[_line(r) for r in rows],
        "",
        f"Scaling exponent of the opifex update: {slope:.2f}.  "
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs.",
        "",
    ]
    atomic_write_text(RESULTS_DIR / "neighbors.md", "\n".join(md))


if __name__ == "__main__":
    main()
