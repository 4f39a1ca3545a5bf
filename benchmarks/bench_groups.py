"""Batched SO(3) exp / log / compose: opifex against jaxlie and scipy, side by side in one run.

Work: N random rotation vectors (angles up to pi) in float32 on the default JAX device; each
method maps N vectors to N rotation matrices (exp), N matrices back to N vectors (log) and
multiplies N pairs of rotations (compose).

Peers:
- jaxlie, matrices in and out (`SO3.exp(w).as_matrix()`, `SO3.from_matrix(R).log()`,
  `(SO3.from_matrix(A) @ SO3.from_matrix(B)).as_matrix()`): the same contract as ours;
- jaxlie, native quaternions (its own storage; compose is a 16-multiply quaternion product),
  the fastest a jaxlie user gets;
- scipy.spatial.transform.Rotation in float64 NumPy, what a non-JAX user would pick.

The timed JAX call is the jitted batch after compile (best of several); compile time is the
first call minus a steady one.  Also printed: the float32 accuracy of each log at angles near
pi, where arccos-of-trace formulas lose about half the digits.

Run: python benchmarks/bench_groups.py [--sizes 100000 1000000]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import RESULTS_DIR, atomic_write_text, machine_info, time_interleaved

from opifex.geometry.algebra import SO3Group

G = SO3Group()


def _tangents(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(n, 3))
    return w / np.linalg.norm(w, axis=1, keepdims=True) * rng.uniform(0, np.pi, (n, 1))


def _jaxlie_fns():
    try:
        import jaxlie
    except ImportError:
        return {}
    so3 = jaxlie.SO3
    return {
        "jaxlie (matrices)": {
            "exp": jax.jit(jax.vmap(lambda w: so3.exp(w).as_matrix())),
            "log": jax.jit(jax.vmap(lambda r: so3.from_matrix(r).log())),
            "compose": jax.jit(
                jax.vmap(lambda a, b: (so3.from_matrix(a) @ so3.from_matrix(b)).as_matrix())
            ),
        },
        "jaxlie (quaternions)": {
            "exp": jax.jit(jax.vmap(lambda w: so3.exp(w).wxyz)),
            "log": jax.jit(jax.vmap(lambda q: so3(q).log())),
            "compose": jax.jit(jax.vmap(lambda a, b: (so3(a) @ so3(b)).wxyz)),
        },
    }


def _ours():
    return {
        "exp": jax.jit(G.exp),
        "log": jax.jit(G.log),
        "compose": jax.jit(G.compose),
    }


def _compile_time(fn, *args) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return first - (time.perf_counter() - t0)


def bench(sizes: list[int], reps: int) -> list[dict]:
    peers = _jaxlie_fns()
    try:
        from scipy.spatial.transform import Rotation
    except ImportError:  # pragma: no cover - scipy is a runtime dependency
        Rotation = None
    rows = []
    for n in sizes:
        w64 = _tangents(n)
        w = jnp.asarray(w64, jnp.float32)
        ours = _ours()
        r = jax.block_until_ready(ours["exp"](w))
        r2 = jax.block_until_ready(ours["exp"](jnp.roll(w, 1, axis=0)))
        args = {"exp": (w,), "log": (r,), "compose": (r, r2)}
        row: dict = {"n": n}
        for op in ("exp", "log", "compose"):
            fns = {"opifex": lambda f=ours[op], a=args[op]: jax.block_until_ready(f(*a))}
            # a fresh jit wrapper compiles the whole program again (the warm-up above filled
            # only the cache of `ours[op]`)
            fresh = jax.jit(lambda *a, op=op: getattr(G, op)(*a))
            row[f"compile_{op}_s"] = _compile_time(fresh, *args[op])
            for name, table in peers.items():
                if name.endswith("(quaternions)"):
                    q = table["exp"](w)
                    q2 = table["exp"](jnp.roll(w, 1, axis=0))
                    a = {"exp": (w,), "log": (q,), "compose": (q, q2)}[op]
                else:
                    a = args[op]
                jax.block_until_ready(table[op](*a))
                fns[name] = lambda f=table[op], a=a: jax.block_until_ready(f(*a))
            if Rotation is not None:
                rot = Rotation.from_rotvec(w64)
                rot2 = Rotation.from_rotvec(np.roll(w64, 1, axis=0))
                mats = rot.as_matrix()
                fns["scipy (float64)"] = {
                    "exp": lambda w64=w64: Rotation.from_rotvec(w64).as_matrix(),
                    "log": lambda mats=mats: Rotation.from_matrix(mats).as_rotvec(),
                    "compose": lambda rot=rot, rot2=rot2: (rot * rot2).as_matrix(),
                }[op]
            timing = time_interleaved(fns, reps)
            for name, t in timing.items():
                row[f"{op}:{name}"] = t["best_s"]
        rows.append(row)
        for line in _lines(row):
            print(line, flush=True)
    return rows


def accuracy_near_pi() -> list[dict]:
    """Max |log(exp(w)) - w| in float32 at angles approaching pi, for each method."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    out = []
    try:
        import jaxlie
    except ImportError:
        jaxlie = None
    for angle in [1e-4, 1.0, np.pi - 1e-3, np.pi - 1e-6]:
        w = jnp.asarray(axis * angle, jnp.float32)
        r = G.exp(w)
        row = {"angle": angle, "opifex": float(jnp.max(jnp.abs(G.log(r) - w)))}
        if jaxlie is not None:
            row["jaxlie"] = float(jnp.max(jnp.abs(jaxlie.SO3.from_matrix(r).log() - w)))
        # the textbook route: angle from arccos((tr R - 1)/2), axis from the skew part
        rn = np.asarray(r, np.float32)
        theta = np.arccos(np.clip((np.trace(rn) - 1) / 2, -1, 1)).astype(np.float32)
        skew = np.array([rn[2, 1] - rn[1, 2], rn[0, 2] - rn[2, 0], rn[1, 0] - rn[0, 1]])
        naive = theta / (2 * np.sin(theta)) * skew
        row["arccos formula"] = float(np.max(np.abs(naive - np.asarray(w))))
        out.append(row)
    return out


METHODS = ["opifex", "jaxlie (matrices)", "jaxlie (quaternions)", "scipy (float64)"]


def _fmt(x):
    return "-" if x is None else f"{x * 1e3:.2f}"


def _lines(r: dict) -> list[str]:
    lines = []
    for op in ("exp", "log", "compose"):
        ours = r[f"{op}:opifex"]
        cells = [_fmt(r.get(f"{op}:{m}")) for m in METHODS]
        ratios = [
            f"{r[f'{op}:{m}'] / ours:.2f}" if r.get(f"{op}:{m}") else "-" for m in METHODS[1:]
        ]
        lines.append(
            f"| {r['n']:>8} | {op} | "
            + " | ".join(cells)
            + " | "
            + " | ".join(ratios)
            + f" | {r[f'compile_{op}_s']:.2f} |"
        )
    return lines


HEADER = (
    "| N | op | opifex ms | jaxlie (matrices) ms | jaxlie (quaternions) ms | scipy ms | "
    "jaxlie-mat / opifex | jaxlie-quat / opifex | scipy / opifex | opifex compile s |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--reps", type=int, default=7)
    args = parser.parse_args()
    info = machine_info()
    print(HEADER)
    rows = bench(args.sizes, args.reps)
    acc = accuracy_near_pi()
    acc_header = "| angle | opifex | jaxlie | arccos formula |\n|---|---|---|---|"
    acc_lines = [
        f"| {a['angle']:.6g} | {a['opifex']:.1e} | "
        + (f"{a['jaxlie']:.1e}" if "jaxlie" in a else "-")
        + f" | {a['arccos formula']:.1e} |"
        for a in acc
    ]
    print("\nfloat32 max |log(exp(w)) - w|:\n" + acc_header + "\n" + "\n".join(acc_lines))
    atomic_write_text(
        RESULTS_DIR / "groups.json",
        json.dumps({"machine": info, "rows": rows, "accuracy_float32": acc}, indent=2),
    )
    md = [
        "## SO(3) exp / log / compose (float32, random rotations, angles up to pi)",
        "",
        "Best-of-several wall time of one jitted batched call; ratios > 1 mean opifex is faster.",
        "",
        HEADER,
        *[line for r in rows for line in _lines(r)],
        "",
        "float32 max |log(exp(w)) - w| by angle:",
        "",
        acc_header,
        *acc_lines,
        "",
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs, "
        f"load {info.get('load_avg_1m')}.",
        "",
    ]
    atomic_write_text(RESULTS_DIR / "groups.md", "\n".join(md))


if __name__ == "__main__":
    main()
