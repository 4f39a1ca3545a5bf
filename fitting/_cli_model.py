"""Model files for `opifex-fit fit-shape`: a CSG tree with initial parameters, as JSON/YAML.

The schema (also printed by ``opifex-fit fit-shape --help``)::

    node   = shape | op
    shape  = {"shape": NAME, PARAM: value, ..., "fixed": [...] | true, "bounds": {...}}
    op     = {"op": "union" | "intersection" | "difference", "a": node, "b": node}
           | {"op": "union" | "intersection" | "difference", "children": [node, node, ...]}
           | {"op": "smooth_union" | "smooth_intersection" | "smooth_difference",
              "a": node, "b": node, "k": blend radius}
           | {"op": "posed", "shape": node, "rotation": R, "translation": [...]}
           | {"op": "scaled", "shape": node, "factor": s}

Shapes and their parameters (2D: circle, rectangle, ellipse, polygon, capsule;
3D: sphere, box, cylinder, torus, capsule):

    circle    center [x, y], radius          sphere   center [x, y, z], radius
    rectangle center, width, height          box      center, size [sx, sy, sz]
    ellipse   center, semi_axes [a, b]       cylinder center, radius, height, axis
    polygon   vertices [[x, y], ...]         torus    center, major_radius, minor_radius, axis
    capsule   start, end, radius

`rotation` is an angle in radians (2D), a rotation vector (3D, angle times unit axis) or a
rotation matrix; it defaults to the identity and `translation` to zero.  The blend radius `k`
of a smooth operation is held fixed.

`"fixed"` holds parameters at their values: a list of the node's parameter names, or `true`
for all of them (on an op node: every parameter below it).  `"bounds"` maps a parameter name
to `[lower, upper]` (numbers, or lists with one entry per component); the fit keeps it
strictly inside (`fitting.constraints.Bounded`).  Sizes (radii, widths, heights, sizes, semi
axes, the scale factor) without bounds are kept positive (`Positive`); other parameters are
free.  A top-level file may wrap the tree as ``{"model": node}``.

`ModelFile.to_spec(geometry)` writes a fitted geometry back into the same schema (the same
keys, "fixed" and "bounds" kept, a rotation in the form it was given), so the output of a fit
is a valid model file for the next one.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import (
    AbstractGeometry,
    Box,
    Capsule,
    Circle,
    Cylinder,
    Ellipse,
    Polygon,
    Rectangle,
    Sphere,
    Torus,
    difference,
    intersection,
    posed,
    scaled,
    smooth_difference,
    smooth_intersection,
    smooth_union,
    union,
)

from ._cli_io import CliError, check_keys, one_line
from .constraints import Bounded, Positive

# name -> (class, required parameters, optional parameters, parameters kept positive)
SHAPES: dict[str, tuple[type, tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "circle": (Circle, ("center", "radius"), (), ("radius",)),
    "sphere": (Sphere, ("center", "radius"), (), ("radius",)),
    "rectangle": (Rectangle, ("center", "width", "height"), (), ("width", "height")),
    "box": (Box, ("center", "size"), (), ("size",)),
    "ellipse": (Ellipse, ("center", "semi_axes"), (), ("semi_axes",)),
    "polygon": (Polygon, ("vertices",), (), ()),
    "capsule": (Capsule, ("start", "end", "radius"), (), ("radius",)),
    "cylinder": (Cylinder, ("center", "radius", "height"), ("axis",), ("radius", "height")),
    "torus": (
        Torus,
        ("center", "major_radius", "minor_radius"),
        ("axis",),
        ("major_radius", "minor_radius"),
    ),
}
BOOLEAN_OPS: dict[str, Callable] = {
    "union": union,
    "intersection": intersection,
    "difference": difference,
}
SMOOTH_OPS: dict[str, Callable] = {
    "smooth_union": smooth_union,
    "smooth_intersection": smooth_intersection,
    "smooth_difference": smooth_difference,
}
OPS = (*BOOLEAN_OPS, *SMOOTH_OPS, "posed", "scaled")
_COMMON = {"fixed", "bounds", "name"}


@dataclass(frozen=True)
class Parameter:
    """One leaf of the model: where it sits in the spec and in the geometry, and its role."""

    label: str  # e.g. "a.b.radius", for reports and messages
    node: tuple[Any, ...]  # keys from the spec's root to the node holding the value
    key: str  # the value's key in that node
    attrs: tuple[str, ...]  # attribute path from the geometry's root to the leaf
    encoding: str  # "array", "angle", "rotvec" or "matrix"
    fixed: bool
    bounds: tuple[Any, Any] | None
    positive: bool

    def leaf(self, geometry: AbstractGeometry) -> Any:
        return functools.reduce(getattr, self.attrs, geometry)

    def where(self) -> Callable:
        attrs = self.attrs
        return lambda g: functools.reduce(getattr, attrs, g)


def _array(value: Any, label: str, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CliError(f"{where}: {label} must be a number or a list of numbers") from None
    if arr.dtype == object or not np.all(np.isfinite(arr)):
        raise CliError(f"{where}: {label} must be finite numbers")
    return arr


class ModelFile:
    """A parsed model file: the geometry it describes and the parameters' constraints.

    Args:
        spec: the parsed JSON/YAML mapping (a node, or ``{"model": node}``).
        source: the file name, used in messages.

    Attributes:
        geometry: the initial-guess geometry.
        parameters: every leaf the model names, in tree order.
        dim: the geometry's dimension.
    """

    def __init__(self, spec: dict, source: str = "model"):
        self.source = source
        if set(spec) == {"model"}:
            spec = spec["model"]
            self._prefix: tuple[Any, ...] = ("model",)
        else:
            self._prefix = ()
        self.spec = copy.deepcopy(spec)
        self.parameters: list[Parameter] = []
        self.geometry = self._node(self.spec, (), (), fixed=False)
        self.dim = int(self.geometry.dim)

    # ------------------------------------------------------------ parsing

    def _where(self, path: tuple[Any, ...]) -> str:
        inside = ".".join(str(p) for p in path) or "(top level)"
        return f"{self.source}: {inside}"

    def _node(self, node: Any, path: tuple, attrs: tuple, fixed: bool) -> AbstractGeometry:
        where = self._where(path)
        if not isinstance(node, dict):
            raise CliError(f"{where}: expected a shape or op mapping, got {type(node).__name__}")
        if "shape" not in node and "op" not in node:
            raise CliError(f"{where}: expected a 'shape' or an 'op' key")
        fixed_here = node.get("fixed", False)
        if not (isinstance(fixed_here, bool) or isinstance(fixed_here, list)):
            raise CliError(f"{where}: 'fixed' must be true, false or a list of parameter names")
        bounds = node.get("bounds", {})
        if not isinstance(bounds, dict):
            raise CliError(f"{where}: 'bounds' must map parameter names to [lower, upper]")
        if "op" in node:  # posed / scaled nodes hold their operand under "shape"
            return self._op(node, path, attrs, fixed or fixed_here is True)
        return self._shape(node, path, attrs, fixed or fixed_here is True)

    def _param(self, node: dict, path, attrs, key, fixed: bool, positive: bool, encoding="array"):
        where = self._where(path)
        fixed_list = node.get("fixed", [])
        names = fixed_list if isinstance(fixed_list, list) else []
        bound = node.get("bounds", {}).get(key)
        if bound is not None:
            if not (isinstance(bound, list) and len(bound) == 2):
                raise CliError(f"{where}: bounds of {key!r} must be [lower, upper]")
            bound = (
                _array(bound[0], f"the lower bound of {key}", where),
                _array(bound[1], f"the upper bound of {key}", where),
            )
        self.parameters.append(
            Parameter(
                label=".".join(str(p) for p in (*path, key)),
                node=path,
                key=key,
                attrs=(*attrs, key),
                encoding=encoding,
                fixed=fixed or key in names,
                bounds=bound,
                positive=positive,
            )
        )

    def _check_names(self, node: dict, params: tuple[str, ...], where: str) -> None:
        fixed = node.get("fixed", [])
        for name in fixed if isinstance(fixed, list) else []:
            if name not in params:
                raise CliError(
                    f"{where}: 'fixed' names {name!r}, which is not one of its parameters "
                    f"({', '.join(params) or 'none'})"
                )
        for name in node.get("bounds", {}):
            if name not in params:
                raise CliError(
                    f"{where}: 'bounds' names {name!r}, which is not one of its parameters "
                    f"({', '.join(params) or 'none'})"
                )

    def _shape(self, node: dict, path, attrs, fixed: bool) -> AbstractGeometry:
        where = self._where(path)
        name = node["shape"]
        if not isinstance(name, str) or name.lower() not in SHAPES:
            raise CliError(f"{where}: unknown shape {name!r}; expected one of {', '.join(SHAPES)}")
        cls, required, optional, positive = SHAPES[name.lower()]
        check_keys(node, {"shape", *required, *optional, *_COMMON}, where)
        missing = [p for p in required if p not in node]
        if missing:
            raise CliError(f"{where}: {name} needs {', '.join(missing)}")
        present = tuple(p for p in (*required, *optional) if p in node)
        self._check_names(node, present, where)
        values = {p: jnp.asarray(_array(node[p], p, where)) for p in present}
        try:
            geometry = cls(**values)
        except (ValueError, TypeError) as err:
            raise CliError(f"{where}: {one_line(err)}") from None
        for p in present:
            self._param(node, path, attrs, p, fixed, p in positive)
        return geometry

    def _op(self, node: dict, path, attrs, fixed: bool) -> AbstractGeometry:
        where = self._where(path)
        op = node["op"]
        if not isinstance(op, str) or op not in OPS:
            raise CliError(f"{where}: unknown op {op!r}; expected one of {', '.join(OPS)}")
        if op in BOOLEAN_OPS and "children" in node:
            check_keys(node, {"op", "children", *_COMMON}, where)
            self._check_names(node, (), where)
            kids = node["children"]
            if not isinstance(kids, list) or len(kids) < 2:
                raise CliError(f"{where}: 'children' must be a list of at least two nodes")
            # union(c0, c1, c2) nests as ((c0 u c1) u c2): the attribute path of child i
            # is 'a' repeated (n - 1 - i) times (then 'b' unless i == 0)
            n = len(kids)
            parts = []
            for i, kid in enumerate(kids):
                sub = ("a",) * (n - 1 - i) + (("b",) if i > 0 else ())
                parts.append(self._node(kid, (*path, "children", i), (*attrs, *sub), fixed))
            return BOOLEAN_OPS[op](*parts)
        if op in BOOLEAN_OPS or op in SMOOTH_OPS:
            extra = {"k"} if op in SMOOTH_OPS else set()
            check_keys(node, {"op", "a", "b", *extra, *_COMMON}, where)
            self._check_names(node, tuple(extra), where)
            for key in ("a", "b", *extra):
                if key not in node:
                    raise CliError(f"{where}: {op} needs {key!r}")
            a = self._node(node["a"], (*path, "a"), (*attrs, "a"), fixed)
            b = self._node(node["b"], (*path, "b"), (*attrs, "b"), fixed)
            try:
                if op in BOOLEAN_OPS:
                    return BOOLEAN_OPS[op](a, b)
                out = SMOOTH_OPS[op](a, b, jnp.asarray(_array(node["k"], "k", where)))
            except (ValueError, TypeError) as err:
                raise CliError(f"{where}: {one_line(err)}") from None
            self._param(node, path, attrs, "k", True, False)  # the blend radius stays fixed
            return out
        if "shape" not in node:
            raise CliError(f"{where}: {op} needs 'shape' (the node it transforms)")
        if op == "scaled":
            check_keys(node, {"op", "shape", "factor", *_COMMON}, where)
            self._check_names(node, ("factor",), where)
            inner = self._node(node["shape"], (*path, "shape"), (*attrs, "shape"), fixed)
            try:
                out = scaled(inner, jnp.asarray(_array(node.get("factor", 1.0), "factor", where)))
            except (ValueError, TypeError) as err:
                raise CliError(f"{where}: {one_line(err)}") from None
            if "factor" in node:
                self._param(node, path, attrs, "factor", fixed, True)
            return out
        check_keys(node, {"op", "shape", "rotation", "translation", *_COMMON}, where)
        self._check_names(node, ("rotation", "translation"), where)
        inner = self._node(node["shape"], (*path, "shape"), (*attrs, "shape"), fixed)
        rotation = translation = None
        encoding = "matrix"
        if "rotation" in node:
            rotation = _array(node["rotation"], "rotation", where)
            encoding = {0: "angle", 1: "rotvec"}.get(rotation.ndim, "matrix")
            rotation = jnp.asarray(rotation)
        if "translation" in node:
            translation = jnp.asarray(_array(node["translation"], "translation", where))
        try:
            out = posed(inner, rotation, translation)
        except (ValueError, TypeError) as err:
            raise CliError(f"{where}: {one_line(err)}") from None
        if "rotation" in node:
            if node.get("bounds", {}).get("rotation") is not None:
                raise CliError(f"{where}: a rotation cannot have bounds")
            self._param(node, path, attrs, "rotation", fixed, False, encoding)
        if "translation" in node:
            self._param(node, path, attrs, "translation", fixed, False)
        return out

    # ------------------------------------------------------------ fitting

    def fit_mask(self) -> AbstractGeometry:
        """`fit_shape`'s `params`: True at the free parameters, False at the fixed ones and
        at leaves the file does not name (a default rotation, axis or scale factor)."""
        mask = jax.tree.map(lambda _: False, self.geometry)
        free = [p for p in self.parameters if not p.fixed]
        if not free:
            return mask
        return eqx.tree_at(lambda g: [p.leaf(g) for p in free], mask, [True] * len(free))

    def constraints(self) -> list:
        """`fitting.constraints` for the free parameters: `Bounded`, else `Positive` sizes."""
        out = []
        for p in self.parameters:
            if p.fixed:
                continue
            if p.bounds is not None:
                lo, hi = p.bounds
                leaf = np.asarray(p.leaf(self.geometry))
                if not (np.all(lo < leaf) and np.all(leaf < hi)):
                    raise CliError(
                        f"{self.source}: {p.label} = {leaf.tolist()} must lie strictly inside "
                        f"its bounds [{lo.tolist()}, {hi.tolist()}]"
                    )
                out.append(Bounded(p.where(), jnp.asarray(lo), jnp.asarray(hi)))
            elif p.positive:
                out.append(Positive(p.where()))
        return out

    def values(self, geometry: AbstractGeometry) -> dict[str, Any]:
        """{label: value in the file's encoding} for every parameter of `geometry`."""
        return {p.label: _encode(np.asarray(p.leaf(geometry)), p.encoding) for p in self.parameters}

    def to_spec(self, geometry: AbstractGeometry) -> dict:
        """The model file's mapping with the values of `geometry` (same structure as this
        model's geometry) in place of the initial ones."""
        spec = copy.deepcopy(self.spec)
        for p in self.parameters:
            node = spec
            for key in p.node:
                node = node[key]
            node[p.key] = _encode(np.asarray(p.leaf(geometry)), p.encoding)
        return {"model": spec} if self._prefix else spec


def _encode(value: np.ndarray, encoding: str) -> Any:
    if encoding == "angle":
        return math.atan2(float(value[1, 0]), float(value[0, 0]))
    if encoding == "rotvec":
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(value).as_rotvec().tolist()
    return value.tolist() if value.ndim else float(value)
