"""The README's main job runs and reports values equal to their truths."""

from __future__ import annotations

import re

from fitting.__main__ import main


def test_demo_runs_and_matches_truth(capsys):
    assert main(["demo", "--points", "4000"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if re.search(r"\d\.\d+e[+-]\d\d$", line)]
    assert len(rows) >= 9
    for line in rows:
        label = line[:48]
        error = float(line.split()[-1])
        # exact quantities to round-off; Monte-Carlo shares within a few percent; fitted
        # parameters from 4000 samples with noise 1e-3 within a few noise/sqrt(n) (float32)
        if "share" in label or "length" in label:
            limit = 0.05
        elif "fit:" in label:
            limit = 1e-3
        else:
            limit = 1e-5
        assert error <= limit, line
