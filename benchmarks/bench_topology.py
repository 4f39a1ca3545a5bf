"""Betti numbers of Vietoris-Rips complexes: opifex against gudhi, side by side in one run.

Point clouds: a noisy unit circle in the plane (noise 0.05, threshold 0.5: beta_1 = 1) and a
noisy torus in R^3 (radii 2 and 1, noise 0.03, threshold 1.2), n points each, max_dim = 2.

Timed separately, best of several calls:

- construction: opifex `vietoris_rips` (k-d tree pairs + vectorised clique expansion, the
  host-side tables) against gudhi `RipsComplex(...).create_simplex_tree(max_dimension=2)`;
- homology: opifex `compute_betti_numbers(field)` against gudhi
  `compute_persistence(homology_coeff_field=field, persistence_dim_max=True)` followed by
  `betti_numbers()` (dim_max=True makes gudhi compute the top dimension, which it otherwise
  skips), over Z/2 and Z/3.  opifex's rational numbers (field=0, arithmetic mod 2^31 - 1)
  are timed too.

The combinatorics runs on the host, so there is no compile time to report.  Both libraries
must report the same simplex counts and the same Betti numbers (asserted).

Run: python benchmarks/bench_topology.py [--sizes 50 100 200 400 600]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np
from _common import RESULTS_DIR, atomic_write_text, machine_info, time_calls

from opifex.geometry.topology import vietoris_rips

FIELDS = (2, 3)


def _cloud(kind: str, n: int, seed: int = 0) -> tuple[np.ndarray, float]:
    rng = np.random.default_rng(seed)
    if kind == "circle":
        t = rng.uniform(0, 2 * np.pi, n)
        return np.stack([np.cos(t), np.sin(t)], 1) + 0.05 * rng.normal(size=(n, 2)), 0.5
    u, v = rng.uniform(0, 2 * np.pi, (2, n))
    pts = np.stack([(2 + np.cos(v)) * np.cos(u), (2 + np.cos(v)) * np.sin(u), np.sin(v)], 1)
    return pts + 0.03 * rng.normal(size=(n, 3)), 1.2


def _reps(n: int) -> int:
    return 5 if n <= 200 else 3


def bench(kinds: list[str], sizes: list[int]) -> list[dict]:
    try:
        import gudhi
    except ImportError:
        gudhi = None
    rows = []
    for kind in kinds:
        for n in sizes:
            pts, r = _cloud(kind, n)
            reps = _reps(n)
            sc = vietoris_rips(pts, r, 2)
            row = {
                "cloud": kind,
                "n_points": n,
                "max_edge_length": r,
                "f_vector": list(sc.f_vector()),
                "opifex_build_s": time_calls(lambda p=pts, r=r: vietoris_rips(p, r, 2), reps)[
                    "best_s"
                ],
            }
            for f in (*FIELDS, 0):
                t0 = time.perf_counter()
                row[f"betti_{f}"] = list(sc.compute_betti_numbers(f))
                first = time.perf_counter() - t0
                row[f"opifex_betti_{f}_s"] = min(
                    first,
                    time_calls(lambda f=f, sc=sc: sc.compute_betti_numbers(f), reps - 1)["best_s"],
                )
            if gudhi is not None:

                def build(p=pts, r=r):
                    return gudhi.RipsComplex(points=p, max_edge_length=r).create_simplex_tree(
                        max_dimension=2
                    )

                row["gudhi_build_s"] = time_calls(build, reps)["best_s"]
                st = build()
                counts = Counter(len(s) - 1 for s, _ in st.get_simplices())
                row["gudhi_f_vector"] = [counts[k] for k in range(st.dimension() + 1)]
                assert row["gudhi_f_vector"] == row["f_vector"], (kind, n)
                for f in FIELDS:

                    def persist(f=f, build=build):
                        st = build()
                        t0 = time.perf_counter()
                        st.compute_persistence(homology_coeff_field=f, persistence_dim_max=True)
                        betti = st.betti_numbers()
                        return time.perf_counter() - t0, betti

                    results = [persist() for _ in range(reps)]
                    row[f"gudhi_betti_{f}_s"] = min(t for t, _ in results)
                    row[f"gudhi_betti_{f}"] = list(results[0][1])
                    assert row[f"gudhi_betti_{f}"] == row[f"betti_{f}"], (kind, n, f)
            rows.append(row)
            print(_line(row), flush=True)
    return rows


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.1f}"


def _ratio(a, b) -> str:
    return "-" if a is None or b is None else f"{a / b:.2f}"


def _line(r: dict) -> str:
    ob, gb = r["opifex_build_s"], r.get("gudhi_build_s")
    o2, g2 = r["opifex_betti_2_s"], r.get("gudhi_betti_2_s")
    o3, g3 = r["opifex_betti_3_s"], r.get("gudhi_betti_3_s")
    agree = "yes" if all(r.get(f"gudhi_betti_{f}") == r[f"betti_{f}"] for f in FIELDS) else "-"
    return (
        f"| {r['cloud']} | {r['n_points']} | {'/'.join(map(str, r['f_vector']))} | "
        f"{tuple(r['betti_2'])} | {tuple(r['betti_0'])} | {agree} | {_ms(ob)} | {_ms(gb)} | "
        f"{_ratio(ob, gb)} | {_ms(o2)} | {_ms(g2)} | {_ratio(o2, g2)} | {_ms(o3)} | "
        f"{_ms(g3)} | {_ratio(o3, g3)} | {_ms(r['opifex_betti_0_s'])} |"
    )


HEADER = (
    "| cloud | n | simplices (n0/n1/n2) | Betti Z/2 | Betti Q | gudhi agrees | "
    "opifex build ms | gudhi build ms | build ratio | opifex Z/2 ms | gudhi Z/2 ms | "
    "Z/2 ratio | opifex Z/3 ms | gudhi Z/3 ms | Z/3 ratio | opifex Q ms |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200, 400, 600])
    parser.add_argument("--clouds", nargs="+", default=["circle", "torus"])
    args = parser.parse_args()
    info = machine_info()
    print(HEADER)
    rows = bench(args.clouds, args.sizes)
    RESULTS_DIR.mkdir(exist_ok=True)
    atomic_write_text(
        RESULTS_DIR / "topology.json", json.dumps({"machine": info, "rows": rows}, indent=2)
    )
    md = [
        "## Topology: Betti numbers of Vietoris-Rips complexes (`bench_topology.py`)",
        "",
        "Noisy unit circle (threshold 0.5) and noisy torus with radii 2, 1 (threshold 1.2), "
        "max_dim 2.  Best of 3-5 calls; ratio = opifex / gudhi (below 1: opifex faster).  "
        "gudhi's homology time is `compute_persistence(homology_coeff_field=p, "
        "persistence_dim_max=True)` + `betti_numbers()`; opifex's is "
        "`compute_betti_numbers(p)`.  Host-side NumPy, no compilation.",
        "",
        HEADER,
        *[_line(r) for r in rows],
        "",
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs, "
        f"1-min load average {info.get('load_avg_1m')}.",
        "",
    ]
    atomic_write_text(RESULTS_DIR / "topology.md", "\n".join(md))


if __name__ == "__main__":
    main()
