"""The geometry examples (Lie groups, manifolds, topology, meshing) run in --fast mode and
reach their stated accuracy against closed-form or brute-force truths."""

from __future__ import annotations

import importlib.util
import json
import math
import pathlib

import numpy as np
import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _saved(tmp_path: pathlib.Path) -> dict:
    return json.loads((tmp_path / "results.json").read_text())


def test_registration_matches_kabsch_and_the_true_pose(tmp_path, capsys):
    out = _load("lie_group_registration").main(["--fast", "--out", str(tmp_path)])
    # the random poses are not all small: Gauss-Newton from the identity must travel far
    assert max(out["true_angle"]) > 2.0
    for run in out["runs"].values():
        # Gauss-Newton and Kabsch minimise the same cost, which has one minimum here: they
        # agree to rounding (the largest coordinate is ~5 A, so 1e-12 is ~1e3 eps)
        assert max(run["angle_vs_kabsch"]) < 1e-12
        assert max(run["translation_vs_kabsch"]) < 1e-12
        # the cost decreases to its minimum and stays there
        costs = np.asarray(run["costs"])
        assert np.all(costs[:, -1] <= costs[:, 0])
        assert np.all(np.abs(costs[:, -1] - costs[:, -2]) <= 1e-12 + 1e-10 * costs[:, -1])
    exact, noisy = out["runs"]["noise-free"], out["runs"]["noisy"]
    # without noise the generating pose is the unique minimiser: recovered to rounding
    assert max(exact["angle_vs_truth"]) < 1e-12 and max(exact["translation_vs_truth"]) < 1e-12
    assert max(exact["costs"][i][-1] for i in range(len(exact["costs"]))) < 1e-20
    # with noise sigma = 0.01 A the errors are the estimator's own: the RMS over 8 poses of a
    # 3-dof Gaussian error is within a factor 2 of the first-order prediction (the
    # chi-square with 24 dof lies in [6, 96] with probability > 0.999)
    for kind in ("angle", "translation"):
        ratio = noisy[f"rms_{kind}_vs_truth"] / out[f"predicted_rms_{kind}"]
        assert 0.5 < ratio < 2.0, (kind, ratio)
    # and the prediction is the right size: sigma sqrt(tr M^-1) with ethanol's unit-mass
    # inertia tensor M, at least 3 sigma / sqrt(tr M) = 4.7e-3 rad (tr M = 2 n R_g^2 = 40 A^2;
    # equality for an isotropic M)
    assert 3e-3 < out["predicted_rms_angle"] < 8e-3
    assert _saved(tmp_path)["runs"] == out["runs"]
    assert "1st order" in capsys.readouterr().out


def test_frechet_mean_matches_brute_force_and_symmetry(tmp_path, capsys):
    out = _load("manifold_mean").main(["--fast", "--out", str(tmp_path)])
    spacing = out["brute_force_spacing"]
    assert spacing < 3e-5
    for name in ("karcher", "riemannian_sgd"):
        r = out["scattered"][name]
        # the brute-force node of least f lies within a grid cell of the true minimiser
        # (f's Hessian is near the identity, so within about one spacing; 2 spacings bound it)
        assert r["distance"] < 2 * spacing, (name, r)
        # the iterate is no worse than the best grid node (up to rounding of f ~ 0.13)
        assert r["cost_gap"] < 1e-14
        # first-order optimality: sum_i log_x(y_i) = 0 (each |log| < 1.5, 20 of them)
        assert r["stationarity"] < 1e-9
        # the symmetric set's mean is its centre
        s = out["symmetric"][name]
        assert s["distance"] < 1e-9 and s["stationarity"] < 1e-9
    # away from 0 and pi, arccos is accurate: the two distances agree to ~1e3 eps
    assert out["random_pairs_max_abs_diff"] < 1e-12
    known = out["known_angles"]
    # the atan2 form keeps full relative accuracy at every angle, arccos loses it near 0, pi
    assert max(known["distance_rel_error"]) < 1e-15
    for angle, naive in zip(known["angle"], known["arccos_rel_error"], strict=True):
        if angle < 1e-8:
            assert naive > 0.5  # arccos(1) = 0: every digit lost
    assert _saved(tmp_path)["scattered"] == out["scattered"]
    assert "brute force" in capsys.readouterr().out


def test_topology_of_csg_domains_matches_the_truth(tmp_path, capsys):
    out = _load("topology_of_a_domain").main(["--fast", "--out", str(tmp_path)])
    truths = {
        "plate with two holes": (1, 2, 0),
        "two disjoint discs": (2, 0, 0),
        "slotted annulus": (1, 1, 0),
    }
    assert set(out["domains"]) == set(truths)
    for name, truth in truths.items():
        row = out["domains"][name]
        # exact homology of the grid complex: the domain's, and no spurious 3-cycles
        assert tuple(row["betti"]) == (*truth, 0), name
        assert row["betti_mod_2"] == row["betti"]  # planar domains have no torsion
        # Euler-Poincare: V - E + F - T from the f-vector = alternating Betti sum = 1 - holes
        f = row["f_vector"]
        assert row["euler_characteristic"] == f[0] - f[1] + f[2] - f[3]
        assert row["euler_characteristic"] == row["alternating_betti_sum"]
        assert row["euler_characteristic"] == truth[0] - truth[1]
        # the complex is nontrivial (hundreds of simplices in each dimension)
        assert min(f) > 100
        # harmonic 0- and 1-chains on the coarse grid count components and loops
        assert tuple(row["hodge_kernel_dimensions"]) == truth[:2], name
    assert _saved(tmp_path)["domains"] == out["domains"]
    assert "plate with two holes" in capsys.readouterr().out


def test_mesh_of_a_plate_with_holes_has_the_exact_area(tmp_path, capsys):
    pytest.importorskip("meshio")  # the example writes and reads its mesh file with it
    out = _load("mesh_a_domain").main(["--fast", "--out", str(tmp_path)])
    assert out["exact_area"] == 8 - math.pi / 2 and out["exact_perimeter"] == 12 + 2 * math.pi
    assert out["converged"] and out["n_triangles"] > 200 and out["n_nodes"] > 150
    # boundary nodes lie on the boundary and the plate's corners are mesh nodes
    assert out["max_boundary_node_sdf"] < 1e-12 and out["max_corner_gap"] < 1e-12
    # the polygonal holes make the area too large and the boundary too short by O(h^2): at
    # h = 0.2 about 2 pi h^2 / 6 = 0.042 (and 5e-2 with the actual chords, about 1.1 h)
    area_error = out["area"] - out["exact_area"]
    length_error = out["perimeter"] - out["exact_perimeter"]
    assert 0.02 < area_error < 0.1 and -0.1 < length_error < -0.02
    # the circular segments and arcs cut off by the chords account for all of it
    assert abs(area_error - out["segments"]) < 1e-12
    assert abs(length_error + out["arcs_minus_chords"]) < 1e-12
    # every hole edge was classified (28 chords of length ~h on circumferences pi each)
    assert 2 * math.pi * 0.5 / 0.3 < out["hole_edges"] < 2 * 2 * math.pi * 0.5 / 0.15
    # DistMesh quality (Persson & Strang report minimum angles above 30 degrees)
    q = out["quality"]
    assert q["min_angle_min"] > 30 and q["radius_ratio_min"] > 0.7 and q["edge_ratio_max"] < 2
    # V - E + F = 1 - 2 holes, and the counts agree: E = (3 F + boundary edges) / 2
    assert out["euler_characteristic"] == -1
    assert out["n_nodes"] - out["n_edges"] + out["n_triangles"] == -1
    assert 2 * out["n_edges"] == 3 * out["n_triangles"] + out["n_boundary_edges"]
    # the mesh file read back has the same counts
    assert out["file"] == {"path": "plate.vtu", "points": out["n_nodes"],
                           "triangles": out["n_triangles"]}  # fmt: skip
    assert (tmp_path / "plate.vtu").exists()
    assert _saved(tmp_path)["area"] == out["area"]
    assert "V - E + F = -1" in capsys.readouterr().out
