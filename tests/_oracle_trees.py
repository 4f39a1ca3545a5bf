"""Random CSG trees for the oracle suites (tests/test_oracle_shapely.py, test_oracle_manifold.py).

One description (`Node`) builds both the opifex geometry and the independent oracle's
(shapely in 2D, manifold3d in 3D), prints as a readable string for assertion messages, and
lists its leaves in world coordinates.  Trees are drawn from a seeded numpy RNG in two steps:
a *structure* (operators, leaf kinds, wrappers) and then several *instances* of it (numbers).
Every instance of a structure has the same pytree structure and leaf shapes, so the library's
jitted kernels compile once per structure: compilation, not evaluation, is what these suites
spend their time on.

Degenerate configurations are drawn on purpose, because that is where CSG samplers go wrong:
coordinates live on a grid of 1/4 (so edges of different leaves are often collinear or
coplanar), and each binary node picks a relation between its operands -- flush (the right
operand shares a face line/plane with the left's bounding box, from inside), touching (shares
it from outside), nested, identical (a copy of a leaf of the left operand), or generic.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

GRID = 0.25
QUAD_SEGS = 256  # shapely Point.buffer: 4 * 256 = 1024 chords per circle / ellipse
SEGMENTS_3D = 64  # manifold3d circular segments of spheres and cylinders

LEAVES_2D = ("rect", "rect", "rect", "circle", "circle", "ellipse", "polygon")
LEAVES_3D = ("box", "box", "box", "sphere", "cylinder")
OPS = ("union", "inter", "diff")

# Polygons with collinear edges.  "L7" (in the random trees) has a vertex in the middle of its
# bottom edge: two collinear adjacent edges.  The others have collinear *non-adjacent* edges
# (issue 16: such simple polygons were refused as self-intersecting); U, T and stairs also
# have straight vertices, and all four have 12 vertices, so their kernels compile once.
# fmt: off
POLYGON_TEMPLATES = {
    "L7": [(0, 0), (1, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)],
    "U": [(0, 0), (1.5, 0), (3, 0), (3, 1), (3, 2), (2, 2), (2, 1), (1.5, 1), (1, 1), (1, 2),
          (0, 2), (0, 1)],
    "T": [(0, 2), (0, 3), (1.5, 3), (3, 3), (3, 2), (2, 2), (2, 1), (2, 0), (1, 0), (1, 1),
          (1, 2), (0.5, 2)],
    "E": [(0, 0), (3, 0), (3, 1), (1, 1), (1, 2), (2, 2), (2, 3), (1, 3), (1, 4), (3, 4),
          (3, 5), (0, 5)],
    "stairs": [(0, 0), (2.5, 0), (5, 0), (5, 1), (4, 1), (4, 2), (2.5, 2), (1, 2), (1, 1),
               (0, 1), (0, 0.5), (0, 0.25)],
}
# fmt: on


@dataclasses.dataclass(eq=False)
class Node:
    """A CSG tree node: a leaf kind with its numbers, an operator, or a wrapper."""

    kind: str
    params: dict = dataclasses.field(default_factory=dict)
    children: tuple = ()
    relation: str = ""  # binary nodes: how the right operand was placed

    def __str__(self) -> str:
        return describe(self)


def _fmt(x) -> str:
    a = np.asarray(x, float)
    if a.ndim == 0:
        return f"{float(a):.6g}"
    return "(" + ", ".join(f"{float(v):.6g}" for v in a.ravel()) + ")"


def describe(node: Node) -> str:
    """A readable one-line rendering, e.g. `union(rect(c=(1, 0.5), 2x1), circle(...))`."""
    p, k = node.params, node.kind
    if k in ("rect", "box"):
        return f"{k}(c={_fmt(p['c'])}, size={_fmt(p['size'])})"
    if k in ("circle", "sphere"):
        return f"{k}(c={_fmt(p['c'])}, r={_fmt(p['r'])})"
    if k == "ellipse":
        return f"ellipse(c={_fmt(p['c'])}, semi_axes={_fmt(p['ab'])})"
    if k == "cylinder":
        return f"cylinder(c={_fmt(p['c'])}, r={_fmt(p['r'])}, h={_fmt(p['h'])}, axis={p['axis']})"
    if k == "polygon":
        return f"polygon({p['template']}, v={_fmt(p['v'])})"
    inner = ", ".join(describe(c) for c in node.children)
    if k == "posed":
        return f"posed({inner}, R={_fmt(p['R'])}, t={_fmt(p['t'])})"
    if k == "scaled":
        return f"scaled({inner}, {_fmt(p['s'])})"
    if k == "tag":
        return f"tag({inner}, {p['name']!r})"
    return f"{k}[{node.relation}]({inner})"


# ------------------------------------------------------------------ structures
def random_structure(rng: np.random.Generator, dim: int, depth: int, polygon: str = "L7") -> Node:
    """A random tree shape of at most `depth` binary levels (numbers filled in later)."""
    kinds = LEAVES_2D if dim == 2 else LEAVES_3D
    if depth == 0 or rng.random() < 0.3:
        kind = str(rng.choice(kinds))
        node = Node(kind, {"template": polygon} if kind == "polygon" else {})
    else:
        op = str(rng.choice(OPS))
        # lopsided trees (one operand a leaf more often than not) reach the depth limit with
        # few leaves, and leaves are what compilation time grows with
        small = random_structure(rng, dim, 0 if rng.random() < 0.6 else depth - 1, polygon)
        big = random_structure(rng, dim, depth - 1, polygon)
        node = Node(op, {}, (big, small) if rng.random() < 0.5 else (small, big))
    u = rng.random()
    if u < 0.12:
        return Node("posed", {}, (node,))
    if u < 0.20:
        return Node("scaled", {}, (node,))
    if u < 0.32:
        return Node("tag", {"name": str(rng.choice(["wall", "inlet", "outlet"]))}, (node,))
    return node


def leaves(node: Node) -> list[Node]:
    """Leaves in the library's order (`_boundary_pieces`: operand a, then b)."""
    if not node.children:
        return [node]
    return [leaf for c in node.children for leaf in leaves(c)]


def _nodes(node: Node):
    yield node
    for c in node.children:
        yield from _nodes(c)


# ------------------------------------------------------------------ numbers
def _grid(rng, lo, hi, size=None):
    return GRID * rng.integers(round(lo / GRID), round(hi / GRID) + 1, size=size)


def _rotation_3d(rng) -> np.ndarray:
    if rng.random() < 0.5:  # a quarter turn about a coordinate axis: keeps faces on the grid
        i, j = rng.choice(3, size=2, replace=False)
        r = np.eye(3)
        r[[i, i, j, j], [i, j, i, j]] = [0.0, -1.0, 1.0, 0.0]
        return r
    w = rng.normal(size=3)
    w *= rng.uniform(0.3, 2.5) / np.linalg.norm(w)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / np.linalg.norm(w)
    a = np.linalg.norm(w)
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)  # Rodrigues


def _leaf_numbers(rng, kind: str, template: str | None, dim: int) -> dict:
    if kind in ("rect", "box"):
        return {"c": _grid(rng, -1, 1, dim), "size": _grid(rng, 0.5, 2, dim)}
    if kind in ("circle", "sphere"):
        return {"c": _grid(rng, -1, 1, dim), "r": _grid(rng, 0.25, 1)}
    if kind == "ellipse":
        return {
            "c": _grid(rng, -1, 1, 2),
            "ab": np.array([_grid(rng, 0.5, 1.25), _grid(rng, 0.25, 0.75)]),
        }
    if kind == "cylinder":
        return {
            "c": _grid(rng, -1, 1, 3),
            "r": _grid(rng, 0.25, 0.75),
            "h": _grid(rng, 0.5, 2),
            "axis": int(rng.integers(3)),
        }
    if kind == "polygon":
        t = np.asarray(POLYGON_TEMPLATES[template], float)
        v = _grid(rng, -1, 0.5, 2) + GRID * rng.integers(1, 3) * t
        return {"template": template, "v": v[::-1] if rng.random() < 0.5 else v}
    raise AssertionError(kind)


def _bare_leaves(node: Node) -> list[Node]:
    """Leaves reached through operators and tags only (their world frame is the node's)."""
    if node.kind in ("posed", "scaled"):
        return []
    if node.kind in OPS or node.kind == "tag":
        return [leaf for c in node.children for leaf in _bare_leaves(c)]
    return [node]


def _placed(rng, kind: str, relation: str, lo, hi, left: Node, dim: int) -> dict | None:
    """Numbers for a right operand leaf placed against the left operand's bounding box."""
    if relation == "identical":
        same = [leaf for leaf in _bare_leaves(left) if leaf.kind == kind]
        if not same:
            return None
        params = same[int(rng.integers(len(same)))].params
        return {k: (np.copy(v) if isinstance(v, np.ndarray) else v) for k, v in params.items()}
    if kind not in ("rect", "box", "circle", "sphere") or relation == "generic":
        return None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None  # the left operand came out empty; the instance will be rejected
    axis, side = int(rng.integers(dim)), int(rng.integers(2))
    ext = hi - lo
    if kind in ("circle", "sphere"):
        if relation == "nested":
            r = max(GRID / 2, GRID * math.floor(ext.min() / 4 / GRID))
            return {"c": np.round((lo + hi) / 2 / GRID) * GRID, "r": r}
        r = _grid(rng, 0.25, 0.75)
        c = _grid(rng, -1, 1, dim)
        c = np.clip(c, lo, hi)
        sign = 1 if side else -1
        edge = hi[axis] if side else lo[axis]
        # touching: tangent to the bounding box from outside; flush: tangent from inside
        c[axis] = edge + sign * r if relation == "touching" else edge - sign * r
        return {"c": c, "r": r}
    if relation == "nested":
        size = np.maximum(GRID, np.floor(ext / 2 / GRID) * GRID)
        return {"c": np.round((lo + hi) / 2 / GRID) * GRID, "size": size}
    size = _grid(rng, 0.5, 1.5, dim)
    lo_b = np.clip(_grid(rng, -1.5, 1, dim), lo - size / 2, hi - size / 2)
    edge = hi[axis] if side else lo[axis]
    inward = (relation == "flush") == bool(side)  # which side of the shared plane it lies on
    lo_b[axis] = edge - size[axis] if inward else edge
    return {"c": lo_b + size / 2, "size": size}


def instantiate(rng, structure: Node, dim: int, bounds, relation: str | None = None) -> Node:
    """Numbers for every node of `structure`; `bounds(node) -> (lo, hi)` from the oracle;
    `relation` forces the root's (else drawn)."""
    k, p = structure.kind, structure.params
    if not structure.children:
        return Node(k, _leaf_numbers(rng, k, p.get("template"), dim))
    if k == "posed":
        child = instantiate(rng, structure.children[0], dim, bounds)
        if dim == 2:
            angle = float(rng.choice([math.pi / 2, math.pi, 0.4, rng.uniform(-3, 3)]))
            r = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        else:
            r = _rotation_3d(rng)
        return Node(k, {"R": r, "t": _grid(rng, -0.5, 0.5, dim)}, (child,))
    if k == "scaled":
        child = instantiate(rng, structure.children[0], dim, bounds)
        return Node(k, {"s": float(rng.choice([0.5, 1.5, 2.0]))}, (child,))
    if k == "tag":
        return Node(k, dict(p), (instantiate(rng, structure.children[0], dim, bounds),))
    left = instantiate(rng, structure.children[0], dim, bounds)
    choices = {
        "union": ["flush", "touching", "nested", "identical", "generic"],
        "inter": ["flush", "nested", "identical", "generic"],
        "diff": ["flush", "touching", "nested", "generic"],
    }[k]
    relation = relation or str(rng.choice(choices))
    right_s = structure.children[1]
    numbers = None
    if not right_s.children:
        lo, hi = bounds(left)
        numbers = _placed(rng, right_s.kind, relation, lo, hi, left, dim)
    if numbers is None:
        relation = "generic"
        right = instantiate(rng, right_s, dim, bounds)
    else:
        right = Node(right_s.kind, numbers)
    return Node(k, {}, (left, right), relation)


# ------------------------------------------------------------------ world frames
def world_leaves(node: Node, a=None, t=None) -> list[tuple[Node, np.ndarray, np.ndarray]]:
    """(leaf, A, t) for each leaf in library order: world point = A @ local point + t."""
    dim = _dim(node)
    a = np.eye(dim) if a is None else a
    t = np.zeros(dim) if t is None else t
    if node.kind == "posed":
        r, tp = node.params["R"], node.params["t"]
        return world_leaves(node.children[0], a @ r, a @ tp + t)
    if node.kind == "scaled":
        return world_leaves(node.children[0], a * node.params["s"], t)
    if node.children:
        return [x for c in node.children for x in world_leaves(c, a, t)]
    return [(node, a, t)]


def _dim(node: Node) -> int:
    while node.children:
        node = node.children[0]
    return 3 if node.kind in LEAVES_3D else 2


def leaf_scale(a: np.ndarray) -> float:
    """The uniform scale of a similarity matrix A = s R."""
    return float(abs(np.linalg.det(a)) ** (1 / a.shape[0]))


def exactness(node: Node, inside_of) -> tuple[np.ndarray, np.ndarray]:
    """(inside, claimed_exact) per point by the set logic of the tree, from leaf inside masks.

    `inside_of(leaf)` gives the leaf's mask at the query points (world coordinates); the
    answer is right at points away from every leaf boundary.  The claims are those of
    opifex/geometry/csg/_boolean.py: primitives exact everywhere, union exact outside,
    intersection and difference exact inside, each provided both operands are exact there
    (e.g. dist to A u B outside both is min(dist A, dist B); depth in A n B is min of depths).
    """
    if not node.children:
        inside = inside_of(node)
        return inside, np.ones_like(inside)
    if node.kind in ("posed", "scaled", "tag"):
        return exactness(node.children[0], inside_of)
    (ia, ea), (ib, eb) = (exactness(c, inside_of) for c in node.children)
    if node.kind == "union":
        inside = ia | ib
        return inside, ~inside & ea & eb
    inside = ia & ib if node.kind == "inter" else ia & ~ib
    return inside, inside & ea & eb


def draw_instances(
    rng, structure: Node, count: int, dim: int, bounds, valid, relations=None
) -> list[Node]:
    """`count` valid instances of `structure` (instance j with root relation
    `relations[j]` if given).

    `bounds(node) -> (lo, hi)` is the oracle's bounding box of a subtree (used to place right
    operands against left ones) and `valid(tree)` rejects instances the suites cannot use (an
    empty intersection, a result of tiny area or boundary).  Returns fewer when the structure
    keeps failing (the caller draws another).
    """
    trees = []
    for _ in range(50 * count):
        relation = relations[len(trees)] if relations else None
        tree = instantiate(rng, structure, dim, bounds, relation)
        if valid(tree):
            trees.append(tree)
            if len(trees) == count:
                break
    return trees


def draw_trees(
    seed: int, dim: int, per_structure: int, depth: int, specs, bounds, valid
) -> list[list[Node]]:
    """One random structure per spec `(n_leaves, kinds)` -- that many leaves, nodes of every
    kind in `kinds`, at most one polygon or ellipse (they cost the most to compile) -- with
    `per_structure` valid instances each, from one seeded RNG (the same trees every run)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < len(specs):
        n_leaves, must_have = specs[len(out)]
        s = random_structure(rng, dim, depth)
        kinds = [leaf.kind for leaf in leaves(s)]
        if len(kinds) != n_leaves or kinds.count("polygon") + kinds.count("ellipse") > 1:
            continue
        if not set(must_have) <= {n.kind for n in _nodes(s)}:
            continue
        trees = draw_instances(rng, s, per_structure, dim, bounds, valid)
        if len(trees) == per_structure:
            out.append(trees)
    return out
