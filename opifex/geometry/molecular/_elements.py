"""Built-in element table for the whole periodic table, Z = 1..118.

Every column is a read-only array or tuple indexed by ``Z - 1``.

Columns and sources:

- ``SYMBOLS``: IUPAC element symbols, case-exact, hydrogen to oganesson.
- ``ATOMIC_MASSES`` (unified atomic mass units, u = Da): IUPAC/CIAAW standard atomic weights
  (2021 table). Where the standard weight is an interval (H, Li, B, C, N, O, Mg, Si, S, Cl, Ar,
  Br, Tl, Pb) the IUPAC conventional value is used (e.g. H 1.008, C 12.011, O 15.999,
  Ar 39.95). Elements with no standard atomic weight (Tc, Pm, Po-Ac, Np-Og) get the mass number
  of their longest-lived known isotope, as is conventional (e.g. Tc 97, Pu 244, Og 294).
- ``COVALENT_RADII`` (ångström): single-bond covalent radii of B. Cordero et al., "Covalent
  radii revisited", Dalton Trans. 2008, 2832-2838, for Z <= 96 (Cm). Carbon is the sp3 value
  0.76; Mn, Fe and Co are the low-spin values. Cordero tabulates nothing beyond curium, so
  Bk..Og (Z = 97..118) reuse the curium value 1.69 as a fallback.
- ``VDW_RADII`` (ångström): van der Waals radii of A. Bondi, J. Phys. Chem. 68 (1964) 441,
  completed for main-group elements Bondi lacks with the consistent values of M. Mantina et al.,
  J. Phys. Chem. A 113 (2009) 5806 (Be, B, Al, Ca, Ge, Rb, Sr, Sb, Cs, Ba, Bi, Po, At, Rn, Fr,
  Ra). Elements tabulated in neither source get a fallback of 2.0 Å; see ``_VDW_FALLBACK_Z``.

No column contains NaN. ``ANGSTROM_TO_BOHR`` converts the radii to atomic units.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = [
    "ANGSTROM_TO_BOHR",
    "ATOMIC_MASSES",
    "COVALENT_RADII",
    "SYMBOLS",
    "VDW_RADII",
    "atomic_number",
    "atomic_numbers",
]

# CODATA 2018: 1 bohr = 0.529177210903 Å, so 1 Å = 1 / 0.529177210903 bohr.
ANGSTROM_TO_BOHR = 1.8897261246257702

SYMBOLS: tuple[str, ...] = tuple(
    """
    H  He Li Be B  C  N  O  F  Ne
    Na Mg Al Si P  S  Cl Ar K  Ca
    Sc Ti V  Cr Mn Fe Co Ni Cu Zn
    Ga Ge As Se Br Kr Rb Sr Y  Zr
    Nb Mo Tc Ru Rh Pd Ag Cd In Sn
    Sb Te I  Xe Cs Ba La Ce Pr Nd
    Pm Sm Eu Gd Tb Dy Ho Er Tm Yb
    Lu Hf Ta W  Re Os Ir Pt Au Hg
    Tl Pb Bi Po At Rn Fr Ra Ac Th
    Pa U  Np Pu Am Cm Bk Cf Es Fm
    Md No Lr Rf Db Sg Bh Hs Mt Ds
    Rg Cn Nh Fl Mc Lv Ts Og
    """.split()
)


def _column(values: list[float]) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (len(SYMBOLS),) or not np.all(np.isfinite(arr)):
        raise AssertionError("element column must hold 118 finite values")
    arr.flags.writeable = False
    return arr


# fmt: off
ATOMIC_MASSES = _column([
    # H .. Ne
    1.008, 4.002602, 6.94, 9.0121831, 10.81, 12.011, 14.007, 15.999, 18.998403162, 20.1797,
    # Na .. Ca
    22.98976928, 24.305, 26.9815384, 28.085, 30.973761998, 32.06, 35.45, 39.95, 39.0983, 40.078,
    # Sc .. Zn
    44.955907, 47.867, 50.9415, 51.9961, 54.938043, 55.845, 58.933194, 58.6934, 63.546, 65.38,
    # Ga .. Zr
    69.723, 72.630, 74.921595, 78.971, 79.904, 83.798, 85.4678, 87.62, 88.905838, 91.222,
    # Nb .. Sn (Tc: mass number of 97Tc)
    92.90637, 95.95, 97.0, 101.07, 102.90549, 106.42, 107.8682, 112.414, 114.818, 118.710,
    # Sb .. Nd
    121.760, 127.60, 126.90447, 131.293, 132.90545196, 137.327, 138.90547, 140.116, 140.90766,
    144.242,
    # Pm .. Yb (Pm: mass number of 145Pm)
    145.0, 150.36, 151.964, 157.249, 158.925354, 162.500, 164.930329, 167.259, 168.934219,
    173.045,
    # Lu .. Hg
    174.96669, 178.486, 180.94788, 183.84, 186.207, 190.23, 192.217, 195.084, 196.966570,
    200.592,
    # Tl .. Th (Po..Ac: mass numbers of the longest-lived isotopes)
    204.38, 207.2, 208.98040, 209.0, 210.0, 222.0, 223.0, 226.0, 227.0, 232.0377,
    # Pa .. Fm (Np onwards: mass numbers)
    231.03588, 238.02891, 237.0, 244.0, 243.0, 247.0, 247.0, 251.0, 252.0, 257.0,
    # Md .. Ds
    258.0, 259.0, 266.0, 267.0, 268.0, 269.0, 270.0, 269.0, 278.0, 281.0,
    # Rg .. Og
    282.0, 285.0, 286.0, 289.0, 290.0, 293.0, 294.0, 294.0,
])

# Cordero et al. 2008 for Z <= 96; Z = 97..118 (Bk..Og) use the Cm value 1.69 (no data).
COVALENT_RADII = _column([
    0.31, 0.28, 1.28, 0.96, 0.84, 0.76, 0.71, 0.66, 0.57, 0.58,  # H .. Ne
    1.66, 1.41, 1.21, 1.11, 1.07, 1.05, 1.02, 1.06, 2.03, 1.76,  # Na .. Ca
    1.70, 1.60, 1.53, 1.39, 1.39, 1.32, 1.26, 1.24, 1.32, 1.22,  # Sc .. Zn
    1.22, 1.20, 1.19, 1.20, 1.20, 1.16, 2.20, 1.95, 1.90, 1.75,  # Ga .. Zr
    1.64, 1.54, 1.47, 1.46, 1.42, 1.39, 1.45, 1.44, 1.42, 1.39,  # Nb .. Sn
    1.39, 1.38, 1.39, 1.40, 2.44, 2.15, 2.07, 2.04, 2.03, 2.01,  # Sb .. Nd
    1.99, 1.98, 1.98, 1.96, 1.94, 1.92, 1.92, 1.89, 1.90, 1.87,  # Pm .. Yb
    1.87, 1.75, 1.70, 1.62, 1.51, 1.44, 1.41, 1.36, 1.36, 1.32,  # Lu .. Hg
    1.45, 1.46, 1.48, 1.40, 1.50, 1.50, 2.60, 2.21, 2.15, 2.06,  # Tl .. Th
    2.00, 1.96, 1.90, 1.87, 1.80, 1.69, 1.69, 1.69, 1.69, 1.69,  # Pa .. Fm (Bk.. fallback)
    1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69,  # Md .. Ds (fallback)
    1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69, 1.69,              # Rg .. Og (fallback)
])

# Bondi 1964, Mantina et al. 2009 where Bondi has none; 2.0 = fallback (see _VDW_FALLBACK_Z).
VDW_RADII = _column([
    1.20, 1.40, 1.82, 1.53, 1.92, 1.70, 1.55, 1.52, 1.47, 1.54,  # H .. Ne
    2.27, 1.73, 1.84, 2.10, 1.80, 1.80, 1.75, 1.88, 2.75, 2.31,  # Na .. Ca
    2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 1.63, 1.40, 1.39,  # Sc .. Zn
    1.87, 2.11, 1.85, 1.90, 1.85, 2.02, 3.03, 2.49, 2.00, 2.00,  # Ga .. Zr
    2.00, 2.00, 2.00, 2.00, 2.00, 1.63, 1.72, 1.58, 1.93, 2.17,  # Nb .. Sn
    2.06, 2.06, 1.98, 2.16, 3.43, 2.68, 2.00, 2.00, 2.00, 2.00,  # Sb .. Nd
    2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00,  # Pm .. Yb
    2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 1.75, 1.66, 1.55,  # Lu .. Hg
    1.96, 2.02, 2.07, 1.97, 2.02, 2.20, 3.48, 2.83, 2.00, 2.00,  # Tl .. Th
    2.00, 1.86, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00,  # Pa .. Fm
    2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00,  # Md .. Ds
    2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00, 2.00,              # Rg .. Og
])
# fmt: on

# Atomic numbers whose vdW radius is the 2.0 Å fallback (in neither Bondi nor Mantina):
# Sc-Co (21-27), Y-Rh (39-45), La-Ir (57-77), Ac-Pa (89-91) and Np-Og (93-118).
_VDW_FALLBACK_Z: tuple[int, ...] = (
    *range(21, 28),
    *range(39, 46),
    *range(57, 78),
    *range(89, 92),
    *range(93, 119),
)

_Z_OF: dict[str, int] = {s: z for z, s in enumerate(SYMBOLS, start=1)}
_FOLDED: dict[str, str] = {s.lower(): s for s in SYMBOLS}


def _unknown(symbol: object, position: int | None = None) -> ValueError:
    where = "" if position is None else f" at position {position}"
    msg = f"unknown element symbol {symbol!r}{where}"
    if isinstance(symbol, str):
        match = _FOLDED.get(symbol.strip().lower())
        if match is not None:
            msg += f"; did you mean {match!r}? (symbols are case-sensitive)"
    return ValueError(msg)


def atomic_number(symbol: str) -> int:
    """Atomic number of a case-exact element symbol (``"Na"``, not ``"NA"`` or ``"na"``).

    Raises ``ValueError`` naming the symbol, with a suggestion when it matches a real symbol
    up to case.
    """
    z = _Z_OF.get(symbol) if isinstance(symbol, str) else None
    if z is None:
        raise _unknown(symbol)
    return z


def atomic_numbers(symbols: Iterable[str]) -> np.ndarray:
    """Atomic numbers (int32 array) of a sequence of case-exact element symbols.

    A bare string is rejected: pass ``["C", "O"]``, not ``"CO"``. Raises ``ValueError`` naming
    the first unknown symbol and its position in the sequence.
    """
    if isinstance(symbols, str):
        raise ValueError(
            f"atomic_numbers expects a sequence of symbols, not the string {symbols!r}"
        )
    out = []
    for i, s in enumerate(symbols):
        z = _Z_OF.get(s) if isinstance(s, str) else None
        if z is None:
            raise _unknown(s, i)
        out.append(z)
    return np.array(out, dtype=np.int32)
