"""The denoising ADMM as a differentiable layer: gradcheck through one iteration (vertices and
lam), finite differences through several unrolled iterations, the same forward map as the
plain scheme, input errors, and the learning example's quick mode."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.ops import face_normals
from torchsurf.ops.geometry import edge_lengths, mean_edge_length
from torchsurf.restoration import (
    DenoiseLayer,
    add_noise,
    load_params,
    restore,
    unrolled_denoise,
)
from torchsurf.restoration.admm import RestorationScheme
from torchsurf.restoration.energy import interior_edges
from torchsurf.structures import Meshes, box, icosphere

ROOT = Path(__file__).resolve().parents[1]
PARAMS = load_params("denoise-gaussian")


def noisy_mesh(n=2, gamma=0.2, seed=0):
    clean = Meshes(*box(n))
    return clean, clean.with_verts(add_noise(clean, gamma, generator=torch.Generator().manual_seed(seed)))


def kink_margins(meshes, params):
    """Distances of the first iteration's discrete choices from their switching points, in
    normalised units: ``(angle margin (degrees) of M_E, knot margin of the firm threshold,
    counts of sharp edges in its zero / shrink / identity branches)``. At iteration 1
    ``rho1 = 0``, so the firm threshold's input is ``r = DN(V0)``."""
    v, topo = meshes.verts_packed(), meshes.topology
    v = (v - v.mean(0)) / mean_edge_length(v, topo)
    ids, fa, fb = interior_edges(meshes)
    n = face_normals(v, meshes.faces_packed())
    angle = torch.rad2deg(torch.acos((n[fa] * n[fb]).sum(1).clamp(-1, 1)))
    sharp = angle > params.threshold
    r = (edge_lengths(v, topo.edges[ids])[:, None] * (n[fa] - n[fb])).norm(dim=1)[sharp]
    knots = (math.sqrt(2 * params.a) / params.beta1, math.sqrt(2 / params.a))
    margin = torch.minimum((r - knots[0]).abs(), (r - knots[1]).abs()).min()
    branches = (int((r < knots[0]).sum()), int(((r > knots[0]) & (r < knots[1])).sum()), int((r > knots[1]).sum()))
    return float((angle - params.threshold).abs().min()), float(margin), branches


def armijo_choices(monkeypatch, f, *args):
    """The accepted Armijo steps of every V-step gradient step while ``f(*args)`` runs."""
    taken = []
    original = RestorationScheme.armijo_steps

    def record(self, *a):
        out = original(self, *a)
        taken.append(out[0].tolist())
        return out

    monkeypatch.setattr(RestorationScheme, "armijo_steps", record)
    with torch.no_grad():
        f(*args)
    monkeypatch.setattr(RestorationScheme, "armijo_steps", original)
    return taken


def test_gradcheck_one_iteration_wrt_vertices_and_lam(monkeypatch):
    _, noisy = noisy_mesh()
    x = noisy.verts_packed().clone().requires_grad_()
    lam = torch.tensor([0.3], dtype=torch.float64, requires_grad=True)

    def one_iteration(x, lam):
        return unrolled_denoise(noisy.with_verts(x), PARAMS, 1, lam=lam)

    # The check is meaningful only away from the kinks of the piecewise-smooth map (gradcheck
    # perturbs by 1e-6): every dihedral angle is >= 0.1 degree from the mask threshold, every
    # sharp edge's |r| >= 1e-3 from the firm threshold's knots, with all three branches used,
    # and the Armijo steps do not change under perturbations 10x larger than gradcheck's.
    angle_margin, knot_margin, branches = kink_margins(noisy, PARAMS)
    assert angle_margin > 0.1 and knot_margin > 1e-3 and min(branches) >= 5
    choices = armijo_choices(monkeypatch, one_iteration, x.detach(), lam.detach())
    assert len({tuple(c) for c in choices}) > 1  # backtracking does happen in this iteration
    g = torch.Generator().manual_seed(1)
    for _ in range(3):
        dx = 1e-5 * torch.randn(x.shape, dtype=x.dtype, generator=g)
        assert armijo_choices(monkeypatch, one_iteration, x.detach() + dx, lam.detach() * (1 + 1e-5)) == choices
    assert torch.autograd.gradcheck(one_iteration, (x, lam), eps=1e-6, atol=1e-7, rtol=1e-5)


def normal_loss(verts, clean):
    faces = clean.faces_packed()
    return (face_normals(verts, faces) - face_normals(clean.verts_packed(), faces)).pow(2).sum()


def test_unrolled_gradient_matches_finite_differences():
    """Directional derivatives of a loss after 4 iterations on a batch (a noisy box, whose
    sharp edges use the firm threshold, and a smooth noisy icosphere) with per-mesh lam."""
    boxes, _ = noisy_mesh(3)
    clean = Meshes([boxes.verts_packed(), icosphere(1)[0]], [boxes.faces_packed(), icosphere(1)[1]])
    v0 = add_noise(clean, 0.2, generator=torch.Generator().manual_seed(3))
    lam0 = torch.tensor([0.3, 2.0], dtype=torch.float64)

    def loss(v, lam):
        return normal_loss(unrolled_denoise(clean.with_verts(v), PARAMS, 4, lam=lam), clean)

    v = v0.clone().requires_grad_()
    lam = lam0.clone().requires_grad_()
    loss(v, lam).backward()
    g = torch.Generator().manual_seed(4)
    dv, dlam = torch.randn(v0.shape, dtype=v0.dtype, generator=g), torch.tensor([1.0, -0.5], dtype=v0.dtype)
    h = 1e-6
    with torch.no_grad():
        fd_v = (loss(v0 + h * dv, lam0) - loss(v0 - h * dv, lam0)) / (2 * h)
        fd_lam = (loss(v0, lam0 + h * dlam) - loss(v0, lam0 - h * dlam)) / (2 * h)
    assert float((v.grad * dv).sum()) == pytest.approx(float(fd_v), rel=1e-5)
    assert float((lam.grad * dlam).sum()) == pytest.approx(float(fd_lam), rel=1e-5)
    assert abs(float(fd_lam)) > 1e-3  # lam does matter for this loss


def test_differentiable_mode_has_the_plain_schemes_forward_map():
    _, noisy = noisy_mesh(3)
    both = Meshes([noisy.verts_packed(), icosphere(1)[0]], [noisy.faces_packed(), icosphere(1)[1]])
    plist = [PARAMS.replace(n_solver="direct", max_iter=5, tol=0.0), PARAMS.replace(n_solver="direct", max_iter=5,
                                                                                  tol=0.0, lam=1.5)]
    plain = restore(both, plist).meshes.verts_packed()
    assert torch.equal(unrolled_denoise(both, plist, 5), plain)
    assert torch.equal(restore(both, plist[0], lam=torch.tensor([0.3, 1.5], dtype=torch.float64)).meshes.verts_packed(), plain)
    assert not torch.equal(restore(both, plist[0]).meshes.verts_packed(), plain)  # lam matters


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_unrolled_gradients_on_cuda_match_cpu():
    clean, noisy = noisy_mesh(3)

    def grads(device):
        x = noisy.verts_packed().to(device).requires_grad_()
        lam = torch.tensor([0.3], dtype=torch.float64, device=device, requires_grad=True)
        m = noisy.to(device)
        normal_loss(unrolled_denoise(m.with_verts(x), PARAMS, 3, lam=lam), clean.to(device)).backward()
        return x.grad, lam.grad

    (gx, gl), (cx, cl) = grads("cpu"), grads("cuda")
    assert cx.device.type == "cuda"
    assert torch.allclose(cx.cpu(), gx, atol=1e-8) and torch.allclose(cl.cpu(), gl, atol=1e-8)


def test_denoise_layer_learns_through_log_lam():
    clean, noisy = noisy_mesh(3)
    layer = DenoiseLayer(PARAMS, n_iter=3, lam=30.0)
    normal_loss(layer(noisy), clean).backward()
    assert layer.log_lam.grad is not None and float(layer.log_lam.grad) > 0  # lam = 30 is too large


def test_input_errors():
    _, noisy = noisy_mesh()
    with pytest.raises(InputError, match="n_iter"):
        unrolled_denoise(noisy, PARAMS, 0)
    with pytest.raises(InputError, match="lam must be one number or one per mesh"):
        unrolled_denoise(noisy, PARAMS, 1, lam=torch.ones(2))
    with pytest.raises(InputError, match="lam must be finite and >= 0"):
        unrolled_denoise(noisy, PARAMS, 1, lam=-1.0)
    with pytest.raises(InputError, match="n_solver='direct'"):
        restore(noisy, PARAMS.replace(n_solver="cg"), differentiable=True)
    with pytest.raises(InputError, match="initial lam > 0"):
        DenoiseLayer(PARAMS, lam=0.0)


def test_learning_example_quick_mode_lowers_the_loss(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("example_learn_denoise", ROOT / "scripts" / "example_learn_denoise.py")
    example = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, example)  # dataclasses look their module up
    spec.loader.exec_module(example)
    train, valid = example.make_pairs(example.QUICK_TRAIN), example.make_pairs(example.QUICK_VALID)
    h = example.train(train, valid, epochs=2, iters=6, lr=0.4, lam0=30.0, report=lambda _: None)
    assert h["loss"][2] < h["loss"][1] < h["loss"][0]
    assert h["lam"][2] < h["lam"][0]
    assert h["valid_msae"][2] < h["valid_msae"][0]
