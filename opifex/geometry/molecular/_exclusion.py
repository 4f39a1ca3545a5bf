"""Computational domains that exclude the space around atoms: a box minus balls."""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp
from jaxtyping import ArrayLike

from .._numerics import as_float_array
from .._validation import check_shape, check_value
from ..csg import BallUnion, Difference
from ..shapes import Box
from ._elements import ANGSTROM_TO_BOHR
from ._molecule import MolecularGeometry


def element_radii(
    molecule: MolecularGeometry,
    kind: Literal["vdw", "covalent"] = "vdw",
    scale: float = 1.0,
    units: Literal["angstrom", "bohr"] = "angstrom",
):
    """Per-atom radii from the element table, times `scale`, in the units of the positions.

    E.g. `element_radii(water, "vdw", 1.2, units="bohr")` for 1.2 x van der Waals radii when
    positions are in bohr.
    """
    table = {"vdw": molecule.vdw_radii, "covalent": molecule.covalent_radii}
    if kind not in table:
        raise ValueError(f"kind must be 'vdw' or 'covalent', got {kind!r}")
    if units not in ("angstrom", "bohr"):
        raise ValueError(f"units must be 'angstrom' or 'bohr', got {units!r}")
    factor = ANGSTROM_TO_BOHR if units == "bohr" else 1.0
    return scale * factor * table[kind]


def create_computational_domain_with_molecular_exclusion(
    molecular_geometry: MolecularGeometry,
    box_dimensions: ArrayLike,
    exclusion_radius: ArrayLike,
    buffer_zone: ArrayLike = 0.0,
) -> Difference:
    """The box around a molecule minus a ball around every atom.

    - The box is axis-aligned and centred on the centre of the molecule's bounding box
      (midpoint of the smallest and largest coordinate along each axis), with edge lengths
      `box_dimensions` (shape (3,)).
    - `exclusion_radius` is the radius of the excluded ball around each atom: one number, or
      one per atom (see `element_radii` for scaled van der Waals or covalent radii).
    - `buffer_zone` (>= 0) is the minimum clearance between any excluded ball and the box
      walls: along each axis the box grows, if needed, to
      max(box_dimensions, molecular extent + 2 (max radius + buffer_zone)).  The holes are
      then strictly inside the box, so the domain's boundary is the box faces plus the
      spheres and no sphere is cut by a wall.  With buffer_zone = 0 the box is only grown to
      contain the balls.

    Returns `Box - BallUnion`, a geometry with the full shape API (exact distance inside the
    domain, `contains`, uniform boundary / interior sampling, normals, `bounds`), whose
    positions, radii and box size are differentiable leaves.
    """
    if not isinstance(molecular_geometry, MolecularGeometry):
        raise ValueError(
            "molecular_geometry must be a MolecularGeometry, "
            f"got {type(molecular_geometry).__name__}"
        )
    positions = molecular_geometry.positions
    size = as_float_array(box_dimensions)
    check_shape(size, (3,), "box_dimensions")
    size = check_value(size, lambda a: a > 0, "box_dimensions", "positive")
    radii = as_float_array(exclusion_radius)
    if jnp.shape(radii) not in ((), (molecular_geometry.n_atoms,)):
        raise ValueError(
            f"exclusion_radius must be a number or have shape ({molecular_geometry.n_atoms},), "
            f"got shape {jnp.shape(radii)}"
        )
    radii = check_value(radii, lambda a: a > 0, "exclusion_radius", "positive")
    buffer = check_value(
        as_float_array(buffer_zone), lambda a: a >= 0, "buffer_zone", "non-negative"
    )
    lo, hi = jnp.min(positions, axis=0), jnp.max(positions, axis=0)
    needed = (hi - lo) + 2 * (jnp.max(radii) + buffer)
    box = Box(center=0.5 * (lo + hi), size=jnp.maximum(size, needed))
    return Difference(box, BallUnion(positions, radii))
