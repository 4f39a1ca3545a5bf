"""The built-in element table: shape, known values, lookups and (optionally) agreement with ASE."""

from __future__ import annotations

import numpy as np
import pytest

from opifex.geometry.molecular._elements import (
    ANGSTROM_TO_BOHR,
    ATOMIC_MASSES,
    COVALENT_RADII,
    SYMBOLS,
    VDW_RADII,
    atomic_number,
    atomic_numbers,
)

COLUMNS = {"ATOMIC_MASSES": ATOMIC_MASSES, "COVALENT_RADII": COVALENT_RADII, "VDW_RADII": VDW_RADII}

# Elements without an IUPAC standard atomic weight (their mass is a mass number).
NO_STANDARD_WEIGHT = {43, 61, *range(84, 90), *range(93, 119)}


def test_symbols_cover_the_periodic_table():
    assert len(SYMBOLS) == 118
    assert len(set(SYMBOLS)) == 118
    assert SYMBOLS[:10] == ("H", "He", "Li", "Be", "B", "C", "N", "O", "F", "Ne")
    assert SYMBOLS[-1] == "Og"
    for s in SYMBOLS:
        assert len(s) in (1, 2) and s[0].isupper() and s[1:] == s[1:].lower()


@pytest.mark.parametrize("name", sorted(COLUMNS))
def test_columns_are_finite_positive_float64(name):
    col = COLUMNS[name]
    assert isinstance(col, np.ndarray)
    assert col.dtype == np.float64
    assert col.shape == (118,)
    assert np.all(np.isfinite(col))
    assert np.all(col > 0)


@pytest.mark.parametrize(
    ("symbol", "z"), [("H", 1), ("He", 2), ("C", 6), ("O", 8), ("Fe", 26), ("U", 92), ("Og", 118)]
)
def test_atomic_number_known(symbol, z):
    assert atomic_number(symbol) == z
    assert SYMBOLS[z - 1] == symbol


def test_atomic_number_roundtrip():
    for z, s in enumerate(SYMBOLS, start=1):
        assert atomic_number(s) == z


@pytest.mark.parametrize(
    ("symbol", "mass"),
    [("H", 1.008), ("C", 12.011), ("N", 14.007), ("O", 15.999), ("Fe", 55.845), ("U", 238.02891)],
)
def test_known_masses(symbol, mass):
    assert ATOMIC_MASSES[atomic_number(symbol) - 1] == pytest.approx(mass, abs=1e-9)


@pytest.mark.parametrize(("symbol", "r"), [("H", 0.31), ("C", 0.76), ("O", 0.66), ("Cm", 1.69)])
def test_known_covalent_radii(symbol, r):
    assert COVALENT_RADII[atomic_number(symbol) - 1] == pytest.approx(r, abs=1e-12)


def test_covalent_fallback_beyond_curium():
    np.testing.assert_array_equal(COVALENT_RADII[96:], 1.69)


@pytest.mark.parametrize(("symbol", "r"), [("H", 1.20), ("C", 1.70), ("N", 1.55), ("O", 1.52)])
def test_known_vdw_radii(symbol, r):
    assert VDW_RADII[atomic_number(symbol) - 1] == pytest.approx(r, abs=1e-12)


def test_mass_inversions_are_exactly_the_known_ones():
    # Among standard atomic weights: Ar/K, Co/Ni, Te/I, Th/Pa.
    std = np.array([z for z in range(1, 119) if z not in NO_STANDARD_WEIGHT])
    m = ATOMIC_MASSES[std - 1]
    drops = {(SYMBOLS[std[i] - 1], SYMBOLS[std[i + 1] - 1]) for i in np.flatnonzero(np.diff(m) < 0)}
    assert drops == {("Ar", "K"), ("Co", "Ni"), ("Te", "I"), ("Th", "Pa")}
    # Over the whole table (mass numbers included) three more appear: U/Np, Pu/Am, Bh/Hs;
    # Cm/Bk (247) and Ts/Og (294) are ties.
    d = np.diff(ATOMIC_MASSES)
    drops_all = {(SYMBOLS[i], SYMBOLS[i + 1]) for i in np.flatnonzero(d < 0)}
    assert drops_all == {
        ("Ar", "K"), ("Co", "Ni"), ("Te", "I"), ("Th", "Pa"), ("U", "Np"), ("Pu", "Am"),
        ("Bh", "Hs"),
    }  # fmt: skip
    ties = {(SYMBOLS[i], SYMBOLS[i + 1]) for i in np.flatnonzero(d == 0)}
    assert ties == {("Cm", "Bk"), ("Ts", "Og")}


def test_mass_numbers_are_integers_where_no_standard_weight():
    for z in NO_STANDARD_WEIGHT:
        assert ATOMIC_MASSES[z - 1] == round(ATOMIC_MASSES[z - 1])


def test_angstrom_to_bohr():
    assert ANGSTROM_TO_BOHR == pytest.approx(1.0 / 0.529177210903, rel=1e-15)  # CODATA 2018


def test_atomic_numbers_vectorised():
    z = atomic_numbers(["O", "H", "H", "Fe", "Og"])
    assert z.dtype == np.int32
    np.testing.assert_array_equal(z, [8, 1, 1, 26, 118])
    assert atomic_numbers(("C",)).shape == (1,)
    assert atomic_numbers([]).shape == (0,)
    np.testing.assert_array_equal(atomic_numbers(SYMBOLS), np.arange(1, 119))


@pytest.mark.parametrize(
    ("bad", "pattern"),
    [
        ("Xx", r"unknown element symbol 'Xx'"),
        ("h", r"unknown element symbol 'h'.*did you mean 'H'\?"),
        ("NA", r"unknown element symbol 'NA'.*did you mean 'Na'\?"),
        ("og", r"did you mean 'Og'\?"),
        ("", r"unknown element symbol ''"),
    ],
)
def test_unknown_symbol_errors(bad, pattern):
    with pytest.raises(ValueError, match=pattern):
        atomic_number(bad)
    with pytest.raises(ValueError, match=pattern):
        atomic_numbers(["C", "O", bad])
    with pytest.raises(ValueError, match="position 2"):
        atomic_numbers(["C", "O", bad])


def test_no_suggestion_for_unrelated_symbol():
    with pytest.raises(ValueError) as info:
        atomic_number("Xx")
    assert "did you mean" not in str(info.value)


def test_non_string_symbol_rejected():
    with pytest.raises(ValueError, match="unknown element symbol 6"):
        atomic_number(6)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not the string 'CO'"):
        atomic_numbers("CO")  # type: ignore[arg-type]


def test_columns_are_read_only():
    for col in COLUMNS.values():
        with pytest.raises(ValueError):
            col[0] = 0.0


def test_agrees_with_ase():
    data = pytest.importorskip("ase.data")
    assert tuple(data.chemical_symbols[1:119]) == SYMBOLS
    std = np.array([z for z in range(1, 119) if z not in NO_STANDARD_WEIGHT])
    # ASE carries older IUPAC values (e.g. Yb 173.054 vs 173.045); all within 0.01 u.
    np.testing.assert_allclose(ATOMIC_MASSES[std - 1], data.atomic_masses[std], rtol=0, atol=0.01)
    # Mass numbers of radioactive elements: ASE uses isotope masses (and sometimes another
    # isotope, e.g. Lr 262 vs 266), so only a loose check.
    nostd = np.array(sorted(NO_STANDARD_WEIGHT))
    np.testing.assert_allclose(ATOMIC_MASSES[nostd - 1], data.atomic_masses[nostd], atol=4.5)
    np.testing.assert_allclose(COVALENT_RADII[:96], data.covalent_radii[1:97], rtol=0, atol=1e-12)
    # vdW: equal wherever ASE has a value; ASE's NaNs are exactly our 2.0 Å fallbacks.
    ase_vdw = np.full(118, np.nan)
    n = min(118, len(data.vdw_radii) - 1)
    ase_vdw[:n] = data.vdw_radii[1 : n + 1]
    known = np.isfinite(ase_vdw)
    np.testing.assert_allclose(VDW_RADII[known], ase_vdw[known], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(VDW_RADII[~known], 2.0)
