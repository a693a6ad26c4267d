"""``torchsurf batch``: a folder run with a bad item, resuming, batching, torchrun, bad input."""

import filecmp
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli

from torchsurf.batch import Item, group_items, run_folder
from torchsurf.batch.distributed import World
from torchsurf.batch.plan import SIZE_RATIO, assign_ranks
from torchsurf.batch.runner import _run_group
from torchsurf.batch.tasks import Task
from torchsurf.errors import InputError
from torchsurf.restoration.noise import add_noise
from torchsurf.structures import Meshes
from torchsurf.structures.primitives import box, icosphere

FAST = ["--set", "max_iter=4"]


def make_folder(path: Path, n: int, broken: bool = True) -> Path:
    """``n`` noisy small meshes of two sizes (and one broken file)."""
    path.mkdir()
    for i in range(n):
        v, f = box(2 + i % 2) if i % 2 else icosphere(1)
        m = Meshes(v, f)
        m.with_verts(add_noise(m, 0.2, generator=torch.Generator().manual_seed(i))).save(path / f"m{i:02d}.obj")
    if broken:
        (path / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")
    return path


def read_report(out: Path) -> dict:
    lines = (out / "report.jsonl").read_text().splitlines()
    return {r["item"]: r for r in map(json.loads, lines)}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return make_folder(tmp_path_factory.mktemp("batch") / "in", 19)


def test_bad_item_is_reported_and_a_second_run_skips_the_rest(folder, tmp_path):
    out = tmp_path / "out"
    p = run_cli("batch", "denoise", folder, out, *FAST, "--quiet")
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == [
        f"torchsurf batch: broken.obj: MeshError: {folder / 'broken.obj'}: 1 faces index vertices outside [0, 2): faces 0"]
    report = read_report(out)
    assert len(report) == 20
    assert sorted(k for k, r in report.items() if r["status"] == "ok") == [f"m{i:02d}.obj" for i in range(19)]
    assert report["broken.obj"]["status"] == "failed" and "outside [0, 2)" in report["broken.obj"]["error"]
    assert all(r["metrics"]["iterations"] == 4 and r["batch_size"] > 1 and r["metrics"]["params"]["max_iter"] == 4
               and r["metrics"]["converged"] is False and 0.1 < r["metrics"]["noise_level"] < 0.4
               for k, r in report.items() if k != "broken.obj")
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("m*.obj")}
    assert len(stamps) == 19 and not (out / "broken.obj").exists()

    again = run_cli("batch", "denoise", folder, out, *FAST)
    assert again.returncode == 1
    assert "denoise: 0 done, 1 failed, 19 skipped (finished earlier)" in again.stdout
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("m*.obj")} == stamps
    assert read_report(out) == report | {"broken.obj": read_report(out)["broken.obj"]}


def test_batched_calls_equal_one_item_per_call(folder, tmp_path):
    a = run_folder("denoise", folder, tmp_path / "a", assignments=FAST[1:], progress=False)
    b = run_folder("denoise", folder, tmp_path / "b", assignments=FAST[1:], max_batch=1, progress=False)
    assert a.n_failed == b.n_failed == 1
    assert max(r["batch_size"] for r in a.records) > 1 and max(r["batch_size"] for r in b.records) == 1
    names = [r["item"] for r in a.records if r["status"] == "ok"]
    assert len(names) == 19
    assert all(filecmp.cmp(tmp_path / "a" / n, tmp_path / "b" / n, shallow=False) for n in names)


def test_torchrun_two_ranks_match_one_process(tmp_path):
    src = make_folder(tmp_path / "in", 6, broken=False)
    one = run_folder("denoise", src, tmp_path / "one", assignments=FAST[1:], progress=False)
    assert one.exit_code == 0
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    p = subprocess.run([*torchrun, "-m", "torchsurf", "batch", "denoise", src, tmp_path / "two", *FAST, "--quiet"],
                       check=False, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    report = read_report(tmp_path / "two")
    assert sorted(report) == [f"m{i:02d}.obj" for i in range(6)]
    assert {r["rank"] for r in report.values()} == {0, 1}  # both ranks worked, each item once
    assert all(r["status"] == "ok" for r in report.values())
    assert all(filecmp.cmp(tmp_path / "one" / n, tmp_path / "two" / n, shallow=False) for n in report)


def test_a_failing_group_is_rerun_item_by_item(tmp_path):
    def run(items, params, outputs):
        if "bad" in items:
            raise RuntimeError("diverged")
        return [{"value": x} for x in items]

    task = Task("t", (".x",), lambda p, d: [d / p.name], lambda c, a: None, lambda p, d: p, len, run)
    items = [Item(n, tmp_path / n, (tmp_path / "out" / n,)) for n in ("a", "bad", "c")]
    records = _run_group(task, None, items, ["a", "bad", "c"], [0.0] * 3, World(0, 1, "cpu"))
    assert [(r["item"], r["status"], r["batch_size"]) for r in records] == [
        ("a", "ok", 1), ("bad", "failed", 1), ("c", "ok", 1)]
    assert records[1]["error"] == "RuntimeError: diverged" and records[0]["metrics"] == {"value": "a"}


def test_groups_and_rank_shares():
    sizes = [5, 100, 7, 9, 180, 11, 3, 40, 41, 90]
    groups = group_items(sizes, max_batch=3)
    assert sorted(i for g in groups for i in g) == list(range(len(sizes)))
    assert all(len(g) <= 3 and max(sizes[i] for i in g) <= SIZE_RATIO * min(sizes[i] for i in g) for g in groups)
    assert all(len(g) == 1 for g in group_items(sizes, 8, batchable=False))
    shares = assign_ranks(sizes, 3)
    assert sorted(i for s in shares for i in s) == list(range(len(sizes)))
    loads = [sum(sizes[i] for i in s) for s in shares]
    assert max(loads) - min(loads) <= max(sizes)
    assert assign_ranks(sizes, 3) == shares


def test_bad_folder_input(folder, tmp_path):
    for args, message in (((tmp_path / "nope", tmp_path / "o"), "does not exist"),
                          ((folder, folder), "must differ"),
                          ((tmp_path, tmp_path / "o"), "holds no .obj")):
        p = run_cli("batch", "denoise", *args)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and message in p.stderr
    p = run_cli("batch", "denoise", folder, tmp_path / "o", "--set", "lam=-1")
    assert p.returncode == 2 and "lam must be >= 0" in p.stderr
    with pytest.raises(InputError, match="unknown batch task"):
        run_folder("nope", folder, tmp_path / "o")
    assert not (tmp_path / "o").exists()
    shutil.rmtree(tmp_path, ignore_errors=True)


def make_images(path: Path, shapes) -> tuple[Path, Path]:
    """Shadowed RGB ramps of the given (H, W) in ``path/in`` and their band masks in ``path/masks``
    (black = band), the last image without a mask."""
    from PIL import Image

    src, masks = path / "in", path / "masks"
    src.mkdir()
    masks.mkdir()
    for n, (h, w) in enumerate(shapes):
        i, j = np.mgrid[0:h, 0:w]
        clean = np.stack([0.3 + 0.4 * j / w, 0.5 + 0.1 * np.sin((i + n) / 3), 0.4 + 0.2 * i / h], -1)
        shade = np.ones((h, w))
        shade[h // 4:3 * h // 4, w // 4:3 * w // 4] = 0.5
        band = np.zeros((h, w), bool)
        band[h // 4 - 1:3 * h // 4 + 1, w // 4 - 1:3 * w // 4 + 1] = True
        band[h // 4 + 1:3 * h // 4 - 1, w // 4 + 1:3 * w // 4 - 1] = False
        Image.fromarray(np.round(255 * clean * shade[..., None]).astype(np.uint8)).save(src / f"im{n}.png")
        if n < len(shapes) - 1:
            Image.fromarray(np.where(band, 0, 255).astype(np.uint8)).save(masks / f"im{n}.png")
    return src, masks


def test_osmosis_folder_batches_images_of_one_size_like_the_single_command(tmp_path):
    src, masks = make_images(tmp_path, [(20, 24), (20, 24), (16, 18), (20, 24)])
    steps = ["--set", "T=2000"]  # round(T / tau) + 1 = 3 steps
    p = run_cli("batch", "osmosis-remove-shadow", src, tmp_path / "out", "--mask-dir", masks, *steps, "--quiet")
    assert p.returncode == 1 and p.stderr.strip() == f"torchsurf batch: im3.png: InputError: im3.png: no mask {masks / 'im3.png'}"
    report = read_report(tmp_path / "out")
    assert [(k, r["status"], r["batch_size"]) for k, r in sorted(report.items())] == [
        ("im0.png", "ok", 2), ("im1.png", "ok", 2), ("im2.png", "ok", 1), ("im3.png", "failed", 1)]
    assert all(r["metrics"]["steps"] == 3 for r in report.values() if r["status"] == "ok")
    for n in range(3):
        single = tmp_path / f"single{n}.png"
        q = run_cli("osmosis", "remove-shadow", src / f"im{n}.png", masks / f"im{n}.png", single, *steps, "--quiet")
        assert q.returncode == 0, q.stderr
        assert filecmp.cmp(single, tmp_path / "out" / f"im{n}.png", shallow=False)
    q = run_cli("batch", "osmosis-remove-shadow", src, tmp_path / "o2")
    assert q.returncode == 2 and "needs a mask folder (--mask-dir)" in q.stderr


def test_segment_folder_batched_equals_one_per_call(tmp_path):
    from torchsurf.spectral.examples import dumbbell

    src = tmp_path / "in"
    src.mkdir()
    for n, neck in enumerate((0.15, 0.2, 0.25)):
        v, f, _ = dumbbell(11, 12, neck=neck)
        Meshes(v, f).save(src / f"d{n}.obj")
    fast = ["p=1.8", "tol=1e-5"]
    a = run_folder("segment", src, tmp_path / "a", assignments=fast, progress=False)
    b = run_folder("segment", src, tmp_path / "b", assignments=fast, max_batch=1, progress=False)
    assert a.exit_code == b.exit_code == 0
    assert [r["batch_size"] for r in a.records] == [3, 3, 3] and [r["batch_size"] for r in b.records] == [1, 1, 1]
    for n, (ra, rb) in enumerate(zip(a.records, b.records)):  # per-graph convergence: equal up to tol
        la, lb = np.load(tmp_path / "a" / f"d{n}.npy"), np.load(tmp_path / "b" / f"d{n}.npy")
        assert np.array_equal(la, lb) and sorted(np.unique(la)) == [0, 1]
        assert np.allclose(ra["metrics"]["lambda_rp"], rb["metrics"]["lambda_rp"], rtol=1e-5)
        assert (tmp_path / "a" / f"d{n}.ply").is_file()
    assert a.records[0]["metrics"]["segment_sizes"] == np.bincount(np.load(tmp_path / "a" / "d0.npy")).tolist()
