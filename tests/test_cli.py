"""The `opifex-fit` command line: readers, model files, pipelines, errors and atomic writes.

Pipelines run in-process through `main([...])`; the numbers are checked against truths
(the radii a noisy sample was drawn from, the tabulated LJ13 minimum, numpy arrays written
by hand in each file format).
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fitting import _cli_io, _cli_plot
from fitting.__main__ import main
from fitting._cli_io import CliError, read_config, read_points, write_atomic
from fitting._cli_model import ModelFile
from fitting.energies import LJ_GLOBAL_MINIMA, lj_cluster
from opifex.geometry import Circle, MolecularGeometry, difference
from opifex.geometry.molecular import read_xyz, write_xyz

# the annulus the fit-shape tests sample: outer circle r = 1.5 at (0.2, -0.1), hole r = 0.5
OUTER_C, OUTER_R, HOLE_C, HOLE_R = (0.2, -0.1), 1.5, (0.3, 0.0), 0.5
NOISE, N_POINTS = 1e-3, 1000


def _one_error_line(capsys, *names: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [e for e in err if e.startswith("opifex-fit: error: ")]
    assert len(errors) == 1, err
    for name in names:
        assert name in errors[0], errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    truth = difference(
        Circle(center=jnp.array(OUTER_C), radius=OUTER_R),
        Circle(center=jnp.array(HOLE_C), radius=HOLE_R),
    )
    x = np.asarray(truth.sample_boundary(N_POINTS, jax.random.PRNGKey(0)))
    return x + NOISE * np.random.default_rng(0).standard_normal(x.shape)


MODEL = {
    "op": "difference",
    "a": {"shape": "circle", "center": [0.0, 0.0], "radius": 1.2},
    "b": {"shape": "circle", "center": [0.1, 0.1], "radius": 0.7, "bounds": {"radius": [0.1, 1.0]}},
}


# ---------------------------------------------------------------- readers


def test_readers_match_numpy(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.standard_normal((7, 3))
    np.save(tmp_path / "p.npy", x)
    np.testing.assert_array_equal(read_points(tmp_path / "p.npy"), x)

    # a header naming the columns in another order, extra columns, comments and blank lines
    rows = "\n".join(f"{i},{c:.17g},{a:.17g},{b:.17g}" for i, (a, b, c) in enumerate(x))
    (tmp_path / "h.csv").write_text(f"# exported\nid,z,x,y\n\n{rows}\n")
    np.testing.assert_array_equal(read_points(tmp_path / "h.csv"), x)
    plain = "\n".join(f"{a:.17g}, {b:.17g}" for a, b in x[:, :2])
    (tmp_path / "n.csv").write_text(plain + "\n")
    np.testing.assert_array_equal(read_points(tmp_path / "n.csv"), x[:, :2])

    (tmp_path / "plain.xyz").write_text("\n".join(" ".join(f"{v:.17g}" for v in p) for p in x))
    np.testing.assert_array_equal(read_points(tmp_path / "plain.xyz"), x)
    write_xyz(tmp_path / "mol.xyz", MolecularGeometry(["Ar"] * 7, jnp.asarray(x)))
    np.testing.assert_array_equal(read_points(tmp_path / "mol.xyz"), x)

    # ASCII PLY with a face element after the vertices and an extra property
    head = "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 7\n"
    head += "property double x\nproperty double y\nproperty double z\nproperty uchar red\n"
    head += "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    body = "\n".join(f"{a:.17g} {b:.17g} {c:.17g} 255" for a, b, c in x) + "\n3 0 1 2\n"
    (tmp_path / "a.ply").write_text(head + body)
    np.testing.assert_array_equal(read_points(tmp_path / "a.ply"), x)

    # binary PLY, both byte orders, float32 coordinates after an int property
    for order, name in (("<", "binary_little_endian"), (">", "binary_big_endian")):
        header = (
            f"ply\nformat {name} 1.0\nelement vertex 7\nproperty int id\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n"
        ).encode()
        payload = b"".join(struct.pack(f"{order}i3f", i, *p) for i, p in enumerate(x))
        (tmp_path / f"{name}.ply").write_bytes(header + payload)
        np.testing.assert_array_equal(read_points(tmp_path / f"{name}.ply"), x.astype(np.float32))


@pytest.mark.parametrize(
    ("name", "content", "expected"),
    [
        ("p.txt", "1,2\n", "unknown point-cloud extension"),
        ("p.csv", "1,2\n3,x\n", "p.csv:2: expected a number, got 'x'"),
        ("p.csv", "1,2\n3,4,5\n", "p.csv:2: expected 2 values"),
        ("p.csv", "1,2,3,4\n", "expected points of shape (n, 2) or (n, 3), got (1, 4)"),
        ("p.csv", "# nothing\n", "holds no points"),
        ("p.ply", "ply\nformat ascii 1.0\nelement vertex 1\n", "not a PLY file"),
        (
            "p.ply",
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
            "end_header\n1 2\n",
            "expected 2 vertex lines, found 1",
        ),
        ("p.xyz", "2\n\nAr 0 0 0\nXx 1 1 1\n", "p.xyz:4"),
    ],
)
def test_reader_errors_name_file_and_line(tmp_path, name, content, expected):
    (tmp_path / name).write_text(content)
    with pytest.raises(CliError) as err:
        read_points(tmp_path / name)
    assert expected in str(err.value) and name in str(err.value)
    assert "\n" not in str(err.value)


_PLY_HEAD = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"


@settings(max_examples=60, deadline=None)
@given(
    text=st.text(alphabet="0123456789.,-+eE#xyz \nAr\t", max_size=80),
    blob=st.binary(max_size=60),
)
def test_readers_fuzzed_fail_only_with_one_line_errors(text, blob):
    """Arbitrary content gives points of a valid shape or a one-line CliError, nothing else."""
    with tempfile.TemporaryDirectory() as folder:
        files = {"f.csv": text.encode(), "f.xyz": text.encode(), "g.ply": _PLY_HEAD + blob}
        files["f.ply"] = b"ply\nformat ascii 1.0\n" + text.encode()
        for name, content in files.items():
            path = Path(folder) / name
            path.write_bytes(content)
            try:
                pts = read_points(path)
            except CliError as err:
                assert "\n" not in str(err) and name in str(err)
            else:
                assert pts.ndim == 2 and pts.shape[1] in (2, 3) and np.isfinite(pts).all()


def test_npy_of_wrong_shape_or_pickled(tmp_path):
    np.save(tmp_path / "w.npy", np.zeros((3, 4)))
    with pytest.raises(CliError, match=r"w\.npy: expected points of shape .* got \(3, 4\)"):
        read_points(tmp_path / "w.npy")
    np.save(tmp_path / "o.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(CliError, match=r"o\.npy: not a plain numeric \.npy array"):
        read_points(tmp_path / "o.npy")


# ---------------------------------------------------------------- model files


def test_model_round_trip_keeps_schema_and_values():
    spec = {
        "op": "union",
        "children": [
            {"shape": "circle", "center": [0.0, 1.0], "radius": 0.5, "fixed": ["center"]},
            {
                "op": "posed",
                "shape": {"shape": "rectangle", "center": [0, 0], "width": 1, "height": 2},
                "rotation": 0.3,
                "translation": [1.0, 0.0],
            },
            {"shape": "ellipse", "center": [-1.0, 0.0], "semi_axes": [0.4, 0.2]},
        ],
    }
    model = ModelFile(spec, "m.json")
    g = model.geometry
    # union(c0, c1, c2) = ((c0 u c1) u c2): the labels follow the file, the leaves the tree
    assert float(g.a.a.radius) == 0.5 and float(g.b.semi_axes[1]) == 0.2
    np.testing.assert_allclose(
        np.asarray(g.a.b.rotation),
        [[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]],
    )
    back = model.to_spec(g)
    assert back["children"][1]["rotation"] == pytest.approx(0.3, abs=1e-15)
    assert back["children"][0]["fixed"] == ["center"]
    again = ModelFile(json.loads(json.dumps(back)), "back.json")
    for p, q in zip(jax.tree.leaves(g), jax.tree.leaves(again.geometry), strict=True):
        np.testing.assert_allclose(np.asarray(p), np.asarray(q), rtol=0, atol=1e-15)
    labels = [p.label for p in model.parameters]
    assert "children.0.center" in labels and "children.1.rotation" in labels
    assert [p.fixed for p in model.parameters if p.label == "children.0.center"] == [True]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ({"shape": "circel", "center": [0, 0], "radius": 1}, "unknown shape 'circel'"),
        ({"op": "xor", "a": {}, "b": {}}, "unknown op 'xor'"),
        ({"shape": "circle", "center": [0, 0]}, "circle needs radius"),
        ({"shape": "circle", "center": [0, 0, 0], "radius": 1}, "center must have shape (2,)"),
        ({"shape": "circle", "center": [0, 0], "radius": -1}, "radius"),
        ({"shape": "circle", "center": [0, 0], "radius": "big"}, "radius must be a number"),
        ({"shape": "circle", "center": [0, 0], "radius": 1, "fixed": ["r"]}, "'fixed' names 'r'"),
        ({"shape": "circle", "center": [0, 0], "radius": 1, "colour": 1}, "unknown key 'colour'"),
        (
            {
                "op": "union",
                "a": {"shape": "circle", "center": [0, 0], "radius": 1},
                "b": {"shape": "sphere", "center": [0, 0, 0], "radius": 1},
            },
            "(top level)",
        ),
    ],
)
def test_model_errors_name_the_field(spec, expected):
    with pytest.raises(CliError) as err:
        ModelFile(spec, "m.json")
    assert expected in str(err.value) and "m.json" in str(err.value)


def test_model_constraints_follow_fixed_and_bounds():
    from fitting.constraints import Bounded, Positive

    spec = {"shape": "rectangle", "center": [0, 0], "width": 1.0, "height": 2.0,
            "fixed": ["height"], "bounds": {"width": [0.5, 1.5]}}  # fmt: skip
    model = ModelFile(spec, "m.json")
    kinds = [type(c) for c in model.constraints()]
    assert kinds == [Bounded]  # width bounded; height fixed; the centre free
    mask = model.fit_mask()
    assert bool(mask.width) and not bool(mask.height) and bool(mask.center)
    spec["fixed"] = []
    assert [type(c) for c in ModelFile(spec, "m.json").constraints()] == [Bounded, Positive]
    spec["bounds"] = {"width": [1.5, 2.0]}
    with pytest.raises(CliError, match=r"m\.json: width = 1\.0 must lie strictly inside"):
        ModelFile(spec, "m.json").constraints()
    spec["bounds"] = {"width": [0.5, "x"]}
    with pytest.raises(CliError, match="the upper bound of width must be a number"):
        ModelFile(spec, "m.json")


def test_config_files(tmp_path, monkeypatch):
    pytest.importorskip("yaml")
    (tmp_path / "m.yaml").write_text("shape: circle\ncenter: [0, 0]\nradius: 2\n")
    assert read_config(tmp_path / "m.yaml", "model file")["radius"] == 2
    (tmp_path / "bad.yaml").write_text("shape: circle\n  radius: [1\n")
    with pytest.raises(CliError, match=r"bad\.yaml:\d+: invalid YAML"):
        read_config(tmp_path / "bad.yaml", "model file")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(CliError, match=r"list\.json: expected a mapping .* got a list"):
        read_config(tmp_path / "list.json", "model file")
    monkeypatch.setitem(sys.modules, "yaml", None)  # as if pyyaml were not installed
    with pytest.raises(CliError, match=r"m\.yaml: reading YAML needs pyyaml \(python -m pip"):
        read_config(tmp_path / "m.yaml", "model file")


# ---------------------------------------------------------------- fit-shape


def test_fit_shape_recovers_radii_and_round_trips(tmp_path, cloud, capsys):
    np.savetxt(tmp_path / "ring.csv", cloud, delimiter=",", header="x,y", comments="")
    (tmp_path / "model.json").write_text(json.dumps(MODEL))
    out = tmp_path / "out"
    assert (
        main(
            [
                "fit-shape",
                str(tmp_path / "ring.csv"),
                str(tmp_path / "model.json"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "fit-shape: converged" in capsys.readouterr().out
    fitted = json.loads((out / "fitted_model.json").read_text())
    report = json.loads((out / "fit_report.json").read_text())
    # a circle fitted to m points with noise s has std(radius) ~ s / sqrt(m) and
    # std(centre component) ~ s sqrt(2 / m); the points split by perimeter, 3 : 1
    m_outer, m_hole = N_POINTS * 0.75, N_POINTS * 0.25
    assert abs(fitted["a"]["radius"] - OUTER_R) < 6 * NOISE / math.sqrt(m_outer)
    assert abs(fitted["b"]["radius"] - HOLE_R) < 6 * NOISE / math.sqrt(m_hole)
    np.testing.assert_allclose(
        fitted["a"]["center"], OUTER_C, atol=6 * NOISE * math.sqrt(2 / m_outer)
    )
    np.testing.assert_allclose(
        fitted["b"]["center"], HOLE_C, atol=6 * NOISE * math.sqrt(2 / m_hole)
    )
    assert fitted["b"]["bounds"] == {"radius": [0.1, 1.0]}  # the schema is kept
    assert report["success"] and report["steps"] > 0
    # the residual RMS of a good fit is the noise (chi with 2 dof projected on the normal: s)
    assert abs(report["residual_rms"] - NOISE) < 0.1 * NOISE
    assert report["parameters"]["a.radius"]["initial"] == 1.2
    if _cli_plot._pyplot() is not None:
        assert (out / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    else:  # without matplotlib: the SVG writer
        assert (out / "fit.svg").read_text().startswith("<svg")

    # the output is a model file: fitting again from it starts at the optimum, and the same
    # points as a 3D binary PLY with z = 0 (a planar scan) give the same fit
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(cloud)}\n"
        "property double x\nproperty double y\nproperty double z\nend_header\n"
    ).encode()
    xyz = np.concatenate([cloud, np.zeros((len(cloud), 1))], axis=1)
    (tmp_path / "ring.ply").write_bytes(header + xyz.astype("<f8").tobytes())
    assert (
        main(
            [
                "fit-shape",
                str(tmp_path / "ring.ply"),
                str(out / "fitted_model.json"),
                "--out",
                str(tmp_path / "again"),
                "--no-plot",
            ]
        )
        == 0
    )
    second = json.loads((tmp_path / "again" / "fitted_model.json").read_text())
    assert abs(second["a"]["radius"] - fitted["a"]["radius"]) < 1e-9
    assert abs(second["b"]["radius"] - fitted["b"]["radius"]) < 1e-9
    assert not any(p.name.startswith("fit.") for p in (tmp_path / "again").iterdir())


@pytest.mark.parametrize(
    ("points", "model", "expected"),
    [
        ("missing.csv", "model.json", "missing.csv: point file not found"),
        ("ring.txt", "model.json", "ring.txt: unknown point-cloud extension"),
        ("ring.npy", "bad.json", "bad.json:1: invalid JSON"),
        ("ring.npy", "shape.json", "shape.json: (top level): unknown shape 'cirle'"),
        ("ring.npy", "model.txt", "model.txt: expected a model file ending in .json"),
        ("ring3.npy", "model.json", "ring3.npy: the points are 3-D but the model is 2-D"),
        ("ring.npy", "fixed.json", "fixed.json: every parameter is fixed"),
    ],
)
def test_fit_shape_errors_are_one_line(tmp_path, capsys, points, model, expected):
    np.save(tmp_path / "ring.npy", np.ones((5, 2)))
    np.save(tmp_path / "ring3.npy", np.ones((5, 3)))
    (tmp_path / "ring.txt").write_text("1 2\n")
    (tmp_path / "model.json").write_text(json.dumps(MODEL))
    (tmp_path / "model.txt").write_text(json.dumps(MODEL))
    (tmp_path / "bad.json").write_text('{"op": "union", ')
    (tmp_path / "shape.json").write_text('{"shape": "cirle", "center": [0, 0], "radius": 1}')
    (tmp_path / "fixed.json").write_text(json.dumps({**MODEL, "fixed": True}))
    rc = main(
        ["fit-shape", str(tmp_path / points), str(tmp_path / model), "--out", str(tmp_path / "out")]
    )
    assert rc == 2
    _one_error_line(capsys, expected)
    assert not (tmp_path / "out").exists()  # nothing written for a rejected input


def test_svg_fallback_without_matplotlib(tmp_path, monkeypatch):
    import xml.etree.ElementTree as ET

    monkeypatch.setattr(_cli_plot, "_pyplot", lambda: None)
    pts = np.stack([np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50))], axis=1)
    path = _cli_plot.scatter(tmp_path / "s", pts, [("fit", 1.01 * pts)], title="a < b")
    curve = _cli_plot.lines(
        tmp_path / "l",
        {"loss": ([1, 2, 3], [1.0, 0.1, 0.01])},
        x_label="epoch",
        y_label="loss",
        log_y=True,
        hline=("min", 0.01),
    )
    assert path.suffix == ".svg" and curve.suffix == ".svg"
    root = ET.parse(path).getroot()
    assert sum(el.tag.endswith("circle") for el in root) == 100
    assert any(el.tag.endswith("polyline") for el in ET.parse(curve).getroot())


# ---------------------------------------------------------------- relax


def test_relax_lj13_reaches_the_global_minimum(tmp_path, capsys):
    start = np.asarray(lj_cluster(13)) + 0.05 * np.random.default_rng(3).standard_normal((13, 3))
    write_xyz(tmp_path / "lj13.xyz", MolecularGeometry(["Ar"] * 13, jnp.asarray(start)))
    out = tmp_path / "r"
    rc = main(
        [
            "relax",
            str(tmp_path / "lj13.xyz"),
            "--fmax",
            "1e-6",
            "--solver",
            "lbfgs",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    log = json.loads((out / "relax_log.json").read_text())
    assert abs(log["final_energy"] - LJ_GLOBAL_MINIMA[13]) < 1e-5  # -44.326801
    assert len(log["energies"]) == log["steps"] + 1 and log["energies"][0] > log["energies"][-1]
    # the per-step force log ends at the solver's own final fmax, below the threshold
    assert len(log["fmax_per_step"]) == log["steps"] + 1
    assert abs(log["fmax_per_step"][-1] - log["final_fmax"]) < 1e-9 <= log["fmax_per_step"][0]
    molecule, cell, info = read_xyz(out / "relaxed.xyz")
    assert cell is None and molecule.atomic_symbols == ("Ar",) * 13
    assert info["converged"] is True and info["energy"] == log["final_energy"]
    forces = info["arrays"]["forces"]
    assert np.linalg.norm(forces, axis=1).max() <= 1e-6
    assert any(p.name.startswith("relax_energy.") for p in out.iterdir())
    assert "relax: converged" in capsys.readouterr().out


def test_relax_inside_sphere_and_errors(tmp_path, capsys):
    ico = np.asarray(lj_cluster(13))
    ico = ico - ico.mean(axis=0)
    write_xyz(tmp_path / "ico.xyz", MolecularGeometry(["Ar"] * 13, jnp.asarray(1.02 * ico)))
    out = tmp_path / "s"
    rc = main(
        [
            "relax",
            str(tmp_path / "ico.xyz"),
            "--inside-sphere",
            "1.0",
            "--sphere-center",
            "0",
            "0",
            "0",
            "--fmax",
            "1e-6",
            "--no-plot",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    log = json.loads((out / "relax_log.json").read_text())
    # squeezed into R = 1, the cluster is the regular icosahedron with its shell on the wall
    shell = ico.copy()
    r = np.linalg.norm(shell, axis=1)
    shell[r > 0.5] /= r[r > 0.5, None]
    i, j = np.triu_indices(13, 1)
    d = np.linalg.norm(shell[i] - shell[j], axis=1)
    assert abs(log["final_energy"] - np.sum(4 * (d**-12 - d**-6))) < 1e-6
    assert log["sphere"]["largest_atom_radius"] <= 1.0 + 1e-6
    assert max(log["violations"].values()) <= log["constraint_tol"]
    capsys.readouterr()

    (tmp_path / "bad.xyz").write_text("2\n\nAr 0 0 0\nAr 1 1\n")
    assert main(["relax", str(tmp_path / "bad.xyz"), "--out", str(tmp_path / "x")]) == 2
    _one_error_line(capsys, "bad.xyz:4")
    assert (
        main(["relax", str(tmp_path / "ico.xyz"), "--fix", "20", "--out", str(tmp_path / "x")]) == 2
    )
    _one_error_line(capsys, "--fix: atom index 20")
    assert main(["relax", str(tmp_path / "none.xyz")]) == 2
    _one_error_line(capsys, "none.xyz: structure file not found")
    assert main(["relax", str(tmp_path / "ico.xyz"), "--fmax", "-1"]) == 2
    _one_error_line(capsys, "--fmax: expected a positive number")
    # non-finite and impossible option values: one line naming the option, nothing written
    for extra, expected in [
        (["--inside-sphere", "3", "--sphere-center", "nan", "0", "0"], "--sphere-center: exp"),
        (["--energy", "morse", "--morse-re", "-1"], "--morse-re: expected a positive number"),
        (["--cutoff", "inf"], "--cutoff: expected finite numbers, got inf"),
        (["--fmax", "nan"], "--fmax: expected finite numbers"),
    ]:
        args = ["relax", str(tmp_path / "ico.xyz"), "--out", str(tmp_path / "x"), *extra]
        assert main(args) == 2
        _one_error_line(capsys, expected)
    assert not (tmp_path / "x").exists()
    # a relaxation that blows up (coincident atoms: infinite LJ energy) keeps its log
    (tmp_path / "same.xyz").write_text("2\n\nAr 0 0 0\nAr 0 0 0\n")
    assert main(["relax", str(tmp_path / "same.xyz"), "--out", str(tmp_path / "y")]) == 2
    _one_error_line(capsys, "same.xyz: non-finite energy after 0 steps", "relax_log.json")
    log = json.loads((tmp_path / "y" / "relax_log.json").read_text())
    assert log["success"] is False and log["final_energy"] is None
    assert not (tmp_path / "y" / "relaxed.xyz").exists()


# ---------------------------------------------------------------- train


def test_train_writes_checkpoints_and_resumes(tmp_path, capsys):
    from fitting import load_trained
    from fitting._cli_commands import build_training, train_config

    config = {
        "dataset": {"kind": "lj_cluster", "n_configs": 40, "n_atoms": 4, "seed": 1},
        "model": {"hidden": 4, "layers": 1, "n_basis": 4, "kernel_hidden": [4]},
        "training": {"epochs": 3, "batch_size": 8},
    }
    (tmp_path / "train.json").write_text(json.dumps(config))
    out = tmp_path / "ckpt"
    assert main(["train", str(tmp_path / "train.json"), "--out", str(out), "--quiet"]) == 0
    history = json.loads((out / "history.json").read_text())
    report = json.loads((out / "train_report.json").read_text())
    assert len(history["train_loss"]) == 3 and report["epochs_run"] == 3
    assert report["n_train"] == 32 and report["n_validation"] == 8
    assert math.isfinite(report["val_force_rmse"]) and report["trivial_force_rmse"] > 0
    assert (out / "best.eqx").exists() and (out / "last.ckpt").exists()
    saved = json.loads((out / "config.json").read_text())
    assert saved["training"]["learning_rate"] == 5e-3  # defaults are written out
    # the checkpoint loads into the model the config describes
    cfg = train_config(config, "train.json")
    _, operator, _ = build_training(cfg)
    from fitting import energy_model_for, lj_cluster_dataset

    like = energy_model_for(operator, lj_cluster_dataset(40, 4, 1))
    loaded, _ = load_trained(out / "best.eqx", like)
    assert all(np.all(np.isfinite(np.asarray(p))) for p in jax.tree.leaves(loaded.params))
    # resuming a finished run changes nothing
    assert (
        main(["train", str(tmp_path / "train.json"), "--out", str(out), "--quiet", "--resume"]) == 0
    )
    assert json.loads((out / "history.json").read_text()) == history
    capsys.readouterr()
    # a changed config is not resumed silently: one line naming the changed keys, and the
    # saved config.json stays the one that produced the checkpoints
    changed = json.loads(json.dumps(config))
    changed["dataset"]["seed"] = 2
    changed["training"]["epochs"] = 5
    (tmp_path / "changed.json").write_text(json.dumps(changed))
    args = ["train", str(tmp_path / "changed.json"), "--out", str(out), "--quiet", "--resume"]
    assert main(args) == 2
    _one_error_line(capsys, "config.json", "dataset.seed (1 -> 2), training.epochs (3 -> 5)")
    assert json.loads((out / "config.json").read_text()) == saved
    assert json.loads((out / "history.json").read_text()) == history
    # explicitly allowed: the seed changes the data, which the checkpoint also refuses
    assert main([*args, "--resume-changed"]) == 2
    _one_error_line(capsys, "changed.json", "training or validation data differ")
    changed["dataset"]["seed"] = 1
    (tmp_path / "changed.json").write_text(json.dumps(changed))
    assert main([*args, "--resume-changed"]) == 0
    report = json.loads((out / "train_report.json").read_text())
    assert report["resumed_with_changes"] == ["training.epochs"] and report["epochs_run"] == 5
    capsys.readouterr()

    for bad, expected in [
        ({"dataset": {"kind": "water"}}, "dataset.kind: unknown dataset 'water'"),
        ({"training": {"epochs": 0}}, "training.epochs: expected an integer >= 1"),
        ({"model": {"width": 3}}, "model: unknown key 'width'"),
        ({"optimiser": {}}, "unknown key 'optimiser'"),
        ({"dataset": {"n_configs": 10}, "training": {"batch_size": 64}}, "batch_size 64 exceeds"),
    ]:
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        assert main(["train", str(tmp_path / "bad.json"), "--out", str(tmp_path / "b")]) == 2
        _one_error_line(capsys, "bad.json", expected)


# ---------------------------------------------------------------- atomic writes, help


def test_atomic_write_leaves_no_half_file(tmp_path, monkeypatch):
    target = tmp_path / "result.json"

    def half_then_fail(fh):
        fh.write(b'{"half": ')
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(target, half_then_fail)
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary file

    _cli_io.write_json(target, {"old": 1})
    with pytest.raises(RuntimeError):
        write_atomic(target, half_then_fail)
    assert json.loads(target.read_text()) == {"old": 1}  # the previous file is untouched

    def fail_rename(src, dst):
        raise OSError(28, "No space left on device", str(dst))

    monkeypatch.setattr(os, "replace", fail_rename)
    with pytest.raises(OSError):
        _cli_io.write_json(tmp_path / "new.json", {"a": [1.0, float("nan")]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


def test_failed_plot_leaves_earlier_outputs_whole(tmp_path, cloud, capsys, monkeypatch):
    from fitting import _cli_commands

    def broken_plot(*args, **kwargs):
        raise OSError(5, "Input/output error", str(tmp_path / "out" / "fit.png"))

    monkeypatch.setattr(_cli_commands, "scatter", broken_plot)
    np.save(tmp_path / "ring.npy", cloud)
    (tmp_path / "model.json").write_text(json.dumps(MODEL))
    rc = main(
        [
            "fit-shape",
            str(tmp_path / "ring.npy"),
            str(tmp_path / "model.json"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert rc == 2
    _one_error_line(capsys, "fit.png", "Input/output error")
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["fit_report.json", "fitted_model.json"]  # whole files, no temporaries
    json.loads((tmp_path / "out" / "fit_report.json").read_text())


def test_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["fit-shape", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for word in ("--loss", "--out", '"op": "difference"', "semi_axes", "fixed", "bounds"):
        assert word in text
    with pytest.raises(SystemExit) as exit_:
        main(["relax", "--solver", "bfgs", "x.xyz"])
    assert exit_.value.code == 2
    assert "invalid choice: 'bfgs'" in capsys.readouterr().err
    # argparse's errors keep the one-line contract too (no usage block)
    for argv, expected in [
        (["fit-shape", "points.csv"], "the following arguments are required: model"),
        (["relax", "--bogus", "x.xyz"], "unrecognized arguments: --bogus"),
        (["relax", "x.xyz", "--fmax", "abc"], "argument --fmax: invalid float value: 'abc'"),
        (["nope"], "invalid choice: 'nope'"),
    ]:
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("opifex-fit: error: "), err
        assert expected in err[0] and "--help" in err[0]
    run = subprocess.run(
        [sys.executable, "-m", "fitting", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert run.returncode == 0
    for command in ("demo", "fit-shape", "relax", "train"):
        assert command in run.stdout


def test_outputs_are_readable_and_stale_temporaries_are_removed(tmp_path, capsys):
    """Outputs get the umask's permissions (not mkstemp's 0600), and the temporary files of
    a run killed mid-write are cleaned when the next run starts in the folder."""
    import os

    out = tmp_path / "out"
    out.mkdir()
    stale = [out / ".relax_log.json.ab3_x9zq.tmp", out / ".last.ckpt.k2m4n6p8.tmp"]
    for p in stale:
        p.write_text("half a file")
    keep = out / "notes.tmp"  # not one of ours
    keep.write_text("mine")
    (tmp_path / "a.xyz").write_text("2\n\nAr 0 0 0\nAr 1.2 0 0\n")
    old = os.umask(0o022)
    try:
        assert main(["relax", str(tmp_path / "a.xyz"), "--out", str(out), "--no-plot"]) == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    assert not any(p.exists() for p in stale) and keep.exists()
    for name in ("relaxed.xyz", "relax_log.json"):
        assert (out / name).stat().st_mode & 0o777 == 0o644
