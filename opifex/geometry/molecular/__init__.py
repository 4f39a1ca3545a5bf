"""Molecules, periodic cells and exclusion domains."""

from ._cell import PeriodicCell as PeriodicCell
from ._elements import (
    ANGSTROM_TO_BOHR as ANGSTROM_TO_BOHR,
    ATOMIC_MASSES as ATOMIC_MASSES,
    COVALENT_RADII as COVALENT_RADII,
    SYMBOLS as SYMBOLS,
    VDW_RADII as VDW_RADII,
    atomic_number as atomic_number,
    atomic_numbers as atomic_numbers,
)
from ._exclusion import (
    create_computational_domain_with_molecular_exclusion as create_computational_domain_with_molecular_exclusion,  # noqa: E501
    element_radii as element_radii,
)
from ._io import (
    from_ase as from_ase,
    read_xyz as read_xyz,
    read_xyz_frames as read_xyz_frames,
    read_xyz_text as read_xyz_text,
    to_ase as to_ase,
    write_xyz as write_xyz,
)
from ._molecule import MolecularGeometry as MolecularGeometry
from ._neighbors import (
    NeighborSpec as NeighborSpec,
    RadiusGraph as RadiusGraph,
    allocate_radius_graph as allocate_radius_graph,
    radius_graph as radius_graph,
)
