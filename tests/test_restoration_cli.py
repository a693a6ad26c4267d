"""The restoration commands: outputs, reports, renders, bad input and interruption."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from conftest import run_cli, two_tetrahedra_sharing_vertex

from torchsurf.restoration import add_noise
from torchsurf.restoration.holes import cut_hole
from torchsurf.structures import Meshes, box, icosphere, write_mesh


@pytest.fixture
def noisy_box(tmp_path):
    v, f = box(8)
    clean = Meshes(v, f)
    noisy = add_noise(clean, 0.3, generator=torch.Generator().manual_seed(0))
    write_mesh(tmp_path / "clean.obj", v.numpy(), f.numpy())
    write_mesh(tmp_path / "noisy.obj", noisy.numpy(), f.numpy())
    return tmp_path


def test_denoise_writes_mesh_report_render(noisy_box):
    d = noisy_box
    r = run_cli("denoise", d / "noisy.obj", d / "out.obj", "--set", "max_iter=30", "--report", d / "r.json",
                "--render", d / "r.png", "--reference", d / "clean.obj", "--quiet")
    assert r.returncode == 0, r.stderr
    report = json.loads((d / "r.json").read_text())
    mesh = report["meshes"][0]
    assert mesh["iterations"] == 30 and len(mesh["energy"]) == 30 and mesh["energy"][-1] < mesh["energy_initial"]
    assert report["params"] == {"config": "denoise-gaussian", "max_iter": 30}
    assert report["reference"]["msae_rad2"] < 0.1 and report["seconds"] > 0
    assert (d / "r.png").read_bytes()[:4] == b"\x89PNG"
    assert Meshes.load(d / "out.obj").faces_packed().equal(Meshes.load(d / "noisy.obj").faces_packed())


def test_denoise_says_on_stderr_and_in_the_report_that_it_did_not_converge(noisy_box):
    d = noisy_box
    # the energy stop rule needs 10 iterations before it can stop: 3 never converge
    r = run_cli("denoise", d / "noisy.obj", d / "out.obj", "--set", "max_iter=3", "--report", d / "r.json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "warning: not converged after 3 iterations (stop rule 'energy'" in r.stderr
    mesh = json.loads((d / "r.json").read_text())["meshes"][0]
    assert mesh["converged"] is False and mesh["params"]["stop_rule"] == "energy"
    assert mesh["noise_level"] == pytest.approx(0.3, rel=0.25) and isinstance(mesh["safeguard"]["kept_input"], bool)


def test_denoise_never_overwrites_inputs_or_outputs(noisy_box):
    d = noisy_box
    before = (d / "noisy.obj").read_bytes()
    r = run_cli("denoise", d / "noisy.obj", d / "noisy.obj", "--overwrite", "--quiet")
    assert r.returncode == 2 and "is one of the inputs" in r.stderr
    r = run_cli("denoise", d / "noisy.obj", d / "clean.obj", "--quiet")
    assert r.returncode == 2 and "exists" in r.stderr
    assert (d / "noisy.obj").read_bytes() == before


@pytest.mark.parametrize("case, message", [
    ("non_manifold", "non-manifold"),
    ("flipped", "orient"),
    ("nan", "NaN"),
    ("bad_set", "unknown restoration parameters"),
    ("bad_value", "eps must be > 1"),
])
def test_bad_input_gives_one_line_error(tmp_path, case, message):
    v, f = icosphere(1)
    args = []
    if case == "non_manifold":
        v, f = two_tetrahedra_sharing_vertex()
    elif case == "flipped":
        f = f.clone()
        f[0] = f[0].flip(0)
    elif case == "nan":
        v = v.clone()
        v[3, 1] = float("nan")
    elif case == "bad_set":
        args = ["--set", "lamda=1"]
    else:
        args = ["--set", "eps=0.5"]
    path = tmp_path / "in.obj"
    text = "".join(f"v {x} {y} {z}\n" for x, y, z in v.tolist()) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f.tolist())
    path.write_text(text)
    for command in (["denoise", path, tmp_path / "o.obj"], ["fill-holes", path, tmp_path / "o.obj"],
                    ["complete", path, path, tmp_path / "o.obj"]):
        r = run_cli(*command, *args, "--quiet")
        assert r.returncode == 2, (command, r.stderr)
        assert message.lower() in r.stderr.lower() and len(r.stderr.strip().splitlines()) == 1
        assert "Traceback" not in r.stderr and not (tmp_path / "o.obj").exists()


def test_fill_holes_command(tmp_path):
    v, f = icosphere(3)
    cut = cut_hole(Meshes(v, f), 0, 0.5)
    cut.meshes.save(tmp_path / "holed.obj")
    r = run_cli("fill-holes", tmp_path / "holed.obj", tmp_path / "filled.obj", "--set", "max_iter=20",
                "--report", tmp_path / "r.json", "--quiet")
    assert r.returncode == 0, r.stderr
    filled = Meshes.load(tmp_path / "filled.obj")
    assert len(filled.topology.boundary_loops) == 0
    assert json.loads((tmp_path / "r.json").read_text())["filled_loops"] == 1


def test_complete_command_with_region_file(tmp_path):
    v, f = icosphere(3)
    mesh = Meshes(v, f)
    cap = (v[f].mean(1)[:, 2] > 0.8)
    sub_f = f[cap]
    used = torch.unique(sub_f)
    remap = torch.full((v.shape[0],), -1, dtype=torch.long)
    remap[used] = torch.arange(used.numel())
    Meshes(v[used] * 1.02, remap[sub_f]).save(tmp_path / "patch.obj")
    mesh.save(tmp_path / "sphere.obj")
    np.savetxt(tmp_path / "region.txt", torch.nonzero(cap).reshape(-1).numpy(), fmt="%d")
    r = run_cli("complete", tmp_path / "sphere.obj", tmp_path / "patch.obj", tmp_path / "done.obj", "--region",
                tmp_path / "region.txt", "--set", "max_iter=10", "--quiet")
    assert r.returncode == 0, r.stderr
    done = Meshes.load(tmp_path / "done.obj")
    assert len(done.topology.boundary_loops) == 0 and done.verts_packed().shape[0] == v.shape[0]


def test_ctrl_c_writes_nothing(tmp_path):
    v, f = icosphere(5)
    noisy = add_noise(Meshes(v, f), 0.3, generator=torch.Generator().manual_seed(0))
    write_mesh(tmp_path / "in.obj", noisy.numpy(), f.numpy())
    proc = subprocess.Popen([sys.executable, "-m", "torchsurf", "denoise", str(tmp_path / "in.obj"),
                             str(tmp_path / "out.obj"), "--report", str(tmp_path / "r.json"), "--set", "max_iter=100000",
                             "--set", "tol=0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)  # start-up, load, then inside the ADMM loop (it would run for hours)
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.obj"]
