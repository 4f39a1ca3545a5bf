"""Triangle meshing of the guide's slotted annulus: opifex `triangulate` (DistMesh) against
the guide's naive recipe (boundary samples + random interior points + one Delaunay) and, when
installed, gmsh (OpenCASCADE booleans, default 2D algorithm), side by side in one run.

Geometry: disk r = 1 minus disk r = 0.5 minus the slot [-0.1, 0.1] x [-0.75, 0.75].  For every
edge length h: wall time (first call, which includes compilation, and the best of repeated
calls; for opifex their difference is reported as compile time), node and triangle counts,
minimum / mean of the minimum angle and the radius ratio, the relative area error against
the exact area, the number of triangles whose centroid lies outside the domain, and the
boundary conformity: the longest boundary edge over h and the chord error, the largest
|SDF| at a boundary edge's midpoint (exact for the circles: the chord's sag, about
l^2 / (8 R) for an edge of length l on a circle of radius R).

Run: python benchmarks/bench_mesh.py [--h 0.2 0.1 0.05 0.025]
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
from scipy.spatial import Delaunay

from opifex.geometry import Circle, Rectangle
from opifex.geometry.mesh import summarize_quality, triangle_quality, triangulate

jax.config.update("jax_enable_x64", True)


def slotted_annulus():
    o = jnp.array([0.0, 0.0])
    annulus = Circle(center=o, radius=1.0) - Circle(center=o, radius=0.5)
    return annulus - Rectangle(center=o, width=0.2, height=1.5)


def exact_area() -> float:
    a, r = 0.1, 0.5
    piece = 2 * a * 0.75 - (a * math.sqrt(r * r - a * a) + r * r * math.asin(a / r))
    return math.pi * 0.75 - 2 * piece


def _stats(geom, points: np.ndarray, tris: np.ndarray, h: float) -> dict:
    q = summarize_quality(triangle_quality(points, tris))
    tri_pts = points[tris]
    u, v = tri_pts[:, 1] - tri_pts[:, 0], tri_pts[:, 2] - tri_pts[:, 0]
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum()
    outside = int(np.sum(np.asarray(geom.distance(tri_pts.mean(axis=1))) > 0))
    # boundary edges: those in exactly one triangle (unused nodes of a peer never appear)
    t = np.asarray(tris, np.int64)
    all_edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    edges, counts = np.unique(all_edges, axis=0, return_counts=True)
    ends = points[edges[counts == 1]]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    chord = np.abs(np.asarray(geom.distance(jnp.asarray(ends.mean(axis=1)))))
    return {
        **q,
        "n_nodes": int(points.shape[0]),
        "area_rel_error": float(area / exact_area() - 1.0),
        "centroids_outside": outside,
        "boundary_edge_max_h": float(length.max() / h),
        "boundary_edge_min_h": float(length.min() / h),
        "chord_error": float(chord.max()),
    }


def naive_mesh(geom, h: float, n_nodes: int, seed: int = 789):
    """The guide's recipe: int(2 pi / h) boundary samples, uniform bounding-box points kept
    if inside (as many as opifex has nodes), one Delaunay of everything, no filtering."""
    key = jax.random.PRNGKey(seed)
    boundary = np.asarray(geom.sample_boundary(int(2 * np.pi / h), key))
    inside_fraction = exact_area() / 4.0
    cand = np.random.default_rng(seed).uniform(-1, 1, (int(n_nodes / inside_fraction), 2))
    interior = cand[np.asarray(geom.contains(cand))]
    pts = np.concatenate([boundary, interior])
    return pts, Delaunay(pts).simplices


def gmsh_mesh(h: float):
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("slotted_annulus")
        occ = gmsh.model.occ
        outer, inner = occ.addDisk(0, 0, 0, 1.0, 1.0), occ.addDisk(0, 0, 0, 0.5, 0.5)
        slot = occ.addRectangle(-0.1, -0.75, 0, 0.2, 1.5)
        occ.cut([(2, outer)], [(2, inner), (2, slot)])
        occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.model.mesh.generate(2)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        pts = coords.reshape(-1, 3)[:, :2]
        index = {int(t): i for i, t in enumerate(tags)}
        _, elem_nodes = gmsh.model.mesh.getElementsByType(2)  # 3-node triangles
        tris = np.asarray([index[int(t)] for t in elem_nodes], np.int64).reshape(-1, 3)
        return pts, tris
    finally:
        gmsh.finalize()


def bench(hs: list[float]) -> list[dict]:
    try:
        import gmsh  # noqa: F401

        has_gmsh = True
    except ImportError:
        has_gmsh = False
    geom = slotted_annulus()
    rows = []
    for h in hs:
        t0 = time.perf_counter()
        mesh, stats = triangulate(geom, h, return_stats=True)
        first = time.perf_counter() - t0
        reps = 3 if h >= 0.05 else 1
        warm = time_calls(lambda h=h: triangulate(geom, h), reps)["best_s"]
        row = {"h": h, "opifex_s": warm, "opifex_compile_s": max(first - warm, 0.0)}
        row["opifex_steps"], row["opifex_converged"] = stats.steps, stats.converged
        pts, tris = np.asarray(mesh.points), np.asarray(mesh.triangles)
        row["opifex"] = _stats(geom, pts, tris, h)
        t0 = time.perf_counter()
        npts, ntris = naive_mesh(geom, h, mesh.n_points)
        row["naive_first_call_s"] = time.perf_counter() - t0
        n = mesh.n_points
        row["naive_s"] = time_calls(lambda h=h, n=n: naive_mesh(geom, h, n), 3)["best_s"]
        row["naive"] = _stats(geom, npts, ntris, h)
        if has_gmsh:
            t0 = time.perf_counter()
            gpts, gtris = gmsh_mesh(h)
            row["gmsh_s"] = time.perf_counter() - t0
            row["gmsh"] = _stats(geom, gpts, gtris, h)
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _q(d: dict | None) -> str:
    if d is None:
        return "- | - | - | - | -"
    return (
        f"{d['n_triangles']} | {d['min_angle_min']:.1f} / {d['min_angle_mean']:.1f} | "
        f"{d['radius_ratio_min']:.3f} / {d['radius_ratio_mean']:.3f} | "
        f"{100 * d['area_rel_error']:+.2f} % ({d['centroids_outside']}) | "
        f"{d['boundary_edge_max_h']:.2f} / {d['chord_error']:.1e}"
    )


def _line(r: dict) -> str:
    g = r.get("gmsh_s")
    ratio = "-" if g is None else f"{r['opifex_s'] / g:.1f}"
    return (
        f"| {r['h']} | {r['opifex_s']:.2f} | {r['opifex_compile_s']:.2f} | {_q(r['opifex'])} | "
        f"{r['naive_s']:.3f} | {_q(r['naive'])} | {'-' if g is None else f'{g:.2f}'} | "
        f"{_q(r.get('gmsh'))} | {ratio} |"
    )


HEADER = (
    "| h | opifex s | opifex compile s | opifex triangles | opifex min angle min / mean | "
    "opifex radius ratio min / mean | opifex area error (centroids outside) | "
    "opifex boundary edge max / h, chord error | naive s | "
    "naive triangles | naive min angle | naive radius ratio | naive area error (outside) | "
    "naive boundary edge, chord | "
    "gmsh s | gmsh triangles | gmsh min angle | gmsh radius ratio | gmsh area error | "
    "gmsh boundary edge, chord | opifex / gmsh time |\n" + "|---" * 21 + "|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--h", type=float, nargs="+", default=[0.2, 0.1, 0.05, 0.025])
    args = parser.parse_args()
    info = machine_info()
    print(HEADER)
    rows = bench(args.h)
    RESULTS_DIR.mkdir(exist_ok=True)
    atomic_write_text(
        RESULTS_DIR / "mesh.json", json.dumps({"machine": info, "rows": rows}, indent=2)
    )
    md = [
        "## Triangle meshing (guide's slotted annulus)",
        "",
        "Angles in degrees; radius ratio 2 r_in / r_circ (1 = equilateral); area error vs the "
        "exact area, with the number of triangles whose centroid lies outside the domain; "
        "longest boundary edge over h and chord error (largest |SDF| at a boundary edge's "
        "midpoint).  gmsh columns are '-' when gmsh is not installed.",
        "",
        HEADER,
        *[_line(r) for r in rows],
        "",
        f"Machine: {info.get('platform')}, {info.get('cpu_count')} CPUs, "
        f"load {info.get('load_avg_1m')}.",
        "",
    ]
    atomic_write_text(RESULTS_DIR / "mesh.md", "\n".join(md))


if __name__ == "__main__":
    main()
