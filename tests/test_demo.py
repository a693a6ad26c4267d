import json
from pathlib import Path

import pytest
from conftest import run_cli

from torchsurf.demo import DEFAULT_CONFIG, OUTPUTS, load_config, run_demo
from torchsurf.errors import InputError


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    report = run_demo(out, quiet=True)
    assert {p.name for p in out.iterdir()} == set(OUTPUTS)
    assert json.loads((out / "metrics.json").read_text()) == report
    noisy, ours, bnf = report["noisy"], report["torchsurf_admm"], report["bilateral_normal_filtering"]
    assert ours["msae_rad2"] < noisy["msae_rad2"] / 10 and ours["msae_rad2"] < bnf["msae_rad2"]
    assert ours["E_V"] < noisy["E_V"] and ours["hausdorff_max"] < noisy["hausdorff_max"]
    assert report["mesh"]["faces"] == 12 * 12 * 12
    before = (out / "metrics.json").read_bytes()
    with pytest.raises(InputError, match="exists"):
        run_demo(out, quiet=True)
    assert (out / "metrics.json").read_bytes() == before


def test_config_file_matches_defaults_and_is_validated(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "configs" / "demo.yaml"
    assert load_config(shipped) == DEFAULT_CONFIG
    bad = tmp_path / "bad.yaml"
    for text, message in (("noise: {gama: 0.2}\n", "unknown key noise.gama"),
                          ("noise: {gamma: big}\n", "noise.gamma must be float"),
                          ("denoise: {preset: fast}\n", "denoise.preset must be one of"),
                          ("denoise: {overrides: {lam: -1}}\n", "lam must be >= 0"),
                          ("noise: [\n", "not valid YAML")):
        bad.write_text(text)
        with pytest.raises(InputError, match=message):
            load_config(bad)


def test_cli_demo_refuses_to_overwrite(tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(json.dumps({"mesh": {"n": 4}, "denoise": {"overrides": {"max_iter": 5}}}))
    r = run_cli("demo", "--out", tmp_path / "o", "--config", cfg, "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "denoised.obj").is_file()
    r = run_cli("demo", "--out", tmp_path / "o", "--config", cfg, "--quiet")
    assert r.returncode == 2 and "exists" in r.stderr and len(r.stderr.strip().splitlines()) == 1
