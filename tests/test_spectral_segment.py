"""p-spectral segmentation (thesis §4.4.3) on shapes made in code, the preset file and the CLI."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import run_cli

from torchsurf.errors import InputError
from torchsurf.spectral import PRESETS, load_params
from torchsurf.spectral.examples import dumbbell, geodesic_sphere, three_lobes
from torchsurf.spectral.segmentation import kmeans, segment
from torchsurf.structures import Meshes, write_mesh

FAST = {"method": "pgd", "continuation_step": 0.4, "continuation_iter": 150, "max_iter": 400}
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "segment.yaml"


def best_match(labels: torch.Tensor, truth: torch.Tensor, k: int) -> float:
    """Fraction of vertices labelled as ``truth`` under the best relabelling."""
    return max(float((torch.tensor(perm)[labels] == truth).double().mean()) for perm in itertools.permutations(range(k)))


def test_dumbbell_splits_at_the_neck():
    v, f, side = dumbbell(15, 12)
    seg = segment(Meshes([v], [f]), "segment", p=1.2, k=2, **FAST)
    assert best_match(seg.labels, side, 2) >= 0.95
    assert float(seg.eigen.porth.max()) < 1e-10


def test_three_lobes_are_found():
    v, f, lobe = three_lobes(2)
    seg = segment(Meshes([v], [f]), "segment", p=1.2, k=3, **FAST)
    u = v / v.norm(dim=1, keepdim=True)
    ang = torch.arange(3, dtype=torch.float64) * (2 * torch.pi / 3)
    lobes = (u[:, :2] @ torch.stack([ang.cos(), ang.sin()])).amax(1) > 0.7  # the lobes, not the central body
    assert int(lobes.sum()) == 75
    assert best_match(seg.labels[lobes], lobe[lobes], 3) == 1.0
    assert best_match(seg.labels, lobe, 3) >= 0.85


@pytest.mark.parametrize("n", [1, 3, 6])
def test_geodesic_sphere_counts_and_orientation(n):
    v, f = geodesic_sphere(n)
    assert v.shape == (10 * n * n + 2, 3) and f.shape == (20 * n * n, 3)
    Meshes([v], [f])  # valid: closed, manifold, the shared edge points merged
    assert float((v.norm(dim=1) - 1).abs().max()) < 1e-15
    normals = torch.linalg.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert bool(((normals * v[f].mean(1)).sum(1) > 0).all())  # outward, as the icosahedron's


def test_three_lobes_on_a_geodesic_sphere():
    v, f, lobe = three_lobes(frequency=6)
    r = v.norm(dim=1)
    assert abs(float(r.max()) - (0.35 + 1.6)) < 1e-12  # a vertex at the tip of lobe 0, direction (1, 0, 0)
    assert int(lobe[r.argmax()]) == 0 and int(torch.bincount(lobe, minlength=3).min()) > 0.3 * v.shape[0]


def test_kmeans_separates_clusters():
    gen = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]], dtype=torch.float64)
    truth = torch.arange(3).repeat_interleave(30)
    X = centres[truth] + 0.3 * torch.randn(90, 2, dtype=torch.float64, generator=gen)
    labels, inertia = kmeans(X, 3, seed=1)
    assert best_match(labels, truth, 3) == 1.0 and float(inertia) < 90 * 0.3 ** 2 * 2 * 2


def test_config_file_equals_the_preset():
    assert yaml.safe_load(CONFIG.read_text()) == PRESETS["segment"]
    assert load_params(CONFIG) == load_params("segment")


def test_segment_cli(tmp_path):
    v, f, side = dumbbell(11, 10)
    mesh = tmp_path / "dumbbell.obj"
    write_mesh(mesh, v.numpy(), f.numpy())
    out, report, png = tmp_path / "seg", tmp_path / "r.json", tmp_path / "seg.png"
    proc = run_cli("segment", mesh, out, "--k", 2, "--p", 1.5, "--method", "pgd", "--set", "continuation_step=0.5",
                   "--set", "max_iter=300", "--report", report, "--render", png, "--quiet")
    assert proc.returncode == 0, proc.stderr
    labels = np.load(tmp_path / "seg.npy")
    assert labels.shape == (v.shape[0],) and set(labels.tolist()) == {0, 1}
    assert best_match(torch.as_tensor(labels), side, 2) >= 0.95
    import trimesh

    coloured = trimesh.load(tmp_path / "seg.ply", process=False)
    assert len(np.unique(coloured.visual.vertex_colors[:, :3], axis=0)) == 2
    rep = json.loads(report.read_text())
    for key in ("lambda_rp", "lambda_ols", "rmsr", "porth", "iterations", "seconds", "segment_sizes"):
        assert key in rep
    assert rep["p"] == 1.5 and rep["method"] == "pgd" and sum(rep["segment_sizes"]) == v.shape[0]
    assert png.stat().st_size > 0


def test_segment_cli_bad_input(tmp_path):
    v, f, _ = dumbbell(7, 6)
    mesh = tmp_path / "m.obj"
    write_mesh(mesh, v.numpy(), f.numpy())
    (tmp_path / "o.npy").write_bytes(b"")
    for args, message in (([], "exists"), (["--overwrite", "--p", "0.9"], "p must be > 1")):
        proc = run_cli("segment", mesh, tmp_path / "o", *args)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert message in proc.stderr
    assert (tmp_path / "o.npy").read_bytes() == b""  # nothing written before the checks
    with pytest.raises(InputError, match="weights must be one of"):
        load_params("segment", {"weights": "bogus"})
    with pytest.raises(InputError, match="unknown spectral parameters"):
        load_params({"bogus": 1})
