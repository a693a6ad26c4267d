"""Non-local kernel graphs (thesis §5.3-5.4) and editing vertex fields by graph osmosis (§5.6)."""

import json
import math

import numpy as np
import pytest
import torch
from conftest import MESH_DIR, run_cli

from torchsurf.errors import InputError
from torchsurf.ops import mesh_graph
from torchsurf.osmosis import (
    GraphOsmosis,
    graph_theta,
    kernel_constant,
    mesh_nonlocal_graph,
    nonlocal_graph,
)
from torchsurf.osmosis.mesh_field import (
    edit_mesh_field,
    load_mesh_field_params,
    mesh_graph_of,
    ring_band,
)
from torchsurf.structures import Meshes, icosphere


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_constant_normalises_the_second_moment(dim):
    h, R = (0.02 if dim < 3 else 0.05), 3.0
    r = torch.arange(-R, R + h / 2, h, dtype=torch.float64)
    z = torch.stack(torch.meshgrid(*[r] * dim, indexing="ij"), -1).reshape(-1, dim)
    n2 = (z ** 2).sum(1)
    w2 = kernel_constant(dim, R) ** 2 * torch.exp(-2 * n2) * (n2 < R ** 2)
    assert abs(float((w2 * z[:, 0] ** 2).sum()) * h ** dim - 1.0) < 1e-6
    assert abs(float((w2 * z[:, 0] * z[:, -1]).sum()) * h ** dim - (1.0 if dim == 1 else 0.0)) < 1e-6


def _u(x):
    return 1.0 + 0.3 * torch.sin(2 * math.pi * x)


def _v(x):
    return 2.0 + torch.cos(1.5 * math.pi * x + 0.3)


def _local_1d(x):
    """``u'' - (u (log v)')'`` by autograd."""
    x = x.clone().requires_grad_(True)
    du, = torch.autograd.grad(_u(x).sum(), x, create_graph=True)
    d2u, = torch.autograd.grad(du.sum(), x, create_graph=True)
    dlv, = torch.autograd.grad(torch.log(_v(x)).sum(), x, create_graph=True)
    dflux, = torch.autograd.grad((_u(x) * dlv).sum(), x)
    return (d2u - dflux).detach()


def _nonlocal_error(eps):
    h = eps / 10
    x = torch.arange(0.0, 1.0 + h / 2, h, dtype=torch.float64)
    g = nonlocal_graph(x[:, None], eps, h, support=3.0)
    Au = GraphOsmosis(g, graph_theta(g, _v(x)[:, None]), 1).apply(_u(x)[:, None])[:, 0]
    inner = (x > 0.4) & (x < 0.6)
    return float((Au[inner] - _local_1d(x[inner])).abs().max())


def test_nonlocal_operator_tends_to_the_local_one_at_second_order():
    e1, e2 = _nonlocal_error(0.04), _nonlocal_error(0.02)
    assert e2 < e1
    assert 1.8 < math.log2(e1 / e2) < 2.2


def test_mesh_nonlocal_graph_approximates_laplace_beltrami():
    # on the unit sphere Δ_S x = -2 x; the kernel graph's 2 sum_j w_ij (x_j - x_i) approaches it.
    # The vertex-area quadrature of an irregular mesh converges slowly pointwise (RMS 0.55 at
    # eps = 0.16), the normal component (the curvature) to 0.2 %.
    mesh = Meshes(*icosphere(4))
    g = mesh_nonlocal_graph(mesh, 0.16)
    assert len(g) == 1 and bool((g.weights > 0).all())
    x = mesh.verts_packed()
    lap = GraphOsmosis(g, torch.zeros(g.edges.shape[0]), 3).apply(x)
    assert abs(float((lap * x).sum(1).mean()) + 2.0) < 0.01
    assert float((lap + 2 * x).norm(dim=1).pow(2).mean().sqrt()) < 0.3 * 2
    with pytest.raises(InputError, match="no neighbour"):
        mesh_nonlocal_graph(mesh, 1e-4)
    two = Meshes([*icosphere(2)][:1] * 2, [icosphere(2)[1]] * 2)
    with pytest.raises(InputError, match=r"no neighbour within eps \* support = 0\.0003"):  # per-mesh eps
        mesh_nonlocal_graph(two, torch.tensor([0.5, 1e-4], dtype=torch.float64))


def _coloured_sphere():
    mesh = Meshes(*icosphere(3))
    v = mesh.verts_packed()
    x = (v + 1) / 2
    truth = torch.stack([0.3 + 0.5 * x[:, 0], 0.2 + 0.6 * x[:, 1], 0.4 + 0.3 * torch.sin(3 * x[:, 2])], 1)
    shadow = (v - v.new_tensor([0.0, 0.0, 1.0])).norm(dim=1) < 0.8
    f = truth.clone()
    f[shadow] *= 0.4
    return mesh, truth, shadow, f


def test_shadow_on_a_vertex_field_is_balanced_and_mass_kept():
    mesh, truth, shadow, f = _coloured_sphere()
    r = edit_mesh_field(mesh, f, shadow)
    ev = r.evolution
    assert bool(ev.converged.all()) and torch.allclose(ev.mass, ev.mass0, rtol=1e-11)
    assert int(r.band.sum()) > 0 and not bool((r.band & ~shadow).all())
    ratio = lambda y: y[shadow].mean(0) / y[~shadow].mean(0)
    before = ratio(f) / ratio(truth)
    after = ratio(r.field) / ratio(truth)
    assert torch.allclose(before, torch.full((3,), 0.4, dtype=torch.float64))
    assert bool((after > 0.75).all()) and bool((after < 1.25).all())  # 0.4 before
    err = lambda y: float((y - truth)[shadow].abs().mean())
    assert err(r.field) < 0.5 * err(f)


def test_a_field_is_rebuilt_from_its_drift_and_geometry_is_untouched():
    mesh, truth, _, _ = _coloured_sphere()
    verts = mesh.verts_packed().clone()
    r = edit_mesh_field(mesh, truth, None, {"init": "constant", "tol": 1e-12})
    assert torch.allclose(r.field, truth, atol=1e-9)  # mean(u0) = mean(v): c = 1
    assert torch.equal(mesh.verts_packed(), verts)


def test_ring_band_grows_one_ring_per_step():
    g = mesh_graph(Meshes(*icosphere(2)))
    region = torch.zeros(g.n_verts, dtype=torch.bool)
    region[:30] = True
    b1, b2 = ring_band(g, region, 1), ring_band(g, region, 2)
    e = g.edges
    crossing = e[region[e[:, 0]] != region[e[:, 1]]].reshape(-1).unique()
    assert torch.equal(b1.nonzero()[:, 0], crossing)
    neighbours = e[(b1[e[:, 0]] | b1[e[:, 1]])].reshape(-1).unique()
    assert torch.equal(b2.nonzero()[:, 0], neighbours)


def test_mesh_field_bad_input():
    mesh, _, shadow, f = _coloured_sphere()
    with pytest.raises(InputError, match="one row|\\(N, C\\)"):
        edit_mesh_field(mesh, f[:-1], shadow)
    with pytest.raises(InputError, match="some but not all"):
        edit_mesh_field(mesh, f, torch.zeros_like(shadow))
    with pytest.raises(InputError, match="must be > 0"):
        edit_mesh_field(mesh, f - 5.0, shadow)
    with pytest.raises(InputError, match="band"):
        load_mesh_field_params(None, {"band": 0})


def test_config_file_equals_the_preset():
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[1] / "configs" / "osmosis-mesh-field.yaml"
    assert load_mesh_field_params(cfg) == load_mesh_field_params()


def test_mesh_field_cli(tmp_path):
    import trimesh

    mesh, _, shadow, f = _coloured_sphere()
    v, fc = mesh.verts_packed().numpy(), mesh.faces_packed().numpy()
    trimesh.Trimesh(v, fc, process=False).export(tmp_path / "m.ply")
    np.save(tmp_path / "f.npy", f.numpy())
    (tmp_path / "s.txt").write_text("\n".join(map(str, shadow.nonzero()[:, 0].tolist())))
    cmd = ["osmosis", "mesh-field", str(tmp_path / "m.ply"), str(tmp_path / "f.npy"),
           str(tmp_path / "out.ply"), "--shadow", str(tmp_path / "s.txt"), "--report", str(tmp_path / "r.json"),
           "--quiet"]
    assert run_cli(*cmd).returncode == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["converged"] == [True] and np.allclose(rep["mass"], rep["mass0"], rtol=1e-11)
    direct = edit_mesh_field(mesh, f, shadow).field.numpy()
    colours = np.asarray(trimesh.load(tmp_path / "out.ply", process=False).visual.vertex_colors)[:, :3]
    assert np.abs(colours - np.round(np.clip(direct, 0, 1) * 255)).max() <= 1
    # the coloured output is a valid FIELD input; an existing output is refused
    again = run_cli(*cmd[:3], tmp_path / "out.ply", tmp_path / "o2.npy", "--quiet")
    assert again.returncode == 0 and np.load(tmp_path / "o2.npy").shape == (v.shape[0], 3)
    clash = run_cli(*cmd)
    assert clash.returncode == 2 and "exists" in clash.stderr and "Traceback" not in clash.stderr


@pytest.mark.data
@pytest.mark.skipif(not (MESH_DIR / "spot.obj").is_file(), reason="shared meshes not available")
def test_shadow_removed_from_a_colour_field_on_a_shared_mesh():
    mesh = Meshes.load(MESH_DIR / "spot.obj")
    v = mesh.verts_packed()
    x = (v - v.min(0).values) / (v.max(0).values - v.min(0).values)
    truth = torch.stack([0.3 + 0.5 * x[:, 0], 0.2 + 0.6 * x[:, 1], 0.4 + 0.3 * torch.sin(6 * x[:, 2])], 1)
    d = (v - v[torch.argmax(v[:, 1])]).norm(dim=1)
    shadow = d < 0.35 * float(d.max())
    f = truth.clone()
    f[shadow] *= 0.4
    r = edit_mesh_field(mesh, f, shadow)
    ratio = lambda y: y[shadow].mean(0) / y[~shadow].mean(0)
    after = ratio(r.field) / ratio(truth)
    assert bool((after > 0.85).all()), after
    err = lambda y: float((y - truth)[shadow].abs().mean())
    assert err(r.field) < 0.5 * err(f)


def test_nonlocal_weights_edit_a_field_too():
    mesh, truth, _, _ = _coloured_sphere()
    r = edit_mesh_field(mesh, truth, None, {"weights": "nonlocal", "init": "constant", "tol": 1e-12})
    assert torch.allclose(r.field, truth, atol=1e-9)  # any positive symmetric weights: A v = 0
    two = Meshes([mesh.verts_packed(), 2 * mesh.verts_packed()], [mesh.faces_packed()] * 2)
    g = mesh_graph_of(two, load_mesh_field_params(None, {"weights": "nonlocal"}))
    assert len(g) == 2 and torch.equal(g.valence()[:mesh.verts_packed().shape[0]],
                                       g.valence()[mesh.verts_packed().shape[0]:])  # per-mesh scale
