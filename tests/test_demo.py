"""The main job (`opifex-fit demo --fast`) runs and reports values equal to their truths."""

from __future__ import annotations

import json
import math
import re

from fitting.__main__ import main
from fitting.energies import LJ_GLOBAL_MINIMA


def test_demo_runs_and_matches_truth(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--fast", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    stdout = captured.out
    rows = [line for line in stdout.splitlines() if re.search(r"\d\.\d+e[+-]\d\d$", line)]
    results = json.loads((out / "results.json").read_text())
    checks = results["checks"]
    assert len(rows) == len(checks) >= 17  # every check is printed and stored
    for row in checks:
        label, error = row["quantity"], row["error"]
        # exact quantities to round-off; a Monte-Carlo share of 4000 points within a few
        # binomial standard deviations (sqrt(p (1 - p) / n) = 0.007); fitted parameters from
        # 2000 samples with noise 1e-3: a few noise / sqrt(n) for radii and centres, the slot
        # height (seen by few points near its ends) within 1e-3; relaxed energies to the
        # square of fmax = 1e-6 times the curvature, well below 1e-5
        if "share" in label:
            limit = 0.03
        elif "slot height" in label:
            limit = 1e-3
        elif "fit:" in label:
            limit = 2e-4
        elif "LJ13" in label:
            limit = 1e-5
        else:
            limit = 1e-9
        assert error <= limit, row
    assert results["success"] and results["fit"]["success"]
    runs = results["relax"]["runs"]
    assert abs(runs["R=1.5"]["energy"] - LJ_GLOBAL_MINIMA[13]) < 1e-5
    for run in runs.values():
        assert run["success"] and run["max_violation"] <= run["constraint_tol"]
        assert run["largest_atom_radius"] <= run["radius"] + run["constraint_tol"]
        assert run["energy"] < run["start_energy"]
    train = results["train"]
    # the trained potential explains most of the force variance the F = 0 baseline leaves
    assert train["force_rmse_ratio"] < 0.5
    assert math.isclose(
        train["force_rmse_ratio"], train["val_force_rmse"] / train["trivial_force_rmse"]
    )
    for part in ("fit", "relax", "train"):
        assert (tmp_path / "demo" / results[part]["plot"].split("/")[-1]).exists()
    assert "[opifex-fit] training" in captured.err  # progress goes to stderr
    assert results["timings"]["total_s"] > 0
