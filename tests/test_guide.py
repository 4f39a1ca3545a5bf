"""The geometry guide's shape, CSG and molecular blocks run unmodified and print the right
numbers.

The guide lives in the shared specification beside the repository (`../shared/spec`); the test
skips cleanly where that folder is absent (e.g. an installed wheel without the checkout).
"""

from __future__ import annotations

import contextlib
import io
import pathlib
import re

import jax.numpy as jnp
import numpy as np
import pytest

GUIDE = pathlib.Path(__file__).resolve().parents[2] / "shared" / "spec" / "geometry-guide.md"
SHAPE_SECTIONS = [
    "2D Basic Shapes",
    "Point Containment and Distance Functions",
    "Boundary Sampling and Normal Computation",
    "Basic CSG Operations",
    "Advanced CSG Compositions",
    "Smooth CSG with SDF Operations",
]


def _blocks(text: str) -> dict[str, str]:
    out, heading = {}, None
    for part in re.split(r"(^```python\n.*?^```$)", text, flags=re.M | re.S):
        if part.startswith("```python"):
            out.setdefault(heading, part[len("```python\n") : -3])
        else:
            heads = re.findall(r"^#{2,3} (.+)$", part, flags=re.M)
            heading = heads[-1] if heads else heading
    return out


@pytest.mark.skipif(not GUIDE.exists(), reason="shared guide not present beside the checkout")
def test_guide_shape_blocks_print_correct_values():
    blocks = _blocks(GUIDE.read_text())
    namespace: dict = {"__name__": "__main__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for name in SHAPE_SECTIONS:
            exec(compile(blocks[name], f"<guide: {name}>", "exec"), namespace)
        # the caching block only needs slotted_annulus from the advanced CSG block
        exec(
            compile(blocks["Geometry Caching and Precomputation"], "<guide: caching>", "exec"),
            namespace,
        )
    text = out.getvalue()
    assert "Rectangle area: 3.0000" in text
    assert "Circle area: 2.0106" in text
    # (0,0): inside the rectangle by 0.75; circle centre (1, .5) r .8: sqrt(1.25) - .8
    assert "Rectangle: contains=True, distance=-0.750" in text
    assert "Circle: contains=False, distance=0.318" in text
    # (1, .5) lies on the rectangle's edge x = 1: inside, distance 0
    assert "Rectangle: contains=True, distance=0.000" in text
    assert "Circle: contains=True, distance=-0.800" in text
    # (2, 2): hypot(1, 1.25) = 1.6008 and hypot(1, 1.5) - .8 = 1.0028
    assert "Rectangle: contains=False, distance=1.601" in text
    assert "Circle: contains=False, distance=1.003" in text
    assert "Sampled 50 rectangle boundary points" in text
    assert "Union: True" in text and "Intersection: True" in text and "Difference: False" in text
    # union of the 2x2 square (depth .5 at (.5, 0)) and the circle (depth .1): min = -0.5
    assert "Union distance at [0.5 0. ]: -0.5000" in text
    ns = namespace
    assert (
        abs(
            float(ns["cached_geometry"].distance(ns["test_point"]))
            - float(ns["slotted_annulus"].distance(ns["test_point"]))
        )
        == 0
    )


@pytest.mark.skipif(not GUIDE.exists(), reason="shared guide not present beside the checkout")
def test_guide_molecular_blocks_print_correct_values():
    blocks = _blocks(GUIDE.read_text())
    namespace: dict = {"__name__": "__main__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for name in [
            "2D Basic Shapes",  # the guide's imports (jax, jnp) live in its first block
            "Molecular System Definition",
            "Periodic Systems and Crystal Structures",
            "Molecular Exclusion Domains",
        ]:
            exec(compile(blocks[name], f"<guide: {name}>", "exec"), namespace)
    text = out.getvalue()
    assert "Number of atoms: 3" in text
    d = namespace["water_molecule"].compute_distances()
    oh = (0.7572**2 + 0.5865**2) ** 0.5  # O-H; H-H = 2 * 0.7572
    assert abs(float(d[0, 1]) - oh) < 1e-6 and abs(float(d[1, 2]) - 1.5144) < 1e-6
    assert "Unit cell volume: 125.0000" in text
    wrapped = namespace["wrapped"]
    assert wrapped.shape == (2, 3) and float(abs(wrapped - namespace["positions"]).max()) == 0
    domain = namespace["computational_domain"]
    # the water atoms are excluded, a point 3 units from all of them is in the domain
    assert not bool(domain.contains(namespace["water_positions"]).any())
    assert bool(domain.contains(namespace["water_positions"][0] + jnp.array([3.5, 0.0, 0.0])))


@pytest.mark.skipif(not GUIDE.exists(), reason="shared guide not present beside the checkout")
def test_guide_lie_group_block_prints_correct_values():
    blocks = _blocks(GUIDE.read_text())
    namespace: dict = {"__name__": "__main__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for name in ["2D Basic Shapes", "Lie Groups and Algebraic Structures"]:
            exec(compile(blocks[name], f"<guide: {name}>", "exec"), namespace)
    text = out.getvalue()
    assert "Max deviation from identity: 0.000000" in text
    assert "Applied SE(3) transformation to 4 points" in text
    rots = np.asarray(namespace["random_rotations"])
    assert rots.shape == (10, 3, 3)
    np.testing.assert_allclose(
        np.swapaxes(rots, 1, 2) @ rots, np.broadcast_to(np.eye(3), rots.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rots), 1.0, atol=1e-12)
    r1, r2 = rots[0], rots[1]
    np.testing.assert_allclose(namespace["composed_rotation"], r1 @ r2, atol=1e-14)
    np.testing.assert_allclose(namespace["R1_inverse"], r1.T, atol=1e-15)
    # the 4 points are the origin and the unit vectors: images are t and t + columns of R1
    moved = np.asarray(namespace["transformed_points"])
    t = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(moved, np.vstack([t, (t + r1.T)]), atol=1e-14)


@pytest.mark.skipif(not GUIDE.exists(), reason="shared guide not present beside the checkout")
def test_guide_manifold_topology_and_pde_blocks_print_correct_values():
    blocks = _blocks(GUIDE.read_text())
    namespace: dict = {"__name__": "__main__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for name in [
            "2D Basic Shapes",
            "Basic CSG Operations",  # imports difference
            "Advanced CSG Compositions",  # defines slotted_annulus
            "Riemannian Manifolds",
            "Topological Spaces and Simplicial Complexes",
            "Domain Definition for PDE Problems",
        ]:
            exec(compile(blocks[name], f"<guide: {name}>", "exec"), namespace)
    text = out.getvalue()
    ns = namespace
    pts = np.asarray(ns["manifold_points"])
    assert pts.shape == (100, 3)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, atol=1e-12)
    assert "Manifold points sampled: 100" in text and "Tangent spaces computed: 5" in text
    # the guide's "transport" is a tangent projection at the end point: check it is one
    v = np.asarray(ns["transported_vector"])
    assert abs(float(v @ pts[1])) < 1e-12
    assert "Betti numbers: (1, 0, 0)" in text and "Euler characteristic: 1" in text
    assert "Generated 1000 collocation points" in text
    colloc = ns["collocation_points"]
    assert bool(ns["slotted_annulus"].contains(colloc).all())


@pytest.mark.skipif(not GUIDE.exists(), reason="shared guide not present beside the checkout")
def test_guide_graph_operator_block_runs_on_the_guide_graph():
    import jax

    blocks = _blocks(GUIDE.read_text())
    namespace: dict = {"__name__": "__main__"}
    with contextlib.redirect_stdout(io.StringIO()):
        for name in [
            "2D Basic Shapes",
            "Molecular System Definition",  # defines water_positions
            "Graph Structures for Scientific Computing",
            "Graph Neural Operators",
        ]:
            exec(compile(blocks[name], f"<guide: {name}>", "exec"), namespace)
    graph = namespace["molecular_graph"]
    # water at cutoff 2.0: every ordered pair of the 3 atoms is an edge
    assert graph.edges.shape == (6, 2) and graph.edge_features.shape == (6, 4)
    out = namespace["graph_operator"](graph)
    assert out.shape == (3, 3) and bool(jax.numpy.isfinite(out).all())
