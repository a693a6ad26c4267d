"""``torchsurf osmosis`` commands: outputs, report, render, typed one-line errors (exit 2), and
inputs never overwritten. One test runs ``python -m torchsurf``; the others call ``cli.main``
in-process (the same code path without a second torch import)."""

import json

import numpy as np
import pytest
from conftest import run_cli
from PIL import Image

from torchsurf.cli import main


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 30 x 32 RGB ramp with a hard shadow, its band mask (black = band) and ground truth."""
    d = tmp_path_factory.mktemp("osmosis")
    i, j = np.mgrid[0:30, 0:32]
    clean = np.stack([0.3 + 0.4 * j / 32, 0.5 + 0.1 * np.sin(i / 3), 0.4 + 0.2 * i / 30], -1)
    shade = np.ones((30, 32))
    shade[8:22, 9:23] = 0.5
    band = np.zeros((30, 32), bool)
    band[7:23, 8:24] = True
    band[9:21, 10:22] = False
    paths = {"image": d / "in.png", "mask": d / "mask.png", "truth": d / "clean.png", "dir": d}
    Image.fromarray(np.round(255 * clean * shade[..., None]).astype(np.uint8)).save(paths["image"])
    Image.fromarray(np.where(band, 0, 255).astype(np.uint8)).save(paths["mask"])
    Image.fromarray(np.round(255 * clean).astype(np.uint8)).save(paths["truth"])
    return paths


def test_remove_shadow_outputs_report_render(scene):
    d = scene["dir"]
    r = run_cli("osmosis", "remove-shadow", scene["image"], scene["mask"], d / "out.png", "--reference",
                scene["truth"], "--report", d / "out.json", "--render", d / "side.png", "--quiet")
    assert r.returncode == 0, r.stderr
    out = np.asarray(Image.open(d / "out.png"))
    assert out.shape == (30, 32, 3) and out.dtype == np.uint8
    report = json.loads((d / "out.json").read_text())
    assert report["params"]["model"] == "nonlinear" and report["steps"] == [11]
    assert report["reference"]["result"]["ssim"] > report["reference"]["input"]["ssim"]
    assert np.asarray(Image.open(d / "side.png")).shape == (30, 3 * 32 + 2 * 4, 3)


def test_linear_model_and_set_override(scene):
    d = scene["dir"]
    assert main(["osmosis", "remove-spotlight", str(scene["image"]), str(scene["mask"]), str(d / "lin.png"),
                 "--model", "linear", "--set", "T=2000", "--report", str(d / "lin.json"), "--quiet"]) == 0
    report = json.loads((d / "lin.json").read_text())
    assert report["config"] == "shadow-linear" and report["params"]["model"] == "linear" and report["steps"] == [3]


def test_compact_with_detected_and_given_edges(scene):
    d = scene["dir"]
    assert main(["osmosis", "compact", str(scene["truth"]), str(d / "cdr.png"), "--report", str(d / "cdr.json"),
                 "--quiet"]) == 0
    report = json.loads((d / "cdr.json").read_text())
    assert np.asarray(Image.open(d / "cdr.png")).ndim == 2  # grey reconstruction
    assert 0 < report["reference"]["result"]["ssim"] <= 1
    assert main(["osmosis", "compact", str(scene["truth"]), str(d / "cdr2.png"), "--mask", str(scene["mask"]),
                 "--quiet"]) == 0


@pytest.mark.parametrize("case", ["missing", "size", "same_as_input", "exists", "unstable"])
def test_bad_input_exits_2_with_one_line(scene, case, capsys):
    d = scene["dir"]
    image, mask = scene["image"], scene["mask"]
    before = image.read_bytes()
    args = {"missing": (d / "nope.png", mask, d / "x1.png"),
            "size": (scene["truth"], d / "small.png", d / "x2.png"),
            "same_as_input": (image, mask, image),
            "exists": (image, mask, mask),
            "unstable": (image, mask, d / "x3.png", "--scheme", "explicit", "--set", "tau=1.0")}[case]
    if case == "size":
        Image.fromarray(np.zeros((5, 5), np.uint8)).save(d / "small.png")
    capsys.readouterr()
    assert main(["osmosis", "remove-shadow", *map(str, args), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("torchsurf: ")
    assert {"missing": "no such image", "size": "pixels", "same_as_input": "one of the inputs",
            "exists": "one of the inputs", "unstable": "stability bound"}[case] in lines[0]
    assert image.read_bytes() == before
