"""The semi-implicit osmosis step's backends: PARDISO and AMG against SuperLU, the choice by size,
the fallback when an optional package is absent, and the host assembly of ``I - tau A``."""

import sys

import numpy as np
import pytest
import scipy.sparse
import torch

import torchsurf.osmosis.schemes as schemes
from torchsurf.errors import InputError
from torchsurf.linalg import add_diagonal, to_scipy
from torchsurf.linalg import amg as amg_module
from torchsurf.linalg import pardiso as pardiso_module
from torchsurf.loop import run
from torchsurf.osmosis import LinearOsmosis, NonlinearOsmosis, OsmosisParams, SemiImplicitOsmosis, evolve

needs_pardiso = pytest.mark.skipif(not pardiso_module.pardiso_available(), reason="pypardiso / MKL not installed")
needs_amg = pytest.mark.skipif(not amg_module.amg_available(), reason="pyamg not installed")


def _shadow_case(B=1, C=3, H=24, W=30, seed=0):
    """Smooth positive images with a darker rectangle, the drift switched off on a band around it."""
    g = torch.Generator().manual_seed(seed)
    i, j = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    base = 0.3 + 0.4 * torch.sin(i / 5 + j / 7) ** 2
    v = base + 0.05 * torch.rand(B, C, H, W, generator=g, dtype=torch.float64) + 0.01
    inside = torch.zeros(B, 1, H, W, dtype=torch.bool)
    inside[..., H // 4:3 * H // 4, W // 4:3 * W // 4] = True
    v = v * torch.where(inside, 0.5, 1.0)
    band = torch.zeros_like(inside)  # two pixels either side of the rectangle's border
    band[..., H // 4 - 2:3 * H // 4 + 2, W // 4 - 2:3 * W // 4 + 2] = True
    band[..., H // 4 + 2:3 * H // 4 - 2, W // 4 + 2:3 * W // 4 - 2] = False
    return v, ~band


def _evolve(model, u0, solver, steps=3, tau=1e3):
    scheme = SemiImplicitOsmosis(model, u0, tau, solver=solver)
    return run(scheme, max_iter=steps, tol=0, progress=False).state["u"], scheme.backend


def _rel(a, b):
    return float((a - b).abs().max() / b.abs().max())


@pytest.fixture
def everything_by_size(monkeypatch):
    """Thresholds low enough for the small test images to take the optional backends."""
    monkeypatch.setattr(schemes, "PARDISO_MIN_NODES", 1)
    monkeypatch.setattr(schemes, "AMG_MIN_NODES", 1)


@needs_pardiso
@pytest.mark.parametrize("model_kind", ["linear", "nonlinear"])
def test_pardiso_gives_superlu_result(model_kind, everything_by_size):
    v, active = _shadow_case(B=2)
    model = LinearOsmosis(v, active) if model_kind == "linear" else NonlinearOsmosis(v, active, eps=1e-3)
    old, backend_old = _evolve(model, v, "superlu")
    new, backend_new = _evolve(model, v, "direct")
    assert (backend_old, backend_new) == ("superlu", "pardiso")
    assert _rel(new, old) < 1e-8
    assert torch.allclose(new.sum((2, 3)), v.sum((2, 3)), rtol=1e-10)  # mass (SuperLU: 3e-11 here)


def _extended_reference(M, b):
    """``M^-1 b`` refined with long-double residuals until it stops changing: the exact solution to
    double precision, against which each backend's own rounding shows."""
    lu = schemes.lu_factor(M.tocsc())
    rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
    data, x = M.data.astype(np.longdouble), lu.solve(b).astype(np.longdouble)
    for _ in range(4):
        Mx = np.zeros(M.shape[0], dtype=np.longdouble)
        np.add.at(Mx, rows, data * x[M.indices])
        x = x + lu.solve((b - Mx).astype(np.float64))
    return x.astype(np.float64)


@needs_pardiso
def test_pardiso_refinement_on_the_ill_conditioned_nonlinear_step():
    """With eps = 1e-7 the conductances span ten decades (g up to 1e7, tau g up to 1e10); PARDISO's
    extended-precision refinement still lands within 1e-10 of the exact solution."""
    v, active = _shadow_case(C=1, H=40, W=48)
    model = NonlinearOsmosis(v, active, eps=1e-7)
    c, theta = model.coefficients(v)
    M = model.flux.implicit_system(c[0, 0], theta[0, 0], 1e3)
    assert M.data.max() > 1e9
    b = v[0, 0].reshape(-1).numpy()
    exact = _extended_reference(M, b)
    x = pardiso_module.PardisoLU(M).solve(b)
    assert np.abs(x - exact).max() / np.abs(exact).max() < 1e-10


@needs_amg
def test_amg_gives_superlu_result_on_the_linear_model(everything_by_size):
    v, active = _shadow_case(B=2, H=40, W=48)
    model = LinearOsmosis(v, active)
    old, _ = _evolve(model, v, "superlu", steps=4)
    new, backend = _evolve(model, v, "auto", steps=4)
    assert backend == "amg"
    assert _rel(new, old) < 1e-8


def test_solver_selection_by_size(monkeypatch):
    monkeypatch.setattr(schemes, "pardiso_available", lambda: True)
    monkeypatch.setattr(schemes, "amg_available", lambda: True)
    small, large = schemes.PARDISO_MIN_NODES - 1, max(schemes.PARDISO_MIN_NODES, schemes.AMG_MIN_NODES)
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert schemes.select_solver("direct", small, False, cpu) == "superlu"
    assert schemes.select_solver("direct", large, False, cpu) == "pardiso"
    assert schemes.select_solver("auto", large, False, cpu) == "pardiso"  # non-linear: LU
    assert schemes.select_solver("auto", large, True, cpu) == "amg"  # linear: AMG
    assert schemes.select_solver("auto", schemes.AMG_MIN_NODES - 1, True, cpu) == \
        ("pardiso" if schemes.AMG_MIN_NODES - 1 >= schemes.PARDISO_MIN_NODES else "superlu")
    assert schemes.select_solver("superlu", large, True, cpu) == "superlu"
    assert schemes.select_solver("bicgstab", large, True, cpu) == "bicgstab"
    for solver in ("auto", "direct"):  # CUDA tensors keep the host SuperLU path
        assert schemes.select_solver(solver, large, True, cuda) == "superlu"
    with pytest.warns(UserWarning, match="superlu runs instead"):
        assert schemes.select_solver("pardiso", large, False, cuda) == "superlu"


@pytest.fixture
def extras_absent(monkeypatch):
    """pyamg and pypardiso as if not installed (their imports fail)."""
    monkeypatch.setitem(sys.modules, "pyamg", None)
    monkeypatch.setitem(sys.modules, "pypardiso", None)
    for probe in (amg_module._pyamg, pardiso_module._mkl):
        probe.cache_clear()
    yield
    monkeypatch.undo()
    for probe in (amg_module._pyamg, pardiso_module._mkl):
        probe.cache_clear()


def test_fallback_to_superlu_when_the_extras_are_absent(extras_absent, everything_by_size):
    assert not amg_module.amg_available() and not pardiso_module.pardiso_available()
    v, active = _shadow_case()
    for model in (LinearOsmosis(v, active), NonlinearOsmosis(v, active, eps=1e-3)):
        old, _ = _evolve(model, v, "superlu", steps=2)
        for solver in ("auto", "direct"):
            new, backend = _evolve(model, v, solver, steps=2)
            assert backend == "superlu" and torch.equal(new, old)  # the old path, bit for bit
        for solver in ("amg", "pardiso"):
            with pytest.warns(UserWarning, match=f"solver='{solver}' needs"):
                new, backend = _evolve(model, v, solver, steps=2)
            assert backend == "superlu" and torch.equal(new, old)
    params = OsmosisParams(model="linear", T=2000.0)
    assert evolve(v, v, active, params, progress=False).report()["backend"] == "superlu"
    assert evolve(v, v, active, params.replace(scheme="explicit", tau=0.1, T=0.2),
                  progress=False).report()["backend"] is None
    with pytest.raises(InputError, match="needs pypardiso"):
        pardiso_module.PardisoLU(scipy.sparse.identity(4, format="csr"))
    with pytest.raises(InputError, match="needs pyamg"):
        amg_module.AMGSolver(scipy.sparse.identity(4, format="csr"))


def test_bad_solver_input_raises_input_error():
    v, active = _shadow_case(C=1)
    with pytest.raises(InputError, match="solver must be one of"):
        SemiImplicitOsmosis(LinearOsmosis(v, active), v, 10.0, solver="umfpack")
    with pytest.raises(InputError, match="solver"):
        OsmosisParams(solver="umfpack")
    with pytest.raises(InputError, match="u0 must be a finite tensor"):
        SemiImplicitOsmosis(LinearOsmosis(v, active), v * float("nan"), 10.0, solver="auto")


def test_host_assembly_is_the_coo_system_bit_for_bit(device):
    v, active = _shadow_case(B=2, C=2)
    model = NonlinearOsmosis(v.to(device), active.to(device), eps=1e-3)
    c, theta = model.coefficients(v.to(device) * 1.1)
    M = model.flux.implicit_system(c[1, 0], theta[1, 0], 250.0)
    ref = to_scipy(add_diagonal(model.flux.matrix(c[1, 0], theta[1, 0]), 1.0, scale=-250.0))
    assert M.has_sorted_indices
    for a, b in ((M.indptr, ref.indptr), (M.indices, ref.indices), (M.data, ref.data)):
        assert np.array_equal(a, b)


def test_auto_on_the_device_keeps_its_result_there(device, everything_by_size):
    v, active = _shadow_case(B=1, C=2)
    model = LinearOsmosis(v.to(device), active.to(device))
    u, backend = _evolve(model, v.to(device), "auto", steps=2)
    old, _ = _evolve(LinearOsmosis(v, active), v, "superlu", steps=2)
    assert u.device.type == device and _rel(u.cpu(), old) < 1e-8
    if device == "cuda":
        assert backend == "superlu"
