"""Mesh a CSG plate with two holes by DistMesh and check its area and boundary length.

Domain: the rectangle 4 x 2 minus two discs of radius 0.5 centred at (+-1, 0); exact area
8 - pi/2 and perimeter 12 + 2 pi.
Method: `opifex.geometry.mesh.triangulate` (Persson & Strang, SIAM Review 46, 329 (2004))
with target edge length h.  The mesh's boundary edges are chords: on the straight sides they
are exact, on a hole of radius r a chord of length l cuts off the circular segment of area
r^2 (t - sin t) / 2 under the arc r t, t = 2 asin(l / 2r) (Bronshtein & Semendyayev,
Handbook of Mathematics, Sec. 3.1.5).  So the mesh area exceeds the exact area by the sum
of those segments (O(h^2): about l^3 / 12r each) and the boundary length falls short by the
arcs minus chords (about l^3 / 24r^2 each); these account for the whole error, to rounding,
because `triangulate` projects boundary nodes onto the boundary.
Also: node and element counts, triangle quality (minimum angle, radius ratio 2 r_in /
r_circ, edge ratio), and V - E + F = 1 - holes = -1.  The mesh is written atomically by
`TriangleMesh.write` (meshio, VTU) and read back; results go to OUT/results.json.

Run: python examples/mesh_a_domain.py [--fast] [--out mesh_out]
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import meshio
import numpy as np

from opifex.geometry import Circle, Rectangle
from opifex.geometry.mesh import triangulate

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {"fast": {"h": 0.2}, "full": {"h": 0.05}}
CENTRES, RADIUS = np.array([[-1.0, 0.0], [1.0, 0.0]]), 0.5
EXACT_AREA, EXACT_PERIMETER = 8.0 - 2 * math.pi * RADIUS**2, 12.0 + 2 * 2 * math.pi * RADIUS


def plate():
    holes = [Circle(center=jnp.asarray(c), radius=RADIUS) for c in CENTRES]
    return Rectangle(center=jnp.zeros(2), width=4.0, height=2.0) - holes[0] - holes[1]


def chord_corrections(mesh) -> dict:
    """Per boundary edge on a hole: chord length, the arc above it and its segment's area."""
    p = np.asarray(mesh.points)[np.asarray(mesh.boundary_edges)]  # (k, 2 ends, 2)
    length = np.linalg.norm(p[:, 1] - p[:, 0], axis=1)
    gap = np.linalg.norm(p[:, :, None, :] - CENTRES[None, None], axis=-1) - RADIUS  # (k, 2, 2)
    on_hole = np.any(np.all(np.abs(gap) < 1e-9, axis=1), axis=1)  # both ends on one circle
    t = 2.0 * np.arcsin(length[on_hole] / (2.0 * RADIUS))  # the angle the chord subtends
    return {
        "boundary_length": float(length.sum()),
        "hole_edges": int(on_hole.sum()),
        "arcs_minus_chords": float(np.sum(RADIUS * t - length[on_hole])),
        "segments": float(np.sum(0.5 * RADIUS**2 * (t - np.sin(t)))),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="coarse mesh (h = 0.2)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("mesh_out"))
    args, t0 = parser.parse_args(argv), time.perf_counter()
    s = SETTINGS["fast" if args.fast else "full"]
    h = s["h"]
    geometry = plate()
    # the plate's four corners are known, so they are fixed directly: `find_corners` would
    # find the same four, but its scan compiles for seconds, most of this script's time
    corners = np.array([[-2.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-2.0, 1.0]])
    mesh, stats = triangulate(
        geometry, h, fixed_points=corners, detect_corners=False, return_stats=True
    )
    q = mesh.quality_summary()
    c = chord_corrections(mesh)
    boundary_nodes = np.asarray(mesh.points)[np.asarray(mesh.boundary_nodes)]
    gaps = np.asarray(mesh.points)[:, None, :] - corners[None, :, :]  # nearest node per corner
    out = {
        "settings": s,
        "n_nodes": mesh.n_points,
        "n_triangles": mesh.n_triangles,
        "n_edges": int(mesh.edges().shape[0]),
        "n_boundary_edges": int(mesh.boundary_edges.shape[0]),
        "converged": bool(stats.converged),
        "steps": int(stats.steps),
        "area": float(mesh.area()),
        "exact_area": EXACT_AREA,
        "perimeter": c.pop("boundary_length"),
        "exact_perimeter": EXACT_PERIMETER,
        "max_boundary_node_sdf": float(np.max(np.abs(geometry.distance(boundary_nodes)))),
        "max_corner_gap": float(np.max(np.min(np.linalg.norm(gaps, axis=-1), axis=0))),
        "euler_characteristic": mesh.euler_characteristic(),
        "quality": q,
    } | c
    print(
        f"h = {h}: {out['n_nodes']} nodes, {out['n_triangles']} triangles, {out['n_edges']} "
        f"edges ({out['n_boundary_edges']} on the boundary, {c['hole_edges']} on the holes); "
        f"{'converged' if stats.converged else 'stopped'} after {stats.steps} steps"
    )
    rows = (
        ("area", out["area"], EXACT_AREA, c["segments"]),
        ("boundary", out["perimeter"], EXACT_PERIMETER, -c["arcs_minus_chords"]),
    )
    for name, value, exact, chords in rows:
        print(
            f"  {name:<8s} {value:.12f}, exact {exact:.12f}: error {value - exact:+.3e}, "
            f"from the chords {chords:+.3e}, difference {value - exact - chords:+.1e}"
        )
    print(
        f"  min angle {q['min_angle_min']:.1f} deg (mean {q['min_angle_mean']:.1f}), radius "
        f"ratio min {q['radius_ratio_min']:.3f} (mean {q['radius_ratio_mean']:.3f}), edge "
        f"ratio max {q['edge_ratio_max']:.3f}; V - E + F = {out['euler_characteristic']}"
    )
    path = args.out / "plate.vtu"
    args.out.mkdir(parents=True, exist_ok=True)
    mesh.write(path)  # meshio, through a temporary file and a rename
    back = meshio.read(path)
    out["file"] = {"path": path.name, "points": int(back.points.shape[0])}
    out["file"]["triangles"] = int(back.cells_dict["triangle"].shape[0])
    out["total_s"] = time.perf_counter() - t0
    write_json(args.out / "results.json", out)
    print(f"wrote {path} ({out['file']['triangles']} triangles read back) and results.json")
    return out


if __name__ == "__main__":
    main()
