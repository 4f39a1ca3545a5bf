"""Model and config files are untrusted input: alias bombs, recursive aliases and deep
nesting get one clear error, fast (issue 18, group 4)."""

import time

import pytest

from fitting._cli_io import MAX_DEPTH, CliError, read_config

yaml = pytest.importorskip("yaml")


def _bomb(levels=9):
    lines = ['a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for i in range(1, levels):
        prev, name = chr(96 + i), chr(97 + i)
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("bomb.yaml", _bomb(), r"bomb.yaml:2: invalid YAML: aliases \(\*a\) are not accepted"),
        ("loop.yaml", "a: &a [*a]\n", "aliases"),
        ("deep.json", "[" * 100_000 + "]" * 100_000, "nested deeper than Python can parse"),
        ("deep.yaml", "a: " + "[" * 20_000 + "]" * 20_000 + "\n", "nested deeper"),
        ("nest.json", '{"a": ' * (MAX_DEPTH + 5) + "1" + "}" * (MAX_DEPTH + 5), "64 levels"),
        ("wide.json", "{" + ", ".join(f'"k{i}": [1, 2]' for i in range(40_000)) + "}", "values"),
    ],
)
def test_hostile_configs_fail_fast_with_one_message(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(CliError, match=message):
        read_config(path, "model file")
    assert time.perf_counter() - t0 < 60.0  # a hang guard (the bomb used to run for minutes)


def test_ordinary_configs_still_load(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("a:\n  shape: circle\n  center: [0, 0]\n  radius: 1.0\n")
    assert read_config(path, "model file") == {
        "a": {"shape": "circle", "center": [0, 0], "radius": 1.0}
    }


def test_npy_header_promising_more_than_the_file_holds(tmp_path):
    import struct

    import numpy as np

    from fitting._cli_io import read_points

    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (10000000000000, 2), }"
    header = header + " " * (118 - len(header)) + "\n"
    (tmp_path / "huge.npy").write_bytes(
        b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + b"\0" * 64
    )
    with pytest.raises(CliError, match=r"huge.npy: the .npy header promises shape"):
        read_points(tmp_path / "huge.npy")
    np.save(tmp_path / "ok.npy", np.ones((5, 2)))
    (tmp_path / "cut.npy").write_bytes((tmp_path / "ok.npy").read_bytes()[:-8])
    with pytest.raises(CliError, match="truncated"):
        read_points(tmp_path / "cut.npy")
    np.testing.assert_array_equal(read_points(tmp_path / "ok.npy"), np.ones((5, 2)))
