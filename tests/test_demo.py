import json
import math

import pytest

from conftest import run_cli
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


def test_config_file_matches_defaults_and_is_validated(tmp_path):
    from pathlib import Path

    from torchsurf.demo import DEFAULT_CONFIG, load_config

    shipped = Path(__file__).resolve().parents[1] / "configs" / "demo.toml"
    assert load_config(shipped) == DEFAULT_CONFIG
    bad = tmp_path / "bad.toml"
    bad.write_text("[fairing]\ntua = 1.0\n")
    with pytest.raises(InputError, match="unknown key fairing.tua"):
        load_config(bad)
    bad.write_text("[fairing]\ntau = 'big'\n")
    with pytest.raises(InputError, match="fairing.tau must be float"):
        load_config(bad)
    bad.write_text("[fairing\n")
    with pytest.raises(InputError, match="invalid TOML"):
        load_config(bad)


def test_cli_demo_with_config(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text("[fairing]\nsubdivisions = [2, 3]\nnoise = [0.2, 0.4]\nmax_iter = 40\n")
    r = run_cli("demo", "--out", tmp_path / "o", "--config", cfg, "--quiet")
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert len(report["fairing"]["iterations"]) == 2
    r = run_cli("demo", "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2 and "exists" in r.stderr and len(r.stderr.strip().splitlines()) == 1
