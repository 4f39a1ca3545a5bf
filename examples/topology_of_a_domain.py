"""Betti numbers and Euler characteristics of CSG domains, from complexes built on grids.

Domains (truth by construction): a 4 x 2 plate with two round holes (b = 1, 2: one piece,
two independent loops), two disjoint discs (b = 2, 0) and the guide's slotted annulus (the
slot notches the ring without cutting it, so b = 1, 1: the hole and notches are one hole).
Method: the nodes of a square grid of spacing h inside each domain (`structured_grid`, then
`contains`) span the Vietoris-Rips complex at scale 1.01 sqrt(2) h with simplices up to
dimension 3 (`vietoris_rips`): every grid square with all four corners inside is a solid
tetrahedron and one with three a triangle, so the complex is homotopy equivalent to the
union of those cells, which deforms onto the domain once h resolves its narrowest feature
(Edelsbrunner & Harer, Computational Topology, 2010, Sec. III.2).  Its exact Betti numbers
(`compute_betti_numbers`) are compared with the truth, and its Euler characteristic
V - E + F - T (`euler_characteristic`, from the f-vector) with sum_k (-1)^k b_k = b_0 - b_1
(Euler-Poincare).  A floating-point cross-check on a coarser grid: the kernel of the Hodge
Laplacian L_k has dimension b_k (Eckmann 1944; `hodge_laplacian`), for k = 0, 1.
Writes OUT/results.json atomically.

Run: python examples/topology_of_a_domain.py [--fast] [--out topology_out]
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import Circle, Rectangle, union
from opifex.geometry.mesh import structured_grid
from opifex.geometry.topology import vietoris_rips

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {"fast": {"h": 0.1, "hodge_h": 0.25}, "full": {"h": 0.025, "hodge_h": 0.1}}
BOX = ((-2.2, 2.2), (-1.2, 1.2))  # holds every domain with a layer of outside nodes


def domains() -> dict:
    """Each domain with its true (b_0, b_1, b_2)."""
    o, left, right = jnp.zeros(2), jnp.array([-1.0, 0.0]), jnp.array([1.0, 0.0])
    plate = Rectangle(center=o, width=4.0, height=2.0)
    plate = plate - Circle(center=left, radius=0.5) - Circle(center=right, radius=0.5)
    discs = union(Circle(center=left, radius=0.7), Circle(center=right, radius=0.7))
    annulus = Circle(center=o, radius=1.0) - Circle(center=o, radius=0.5)
    slotted = annulus - Rectangle(center=o, width=0.2, height=1.5)
    return {
        "plate with two holes": (plate, (1, 2, 0)),
        "two disjoint discs": (discs, (2, 0, 0)),
        "slotted annulus": (slotted, (1, 1, 0)),
    }


def grid_complex(geometry, h: float):
    """The Rips complex (up to tetrahedra) of the square-grid nodes of spacing h inside."""
    resolution = tuple(round((hi - lo) / h) + 1 for lo, hi in BOX)
    nodes, _ = structured_grid(BOX, resolution)
    inside = np.asarray(geometry.contains(nodes))  # a data-dependent size: on the host
    return vietoris_rips(np.asarray(nodes)[inside], 1.01 * math.sqrt(2.0) * h, max_dim=3)


def harmonic_dimensions(complex_, tol: float = 1e-8) -> list[int]:
    """Number of eigenvalues of L_0 and L_1 below `tol` (integer matrices of size a few
    hundred: their nonzero eigenvalues are far above 1e-8)."""
    laplacians = (np.asarray(complex_.hodge_laplacian(k)) for k in (0, 1))
    return [int(np.sum(np.linalg.eigvalsh(lap) < tol)) for lap in laplacians]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="coarser grids")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("topology_out"))
    args, t0 = parser.parse_args(argv), time.perf_counter()
    s = SETTINGS["fast" if args.fast else "full"]
    out = {"settings": s, "domains": {}}
    print(f"grid spacing h = {s['h']} (Hodge check at {s['hodge_h']})")
    print(f"{'domain':<22s} {'f-vector':>26s} {'betti':>12s} {'truth':>9s} {'chi':>4s} "
          f"{'b0 - b1':>7s} {'ker L_k':>9s}")  # fmt: skip
    for name, (geometry, truth) in domains().items():
        cx = grid_complex(geometry, s["h"])
        betti = cx.compute_betti_numbers()
        harmonic = harmonic_dimensions(grid_complex(geometry, s["hodge_h"]))
        row = {
            "truth": list(truth),
            "f_vector": list(cx.f_vector()),
            "betti": list(betti),
            "betti_mod_2": list(cx.compute_betti_numbers(2)),
            "euler_characteristic": cx.euler_characteristic(),
            "alternating_betti_sum": sum((-1) ** k * b for k, b in enumerate(betti)),
            "true_euler_characteristic": truth[0] - truth[1] + truth[2],
            "hodge_kernel_dimensions": harmonic,
        }
        out["domains"][name] = row
        print(
            f"{name:<22s} {tuple(row['f_vector'])!s:>26s} {betti[:3]!s:>12s} "
            f"{truth!s:>9s} {row['euler_characteristic']:4d} "
            f"{row['true_euler_characteristic']:7d} {tuple(harmonic)!s:>9s}"
        )
    out["total_s"] = time.perf_counter() - t0
    write_json(args.out / "results.json", out)
    print(f"wrote {args.out / 'results.json'}")
    return out


if __name__ == "__main__":
    main()
