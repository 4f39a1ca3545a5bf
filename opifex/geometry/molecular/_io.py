"""XYZ and extended XYZ files, and conversion to and from ASE `Atoms`.

Files are untrusted input: the parser uses no `eval`, checks every token, and rejects a
malformed file with one `ValueError` whose message starts with ``"{name}:{line}: "`` (1-based
line numbers) and says what was expected.  Writes are atomic (temp file + `os.replace`).

Extended XYZ (the form ASE's writer produces and its reader accepts): the comment line is
read as ``key=value`` entries when it consists of nothing else and has at least one ``=``.
Values are bare words or delimited by double or single quotes, braces or brackets
(``Lattice="..."``, ``Lattice={...}``; a backslash takes the next character literally), and
list items may be separated by spaces or commas; a bare key (an identifier with no ``=``)
is a flag and reads as True.  A line of words without any ``=`` is a plain comment.

- ``Lattice`` (9 floats, rows = lattice vectors a_1 a_2 a_3) and ``pbc`` (1 or 3 of T/F;
  default T T T when a Lattice is given, as in ASE) give the cell:
  ``PeriodicCell(lattice, pbc)`` when any axis is periodic (a slab ``pbc="T T F"`` keeps its
  flags), None when none is (``pbc="F F F"``, a molecule in a box).  A periodic pbc without
  a Lattice is an error.
- ``info["pbc"]`` is the file's flags as a tuple of 3 bools whenever the header has a
  Lattice or a pbc (equal to ``cell.pbc`` when there is a cell), and absent otherwise.
- ``info["lattice"]`` is the (3, 3) float64 Lattice of an open system (Lattice with pbc all
  F, cell None), so that `write_xyz` writes it back; absent when there is a cell (the
  lattice is then ``cell.lattice_vectors``).
- ``Properties`` describes the per-atom columns (types S, R, I, L).  Extra columns are
  returned as numpy arrays in ``info["arrays"]``; an R:1 column ``initial_charges`` (what
  ASE writes for `Atoms.get_initial_charges`), else ``charge`` (ASE's name for a
  calculator's charges), else ``charges`` becomes `MolecularGeometry.charges`, the others
  stay in ``info["arrays"]``.  `write_xyz` writes the charges as ``initial_charges``.
- Other values are parsed as bool (T/F), int or float when they look like one, a delimited
  list of 2+ numbers or bools becomes a 1-D numpy array, anything else (ASE's ``_JSON ...``
  values included, which are never evaluated) stays a string.
- ASE's ``vec_cell`` form (lines ``VEC1 x y z`` ... after the atoms) is read when it gives
  all three vectors (a fully periodic cell).

Positions are float64 only when JAX x64 is enabled (otherwise they are stored in the default
float32).
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from ._cell import PeriodicCell
from ._elements import SYMBOLS, atomic_number
from ._molecule import MolecularGeometry

__all__ = ["from_ase", "read_xyz", "read_xyz_frames", "read_xyz_text", "to_ase", "write_xyz"]

Frame = tuple[MolecularGeometry, "PeriodicCell | None", dict]

_COUNT = re.compile(r"\d{1,12}", re.ASCII)
_INT = re.compile(r"[+-]?\d{1,4000}", re.ASCII)
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.ASCII | re.IGNORECASE)
_KEY = r'[^\s="]+'  # what write_xyz writes as a key
_HEADER_KEY = re.compile(r"[^\s=\"'{}\[\]\\]+")  # what the reader takes as an unquoted key
_SPACE = re.compile(r"\s*")
_NONSPACE = re.compile(r"\S+")
_TRUE, _FALSE = ("T", "True", "true", "TRUE"), ("F", "False", "false", "FALSE")
# ASE reads an "initial_charges" column as Atoms.get_initial_charges() and writes the charges
# a calculator computed as "charge" (its name for the "charges" result); we write the first
# and read any, preferring the input charges when a file has both
_CHARGE_NAMES = ("initial_charges", "charge", "charges")
_I64 = 2**63


class _Fail(Exception):
    """Internal: a message without its location, turned into ValueError by the caller."""


def _float(tok: str, what: str) -> float:
    if _FLOAT.fullmatch(tok):
        value = float(tok)
        if np.isfinite(value):
            return value
    elif not _NONFINITE.fullmatch(tok):
        raise _Fail(f"expected {what} as a real number, got {tok!r}")
    raise _Fail(f"expected {what} as a finite real number, got {tok!r}")


def _int(tok: str, what: str) -> int:
    if not _INT.fullmatch(tok) or not -_I64 <= int(tok) < _I64:
        raise _Fail(f"expected {what} as a 64-bit integer, got {tok!r}")
    return int(tok)


def _bool(tok: str, what: str) -> bool:
    if tok in _TRUE or tok in _FALSE:
        return tok in _TRUE
    raise _Fail(f"expected {what} as a logical T or F, got {tok!r}")


def _symbol(tok: str) -> str:
    if _COUNT.fullmatch(tok) and 1 <= int(tok) <= len(SYMBOLS):
        return SYMBOLS[int(tok) - 1]  # an atomic number in the species column
    try:
        atomic_number(tok)
    except ValueError as e:
        raise _Fail(f"expected an element symbol in the species column: {e}") from None
    return tok


_OPEN_CLOSE = {'"': '"', "'": "'", "{": "}", "[": "]"}
_SPECIAL = set("=\"'{}[]\\")
_BARE_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*", re.ASCII)


def _delimited(text: str, pos: int) -> tuple[str, int] | None:
    """The value delimited at text[pos] ('"', "'", '{' or '['), and the position after it.

    A backslash takes the next character literally (``\\"``, ``\\\\``), as ASE reads it;
    there is no nesting.  None when the closing delimiter is missing.
    """
    close, out, i = _OPEN_CLOSE[text[pos]], [], pos + 1
    while i < len(text):
        c = text[i]
        if c == "\\" and i + 1 < len(text):
            out.append(text[i + 1])
            i += 2
        elif c == close:
            return "".join(out), i + 1
        else:
            out.append(c)
            i += 1
    return None


def _split_entries(comment: str) -> list[tuple[str, str | None, bool]] | None:
    """The header's entries (key, value or None for a bare key, delimited), or None when the
    line is not made only of such entries.

    Grammar (what ASE's writer produces and its reader accepts, minus its oddities):
    ``key=value`` with optional spaces around ``=``; a value is a run of non-space
    characters or is delimited by double or single quotes, braces or brackets; a key is a
    run of characters other than spaces, ``=``, quotes, braces and brackets, or a quoted
    string; a bare key (no ``=``) must look like an identifier and means True.  Anything
    else (a delimiter glued to more text, an ``=`` with no value) makes the line prose.
    """
    text, pos, entries = comment.strip(), 0, []
    while pos < len(text):
        if text[pos] in "\"'":  # a quoted key (ASE quotes keys that contain spaces)
            got = _delimited(text, pos)
            if got is None or not got[0]:
                return None
            key, pos = got
        else:
            m = _HEADER_KEY.match(text, pos)
            if m is None:
                return None
            key, pos = m.group(), m.end()
        after = _SPACE.match(text, pos).end()
        if after < len(text) and text[after] == "=":
            pos = _SPACE.match(text, after + 1).end()
            if pos >= len(text):
                return None
            if text[pos] in _OPEN_CLOSE:
                got = _delimited(text, pos)
                if got is None:
                    return None
                (value, pos), delimited = got, True
            else:
                m = _NONSPACE.match(text, pos)
                if any(c in _SPECIAL - {"="} for c in m.group()):
                    return None
                value, pos, delimited = m.group(), m.end(), False
            if pos < len(text) and not text[pos].isspace():
                return None  # a closing delimiter glued to more text
        else:
            if not _BARE_KEY.fullmatch(key):
                return None
            value, delimited, pos = None, False, after
        entries.append((key, value, delimited))
        pos = _SPACE.match(text, pos).end()
    return entries


def _tokens(value: str) -> list[str]:
    # ASE separates the items of a list value by spaces and/or commas ("1, 2, 3")
    return [t for t in re.split(r"[\s,]+", value) if t]


def _info_value(value: str | None, delimited: bool) -> Any:
    if value is None:
        return True  # a bare key is a flag (ASE reads it as True)
    if not delimited:
        for parse in (_bool, _int, _float):
            try:
                return parse(value, "")
            except _Fail:
                pass
        return value
    toks = _tokens(value)
    if len(toks) >= 2:
        for parse, dtype in ((_bool, bool), (_int, np.int64), (_float, np.float64)):
            try:
                return np.array([parse(t, "") for t in toks], dtype=dtype)
            except _Fail:
                pass
    return value


def _properties(spec: str) -> list[tuple[str, str, int]]:
    fields = spec.split(":")
    if len(fields) % 3 or not spec:
        raise _Fail(f"expected Properties as name:type:ncols triples, got {spec!r}")
    props = []
    for name, kind, ncols in zip(fields[::3], fields[1::3], fields[2::3], strict=True):
        if not name or kind not in "SRIL" or len(kind) != 1:
            raise _Fail(f"expected Properties types S, R, I or L with a name, got {spec!r}")
        if not _COUNT.fullmatch(ncols) or not 1 <= int(ncols) <= 10**6:
            raise _Fail(f"expected a positive column count in Properties, got {ncols!r}")
        if name in (p[0] for p in props):
            raise _Fail(f"Properties names the column {name!r} twice")
        props.append((name, kind, int(ncols)))
    if ("species", "S", 1) not in props or ("pos", "R", 3) not in props:
        raise _Fail(f"expected Properties to contain species:S:1 and pos:R:3, got {spec!r}")
    return props


def _pbc(value: str | None) -> tuple[bool, ...]:
    if value is None:
        return (True, True, True)  # a bare "pbc" is True, as in ASE
    toks = _tokens(value)
    if len(toks) not in (1, 3):
        raise _Fail(f"expected pbc as 1 or 3 logicals (T/F), got {value!r}")
    flags = tuple(_bool(t, "each pbc flag") for t in toks)
    return flags * 3 if len(flags) == 1 else flags


def _header(comment: str) -> tuple[dict, np.ndarray | None, tuple | None, list | None]:
    """Parse a comment line: (info, lattice or None, pbc or None, properties or None for
    plain XYZ)."""
    entries = _split_entries(comment)
    if not entries or all(value is None for _, value, _ in entries):
        # prose, or only bare words ("water dimer"): a plain comment
        if re.search(r"(?:^|\s)(?:Lattice|Properties|pbc)\s*=", comment):
            raise _Fail("expected an extended XYZ header of key=value pairs (check the quotes)")
        return {"comment": comment.strip()}, None, None, None
    info: dict[str, Any] = {}
    lattice, props, pbc, seen = None, "species:S:1:pos:R:3", None, set()
    for key, value, delimited in entries:
        if key in seen:
            raise _Fail(f"the key {key!r} appears twice in the header")
        seen.add(key)
        if key in ("Lattice", "Properties") and value is None:
            raise _Fail(f"expected {key}=... with a value, got the bare key {key!r}")
        if key == "Lattice":
            toks = _tokens(value)
            if len(toks) != 9:
                raise _Fail(f"expected Lattice as 9 real numbers, got {len(toks)} values")
            lattice = np.array([_float(t, "a Lattice entry") for t in toks]).reshape(3, 3)
        elif key == "Properties":
            props = value
        elif key == "pbc":
            pbc = _pbc(value)
        else:
            info[key] = _info_value(value, delimited)
    if lattice is None and pbc is not None and any(pbc):
        axes = " ".join("T" if p else "F" for p in pbc)
        raise _Fail(
            f'pbc is periodic but the header has no Lattice (pbc="{axes}"): a periodic axis '
            f'needs its lattice vector; give Lattice="ax ay az bx by bz cx cy cz" or pbc="F F F"'
        )
    if lattice is not None or pbc is not None:
        pbc = pbc if pbc is not None else (True, True, True)  # ASE's default with a Lattice
        info["pbc"] = pbc
    return info, lattice, pbc, _properties(props)


def _cell(lattice: np.ndarray | None, pbc: tuple | None, info: dict) -> PeriodicCell | None:
    """The frame's cell (None for an open system); an open system's Lattice goes to info."""
    if lattice is None:
        return None
    if not any(pbc):
        if "lattice" in info:
            raise _Fail(
                "the header has both a Lattice (of an open system, pbc all F, returned as "
                "info['lattice']) and a key named 'lattice'; rename the key"
            )
        info["lattice"] = lattice
        return None
    for k in range(3):
        if not pbc[k] and not np.any(lattice[k]):
            raise _Fail(
                f"Lattice vector {k + 1} is zero along the open axis {k + 1} (pbc F): a "
                "PeriodicCell needs 3 independent vectors, give that axis its length (the "
                "vacuum), e.g. with ASE's atoms.center(vacuum=..., axis=...)"
            )
    try:
        return PeriodicCell(lattice, pbc)
    except ValueError as e:
        raise _Fail(f"bad Lattice: {e}") from None


_VEC = re.compile(r"VEC(\d)")


_PLAIN = [("species", "S", 1), ("pos", "R", 3)]
_CONVERT = {"R": (_float, np.float64), "I": (_int, np.int64), "L": (_bool, bool), "S": (None, str)}


def _parse_frame(lines: list[str], start: int, name: str) -> tuple[Frame, int]:
    line = start + 1  # 1-based number of the line being parsed, for errors

    def fail(msg: str):
        raise ValueError(f"{name}:{line}: {msg}") from None

    tok = lines[start].strip()
    if not _COUNT.fullmatch(tok) or int(tok) == 0:
        fail(f"expected the number of atoms (a positive integer), got {tok!r}")
    n = int(tok)
    if start + 1 >= len(lines):
        fail(f"expected a comment line after the atom count {n}, but the file ends")
    have = len(lines) - start - 2
    if have < n:
        line = len(lines)
        fail(f"expected {n} atom lines after line {start + 2}, but the file ends after {have}")
    line = start + 2
    try:
        info, lattice, pbc, props = _header(lines[start + 1])
    except _Fail as e:
        fail(str(e))
    layout = "symbol x y z" if props is None else None
    props = props or _PLAIN
    layout = layout or "Properties=" + ":".join(f"{a}:{b}:{c}" for a, b, c in props)
    ncols = sum(p[2] for p in props)
    symbols: list[str] = []
    columns: dict[str, list] = {p[0]: [] for p in props if p[0] != "species"}
    for line in range(start + 3, start + 3 + n):
        toks = lines[line - 1].split()
        if len(toks) != ncols:
            fail(f"expected {ncols} columns ({layout}), got {len(toks)}")
        col = 0
        try:
            for pname, kind, k in props:
                vals, col = toks[col : col + k], col + k
                if pname == "species":
                    symbols.append(_symbol(vals[0]))
                elif kind == "S":
                    columns[pname].append(vals)
                else:
                    columns[pname].append([_CONVERT[kind][0](v, repr(pname)) for v in vals])
        except _Fail as e:
            fail(str(e))
    arrays = {}
    for pname, kind, k in props:
        if pname != "species":
            arr = np.array(columns[pname], dtype=_CONVERT[kind][1])
            arrays[pname] = arr[:, 0] if k == 1 else arr
    positions, charges = arrays.pop("pos"), None
    kinds = {pname: (kind, k) for pname, kind, k in props}
    for pname in _CHARGE_NAMES:  # in order of preference
        if charges is None and kinds.get(pname) == ("R", 1):
            charges = jnp.asarray(arrays.pop(pname))
    if arrays:
        info["arrays"] = arrays
    end = start + 2 + n
    vectors = []  # ASE's vec_cell form: lines "VEC1 x y z" ... after the atoms
    while end < len(lines) and _VEC.fullmatch((lines[end].split() or [""])[0]):
        line = end + 1
        toks = lines[end].split()
        if len(vectors) == 3:
            fail(f"expected at most 3 cell vector lines VEC1 VEC2 VEC3, got {toks[0]!r}")
        if toks[0] != f"VEC{len(vectors) + 1}" or len(toks) != 4:
            fail(f"expected the cell vector line 'VEC{len(vectors) + 1} x y z', got {toks!r}")
        try:
            vectors.append([_float(t, f"a {toks[0]} component") for t in toks[1:]])
        except _Fail as e:
            fail(str(e))
        end += 1
    if vectors:
        if lattice is not None:
            fail("the frame gives its cell twice, as Lattice= and as VEC lines")
        if len(vectors) != 3:
            fail(
                f"expected 3 cell vector lines VEC1 VEC2 VEC3, got {len(vectors)}: a cell with "
                "open axes needs all 3 vectors, write it as Lattice=... pbc=... in the header"
            )
        lattice, pbc = np.asarray(vectors), (True, True, True)
        info["pbc"] = pbc
    line = start + 3 + n if vectors else start + 2  # where the cell was given
    try:
        cell = _cell(lattice, pbc, info)
    except _Fail as e:
        fail(str(e))
    line = start + 2
    try:
        mol = MolecularGeometry(tuple(symbols), jnp.asarray(positions), charges)
    except ValueError as e:
        fail(str(e))
    return (mol, cell, info), end


def _parse(text: str, name: str) -> list[Frame]:
    lines = text.replace("\r\n", "\n").split("\n")
    if lines[-1] == "":
        lines.pop()
    frames, i = [], 0
    while i < len(lines):
        if not lines[i].strip() and all(not rest.strip() for rest in lines[i:]):
            break  # trailing blank lines
        frame, i = _parse_frame(lines, i, name)
        frames.append(frame)
    if not frames:
        raise ValueError(f"{name}:1: expected the number of atoms on line 1, the file is empty")
    return frames


def _load(path_or_text: str | os.PathLike) -> tuple[str, str]:
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        return path_or_text, "<string>"
    name = os.fspath(path_or_text)
    data = Path(name).read_bytes()
    try:
        return data.decode("utf-8-sig"), name
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ValueError(
            f"{name}:{line}: expected UTF-8 text, got the byte {data[e.start]:#04x}"
        ) from None


def read_xyz_text(text: str, name: str = "<string>", *, index: int = 0) -> Frame:
    """Frame `index` of XYZ / extended XYZ `text`: (molecule, cell or None, info).

    `name` is used in error messages in place of a file name.
    """
    frames = _parse(text, name)
    if not -len(frames) <= index < len(frames):
        raise IndexError(f"{name}: frame index {index} is out of range for {len(frames)} frames")
    return frames[index]


def read_xyz(path_or_text: str | os.PathLike, *, index: int = 0) -> Frame:
    """Frame `index` (negative counts from the end) of an XYZ / extended XYZ file.

    Returns (molecule, cell or None, info).  A `str` containing a newline is taken as the file
    contents rather than a path.  Every frame is validated, not only the one returned.
    """
    text, name = _load(path_or_text)
    return read_xyz_text(text, name, index=index)


def read_xyz_frames(path_or_text: str | os.PathLike) -> list[Frame]:
    """All frames of an XYZ / extended XYZ file, each (molecule, cell or None, info)."""
    return _parse(*_load(path_or_text))


# ------------------------------------------------------------------------------- writing


def _fmt(x: Any) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "T" if x else "F"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            raise ValueError(f"cannot write the non-finite value {x!r} to an XYZ file")
        return repr(float(x))  # shortest string that round-trips float64 exactly
    raise ValueError(f"cannot write a value of type {type(x).__name__} to an XYZ file")


def _info_str(key: str, value: Any) -> str:
    if not re.fullmatch(_KEY, key) or key in ("Lattice", "Properties", "pbc", "arrays"):
        raise ValueError(f"info key {key!r} is reserved or not a valid extended XYZ key")
    if isinstance(value, str):
        if "\n" in value or "\r" in value:
            raise ValueError(f"info[{key!r}] contains a line break")
        return key + '="' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    arr = np.asarray(value)
    if arr.ndim == 1 and arr.size >= 2 and arr.dtype.kind in "biuf":
        return f'{key}="{" ".join(_fmt(v) for v in arr)}"'
    if arr.ndim == 0 and arr.dtype.kind in "biuf":
        return f"{key}={_fmt(arr.item())}"
    raise ValueError(f"info[{key!r}] must be a str, bool, int, float or 1-D array of 2+ numbers")


def _columns(name: str, value: Any, n: int) -> tuple[str, np.ndarray]:
    arr = np.asarray(value)
    arr = arr[:, None] if arr.ndim == 1 else arr
    kind = {"b": "L", "i": "I", "u": "I", "f": "R", "U": "S"}.get(arr.dtype.kind)
    if not re.fullmatch(r"[^\s=\":]+", name) or name in ("species", "pos"):
        raise ValueError(f"array name {name!r} is reserved or not a valid Properties name")
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] == 0 or kind is None:
        raise ValueError(
            f"arrays[{name!r}] must be a bool, int, float or str array of shape ({n},) or "
            f"({n}, k), got dtype {arr.dtype} and shape {arr.shape}"
        )
    if kind == "S" and any(not s or s.split() != [s] for s in arr.ravel()):
        raise ValueError(f"arrays[{name!r}] strings must be non-empty and without whitespace")
    return f"{name}:{kind}:{arr.shape[1]}", arr


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: str | os.PathLike, data: bytes) -> None:
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if os.path.exists(path):  # keep the permissions of the file being replaced
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)
        else:  # mkstemp makes 0o600; give a new file the usual 0o666 & ~umask
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _flags(pbc: Any, what: str) -> tuple[bool, bool, bool]:
    arr = np.asarray(pbc)
    if arr.dtype != bool or arr.shape not in ((), (3,)):
        raise ValueError(f"{what} must be a bool or 3 bools, got {pbc!r}")
    return tuple(bool(p) for p in np.broadcast_to(arr, (3,)))


def _frame_cell(
    cell: PeriodicCell | None, info: dict
) -> tuple[np.ndarray | None, tuple[bool, bool, bool] | None]:
    """(Lattice to write or None, pbc to write or None); pops info's "pbc" and "lattice"."""
    pbc = info.pop("pbc", None)
    lattice = info.pop("lattice", None)
    pbc = None if pbc is None else _flags(pbc, "info['pbc']")
    if lattice is not None:
        lattice = np.asarray(lattice)
        if lattice.shape != (3, 3) or lattice.dtype.kind not in "iuf":
            raise ValueError(
                f"info['lattice'] must be a (3, 3) array of numbers (rows = lattice vectors), "
                f"got dtype {lattice.dtype} and shape {lattice.shape}"
            )
        lattice = lattice.astype(np.float64)
    if cell is None:
        if pbc is not None and any(pbc):
            raise ValueError(
                f"info['pbc'] = {pbc} is periodic but no cell was given: pass "
                "cell=PeriodicCell(lattice, pbc), or set info['pbc'] to all False"
            )
        # an open system: a Lattice read from the file (its box) goes back with pbc all F
        return lattice, (False,) * 3 if lattice is not None else pbc
    lat = np.asarray(cell.lattice_vectors, np.float64)
    if lat.shape != (3, 3):
        raise ValueError(f"XYZ files need a 3D cell, got lattice shape {lat.shape}")
    if pbc is not None and pbc != tuple(cell.pbc):
        raise ValueError(
            f"info['pbc'] = {pbc} disagrees with cell.pbc = {tuple(cell.pbc)}; the cell's pbc "
            "is written, drop info['pbc'] (or make the two agree)"
        )
    if lattice is not None and not np.array_equal(lattice, lat):
        raise ValueError(
            "info['lattice'] (the box of an open system) disagrees with the cell given; the "
            "cell's lattice is written, drop info['lattice']"
        )
    return lat, tuple(cell.pbc)


def write_xyz(
    path: str | os.PathLike,
    molecule: MolecularGeometry,
    *,
    cell: PeriodicCell | None = None,
    info: dict | None = None,
    arrays: dict | None = None,
    append: bool = False,
) -> None:
    """Write one frame to `path`, atomically (temp file in the same folder + `os.replace`).

    Plain XYZ when there is no cell, no charges, no arrays and `info` holds at most
    ``"comment"``; extended XYZ otherwise.  `info` may be an info dict returned by `read_xyz`:
    its ``"arrays"`` become columns, and for an open system (``cell=None``) its ``"lattice"``
    and ``"pbc"`` (all False) are written back as ``Lattice=... pbc="F F F"``.  With a cell,
    the cell's lattice and ``cell.pbc`` are written (an ``info["pbc"]`` that disagrees is an
    error).  `molecule.charges` are written as an ``initial_charges`` column (ASE's name for
    them).  Floats are written with `repr`, so a float64 write -> read round trip is exact.
    `append=True` adds a frame to an existing file.
    """
    info = dict(info or {})
    arrays = {**info.pop("arrays", {}), **(arrays or {})}
    lattice, pbc = _frame_cell(cell, info)
    n = molecule.n_atoms
    pos = np.asarray(molecule.positions)
    extended = bool(
        lattice is not None
        or pbc is not None
        or molecule.charges is not None
        or arrays
        or set(info) - {"comment"}
    )
    if extended:
        header, props, cols = [], ["species:S:1", "pos:R:3"], []
        if lattice is not None:
            header.append(f'Lattice="{" ".join(_fmt(v) for v in lattice.ravel())}"')
        if molecule.charges is not None:
            if "initial_charges" in arrays:
                raise ValueError(
                    "both molecule.charges and an 'initial_charges' column in arrays were "
                    "given (molecule.charges is written as initial_charges)"
                )
            arrays = {"initial_charges": np.asarray(molecule.charges), **arrays}
        for key, value in arrays.items():
            prop, arr = _columns(key, value, n)
            props.append(prop)
            cols.append(arr)
        header.append("Properties=" + ":".join(props))
        header.extend(_info_str(k, v) for k, v in info.items())
        if pbc is not None:
            header.append(f'pbc="{" ".join(_fmt(p) for p in pbc)}"')
        comment = " ".join(header)
    else:
        comment, cols = str(info.get("comment", "")), []
        if "\n" in comment or "\r" in comment:
            raise ValueError("info['comment'] contains a line break")
    out = [str(n), comment]
    for i, symbol in enumerate(molecule.atomic_symbols):
        row = [symbol, *(_fmt(x) for x in pos[i])]
        for arr in cols:
            row.extend(str(v) if arr.dtype.kind == "U" else _fmt(v) for v in arr[i])
        out.append(" ".join(row))
    data = ("\n".join(out) + "\n").encode("utf-8")
    if append and os.path.exists(path):
        old = Path(path).read_bytes()
        data = old + (b"\n" if old and not old.endswith(b"\n") else b"") + data
    _atomic_write(path, data)


# ----------------------------------------------------------------------------------- ASE


def _ase():
    try:
        import ase
    except ImportError as e:
        msg = "ASE conversion needs ase: pip install ase (or opifex's 'reference' extra)"
        raise ImportError(msg) from e
    return ase


def to_ase(molecule: MolecularGeometry, cell: PeriodicCell | None = None):
    """An `ase.Atoms` with the molecule's symbols, positions, initial charges, and the cell's
    lattice and `pbc` (no cell and pbc all False for ``cell=None``)."""
    ase = _ase()
    lattice, pbc = None, False
    if cell is not None:
        lattice = np.asarray(cell.lattice_vectors, np.float64)
        if lattice.shape != (3, 3):
            raise ValueError(f"ASE needs a 3D cell, got lattice shape {lattice.shape}")
        pbc = list(cell.pbc)
    charges = None if molecule.charges is None else np.asarray(molecule.charges, np.float64)
    return ase.Atoms(
        symbols=list(molecule.atomic_symbols),
        positions=np.asarray(molecule.positions, np.float64),
        charges=charges,
        cell=lattice,
        pbc=pbc,
    )


def from_ase(atoms) -> tuple[MolecularGeometry, PeriodicCell | None]:
    """(molecule, cell or None) from an `ase.Atoms`.

    The cell is ``PeriodicCell(atoms.cell, atoms.pbc)`` when any axis is periodic (a slab,
    ``pbc=(True, True, False)``, keeps its flags) and None when ``atoms.pbc`` is all False
    (the box of an open system is dropped).  Raises ValueError when a periodic axis has a
    zero cell vector, or when the cell is singular (a slab needs its vacuum length along
    the open axis).
    """
    _ase()
    pbc = tuple(bool(p) for p in np.asarray(atoms.pbc, bool))
    charges = None
    if atoms.has("initial_charges"):
        charges = jnp.asarray(atoms.get_initial_charges())
    mol = MolecularGeometry(
        tuple(atoms.get_chemical_symbols()), jnp.asarray(atoms.get_positions()), charges
    )
    if not any(pbc):
        return mol, None
    lattice = np.asarray(atoms.cell, np.float64)
    zero = [k + 1 for k in range(3) if not np.any(lattice[k])]
    flags = " ".join("T" if p else "F" for p in pbc)
    if any(pbc[k - 1] for k in zero):
        raise ValueError(
            f"atoms.pbc is {flags} but the cell vector(s) {zero} of a periodic axis are zero "
            "(atoms.cell has no length there): set atoms.cell, or atoms.pbc = False for an "
            "open system"
        )
    if zero:
        raise ValueError(
            f"atoms.cell vector(s) {zero} are zero along the open axes (atoms.pbc is "
            f"{flags}): a PeriodicCell needs 3 independent vectors, give the open axes a "
            "length, e.g. atoms.center(vacuum=..., axis=...)"
        )
    try:
        return mol, PeriodicCell(jnp.asarray(lattice), pbc)
    except ValueError as e:
        raise ValueError(f"from_ase: atoms.cell (pbc {flags}) is not a usable cell: {e}") from None
