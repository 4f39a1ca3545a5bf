"""Which leaves of a geometry are fitted, and through which reparameterisation.

Resolution happens once, on the host, before any tracing: the `params` filter and every
constraint's `where` are turned into leaf positions of `jax.tree_util.tree_flatten(geometry)`,
and constraints are stripped of their selector.  What reaches the jitted solve is then only
arrays and hashable structure, so two fits of the same structure share one compiled solve even
when the user writes new lambdas each time.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from opifex.geometry import AbstractGeometry, Posed

from .constraints import AbstractConstraint, OnSO2, OnSO3, _as_constraint_tuple, _resolved


class _Slot:
    """Marker standing in for leaf `index` while a `where` function is evaluated."""

    def __init__(self, index: int):
        self.index = index


def _slots(geometry: AbstractGeometry) -> tuple[Any, int]:
    leaves, treedef = jax.tree_util.tree_flatten(geometry)
    return jax.tree_util.tree_unflatten(treedef, [_Slot(i) for i in range(len(leaves))]), len(
        leaves
    )


def _selected(where, slotted, what: str) -> list[int]:
    try:
        picked = where(slotted)
    except Exception as err:  # a selector that reads a derived property, a typo, ...
        raise ValueError(
            f"{what} where could not select leaves of the geometry ({err}); it must return "
            "attributes of the geometry, e.g. lambda g: g.radius"
        ) from err
    found = jax.tree_util.tree_leaves(picked, is_leaf=lambda x: isinstance(x, _Slot))
    if not found or not all(isinstance(s, _Slot) for s in found):
        raise ValueError(f"{what} where must return array leaves of the geometry, got {picked!r}")
    return [s.index for s in found]


def _filter_mask(geometry: AbstractGeometry, params: Any) -> list[bool]:
    if params is None:
        params = eqx.is_inexact_array

    def expand(spec, sub):
        return jax.tree_util.tree_map(
            lambda leaf: bool(spec(leaf) if callable(spec) else spec), sub
        )

    try:
        mask = jax.tree_util.tree_map(expand, params, geometry, is_leaf=lambda x: x is None)
    except (ValueError, TypeError) as err:
        raise ValueError(
            "params must be a callable leaf -> bool or a pytree of bools with the geometry's "
            f"structure ({err})"
        ) from err
    flat = jax.tree_util.tree_leaves(mask)
    n = len(jax.tree_util.tree_leaves(geometry))
    if len(flat) != n:
        raise ValueError(f"params filter selected {len(flat)} entries for {n} geometry leaves")
    return flat


@dataclasses.dataclass(frozen=True)
class Resolved:
    """Host-side resolution of the fit parameters (see module docstring)."""

    fitted: tuple[int, ...]  # leaf positions fitted, in flatten order
    transforms: tuple[AbstractConstraint | None, ...]  # one per fitted leaf, selector stripped
    names: tuple[str, ...]  # one per fitted leaf, e.g. ".shape.radius"


def resolve(
    geometry: AbstractGeometry, params: Any, constraints: Any
) -> tuple[Resolved, list[Array]]:
    """Resolve `params` and `constraints` to fitted leaf positions and transforms.

    Returns the resolution and the geometry's flat leaves.  Raises `ValueError` for a filter
    that selects nothing, a leaf constrained twice, or an infeasible start.
    """
    leaves_with_paths, _ = jax.tree_util.tree_flatten_with_path(geometry)
    leaves = [leaf for _, leaf in leaves_with_paths]
    paths = [jax.tree_util.keystr(p) for p, _ in leaves_with_paths]
    mask = _filter_mask(geometry, params)
    slotted, _ = _slots(geometry)
    per_leaf: dict[int, AbstractConstraint] = {}
    for c in _as_constraint_tuple(constraints):
        for i in _selected(c.where, slotted, type(c).__name__):
            if i in per_leaf:
                raise ValueError(
                    f"leaf {paths[i]} has two constraints ({type(per_leaf[i]).__name__} and "
                    f"{type(c).__name__}); give one per leaf"
                )
            c.check(leaves[i], paths[i])
            per_leaf[i] = c
    # A fitted rotation matrix of a `Posed` must stay a rotation: without a constraint the
    # solver would move its d^2 entries freely and the SDF would stop being a distance.
    posed_nodes = [
        n
        for n in jax.tree_util.tree_leaves(slotted, is_leaf=lambda x: isinstance(x, Posed))
        if isinstance(n, Posed)
    ]
    for node in posed_nodes:
        i = node.rotation.index
        if i not in per_leaf:
            per_leaf[i] = (OnSO2 if leaves[i].shape == (2, 2) else OnSO3)(where=_resolved)
    fitted, transforms, names = [], [], []
    for i, leaf in enumerate(leaves):
        c = per_leaf.get(i)
        if not mask[i] or not eqx.is_inexact_array(leaf) or (c is not None and not c.fitted):
            continue
        fitted.append(i)
        transforms.append(None if c is None else dataclasses.replace(c, where=_resolved))
        names.append(paths[i])
    if not fitted:
        raise ValueError(
            "params selects no leaf to fit (after Fixed constraints): nothing would be fitted"
        )
    return Resolved(tuple(fitted), tuple(transforms), tuple(names)), leaves


def initial_latent(resolved: Resolved, leaves: list[Array]) -> tuple[Array, ...]:
    """The unconstrained starting point: each transform's inverse at the initial leaf."""
    return tuple(
        jnp.asarray(leaves[i]) if t is None else t.init(jnp.asarray(leaves[i]))
        for i, t in zip(resolved.fitted, resolved.transforms, strict=True)
    )


def build(
    treedef: Any,
    leaves: list[Array],
    fitted: tuple[int, ...],
    transforms: tuple[AbstractConstraint | None, ...],
    latent: tuple[Array, ...],
) -> AbstractGeometry:
    """The geometry whose fitted leaves are the transforms of `latent` (traceable)."""
    new = list(leaves)
    for i, t, z in zip(fitted, transforms, latent, strict=True):
        new[i] = z if t is None else t.apply(z, leaves[i])
    # tree_unflatten bypasses __init__: no converter re-runs on traced values
    return jax.tree_util.tree_unflatten(treedef, new)


def natural_transforms(
    transforms: tuple[AbstractConstraint | None, ...],
) -> tuple[AbstractConstraint | None, ...]:
    """Coordinates in which identifiability is judged: the leaf value itself, except for
    rotations, whose local tangent at the solution is used (R = R* exp(hat w), w = 0)."""
    return tuple(t if isinstance(t, OnSO2 | OnSO3) else None for t in transforms)


def component_names(resolved: Resolved, leaves: list[Array]) -> list[str]:
    """One name per scalar natural coordinate, e.g. '.center[0]', '.rotation(w2)'."""
    out = []
    for i, t, name in zip(resolved.fitted, resolved.transforms, resolved.names, strict=True):
        if isinstance(t, OnSO3):
            out += [f"{name}(w{k})" for k in range(3)]
        elif isinstance(t, OnSO2):
            out.append(f"{name}(angle)")
        else:
            shape = np.shape(leaves[i])
            if shape == ():
                out.append(name)
            else:
                out += [name + str(list(ix)) for ix in np.ndindex(*shape)]
    return out
