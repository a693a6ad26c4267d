import json
import math

import pytest

from torchsurf.demo import run_demo
from torchsurf.errors import InputError


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    report = run_demo(out, quiet=True)
    assert all(err < 1e-8 for err in report["gauss_bonnet_error"])
    assert abs(report["sphere_mean_curvature"]["min"] - 1) < 0.01
    fair = report["fairing"]
    assert all(fair["converged"]) and fair["stop_reason"] == "converged"
    assert len(set(fair["iterations"])) == 3  # items froze at different iterations
    assert all(after < before / 5 for before, after in zip(fair["radius_spread_before"], fair["radius_spread_after"]))
    names = {p.name for p in out.iterdir()}
    assert {"report.json", "convergence.png", "faired_0.obj", "sphere_mean_curvature.png"} <= names
    assert json.loads((out / "report.json").read_text()) == report
    before = (out / "report.json").read_bytes()
    with pytest.raises(InputError, match="exists"):
        run_demo(out, quiet=True)
    assert (out / "report.json").read_bytes() == before
    assert not math.isnan(report["sphere_gaussian_curvature"]["max"])
