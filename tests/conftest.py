import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# Tests run one intra-op thread: small tensors gain nothing from more, and a shared or loaded
# machine stalls badly when torch's threads oversubscribe its cores.
torch.set_num_threads(1)

DEVICES = ("cpu", "cuda")


def pytest_addoption(parser):
    parser.addoption("--device", choices=(*DEVICES, "all"), default="all",
                     help="devices of the tests that take `device` or `accelerator` (default: all available)")


def pytest_generate_tests(metafunc):
    """Run every test that takes ``device`` once per device chosen by ``--device``, and every test
    that takes ``accelerator`` (a CPU-parity check) once per chosen device other than the CPU. A
    chosen device that is not available gives a skipped test, not an error."""
    chosen = metafunc.config.getoption("device")
    for fixture, names in (("device", DEVICES), ("accelerator", DEVICES[1:])):
        if fixture not in metafunc.fixturenames:
            continue
        params = []
        for name in names if chosen == "all" else [n for n in names if n == chosen]:
            if name != "cuda" or torch.cuda.is_available():
                params.append(pytest.param(name, id=name))
            elif chosen == "cuda" or fixture == "accelerator":  # asked for, or nothing else to run
                params.append(pytest.param(name, id=name, marks=pytest.mark.skip(reason="CUDA is not available")))
        if not params:  # --device cpu: nothing to compare the CPU with
            params = [pytest.param(None, id="none", marks=pytest.mark.skip(reason="--device cpu"))]
        metafunc.parametrize(fixture, params, scope="module")  # module fixtures may take it too


DATA = Path(os.environ.get("TORCHSURF_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
MESH_DIR = DATA / "meshes"
SHARED_MESHES = sorted(MESH_DIR.glob("*")) if MESH_DIR.is_dir() else []


def shared_mesh_params():
    """One pytest param per shared mesh, or a single skipped param when the data is absent."""
    if not SHARED_MESHES:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no shared meshes under {MESH_DIR}"))]
    return [pytest.param(p, id=p.name, marks=pytest.mark.data) for p in SHARED_MESHES]


def two_tetrahedra_sharing_vertex():
    """A bow-tie of two closed tetrahedra glued at vertex 0 (non-manifold vertex)."""
    v = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1],
                      [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=torch.float64)
    tet = torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    other = torch.tensor([[0, 5, 4], [0, 4, 6], [0, 6, 5], [4, 5, 6]])
    return v, torch.cat([tet, other])


def run_cli(*args):
    """Run ``python -m torchsurf ARGS``; returns the completed process (text output)."""
    return subprocess.run([sys.executable, "-m", "torchsurf", *map(str, args)], capture_output=True, text=True)
