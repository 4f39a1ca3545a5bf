"""The examples run and reach their stated accuracy (training examples with --fast; the
PINN part is left to `python examples/...` since its loop is minutes, not seconds)."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import numpy as np

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_poisson_example_solves_the_manufactured_problem(capsys):
    result = _load("poisson_tagged_domain").main(["--steps", "0"])
    # u* lies in the degree-4 basis, so collocation least squares recovers it to rounding
    assert result["least_squares_max_error"] < 1e-10
    out = capsys.readouterr().out
    # tagged parts have their exact measures (Monte-Carlo, 2000 points): 2 pi, 1.4404, 2.7389
    for name, exact in [("wall", 2 * 3.141592653589793), ("symmetry", 1.44041), ("hole", 2.73886)]:
        line = next(li for li in out.splitlines() if f"'{name}'" in li)
        assert abs(float(line.split()[-1]) - exact) / exact < 0.05


def test_fit_example_recovers_the_slotted_annulus(tmp_path, capsys):
    out = tmp_path / "fit.svg"
    errors = _load("fit_slotted_annulus").main(["--out", str(out)])
    # 3600 samples with noise 1e-3 and 10% outliers under a Cauchy loss
    assert max(errors.values()) < 1e-3, errors
    svg = out.read_text()
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    for color in ("#999", "#e69f00", "#0072b2"):
        assert svg.count(f'fill="{color}"') >= 3000
    assert "converged" in capsys.readouterr().out


def test_train_potential_example_relaxes_to_the_lj5_minimum(tmp_path, capsys):
    out = _load("train_potential_and_relax").main(["--fast", "--out", str(tmp_path)])
    s = out["summary"]
    # held-out forces: RMSE under a fifth of the trivial F = 0 predictor's (96% of the
    # variance explained); the trivial RMSE is the RMS force of the validation clusters
    assert s["force_rmse_ratio"] < 0.2 and s["trivial_force_rmse"] > 5.0
    # LJ5 has one minimum (-9.103852, Wales & Doye 1997): the true relaxation always ends
    # there, and relaxing with the learned potential must too (by the true energy)
    assert s["true_at_global_minimum"] == s["starts"] == 4
    # a learned potential can hold minima the reference lacks (docs/fitting/train.md): with
    # this budget seeds 0, 1, 2 ended 2, 4 and 4 of the 4 learned relaxations at the global
    # minimum (tests/test_train.py checks relaxation with a trained model on its own); the
    # others must be genuine stationary points of the learned potential, not failures
    assert s["learned_at_global_minimum"] >= 2
    for row in out["relaxations"]:
        assert row["learned_success"] and row["true_relax_success"]
        assert abs(row["true_relax_energy"] - (-9.103852)) < 1e-5
        if abs(row["true_energy_at_learned_minimum"] - (-9.103852)) < 0.01:
            assert abs(row["true_energy_at_learned_minimum"] - row["true_relax_energy"]) < 0.01
    # the files hold the same numbers
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["summary"] == s and len(saved["history"]["val_loss"]) == 60
    svg = (tmp_path / "loss_curve.svg").read_text()
    assert svg.startswith("<svg") and svg.count("<polyline") == 2
    assert f"{s['learned_at_global_minimum']} at the global minimum" in capsys.readouterr().out


def test_inverse_design_example_matches_the_brute_force_scan(tmp_path, capsys):
    out = _load("inverse_design").main(["--fast", "--out", str(tmp_path)])
    # the target is the operator's own prediction at r = 0.3: the scan must find that one
    # crossing in (0.15, 0.65), and the design (started at 0.4) must land on it
    assert out["design_success"] and len(out["scan_roots"]) == 1
    (root,) = out["scan_roots"]
    assert abs(root - 0.3) < 1e-8
    assert abs(out["designed_radius"] - root) < 1e-8 and out["design_residual"] < 1e-10
    # the scan really varies over the bounds (not a flat objective that any radius solves)
    q = np.asarray(out["scan"]["operator"])
    assert q.max() - q.min() > 1e-4
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["designed_radius"] == out["designed_radius"]
    assert (tmp_path / "design.svg").read_text().count("<polyline") == 2
    assert "converged" in capsys.readouterr().out


def test_relax_example_ends_on_the_exclusion_sphere(tmp_path, capsys):
    svg_path = tmp_path / "relax.svg"
    out = _load("relax_in_exclusion_domain").main(["--fast", "--out", str(svg_path)])
    run = out["runs"]["LBFGS"]
    assert run["success"] and run["max_violation"] <= run["constraint_tol"]
    # every atom is inside the domain, and only the pulled oxygen is on its wall: the sphere
    # of radius 2 around the solute atom at the origin
    assert max(run["distances"]) <= run["constraint_tol"] and run["on_wall"] == [0]
    x = np.asarray(run["positions"])
    assert abs(np.linalg.norm(x[0]) - 2.0) < 1e-9
    # nothing strains the water at the optimum: rest bonds, and the energy is the spring's,
    # k R^2 / 2 = 2 * 2^2 / 2 = 4 eV
    assert np.allclose(np.linalg.norm(x[1:] - x[0], axis=1), 0.9572, atol=1e-7)
    assert out["closed_form_energy"] == 4.0 and abs(run["energy"] - 4.0) < 1e-9
    # the printed per-step energies are the trajectory's, from the strained start down
    energies = run["energies"]
    assert len(energies) == run["steps"] + 1 and energies[-1] == run["energy"]
    assert energies[0] > 17.0
    svg = svg_path.read_text()
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    assert svg.count("<polyline") == 1 and "k R^2 / 2" in svg
    printed = capsys.readouterr().out
    assert "atoms on the wall: [0]" in printed and f"{energies[0]:.10f}" in printed


def test_periodic_crystal_example_matches_shells_and_brute_force(tmp_path):
    out = _load("periodic_crystal").main(["--fast", "--out", str(tmp_path)])
    # fcc coordination shells inside 1.9 r_nn, in a 60-degree cell of 2 x 2 x 2 primitive cells
    assert out["neighbours_per_atom"] == {"1": 12.0, "sqrt2": 6.0, "sqrt3": 24.0}
    assert out["edges_in_shells"]
    # the rattled crystal: every image pair found, none extra (brute force over the images)
    assert out["same_distances"] and out["rattled_edges"] == out["brute_force_edges"] > 300
    if out["ase"] is not None:
        assert out["ase"]["same_as_brute_force"]
    # energy per atom equals the shell sum to rounding; forces vanish by symmetry and equal
    # minus central differences (step 1e-6: truncation ~1e-12, rounding ~1e-9)
    assert abs(out["energy_per_atom"] - out["shell_sum_energy_per_atom"]) < 1e-12
    u = lambda r: 4 * (r**-12 - r**-6) - 4 * (2.5**-12 - 2.5**-6)  # noqa: E731
    r_nn = 2 ** (1 / 6)  # shells 12, 6, 24, 12 at r_nn sqrt(1, 2, 3, 4), inside 2.5 sigma
    shells = 0.5 * sum(z * u(r_nn * m**0.5) for z, m in ((12, 1), (6, 2), (24, 3), (12, 4)))
    assert abs(out["shell_sum_energy_per_atom"] - shells) < 1e-12
    assert out["max_force_perfect"] < 1e-10
    assert abs(out["force_component"] - out["force_central_difference"]) < 1e-7
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["energy_per_atom"] == out["energy_per_atom"]


def test_spherical_coordinates_example_matches_closed_forms(tmp_path):
    out = _load("spherical_coordinates").main(["--fast", "--out", str(tmp_path)])
    # det J = r^2 sin(theta) and rho, to rounding (a 3 x 3 determinant of O(r) entries)
    assert out["jacobian_spherical_error"] < 1e-13 and out["jacobian_cylindrical_error"] < 1e-13
    # 24-point Gauss-Legendre integrates r^2 exactly and sin(theta) on [0, 1] to ~1e-40
    assert abs(out["cap_volume"] - out["cap_volume_exact"]) < 1e-13 * out["cap_volume_exact"]
    # the atan2 polar angle keeps every digit down to 1e-12; the arccos form loses them all
    assert out["polar_worst_relative_error"] < 1e-12
    assert [row["arccos"] for row in out["polar_angles"][1:]] == [0.0, 0.0, 0.0]
    # composed transforms equal step-by-step Rodrigues rotations and translations
    assert out["chain_error"] < 1e-12 and out["se3_error"] < 1e-14
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["cap_volume"] == out["cap_volume"]
