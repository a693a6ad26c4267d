"""The ``transfer`` command: inputs, outputs, report, render and one-line typed errors."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli
from test_texture import bump, sphere_cap

from torchsurf.errors import InputError, MeshError
from torchsurf.structures import Meshes, icosphere, write_mesh
from torchsurf.texture.commands import read_region, run_command
from torchsurf.texture.params import load_transfer_params

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "transfer.yaml"


def registered() -> bool:
    from torchsurf.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return "transfer" in sub.choices


@pytest.fixture
def files(tmp_path):
    from PIL import Image

    base, mask = sphere_cap(3)
    write_mesh(tmp_path / "base.obj", base.verts_packed().numpy(), base.faces_packed().numpy())
    np.savetxt(tmp_path / "region.txt", torch.nonzero(mask).reshape(-1).numpy(), fmt="%d")
    np.save(tmp_path / "region.npy", mask.numpy())
    Image.fromarray((255 * bump(32).numpy()).astype(np.uint8)).save(tmp_path / "tex.png")
    return tmp_path


def args(d, **kw):
    a = {"base": d / "base.obj", "region": d / "region.txt", "texture": d / "tex.png", "out": d / "out.obj",
         "model": None, "config": None, "overrides": [], "report": None, "render": None, "overwrite": False,
         "quiet": True}
    return argparse.Namespace(**{**a, **kw})


def test_command_writes_mesh_report_render(files):
    d = files
    run_command(args(d, model="mve", region=d / "region.npy", report=d / "r.json", render=d / "r.png",
                     overrides=["rate=30", "amplitude=2"]))
    rep = json.loads((d / "r.json").read_text())
    assert (rep["model"], rep["lam"], rep["mu"], rep["rate"]) == ("mve", 1.0, 2.0, 30.0)
    assert rep["params"] == {"config": None, "rate": 30, "amplitude": 2, "model": "mve"}
    out = Meshes.load(d / "out.obj")
    assert out.verts_packed().shape[0] == rep["output_vertices"] and rep["iterations"] >= 1
    assert (d / "r.png").read_bytes()[:4] == b"\x89PNG"


def test_config_sections_and_defaults(tmp_path):
    p = load_transfer_params(CONFIG, {"model": "mve"})
    assert (p.lam_value, p.mu, p.tol_value, p.max_iter_value, p.rate) == (1.0, 2.0, 1e-4, 100, 20.0)
    p = load_transfer_params(CONFIG)
    assert (p.model, p.lam_value, p.mu, p.max_iter_value) == ("ncc", 10.0, 100.0, 50)
    assert load_transfer_params(None, {"model": "lap"}).mu == 100.0
    (tmp_path / "bad.yaml").write_text("rate: [1]\n")
    with pytest.raises(InputError, match="rate must be float"):
        load_transfer_params(tmp_path / "bad.yaml")


def test_command_checks_outputs_before_work(files):
    d = files
    (d / "out.obj").write_text("keep")
    with pytest.raises(InputError, match="exists"):
        run_command(args(d))
    with pytest.raises(InputError, match="is one of the inputs"):
        run_command(args(d, out=d / "base.obj", overwrite=True))
    with pytest.raises(InputError, match="must differ"):
        run_command(args(d, out=d / "o.obj", report=d / "o.obj"))
    assert (d / "out.obj").read_text() == "keep"


def test_region_files(files):
    d = files
    assert torch.equal(read_region(d / "region.txt", 642), torch.as_tensor(np.load(d / "region.npy")))
    (d / "bad.txt").write_text("0\n7000\n")
    with pytest.raises(InputError, match=r"\[0, 642\)"):
        read_region(d / "bad.txt", 642)
    np.save(d / "short.npy", np.ones(5, dtype=bool))
    with pytest.raises(InputError, match="one entry per base vertex"):
        read_region(d / "short.npy", 642)


def test_command_typed_errors(files):
    d = files
    v, f = icosphere(1)
    write_mesh(d / "closed.obj", v.numpy(), f.numpy())
    with pytest.raises(MeshError) as e:
        run_command(args(d, texture=d / "closed.obj"))
    assert e.value.problem == "texture_without_boundary"
    np.savetxt(d / "ring.txt", np.arange(10, 12), fmt="%d")
    with pytest.raises(MeshError) as e:
        run_command(args(d, region=d / "ring.txt"))
    assert e.value.problem == "region_not_disk"
    assert not (d / "out.obj").exists()


@pytest.mark.skipif(not registered(), reason="torchsurf.cli has no 'transfer' subcommand (see the texture report)")
def test_cli_transfer(files):
    d = files
    r = run_cli("transfer", d / "base.obj", d / "region.txt", d / "tex.png", d / "out.obj", "--model", "ncc",
                "--config", CONFIG, "--report", d / "r.json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert json.loads((d / "r.json").read_text())["mu"] == 100.0
    np.savetxt(d / "ring.txt", np.arange(10, 12), fmt="%d")
    r = run_cli("transfer", d / "base.obj", d / "ring.txt", d / "tex.png", d / "out2.obj", "--quiet")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "disk" in r.stderr
