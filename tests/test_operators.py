import math

import numpy as np
import pytest
import scipy.sparse as sp
import torch

from conftest import shared_mesh_params
from torchsurf.errors import InputError
from torchsurf.ops import (cotan_edge_weights, cotmatrix, dihedral_angles, divergence_operator, face_areas,
                           face_gradient, face_massmatrix, face_normals, gradient_operator, halfedge_weights,
                           laplacian, massmatrix, normal_jump_operator, vertex_areas, vertex_normals)
from torchsurf.ops.laplacian import NORMALIZE, WEIGHTS
from torchsurf.structures import Meshes, grid, icosphere, read_mesh, torus


def to_scipy(a):
    i = a.indices().cpu().numpy()
    return sp.coo_matrix((a.values().detach().cpu().numpy(), (i[0], i[1])), shape=a.shape).tocsr()


def bumpy(device="cpu"):
    return Meshes(*grid(7, 6, jitter=0.3, height=lambda x, y: 0.2 * torch.sin(3 * x) * torch.cos(2 * y)),
                  device=device)


# ---- libigl reference ---------------------------------------------------------------------
@pytest.mark.parametrize("path", shared_mesh_params())
def test_cotmatrix_and_mass_equal_libigl_on_shared_meshes(path, device):
    igl = pytest.importorskip("igl")
    v, f = read_mesh(path, triangulate=True)
    m = Meshes(v, f, validate=False, device=device)
    c = to_scipy(cotmatrix(m))
    assert np.isfinite(c.data).all()
    # libigl gives inf/NaN on zero-area faces, where torchsurf drops the face's contribution:
    # compare every row and column that touches no degenerate face.
    bad = m.reports[0].to_dict().get("degenerate_faces", {"indices": []})["indices"]
    keep = np.setdiff1d(np.arange(len(v)), f[bad].ravel())
    ref = igl.cotmatrix(v, f)[keep][:, keep]
    c = c[keep][:, keep]
    scale = max(1.0, abs(ref).max())
    assert abs(c + ref).max() <= 1e-10 * scale  # documented sign: C = -igl.cotmatrix
    for kind, igl_kind in (("voronoi", igl.MASSMATRIX_TYPE_VORONOI), ("barycentric", igl.MASSMATRIX_TYPE_BARYCENTRIC)):
        ours = vertex_areas(m, kind).cpu().numpy()
        theirs = igl.massmatrix(v, f, igl_kind).diagonal()
        assert np.isfinite(ours).all()
        assert np.abs(ours - theirs)[keep].max() <= 1e-10 * max(1.0, theirs.max())
        mm = massmatrix(m, kind)
        assert torch.equal(mm.indices()[0], mm.indices()[1]) and torch.equal(mm.values().cpu(), torch.as_tensor(ours))


@pytest.mark.parametrize("make", [lambda: icosphere(2), lambda: torus(20, 9), lambda: grid(6, 6, jitter=0.4)])
def test_cotmatrix_equals_libigl_synthetic(make, device):
    igl = pytest.importorskip("igl")
    v, f = make()
    m = Meshes(v, f, device=device)
    assert abs(to_scipy(cotmatrix(m)) + igl.cotmatrix(v.numpy(), f.numpy())).max() < 1e-12
    mass = igl.massmatrix(v.numpy(), f.numpy(), igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    assert np.allclose(vertex_areas(m).cpu().numpy(), mass, rtol=0, atol=1e-14)


# ---- algebraic facts ----------------------------------------------------------------------
@pytest.mark.parametrize("weights", WEIGHTS)
@pytest.mark.parametrize("normalize", NORMALIZE)
def test_rows_sum_to_zero(weights, normalize, device):
    for m in (bumpy(device), Meshes(*torus(10, 6), device=device)):
        lap = laplacian(m, weights, normalize)
        assert lap.is_coalesced()
        # the kernel is the constants, or D^(1/2) 1 for the symmetric normalisation
        null = halfedge_weights(m, weights).new_zeros(lap.shape[0]).index_add(
            0, m.topology.edges.reshape(-1), halfedge_weights(m, weights)).sqrt() if normalize == "sym" \
            else torch.ones(lap.shape[0], dtype=torch.float64, device=device)
        assert torch.sparse.mm(lap, null[:, None]).abs().max() < 1e-12


def test_linear_field_in_kernel_on_planar_mesh(device):
    m = Meshes(*grid(9, 8, jitter=0.35, seed=3), device=device)
    v = m.verts_packed()
    field = torch.stack([v[:, 0], v[:, 1], 2 * v[:, 0] - 3 * v[:, 1] + 1], 1)
    interior = ~m.topology.is_boundary_vertex
    for weights, normalize in (("cotan", "none"), ("cotan", "row"), ("cotan", "area"), ("mean_value", "row")):
        out = torch.sparse.mm(laplacian(m, weights, normalize), field)[interior]
        assert out.abs().max() < 1e-12, (weights, normalize)
    uniform = torch.sparse.mm(laplacian(m, "uniform", "row"), field)[interior]
    assert uniform.abs().max() > 1e-3  # the umbrella operator sees the irregular triangulation


def test_symmetry_by_normalisation(device):
    m = bumpy(device)
    for weights, normalize, symmetric in (("cotan", "none", True), ("cotan", "sym", True), ("kernel", "none", True),
                                          ("cotan", "row", False), ("mean_value", "none", False)):
        a = laplacian(m, weights, normalize).to_dense()
        assert torch.allclose(a, a.T, atol=1e-13) == symmetric, (weights, normalize)


def test_stiffness_psd_with_rank_n_minus_components(device):
    a, b = icosphere(1), torus(8, 5)
    m = Meshes([a[0], b[0]], [a[1], b[1]], device=device)
    ev = torch.linalg.eigvalsh(cotmatrix(m).to_dense())
    assert ev.min() > -1e-12
    assert int((ev.abs() < 1e-10).sum()) == 2  # one zero eigenvalue per component


def test_gradient_divergence_identities(device):
    m = bumpy(device)
    g = gradient_operator(m).to_dense()
    mt = face_massmatrix(m, vector=True).to_dense()
    c = cotmatrix(m).to_dense()
    assert torch.allclose(g.T @ mt @ g, c, atol=1e-12)
    assert torch.allclose(-divergence_operator(m).to_dense() @ g, c, atol=1e-12)
    # gradient of a linear function is its (tangential) constant gradient
    flat = Meshes(*grid(5, 5, jitter=0.3), device=device)
    x = flat.verts_packed()
    f = 2 * x[:, 0] - x[:, 1]
    grad = face_gradient(flat, f)
    assert torch.allclose(grad, torch.tensor([2.0, -1.0, 0.0], dtype=torch.float64, device=device).expand_as(grad), atol=1e-12)
    assert torch.allclose(gradient_operator(flat).to_dense() @ f, grad.reshape(-1), atol=1e-12)
    assert torch.allclose(face_gradient(flat, torch.stack([f, f], 1))[..., 1], grad)


def test_area_laplacian_is_mass_scaled_stiffness(device):
    m = bumpy(device)
    a = laplacian(m, "cotan", "area").to_dense()
    assert torch.allclose(a, cotmatrix(m).to_dense() / vertex_areas(m)[:, None], atol=1e-12)


def test_raw_weight_values(device):
    v = torch.tensor([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]], dtype=torch.float64, device=device)
    m = Meshes(v, torch.tensor([[0, 1, 2]]))
    e = m.topology.edges  # (0,1) (0,2) (1,2)
    length = (v[e[:, 0]] - v[e[:, 1]]).norm(dim=1)
    assert torch.allclose(halfedge_weights(m, "scale_umbrella")[::2], 1 / length)
    assert torch.allclose(halfedge_weights(m, "kernel", sigma=0.5)[::2], torch.exp(-(length / 0.5) ** 2))
    # cot at vertex 2 is 1/2 (legs 1, 2), at vertex 1 it is 2, at the right angle 0
    cot = cotan_edge_weights(m)
    assert torch.allclose(cot, torch.tensor([0.25, 1.0, 0.0], dtype=torch.float64, device=device), atol=1e-15)
    mv = halfedge_weights(m, "mean_value")
    # at vertex 0 (angle 90°): tan(45°) / l for each of its edges
    assert float(mv[0]) == 0.5 and float(mv[2]) == 1.0
    with pytest.raises(InputError, match="weights"):
        laplacian(m, "cotangent")
    with pytest.raises(InputError, match="normalize"):
        laplacian(m, "cotan", "rows")
    with pytest.raises(InputError, match="sigma"):
        laplacian(m, "kernel", sigma=-1.0)


def test_kernel_default_sigma_per_mesh(device):
    a = icosphere(1)
    big = Meshes([a[0], 10 * a[0]], [a[1], a[1]], device=device)
    w = halfedge_weights(big, "kernel")
    half = w.numel() // 2
    assert torch.allclose(w[:half], w[half:])  # scale-free with each mesh's own sigma


def test_normal_jump_operator(device):
    m = bumpy(device)
    d = normal_jump_operator(m)
    n = face_normals(m.verts_packed(), m.faces_packed())
    t = torch.sparse.mm(d, n)
    ef = m.topology.edge_faces
    inner = ef[:, 1] >= 0
    length = (m.verts_packed()[m.topology.edges[:, 0]] - m.verts_packed()[m.topology.edges[:, 1]]).norm(dim=1)
    expect = length[inner, None] * (n[ef[inner, 0]] - n[ef[inner, 1]])
    assert torch.allclose(t[inner], expect, atol=1e-14)
    assert (t[~inner] == 0).all() and (~inner).any()


def test_dihedral_angles_of_a_fold(device):
    v, f = grid(5, 5)
    v = v.clone()
    theta = 0.7
    right = v[:, 0] > 0.5 + 1e-9
    x = v[right, 0] - 0.5
    v[right, 0] = 0.5 + x * math.cos(theta)
    v[right, 2] = x * math.sin(theta)
    m = Meshes(v, f, device=device)
    ang = dihedral_angles(m.verts_packed(), m.topology).cpu()
    e = m.topology.edges.cpu()
    crease = (v[e[:, 0], 0] - 0.5).abs().lt(1e-9) & (v[e[:, 1], 0] - 0.5).abs().lt(1e-9)
    inner = m.topology.edge_faces[:, 1].cpu() >= 0
    assert torch.allclose(ang[crease & inner], torch.full_like(ang[crease & inner], theta), atol=1e-12)
    assert ang[~crease & inner].abs().max() < 1e-7
    assert torch.isnan(ang[~inner]).all()


@pytest.mark.parametrize("weighting", ["area", "uniform", "angle"])
def test_vertex_normals_on_sphere(weighting, device):
    v, f = (t.to(device) for t in icosphere(4, radius=2.0))
    n = vertex_normals(v, f, weighting)
    assert n.device == v.device
    assert torch.allclose(n.norm(dim=1), torch.ones_like(v[:, 0]))
    assert ((n * v / 2).sum(1) > 1 - 1e-3).all()


def test_vertex_areas_sum_to_total_area(device):
    m = bumpy(device)
    total = face_areas(m.verts_packed(), m.faces_packed()).sum()
    for kind in ("voronoi", "barycentric", "circumcentric"):
        assert torch.allclose(vertex_areas(m, kind).sum(), total)
    with pytest.raises(InputError):
        vertex_areas(m, "lumped")


# ---- batching -----------------------------------------------------------------------------
def test_batched_operators_equal_per_mesh(device):
    parts = [icosphere(1), torus(9, 5), grid(5, 4, jitter=0.3)]
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts], device=device)
    ops = [lambda m: laplacian(m, "cotan", "none"), lambda m: laplacian(m, "mean_value", "row"),
           lambda m: laplacian(m, "kernel", "none"), lambda m: laplacian(m, "cotan", "area"),
           massmatrix, gradient_operator, normal_jump_operator]
    for op in ops:
        whole = op(batch).to_dense()
        r = c = 0
        for p in parts:
            single = op(Meshes(*p, device=device)).to_dense()
            block = whole[r:r + single.shape[0], c:c + single.shape[1]]
            assert torch.allclose(block, single, atol=1e-14, rtol=0)
            r, c = r + single.shape[0], c + single.shape[1]
        assert (r, c) == tuple(whole.shape)
        assert torch.count_nonzero(whole).item() == sum(torch.count_nonzero(op(Meshes(*p, device=device)).to_dense()).item()
                                                        for p in parts)


def test_pattern_cached_on_topology(device):
    m = bumpy(device)
    a = laplacian(m)
    b = laplacian(m.with_verts(m.verts_packed() * 1.5))
    assert a.indices().data_ptr() == b.indices().data_ptr()  # same cached pattern, new values
    assert torch.allclose(a.values(), b.values())  # cotan weights are scale invariant


# ---- gradients ----------------------------------------------------------------------------
def _small(device="cpu"):
    v, f = icosphere(1)
    g = torch.Generator().manual_seed(0)
    return Meshes(v + 0.05 * torch.randn(v.shape, generator=g, dtype=torch.float64), f, device=device)


@pytest.mark.parametrize("fn", [
    lambda m: face_normals(m.verts_packed(), m.faces_packed()),
    lambda m: face_areas(m.verts_packed(), m.faces_packed()),
    lambda m: vertex_normals(m.verts_packed(), m.faces_packed(), "angle"),
    cotan_edge_weights,
    lambda m: laplacian(m, "cotan", "none").values(),
    lambda m: laplacian(m, "mean_value", "row").values(),
    lambda m: laplacian(m, "cotan", "area").values(),
    lambda m: laplacian(m, "kernel", "sym").values(),
    lambda m: vertex_areas(m, "voronoi"),
    lambda m: gradient_operator(m).values(),
    lambda m: divergence_operator(m).values(),
    lambda m: normal_jump_operator(m).values(),
    lambda m: dihedral_angles(m.verts_packed(), m.topology),
], ids=["normals", "areas", "vnormals", "cot", "L", "Lmv", "Larea", "Lkernel", "mass", "G", "Div", "D", "dihedral"])
def test_gradcheck(fn, device):
    m = _small(device)
    v = m.verts_packed().clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda x: fn(m.with_verts(x)), (v,), eps=1e-6, atol=1e-6)


def test_stiffness_and_mass_one_pass_equals_separate(device):
    from torchsurf.ops import stiffness_and_mass

    m = bumpy(device)
    c, a = stiffness_and_mass(m, "voronoi")
    assert torch.equal(c.values(), cotmatrix(m).values()) and torch.equal(c.indices(), cotmatrix(m).indices())
    assert torch.equal(a, vertex_areas(m, "voronoi"))


def test_vertex_pattern_is_coalesced_order(device):
    from torchsurf.ops.assembly import vertex_pattern

    for m in (bumpy(device), Meshes([icosphere(1)[0], torus(6, 4)[0]], [icosphere(1)[1], torus(6, 4)[1]],
                                    device=device)):
        p = vertex_pattern(m.topology)
        assert p.indices.device == m.device
        n, e = m.topology.n_verts, m.topology.edges.cpu()
        rows = torch.cat([torch.arange(n), e.reshape(-1)])
        cols = torch.cat([torch.arange(n), e.flip(1).reshape(-1)])
        ref = torch.sparse_coo_tensor(torch.stack([rows, cols]), torch.arange(rows.numel(), dtype=torch.float64),
                                      (n, n)).coalesce()
        assert torch.equal(p.indices.cpu(), ref.indices())
        assert torch.equal(p.perm.cpu(), ref.values().long())  # each entry reads its own source slot


def test_obtuse_fraction_per_mesh(device):
    from torchsurf.ops import obtuse_fraction

    acute = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0.5, 0.8, 0]], dtype=torch.float64)
    obtuse = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0.5, 0.1, 0]], dtype=torch.float64)
    tri = torch.tensor([[0, 1, 2]])
    two = torch.cat([acute, obtuse + torch.tensor([0.0, 0, 1], dtype=torch.float64)])
    m = Meshes([acute, two], [tri, torch.tensor([[0, 1, 2], [3, 4, 5]])], device=device)
    assert obtuse_fraction(m).tolist() == [0.0, 0.5]
    # clamping removes exactly the negative cot weights
    w = cotan_edge_weights(m)
    assert (w < 0).any() and torch.equal(cotan_edge_weights(m, clamp_negative=True), w.clamp(min=0))


def test_bad_operator_inputs_are_typed_errors(device):
    v, f = (t.to(device) for t in icosphere(1))
    with pytest.raises(InputError, match="cotmatrix takes a torchsurf Meshes batch, got tuple"):
        cotmatrix((v, f))
    with pytest.raises(InputError, match=r"face_normals: verts must be a floating \(V, 3\)"):
        face_normals(v[:, :2], f)
    with pytest.raises(InputError, match="face_areas: faces must be an integer"):
        face_areas(v, f.double())
    with pytest.raises(InputError, match=r"vertex_normals: faces index vertices outside \[0, 42\)"):
        vertex_normals(v, f + 1)
    with pytest.raises(InputError, match="face_normals: verts on .* but faces on meta"):
        face_normals(v, f.to("meta"))


@pytest.mark.parametrize("weights", WEIGHTS)
@pytest.mark.parametrize("normalize", NORMALIZE)
def test_allowed_degenerate_faces_give_finite_operators(weights, normalize, device):
    v, f = grid(4, 4)
    v = v.clone()
    v[5] = v[4]  # a zero-length edge and two zero-area faces
    m = Meshes(v, f, allow=("degenerate_faces",), device=device)
    assert torch.isfinite(laplacian(m, weights, normalize).values()).all()
    for op in (gradient_operator, divergence_operator, normal_jump_operator, massmatrix):
        assert torch.isfinite(op(m).values()).all()


def test_shared_face_pass_follows_the_vertices(device):
    m = bumpy(device)
    v0 = m.verts_packed().clone()
    c, a = cotmatrix(m), vertex_areas(m)
    a.mul_(0)  # the caller's copy: later calls are unaffected
    fresh = Meshes(m.verts_packed().clone(), m.faces_packed(), validate=False)
    assert torch.equal(vertex_areas(m), vertex_areas(fresh)) and torch.equal(c.values(), cotmatrix(fresh).values())
    m.verts_packed().mul_(2)  # in place: the kept pass is stale
    assert torch.allclose(vertex_areas(m), 4 * vertex_areas(Meshes(v0, m.faces_packed(), validate=False)))
    assert torch.allclose(cotmatrix(m).values(), c.values())  # cotangents are scale-free
    assert torch.equal(vertex_areas(m, "barycentric"), vertex_areas(Meshes(2 * v0, m.faces_packed()), "barycentric"))
