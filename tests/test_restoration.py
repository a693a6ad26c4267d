"""ADMM restoration (thesis ch. 2): closed forms of the energy terms, the V-step gradient,
the N-step solvers, batching, equivariance and a denoising regression on synthetic data."""

import math

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.ops import face_normals, normal_jump_operator
from torchsurf.ops.geometry import rowdot
from torchsurf.restoration.admm import Problem, RestorationScheme
from torchsurf.restoration.energy import (
    firm_threshold_scale,
    interior_edges,
    jump_operator,
    mc_penalty,
    sharp_edge_mask,
)
from torchsurf.restoration.params import RestorationParams, load_params
from torchsurf.restoration.pipeline import denoise, restore
from torchsurf.restoration.vstep import FaceCorners, SearchLine
from torchsurf.structures import Meshes, box, icosphere


def cm(x):
    """Coordinate-major (3, N) copy of per-row vectors (N, 3): the scheme's operand layout."""
    return x.T.contiguous()


def noisy(v, f, gamma, seed=0):
    """Vertices moved along their normals by N(0, (gamma * mean edge)^2)."""
    from torchsurf.ops import vertex_normals
    m = Meshes(v, f)
    h = m.topology.edges.new_tensor(0, dtype=v.dtype) + (v[m.topology.edges[:, 0]] - v[m.topology.edges[:, 1]]).norm(dim=1).mean()
    g = torch.Generator().manual_seed(seed)
    return v + gamma * h * torch.randn(v.shape[0], 1, generator=g, dtype=v.dtype) * vertex_normals(v, f)


def msae(v, v_gt, f):
    cos = (face_normals(v, f) * face_normals(v_gt, f)).sum(1).clamp(-1, 1)
    return float(torch.acos(cos).pow(2).mean())


# ---- energy terms ---------------------------------------------------------------------------

@pytest.mark.parametrize("r, expected", [(0.1, 0.0), (0.8, 0.4), (1.0, 1.0), (1.5, 1.5)])
def test_firm_threshold_spec_values(r, expected, device):
    direction = torch.tensor([[0.6, 0.0, 0.8]], dtype=torch.float64, device=device)
    point = r * direction
    t = firm_threshold_scale(point.norm(dim=1), torch.tensor([3.0], dtype=torch.float64, device=device),
                             torch.tensor([2.0], dtype=torch.float64, device=device))[:, None] * point
    assert t.device == direction.device and torch.allclose(t, expected * direction, atol=1e-12)


def test_firm_threshold_is_the_prox_by_brute_force():
    a, alpha = 2.0, 2.4
    radii = torch.linspace(0, 1.6, 81, dtype=torch.float64)
    grid = torch.linspace(0, 2, 200001, dtype=torch.float64)
    for r in radii:
        objective = mc_penalty(grid, a) + alpha / 2 * (grid - r) ** 2  # along r's direction
        best = grid[objective.argmin()]
        t = firm_threshold_scale(r[None], torch.tensor([alpha]), torch.tensor([a])) * r
        assert abs(float(t[0]) - float(best)) < 2e-5


def test_mc_penalty_is_c1_with_plateau_one():
    a = 5.0
    knee = math.sqrt(2 / a)
    t = torch.tensor([0.0, knee - 1e-7, knee, knee + 1e-7, 3.0], dtype=torch.float64)
    phi = mc_penalty(t, a)
    assert float(phi[0]) == 0 and torch.allclose(phi[2:], torch.ones(3, dtype=torch.float64))
    assert abs(float(phi[1]) - 1) < 1e-12  # continuous and flat (phi' = 0) at the knee


def test_jump_operator_matches_sparse_operator_and_adjoint(device):
    m = Meshes(*icosphere(2)).to(device)
    v, f = m.verts_packed(), m.faces_packed()
    ids, fa, fb = interior_edges(m)
    D = jump_operator(v, m.topology.edges[ids], fa, fb, f.shape[0])
    X = torch.randn(f.shape[0], 3, dtype=torch.float64).to(device)
    Y = torch.randn(ids.shape[0], 3, dtype=torch.float64).to(device)
    dense = normal_jump_operator(m).to_dense()[ids]
    assert torch.allclose(D.apply(X.T.contiguous()).T, dense @ X, atol=1e-12)  # coordinate-major operands
    assert torch.allclose(D.adjoint(Y.T.contiguous()).T, dense.T @ Y, atol=1e-12)
    assert torch.allclose(D.gram_diagonal(), (dense ** 2).sum(0), atol=1e-12)


@pytest.mark.parametrize("level, energy", [(1, 2.4846), (3, 0.16668), (5, 0.010490)])
def test_edge_willmore_energy_on_unit_icospheres(level, energy, device):
    """Spec §5.6 (3): ½ Σ |DN|² on unit icospheres, O(h²) with ratio ~7.33."""
    m = Meshes(*icosphere(level)).to(device)
    v, f = m.verts_packed(), m.faces_packed()
    ids, fa, fb = interior_edges(m)
    D = jump_operator(v, m.topology.edges[ids], fa, fb, f.shape[0])
    value = 0.5 * float(D.apply(face_normals(v, f).T.contiguous()).pow(2).sum())
    assert value == pytest.approx(energy, rel=1e-3)
    assert value / float(D.lengths.mean()) ** 2 == pytest.approx(7.33, abs=0.03)


def test_sharp_edge_mask_finds_exactly_the_box_edges(device):
    m = Meshes(*box(4)).to(device)
    v, f = m.verts_packed(), m.faces_packed()
    _, fa, fb = interior_edges(m)
    sharp = sharp_edge_mask(face_normals(v, f), fa, fb, 30.0)
    assert int(sharp.sum()) == 12 * 4  # 12 box edges of 4 segments each


# ---- V-step gradient ------------------------------------------------------------------------

def _scheme(v, f, lam=0.7, target=None, mask=None):
    m = Meshes(v, f)
    target = v + 0.01 * torch.randn_like(v) if target is None else target
    mask = torch.ones(v.shape[0], dtype=v.dtype, device=v.device) if mask is None else mask
    lock = torch.full((m.topology.n_edges,), -1, device=v.device)
    return RestorationScheme(Problem(m, target, mask, lock), [RestorationParams(lam=lam)])


def closed_form_gradient(v, f, z, lam, mask, target):
    """Thesis (2.26): per face (v_i, v_j, v_k) cyclic, ((z - <z,N>N) / 2s) x (v_k - v_j)."""
    c = torch.linalg.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]], dim=1)
    two_s = c.norm(dim=1, keepdim=True)
    n = c / two_s
    w = (z - (z * n).sum(1, keepdim=True) * n) / two_s
    g = lam * mask[:, None] * (v - target)
    for corner in range(3):
        j, k = f[:, (corner + 1) % 3], f[:, (corner + 2) % 3]
        g = g.index_add(0, f[:, corner], torch.linalg.cross(w, v[k] - v[j], dim=1))
    return g


def test_vstep_gradient_matches_closed_form_autograd_and_finite_differences(device):
    torch.manual_seed(0)
    v, f = icosphere(2)
    v = v + 0.02 * torch.randn_like(v)
    mask = (torch.rand(v.shape[0]) > 0.3).double()
    z = torch.randn(f.shape[0], 3, dtype=torch.float64)
    v, f, mask, z = v.to(device), f.to(device), mask.to(device), z.to(device)
    scheme = _scheme(v, f, mask=mask)
    grad = scheme.vstep_gradient(cm(v), cm(z)).T
    ref = closed_form_gradient(v, f, z, 0.7, mask, scheme.problem.target)
    assert grad.device == v.device and torch.allclose(grad, ref, rtol=1e-10, atol=1e-10)
    x = cm(v).requires_grad_(True)
    (auto,) = torch.autograd.grad(scheme.vstep_energy(x, cm(z)).sum(), x)
    assert torch.allclose(grad, auto.T, rtol=1e-10, atol=1e-12)
    direction = torch.randn_like(v)
    h = 1e-6
    fd = (scheme.vstep_energy(cm(v + h * direction), cm(z)) - scheme.vstep_energy(cm(v - h * direction), cm(z))) / (2 * h)
    assert float(fd) == pytest.approx(float((grad * direction).sum()), rel=1e-6)


def test_vstep_gradient_is_zero_on_zero_area_faces_as_autograd():
    v0, f = icosphere(1)
    scheme = _scheme(v0, f)
    v = v0.clone()
    v[f[0, 1]] = v[f[0, 0]]  # face 0 (and its neighbour across that edge) collapse
    z = cm(torch.randn(f.shape[0], 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2)))
    x = cm(v).requires_grad_(True)
    (auto,) = torch.autograd.grad(scheme.vstep_energy(x, z).sum(), x)
    assert torch.isfinite(scheme.vstep_gradient(cm(v), z)).all()
    assert torch.allclose(scheme.vstep_gradient(cm(v), z), auto, rtol=1e-10, atol=1e-12)


def test_search_line_polynomials_equal_the_trial_vertices_normals(device):
    """Along V - s G, the quadratic cross product and the quartic |c(s)|² are exact: the normal
    term and the frame at s equal those recomputed from the trial vertices."""
    g = torch.Generator().manual_seed(4)
    v, f = icosphere(2)
    v, f = (v + 0.05 * torch.randn(v.shape, generator=g, dtype=v.dtype)).to(device), f.to(device)
    z = torch.randn(f.shape[0], 3, generator=g, dtype=v.dtype).to(device)
    grad = torch.randn(v.shape, generator=g, dtype=v.dtype).to(device)
    corners = FaceCorners(f, v.shape[0])
    line = SearchLine.along(corners.frame(cm(v)), cm(grad), corners, cm(z))
    steps = torch.tensor([0.0, 1e-3, 0.05, 0.7], dtype=v.dtype, device=device)
    at_once = line.normal_term(steps[:, None].expand(-1, f.shape[0]))  # (K, F): all trials in one pass
    for k, s in enumerate(steps.tolist()):
        trial = v - s * grad
        expected = rowdot(z, face_normals(trial, f))
        assert torch.allclose(line.normal_term(s), expected, rtol=1e-12, atol=1e-12)
        assert torch.allclose(at_once[k], expected, rtol=1e-12, atol=1e-12)
        frame = line.frame_at(torch.full((f.shape[0],), s, dtype=v.dtype, device=device))
        assert torch.allclose(frame.cross, corners.frame(cm(trial)).cross, rtol=1e-12, atol=1e-12)
        assert torch.allclose(frame.normals.T, face_normals(trial, f), rtol=1e-12, atol=1e-12)


def test_vstep_energy_gradcheck():
    v, f = icosphere(1)
    v = v + 0.02 * torch.randn(v.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    scheme = _scheme(v, f)
    z = torch.randn(f.shape[0], 3, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda x: scheme.vstep_energy(x, cm(z)), (cm(v).requires_grad_(True),))


def test_armijo_step_decreases_vstep_energy_per_mesh(device):
    v, f = icosphere(2)
    z = (-30 * face_normals(v, f)).to(device)
    v, f = noisy(v, f, 0.3).to(device), f.to(device)
    scheme = _scheme(v, f)
    before = scheme.vstep_energy(cm(v), cm(z))
    new, step, frame = scheme.v_step(cm(v), cm(z), torch.tensor([1e-2], dtype=torch.float64, device=device),
                                     torch.tensor([True], device=device))
    assert float(scheme.vstep_energy(new, cm(z))) < float(before) and float(step) > 0
    assert torch.allclose(frame.normals.T, face_normals(new.T, f), rtol=1e-12, atol=1e-12)


# ---- N-step --------------------------------------------------------------------------------

def test_n_step_cg_equals_direct_solve(device):
    v, f = icosphere(2)
    v, f = noisy(v, f, 0.2).to(device), f.to(device)
    out = {}
    for solver in ("cg", "direct"):
        p = RestorationParams(n_solver=solver, cg_maxiter=500, cg_rtol=1e-13)
        m = Meshes(v, f)
        scheme = RestorationScheme(Problem(m, v, torch.ones(v.shape[0], dtype=v.dtype, device=device),
                                           torch.full((m.topology.n_edges,), -1, device=device)), [p])
        state = scheme.init()
        rho1 = cm(torch.randn(state["rho1"].shape, generator=torch.Generator().manual_seed(0), dtype=v.dtype).to(device))
        normals, rho2 = cm(state["normals"]), cm(state["rho2"])
        D = scheme.jump.with_lengths(state["lengths"])
        t = scheme.t_step(D.apply(normals), rho1, state["sharp"])
        out[solver] = scheme.n_step(D, t, rho1, rho2, normals, normals)
    assert torch.allclose(out["cg"], out["direct"], atol=1e-9)
    assert out["cg"].device == v.device
    assert torch.allclose(out["cg"].norm(dim=0), torch.ones(f.shape[0], dtype=torch.float64, device=device))


# ---- whole runs -----------------------------------------------------------------------------

def test_denoising_a_noisy_box_cuts_msae_tenfold_and_the_energy(device):
    v_gt, f = box(10, (2.0, 1.5, 1.0))
    v0 = noisy(v_gt, f, 0.3)
    result = denoise(Meshes(v0, f).to(device), RestorationParams(a=1.0, beta2=10.0, max_iter=60))
    assert result.meshes.device.type == device
    v = result.meshes.verts_packed().cpu()
    assert msae(v, v_gt, f) < msae(v0, v_gt, f) / 10
    energy = result.run.history.energies[:, 0]
    assert float(energy[-1]) < 0.5 * float(energy[0])
    assert result.meshes.faces_packed().cpu().equal(f)


@pytest.mark.parametrize("solver", ["cg", "direct"])
def test_batch_of_8_equals_separate_runs(solver):
    """8 meshes of different sizes and per-mesh parameters in one call = 8 calls: per-mesh CG
    recurrences, Armijo steps and stopping."""
    parts = [box(3 + i) if i % 2 else icosphere(1 + i // 3) for i in range(8)]
    noisy_parts = [(noisy(v, f, 0.0 if i == 5 else 0.2, seed=i), f) for i, (v, f) in enumerate(parts)]
    params = [RestorationParams(a=1.0 + 0.1 * i, beta2=10.0, max_iter=15, n_solver=solver, lam=0.1 * (i + 1))
              for i in range(8)]
    batch = restore(Meshes([p[0] for p in noisy_parts], [p[1] for p in noisy_parts]), params)
    for i, (v, f) in enumerate(noisy_parts):
        alone = restore(Meshes(v, f), params[i])
        assert torch.allclose(batch.meshes.verts_list()[i], alone.meshes.verts_packed(), rtol=0, atol=1e-10)
        assert int(batch.iterations[i]) == int(alone.iterations[0])
    assert int(batch.iterations[5]) == 1 and int(batch.iterations[0]) == 15  # the clean box froze at once


def test_rigid_motion_and_scale_equivariance(device):
    v, f = box(5)
    v0 = noisy(v, f, 0.2)
    p = RestorationParams(a=1.0, beta2=10.0, max_iter=10, n_solver="direct")
    base = restore(Meshes(v0, f).to(device), p).meshes.verts_packed().cpu()
    q, _ = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3)))
    q = q * torch.sign(torch.det(q))  # a rotation
    shift = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    moved = restore(Meshes(3.0 * v0 @ q.T + shift, f).to(device), p).meshes.verts_packed().cpu()
    assert torch.allclose(moved, 3.0 * base @ q.T + shift, atol=1e-8)


def test_mask_refresh_drops_noise_edges_from_the_sharp_mask():
    """Severe noise marks many spurious sharp edges on the input; refreshing M_E from N(V)
    every 3 iterations (thesis Example 1) brings the count down towards the 48 box edges."""
    v, f = box(4)
    v0 = noisy(v, f, 0.4)
    base = RestorationParams(a=1.5, beta2=14.0, threshold=30.0, max_iter=30)
    fixed = denoise(Meshes(v0, f), base)
    refreshed = denoise(Meshes(v0, f), base.replace(refresh_every=3))
    assert int(fixed.sharp_edges.sum()) > 60  # the initial mask, kept
    assert abs(int(refreshed.sharp_edges.sum()) - 48) < abs(int(fixed.sharp_edges.sum()) - 48)
    assert int(refreshed.run.state["count"][0]) == 30


def test_fidelity_mask_zero_leaves_masked_vertices_free_and_others_anchored():
    v, f = icosphere(3)
    v0 = noisy(v, f, 0.2)
    m = Meshes(v0, f)
    free = v[:, 2] > 0.8
    out = restore(m, RestorationParams(lam=1e3, max_iter=20), vertex_mask=(~free).double()).meshes.verts_packed()
    assert (out[~free] - v0[~free]).norm(dim=1).max() < (out[free] - v0[free]).norm(dim=1).max()


# ---- parameters and bad input ---------------------------------------------------------------

def test_params_validation_and_presets():
    with pytest.raises(InputError, match="eps must be > 1"):
        RestorationParams(eps=1.0)
    with pytest.raises(InputError, match="unknown restoration parameters"):
        load_params("denoise-gaussian", {"lamda": 1.0})
    with pytest.raises(InputError, match="n_solver"):
        load_params({"n_solver": "lu"})
    assert load_params("denoise-gaussian", {"lam": 2}).lam == 2.0


def test_restore_rejects_bad_masks_and_targets():
    v, f = icosphere(1)
    m = Meshes(v, f)
    with pytest.raises(InputError, match="target"):
        restore(m, target=torch.full_like(v, float("nan")))
    with pytest.raises(InputError, match="vertex_mask must have shape"):
        restore(m, vertex_mask=torch.ones(3))
    with pytest.raises(InputError, match="edge_lock"):
        restore(m, edge_lock=torch.full((m.topology.n_edges,), 2))
    with pytest.raises(InputError, match="parameter sets"):
        restore(m, [RestorationParams()] * 2)
    two = Meshes([v, v], [f, f])
    with pytest.raises(InputError, match="max_iter must be the same for every mesh"):
        restore(two, [RestorationParams(max_iter=5), RestorationParams(max_iter=6)])


def test_config_files_equal_the_presets():
    from pathlib import Path

    import yaml

    from torchsurf.restoration import PRESETS

    configs = Path(__file__).resolve().parents[1] / "configs"
    for name, values in PRESETS.items():
        assert yaml.safe_load((configs / f"{name}.yaml").read_text()) == values
        assert load_params(configs / f"{name}.yaml") == load_params(name)
