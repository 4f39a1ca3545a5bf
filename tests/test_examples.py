"""The examples run and reach their stated accuracy (the training-free parts only: the PINN
part is left to `python examples/...` since its loop is minutes, not seconds)."""

from __future__ import annotations

import importlib.util
import pathlib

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
