"""Start-up: ``--help`` and calls that stop at their argument, input or output checks load no
method code (no torch, scipy, matplotlib, kornia, trimesh), and the lazy packages export the same
objects as their submodules."""

import importlib
import json
import subprocess
import sys

import pytest

HEAVY = ("torch", "numpy", "scipy", "matplotlib", "kornia", "trimesh", "tqdm", "PIL")
PACKAGES = ("torchsurf", "torchsurf.restoration", "torchsurf.osmosis", "torchsurf.spectral", "torchsurf.texture",
            "torchsurf.meshosmosis", "torchsurf.batch")

PROBE = """
import contextlib, io, json, sys
from torchsurf.cli import main
err = io.StringIO()
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
    try:
        rc = main(sys.argv[1:])
    except SystemExit as exc:
        rc = exc.code
print(json.dumps({"rc": rc, "err": err.getvalue(), "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


def probe(*args) -> dict:
    """Run the CLI on ``args`` in a fresh interpreter: exit status, stderr, heavy modules loaded."""
    p = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True, check=True)
    return json.loads(p.stdout)


@pytest.mark.parametrize("args", [["--help"], ["denoise", "--help"], ["osmosis", "mesh-field", "--help"],
                                  ["batch", "--help"], ["segment"], ["denoise", "a.obj", "b.obj", "--threads", "0"]],
                         ids=["help", "denoise-help", "mesh-field-help", "batch-help", "missing-arg", "bad-threads"])
def test_help_and_argument_errors_load_no_method_code(args):
    r = probe(*args)
    assert r["rc"] == (0 if "--help" in args else 2)
    assert r["loaded"] == []


def test_output_and_input_errors_load_no_method_code(tmp_path):
    mesh, image, out = tmp_path / "m.obj", tmp_path / "i.png", tmp_path / "out.obj"
    for p in (mesh, image, out, tmp_path / "seg.npy"):
        p.write_text("x")
    missing = tmp_path / "nope.obj"
    cases = [
        (["denoise", mesh, out], "exists"),
        (["denoise", mesh, mesh, "--overwrite"], "one of the inputs"),
        (["denoise", missing, tmp_path / "o.obj"], "no such mesh file"),
        (["complete", mesh, missing, tmp_path / "o.obj"], "no such patch mesh file"),
        (["fill-holes", mesh, tmp_path / "o.obj", "--reference", missing], "no such reference mesh file"),
        (["segment", mesh, tmp_path / "seg"], "exists"),
        (["transfer", mesh, tmp_path / "r.txt", image, tmp_path / "o.obj"], "no such region file"),
        (["clone", mesh, mesh, mesh, out], "exists"),
        (["inpaint", mesh, "holes", out], "exists"),
        (["osmosis", "remove-shadow", tmp_path / "nope.png", image, tmp_path / "o.png"], "no such image file"),
        (["osmosis", "compact", image, image], "one of the inputs"),
        (["osmosis", "mesh-field", mesh, tmp_path / "f.npy", tmp_path / "o.npy"], "no such field file"),
        (["info", missing], "no such mesh file"),
        (["demo", "--out", tmp_path], "exists"),
        (["batch", "denoise", tmp_path / "nope", tmp_path / "o"], "does not exist"),
    ]
    for name in ("noisy.obj", "denoised.obj", "before_after.png", "convergence.png", "metrics.json"):
        (tmp_path / name).write_text("x")  # the demo's outputs exist
    for args, message in cases:
        r = probe(*args)
        assert r["rc"] == 2 and r["err"].count("\n") == 1, (args, r)
        assert message in r["err"], (args, r)
        assert r["loaded"] == [], (args, r)


def test_lazy_packages_export_the_submodules_objects():
    for name in PACKAGES:
        package = importlib.import_module(name)
        assert set(package.__all__) <= set(dir(package))
        for attr in package.__all__:
            value = getattr(package, attr)
            owner = importlib.import_module(getattr(value, "__module__", None) or name)
            assert getattr(owner, attr, value) is value, f"{name}.{attr}"
        with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
            package.not_a_name  # noqa: B018
    import torchsurf
    from torchsurf.structures import Meshes

    assert torchsurf.Meshes is Meshes and torchsurf.ops is sys.modules["torchsurf.ops"]


def test_a_name_shared_with_its_submodule_stays_the_function():
    """``osmosis.evolve`` and ``texture.transfer`` are functions named like their modules; loading
    the module first (as ``osmosis.shadow`` does) must not replace the package's name by it."""
    code = ("import torchsurf.osmosis.shadow, torchsurf.texture.setup, types\n"
            "from torchsurf.osmosis import evolve, ssim\n"
            "from torchsurf.texture import transfer, assemble\n"
            "print(all(isinstance(f, types.FunctionType) for f in (evolve, ssim, transfer, assemble)))\n"
            "import torchsurf.osmosis.evolve as m; from torchsurf.osmosis.evolve import evolve as e\n"
            "print(m is e is evolve)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.split() == ["True", "True"]
