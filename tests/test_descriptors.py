"""Shape descriptors (thesis ch. 3): encode/decode exactness, the invariance tables of
Figs. 3.2-3.3 as properties, MVE Jacobians, Gauss-Newton, the flat-texture identity
GTT-MVE = GTT-NCC, the penalty convention and typed errors."""

import math

import pytest
import torch

from torchsurf.descriptors import (
    SoftConstraints,
    decode_laplacian,
    decode_mve,
    decode_ncc,
    laplacian_coordinates,
    mean_value_encoding,
    mve_decoder,
    mve_jacobian,
    mve_residual,
    mve_residual_vjp,
    mve_ring_jacobian,
    normal_controlled_coordinates,
)
from torchsurf.descriptors.constraints import check_dirichlet
from torchsurf.descriptors.gauss_newton import GaussNewtonScheme
from torchsurf.descriptors.mve import mve_residual_terms
from torchsurf.descriptors.weights import row_normalize
from torchsurf.errors import InputError, SolverError
from torchsurf.linalg import gram
from torchsurf.ops import vertex_normals
from torchsurf.structures import Meshes, grid, icosphere, torus


def bumpy_grid(n=10, seed=0):
    """Open height-field texture: jittered grid with a sinusoidal relief."""
    return grid(n, n, jitter=0.3, seed=seed, height=lambda x, y: 0.12 * torch.sin(7 * x) * torch.cos(5 * y))


def bumpy_torus(seed=0):
    v, f = torus(14, 8)
    g = torch.Generator().manual_seed(seed)
    return v + 0.02 * torch.randn(v.shape, generator=g, dtype=v.dtype), f


def rotation(axis, angle):
    a = torch.tensor(axis, dtype=torch.float64)
    a = a / a.norm()
    K = torch.tensor([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


R = rotation([1.0, 2.0, 0.5], 0.6)
T = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
S = 1.7
TRANSFORMS = {  # name -> (linear part, translation)
    "translation": (torch.eye(3, dtype=torch.float64), T),
    "rotation": (R, torch.zeros(3, dtype=torch.float64)),
    "scaling": (S * torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)),
}


def perturbed(v, scale, seed=1):
    g = torch.Generator().manual_seed(seed)
    return v + scale * torch.randn(v.shape, generator=g, dtype=v.dtype).to(v.device)


def on(device, mesh):
    """A (verts, faces) pair moved to ``device``."""
    return tuple(t.to(device) for t in mesh)


def max_rel(a, b):
    return float((a - b).abs().max() / b.abs().max().clamp(min=1e-300))


# ---- encode / decode exactness ------------------------------------------------------------

def test_laplacian_coordinates_are_row_normalised(device):
    m = Meshes(*bumpy_torus(), device=device)
    c = laplacian_coordinates(m)
    L = c.operator.to_dense()
    assert torch.allclose(L.sum(1), torch.zeros_like(L[0]), atol=1e-13)  # L_w 1 = 0
    assert torch.equal(L.diagonal(), torch.ones_like(L[0]))
    assert torch.allclose(c.delta, L @ m.verts_packed(), atol=1e-14)
    assert not bool((L - L.T).abs().max() < 1e-6)  # row normalisation: not symmetric


def test_row_normalize_falls_back_to_uniform_on_non_positive_sums():
    v, f = grid(3, 3)
    topo = Meshes(v, f).topology
    origin = topo.edges.reshape(-1)
    raw = torch.ones(2 * topo.n_edges, dtype=torch.float64)
    raw[origin == 4] = -1.0  # centre row sums to -d
    raw[origin == 0] = torch.tensor([2.0, -1.0, -1.0], dtype=torch.float64)  # sums to 0
    w, fallback = row_normalize(raw, topo)
    assert fallback.tolist() == [True, False, False, False, True, False, False, False, False]
    d = torch.bincount(origin, minlength=9).double()
    assert torch.allclose(w[origin == 4], 1 / d[4].expand(int(d[4])))
    # signed mean-value rows reproduce for any nonzero sum: only the zero sum falls back
    w, fallback = row_normalize(raw, topo, signed=True)
    assert fallback.tolist() == [True] + [False] * 8
    assert torch.allclose(w[origin == 4], 1 / d[4].expand(int(d[4])))


def test_ncc_delta_is_normal_for_any_normal_field(device):
    v, f = on(device, bumpy_torus())
    m = Meshes(v, f)
    for normals in (None, torch.nn.functional.normalize(perturbed(vertex_normals(v, f), 0.3), dim=1)):
        c = normal_controlled_coordinates(m, normals)
        assert bool(c.interior.all())
        assert torch.linalg.cross(c.delta, c.normals, dim=1).abs().max() < 1e-14
        assert torch.allclose(c.signature.abs(), c.delta.norm(dim=1), atol=1e-14)
        assert torch.allclose(c.operator.to_dense() @ v, c.delta, atol=1e-14)
    assert c.signature.abs().max() > 1e-2  # a curved mesh: the coordinates carry information


def test_mve_decoder_is_exact_and_delta_is_the_projection_offset(device):
    v, f = on(device, bumpy_grid())
    m = Meshes(v, f)
    enc = mean_value_encoding(m)
    assert torch.equal(enc.interior, ~m.topology.is_boundary_vertex)
    assert torch.allclose(enc.weights.sum(1), torch.ones_like(enc.weights[:, 0]), atol=1e-14)
    assert mve_residual(v, enc).abs().max() < 1e-14  # F(V_S) = V_S
    assert torch.equal(mve_decoder(v, enc)[~enc.interior], v[~enc.interior])
    # (1.37): delta_M = sum_j w_ij (|v'_i - v'_j| b_ij + <v_j - v'_j, n_i>) n_i = v_i - v'_i
    r = enc.rings
    n, ring, vi = enc.normals[r.center], v[r.neighbor], v[r.center]
    centroid = (ring * r.mask[..., None]).sum(1) / r.mask.sum(1, keepdim=True)

    def project(x):
        return x - ((x - centroid[:, None]) * n[:, None]).sum(-1, keepdim=True) * n[:, None]

    vi_p, ring_p = project(vi[:, None])[:, 0], project(ring)
    inner = (ring_p - vi_p[:, None]).norm(dim=-1) * enc.cotangents + ((ring - ring_p) * n[:, None]).sum(-1)
    formula = (enc.weights * inner).sum(1, keepdim=True) * n
    assert torch.allclose(formula, enc.delta[r.center], atol=1e-14)
    assert torch.allclose(enc.delta[r.center], vi - vi_p, atol=1e-14)
    assert enc.delta.norm(dim=1).max() > 1e-2


@pytest.mark.parametrize("boundary_rows", ["drop", "keep"])
def test_linear_decoders_round_trip_on_open_and_closed_meshes(boundary_rows, device):
    for v, f in (on(device, bumpy_grid()), on(device, bumpy_torus())):
        m = Meshes(v, f)
        fixed = m.topology.is_boundary_vertex.clone()
        fixed[[0, 40, 77]] = True
        lap = decode_laplacian(laplacian_coordinates(m), m, fixed, v, boundary_rows=boundary_rows)
        assert lap.verts.device == v.device
        assert max_rel(lap.verts, v) < 1e-12 and lap.descriptor_energy.max() < 1e-25
        assert torch.equal(lap.verts[fixed], v[fixed])
    ncc = decode_ncc(normal_controlled_coordinates(m), m, fixed, v)
    assert max_rel(ncc.verts, v) < 1e-12 and ncc.iterations.tolist() == [1] and ncc.verts.device == v.device


# ---- invariance tables (Fig. 3.2, Fig. 3.3, Props. 3.1.1-3.1.2) -----------------------------

def descriptors(v, f):
    """Every quantity of the tables, for the mesh (v, f)."""
    m = Meshes(v, f)
    lap, ncc, mve = laplacian_coordinates(m), normal_controlled_coordinates(m), mean_value_encoding(m)
    return {"L_w": lap.operator.values(), "delta_L": lap.delta, "N_w": ncc.operator.values(), "delta_N": ncc.delta,
            "w": mve.weights, "b": mve.cotangents, "delta_M": mve.delta}


#: Fig. 3.2 (G-invariance), copied from the thesis: quantity -> transforms it is invariant under.
INVARIANT = {"L_w": {"translation", "rotation", "scaling"}, "delta_L": {"translation"},
             "N_w": {"translation", "rotation", "scaling"}, "delta_N": {"translation"},
             "w": {"translation", "rotation", "scaling"}, "b": {"translation", "rotation", "scaling"},
             "delta_M": {"translation"}}
#: Fig. 3.3 (G-equivariance): f(T x) = T f(x), with the coordinates transformed as points.
EQUIVARIANT = {"delta_L": {"rotation", "scaling"}, "delta_N": {"rotation", "scaling"},
               "delta_M": {"rotation", "scaling"}}


@pytest.fixture(scope="module")
def tables(device):
    v, f = on(device, bumpy_torus())
    return v, ({name: descriptors(v @ A.T.to(device) + t.to(device), f) for name, (A, t) in TRANSFORMS.items()}
               | {"id": descriptors(v, f)})


@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("quantity", list(INVARIANT))
def test_fig_3_2_invariance(tables, transform, quantity):
    _, d = tables
    gap = max_rel(d[transform][quantity], d["id"][quantity])
    if transform in INVARIANT[quantity]:
        assert gap < 1e-10
    else:
        assert gap > 1e-2  # the stated non-invariance is real, not rounding


@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("quantity", list(EQUIVARIANT))
def test_fig_3_3_equivariance(tables, transform, quantity):
    _, d = tables
    A, t = (x.to(tables[0].device) for x in TRANSFORMS[transform])
    gap = max_rel(d[transform][quantity], d["id"][quantity] @ A.T + t)
    if transform in EQUIVARIANT[quantity]:
        assert gap < 1e-10
    else:
        assert gap > 1e-2


def test_mve_decoder_is_similarity_equivariant_but_not_under_reflections(device):
    v, f = on(device, bumpy_torus())
    enc = mean_value_encoding(Meshes(v, f))
    x = perturbed(v, 0.03)  # any configuration, not only the source
    for s, A, t in ((S, R, T), (0.4, rotation([0, 0, 1], 2.0), -T)):
        g, t = (s * A).to(device), t.to(device)
        assert max_rel(mve_decoder(x @ g.T + t, enc), mve_decoder(x, enc) @ g.T + t) < 1e-12
        assert max_rel(mve_residual(x @ g.T + t, enc), mve_residual(x, enc) @ g.T) < 1e-11
    Q = (R @ torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))).to(device)  # det -1: flips every ring normal
    assert max_rel(mve_decoder(x @ Q.T, enc), mve_decoder(x, enc) @ Q.T) > 1e-3


def test_mve_zero_set_is_closed_under_similarities_and_lap_ncc_are_not(device):
    v, f = on(device, bumpy_torus())
    m = Meshes(v, f)
    moved = S * v @ R.T.to(device) + T.to(device)
    assert mve_residual(moved, mean_value_encoding(m)).abs().max() < 1e-13
    lap = laplacian_coordinates(m)
    # L_w (sRV + t) - delta_L = (sR - I) delta_L != 0
    gap = lap.operator.to_dense() @ moved - lap.delta
    assert torch.allclose(gap, lap.delta @ (S * R - torch.eye(3, dtype=torch.float64)).T.to(device), atol=1e-13)
    assert gap.abs().max() > 1e-2
    ncc = normal_controlled_coordinates(m)
    assert (ncc.operator.to_dense() @ moved - ncc.delta).abs().max() > 1e-2


def test_fig_3_4_similarity_placed_texture(device):
    """A relief texture whose boundary is moved by a rotation + scaling: MVE decodes the
    transformed texture; LAP does not, NCC's normal update repairs the rotation only."""
    v, f = on(device, bumpy_grid(12))
    m = Meshes(v, f)
    fixed = m.topology.is_boundary_vertex
    for s in (1.0, 1.5):
        target = s * v @ R.T.to(device) + T.to(device)
        mve = decode_mve(mean_value_encoding(m), m, fixed, target, tol=1e-12)
        assert max_rel(mve.verts, target) < 1e-12
        assert max_rel(decode_laplacian(laplacian_coordinates(m), m, fixed, target).verts, target) > 1e-2
        ncc = normal_controlled_coordinates(m)
        once = decode_ncc(ncc, m, fixed, target, max_iter=1)
        iterated = decode_ncc(ncc, m, fixed, target, max_iter=100, tol=1e-13)
        assert max_rel(once.verts, target) > 1e-2
        if s == 1.0:
            assert max_rel(iterated.verts, target) < 1e-10
        else:  # delta is not rescaled: the NCC fixed point is not the scaled texture
            assert max_rel(iterated.verts, target) > 1e-2


# ---- MVE Jacobians (§6.3, Prop. 3.3.1) ------------------------------------------------------

@pytest.fixture(scope="module")
def jac_setup(device):
    """A curved closed mesh's encoding, a configuration away from the source, the valences."""
    v, f = on(device, bumpy_torus())
    m = Meshes(v, f)
    return mean_value_encoding(m), perturbed(v, 0.03), m.topology.valence


def test_exact_jacobian_equals_central_differences(jac_setup):
    enc, x, _ = jac_setup
    J = mve_jacobian(x, enc, "exact").to_dense()
    h = 1e-6
    flat = x.reshape(-1)
    steps = h * torch.eye(flat.numel(), dtype=x.dtype, device=x.device)
    fd = torch.stack([(mve_residual((flat + e).reshape(-1, 3), enc) - mve_residual((flat - e).reshape(-1, 3), enc))
                      .reshape(-1) for e in steps], 1) / (2 * h)
    assert (fd - J).abs().max() < 1e-8 * J.abs().max()
    dense = torch.autograd.functional.jacobian(lambda y: mve_residual(y.reshape(-1, 3), enc).reshape(-1), flat)
    assert (dense - J).abs().max() < 1e-13


def test_frozen_normal_closed_form_equals_autograd_with_the_normal_held(jac_setup):
    enc, x, _ = jac_setup
    closed = mve_ring_jacobian(x, enc, "frozen_normal")
    auto = mve_ring_jacobian(x, enc, "frozen_normal", autograd=True)
    assert (closed - auto).abs().max() < 1e-13
    # the frozen normal is an approximation (A5): d n_i / d V matters on a curved mesh
    assert (mve_ring_jacobian(x, enc, "exact") - closed).abs().max() > 1e-2


def test_residual_vjp_is_the_exact_jacobian_transpose_product(jac_setup):
    """The closed-form (dr/dV)^T c, normals' derivative included, equals autograd's product and
    the central differences of <c, r>."""
    enc, x, _ = jac_setup
    c = torch.randn(x.shape, dtype=x.dtype, generator=torch.Generator().manual_seed(1)).to(x.device)
    _, terms = mve_residual_terms(x, enc)
    got = mve_residual_vjp(x, enc, terms, c)
    y = x.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad((mve_residual(y, enc) * c).sum(), y)
    assert (got - auto).abs().max() < 1e-13 * auto.abs().max()
    h, g = 1e-6, torch.Generator().manual_seed(2)
    for _ in range(3):
        d = torch.randn(x.shape, dtype=x.dtype, generator=g).to(x.device)
        fd = ((mve_residual(x + h * d, enc) - mve_residual(x - h * d, enc)) * c).sum() / (2 * h)
        assert abs(float(fd - (got * d).sum())) < 1e-7 * float(got.abs().sum())
    with pytest.raises(InputError, match="cotangent must be"):
        mve_residual_vjp(x, enc, terms, c[:-1])
    with pytest.raises(InputError, match="terms must be the RingTerms"):
        mve_residual_vjp(x, enc, None, c)


@pytest.mark.parametrize("jacobian", ["frozen_normal", "block_diagonal"])
def test_gauss_newton_gradient_is_autograds(jacobian, device):
    """The scheme's closed-form grad E (fidelity of the free rows plus the soft constraints)
    equals autograd's on a two-mesh batch with interior vertices fixed."""
    m, enc, v, fixed, cons = _two_mesh_scheme(device, cons_mu=2.0)
    scheme = GaussNewtonScheme(enc, m, fixed, cons, v, jacobian, 1e-4)
    here = scheme.evaluate(v)
    y = v.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad(scheme.energy(y).sum(), y)
    got = scheme.gradient(here)
    assert (got - auto * (~fixed)[:, None]).abs().max() < 1e-13 * auto.abs().max()


@pytest.mark.parametrize("kind", ["frozen_normal", "exact", "block_diagonal"])
def test_jacobian_structure_prop_3_3_1(jac_setup, kind):
    enc, x, valence = jac_setup
    J = mve_jacobian(x, enc, kind)
    assert J.is_coalesced() and J.shape == (3 * enc.n_verts,) * 2
    D = J.to_dense()
    eye = torch.eye(3, dtype=x.dtype, device=x.device)
    for i in range(0, enc.n_verts, 7):
        assert torch.equal(D[3 * i:3 * i + 3, 3 * i:3 * i + 3], eye)  # dr_i/dv_i = I
    nnz_per_row = torch.bincount(J.indices()[0], minlength=3 * enc.n_verts)
    valence = torch.repeat_interleave(valence, 3)
    bound = 3 * valence + 1 if kind != "block_diagonal" else valence + 1
    assert torch.equal(nnz_per_row, bound)  # at most 3|N(i)| + 1, all structural entries kept
    if kind == "block_diagonal":
        full = mve_jacobian(x, enc, "frozen_normal").to_dense()
        coord = torch.arange(D.shape[0], device=D.device) % 3
        same_coord = coord[:, None] == coord
        assert torch.equal(D, full * same_coord)


def test_open_mesh_jacobian_rows_of_boundary_vertices_are_empty(device):
    v, f = on(device, bumpy_grid(6))
    enc = mean_value_encoding(Meshes(v, f))
    rows = mve_jacobian(v, enc).indices()[0] // 3
    assert not bool(enc.interior[rows].logical_not().any())
    assert set(rows.tolist()) == set(torch.nonzero(enc.interior).reshape(-1).tolist())


# ---- Gauss-Newton ---------------------------------------------------------------------------

def test_gauss_newton_from_a_perturbed_start_returns_the_texture(device):
    v, f = on(device, bumpy_grid())
    m = Meshes(v, f)
    enc = mean_value_encoding(m)
    fixed = m.topology.is_boundary_vertex
    start = perturbed(v, 0.02)
    exact = decode_mve(enc, m, fixed, v, init=start, jacobian="exact", tol=1e-13)
    assert exact.verts.device == v.device and max_rel(exact.verts, v) < 1e-9
    assert exact.iterations.item() <= 10
    for jacobian in ("frozen_normal", "block_diagonal"):
        r = decode_mve(enc, m, fixed, v, init=start, jacobian=jacobian)  # thesis tol 1e-4
        e = r.energies[:, 0]
        assert bool((e[1:] <= e[:-1]).all())  # Armijo: the energy never increases
        assert e[-1] < 1e-6 * e[0] and r.iterations.item() <= 15
        assert bool(r.run.converged.all())


def test_pcg_gauss_newton_takes_the_direct_solver_steps(device):
    """gn_solver='pcg' (CG preconditioned by one factorization of the mean-value part) takes
    the direct solver's steps: same iteration count, same vertices to the CG tolerance."""
    v, f = on(device, bumpy_grid())
    m = Meshes(v, f)
    enc = mean_value_encoding(m)
    fixed = m.topology.is_boundary_vertex
    start = perturbed(v, 0.02)
    for jacobian in ("frozen_normal", "block_diagonal"):
        direct = decode_mve(enc, m, fixed, v, init=start, jacobian=jacobian, gn_solver="direct")
        pcg = decode_mve(enc, m, fixed, v, init=start, jacobian=jacobian)
        assert pcg.iterations.item() == direct.iterations.item()
        assert max_rel(pcg.verts, direct.verts) < 1e-5 and max_rel(pcg.verts, v) < 1e-3
    with pytest.raises(InputError, match="gn_solver must be one of"):
        decode_mve(enc, m, fixed, v, gn_solver="lu")


def _two_mesh_scheme(device, cons_mu=None):
    """Two bumpy grids, boundary and every 7th vertex fixed, perturbed start; soft constraints
    on every 5th vertex with ``cons_mu``."""
    meshes = [on(device, bumpy_grid(7, seed=0)), on(device, bumpy_grid(8, seed=3))]
    m = Meshes([v for v, _ in meshes], [f for _, f in meshes])
    enc = mean_value_encoding(m)
    v = perturbed(m.verts_packed(), 0.02)
    fixed = m.topology.is_boundary_vertex.clone()
    fixed[torch.arange(0, fixed.shape[0], 7, device=fixed.device)] = True
    soft = None
    if cons_mu is not None:
        index = torch.arange(3, fixed.shape[0], 5, device=device)
        soft = SoftConstraints(index, m.verts_packed()[index], mu=cons_mu)
    fixed, _, cons = check_dirichlet(m, fixed, m.verts_packed(), soft, "test")
    return m, enc, v, fixed, cons


@pytest.mark.parametrize("jacobian", ["frozen_normal", "block_diagonal", "exact"])
def test_gauss_newton_gathers_the_restricted_jacobian(jacobian, device):
    """The scheme's one-gather J_FF and J_FF^T equal mve_jacobian restricted to the free rows
    and columns (a batch of two meshes, extra interior vertices fixed)."""
    m, enc, v, fixed, cons = _two_mesh_scheme(device)
    scheme = GaussNewtonScheme(enc, m, fixed, cons, v, jacobian, 1e-4)
    values = scheme.jacobian_values(scheme.evaluate(v))
    free3 = (~fixed).repeat_interleave(3)
    full = mve_jacobian(v, enc, jacobian).to_dense()[free3][:, free3]
    row, col = scheme.pattern.indices
    keys = row * scheme.pattern.shape[1] + col
    assert bool((keys[1:] > keys[:-1]).all())  # coalesced: unique, row-major
    J = scheme.pattern.coo(values[scheme.j_index]).to_dense()
    Jt = scheme.pattern.coo(values[scheme.jt_index]).to_dense()
    assert torch.equal(J, full) and torch.equal(Jt, full.T)


def test_ring_preconditioner_factors_the_mean_value_system(device):
    """M^-1 = (A_FF^T A_FF + mu S^T S)^-1 per coordinate, with A = I - W assembled densely here
    from the encoding's ring weights (two meshes, soft constraints)."""
    m, enc, v, fixed, cons = _two_mesh_scheme(device, cons_mu=3.0)
    scheme = GaussNewtonScheme(enc, m, fixed, cons, v, "frozen_normal", 1e-4)
    r = enc.rings
    A = torch.eye(enc.n_verts, dtype=torch.float64, device=device)
    A[r.center[:, None].expand_as(r.neighbor)[r.mask], r.neighbor[r.mask]] -= enc.weights[r.mask]
    free = ~fixed
    A_FF = A[free][:, free]
    H = A_FF.T @ A_FF + torch.diag(cons.diagonal(fixed.shape[0], v)[free])
    R = torch.randn(3 * int(free.sum()), 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0)).to(device)
    expected = torch.linalg.solve(H, R.reshape(-1, 3)).reshape(R.shape)
    assert max_rel(scheme.ring_preconditioner()(R), expected) < 1e-10


def test_gauss_newton_reuses_the_accepted_trial_exactly(device):
    """Carrying the accepted line-search pass into the next step gives the same iterates, bit
    for bit, as evaluating the new point afresh, with one pass fewer per carried iteration."""
    from torchsurf.loop import run

    m, enc, v, fixed, cons = _two_mesh_scheme(device, cons_mu=2.0)
    passes = {}

    class Counted(GaussNewtonScheme):
        def evaluate(self, verts):
            passes[self.name] = passes.get(self.name, 0) + 1
            return super().evaluate(verts)

    class Fresh(Counted):
        def step(self, state, active):
            self.carried = None
            return super().step(state, active)

    results = {}
    for cls in (Counted, Fresh):
        scheme = cls(enc, m, fixed, cons, v, "frozen_normal", 1e-4)
        scheme.name = cls.__name__
        results[cls.__name__] = run(scheme, max_iter=6, tol=0.0)
    carried, fresh = results["Counted"], results["Fresh"]
    assert torch.equal(carried.state["verts"], fresh.state["verts"])
    assert torch.equal(carried.state["energy"], fresh.state["energy"])
    assert 0 < passes["Fresh"] - passes["Counted"] <= 6  # not after a step the two meshes took apart


def test_mve_decode_of_a_batch_equals_separate_decodes(device):
    meshes = [on(device, bumpy_grid(8, seed=0)), on(device, bumpy_grid(10, seed=3))]
    batch = Meshes([v for v, _ in meshes], [f for _, f in meshes])
    enc = mean_value_encoding(batch)
    fixed = batch.topology.is_boundary_vertex
    start = perturbed(batch.verts_packed(), 0.02)
    together = decode_mve(enc, batch, fixed, batch.verts_packed(), init=start)
    for b, (v, f) in enumerate(meshes):
        lo, hi = int(batch.vertex_ptr[b]), int(batch.vertex_ptr[b + 1])
        m = Meshes(v, f)
        alone = decode_mve(mean_value_encoding(m), m, fixed[lo:hi], v, init=start[lo:hi])
        assert alone.iterations.item() == together.iterations[b].item()
        assert torch.allclose(alone.verts, together.verts[lo:hi], atol=1e-12)


# ---- flat texture: GTT-MVE = GTT-NCC (Example 1 analysis) -----------------------------------

def test_flat_texture_mve_decode_equals_ncc_decode(device):
    v, f = on(device, grid(12, 12, jitter=0.35, seed=2))
    m = Meshes(v, f)
    ncc, enc = normal_controlled_coordinates(m), mean_value_encoding(m)
    assert ncc.delta[ncc.interior].abs().max() < 1e-15 and enc.cotangents.abs().max() < 1e-15
    N = ncc.operator.to_dense()
    rows = enc.rings.center[:, None].expand_as(enc.rings.neighbor)
    assert torch.allclose(-N[rows, enc.rings.neighbor] * enc.rings.mask, enc.weights, atol=1e-15)  # same weights

    def on_cylinder(p, radius=0.8):  # the flat patch bent onto a cylinder (a curved base P)
        a = p[:, 1] / radius
        return torch.stack([p[:, 0], radius * torch.sin(a), radius * (1 - torch.cos(a))], 1)

    fixed = m.topology.is_boundary_vertex
    g = torch.Generator().manual_seed(0)
    interior = torch.nonzero(~fixed).reshape(-1)
    index = interior[torch.randperm(interior.numel(), generator=g).to(device)[:30]]
    cons = SoftConstraints(index, on_cylinder(v[index]) + 0.01, mu=5.0)
    a = decode_ncc(ncc, m, fixed, on_cylinder(v), cons, tol=1e-12)
    for jacobian in ("frozen_normal", "exact"):
        b = decode_mve(enc, m, fixed, on_cylinder(v), cons, jacobian=jacobian, tol=1e-12)
        assert (a.verts - b.verts).abs().max() < 1e-10
        assert torch.allclose(a.penalty, b.penalty, rtol=1e-8)
    assert (a.verts - on_cylinder(v)).abs().max() > 1e-3  # the constraints really pulled


# ---- penalty convention (§4.2) --------------------------------------------------------------

def test_penalty_convention_is_half_mu_and_lambda_maps_per_model(device):
    assert SoftConstraints.from_lambda(torch.tensor([0]), torch.zeros(1, 3), 10.0, "lap").mu == 100.0
    assert SoftConstraints.from_lambda(torch.tensor([0]), torch.zeros(1, 3), 10.0, "ncc").mu == 100.0
    assert SoftConstraints.from_lambda(torch.tensor([0]), torch.zeros(1, 3), 1.0, "mve").mu == 2.0
    v, f = on(device, bumpy_grid())
    m = Meshes(v, f)
    fixed = m.topology.is_boundary_vertex
    index = torch.tensor([23, 45, 56, 67], device=device)
    cons = SoftConstraints(index, v[index] + torch.tensor([0.0, 0.0, 0.1], dtype=torch.float64, device=device), mu=3.0)
    lap = laplacian_coordinates(m)
    r = decode_laplacian(lap, m, fixed, v, cons)
    assert r.mu == 3.0
    x = r.verts.clone().requires_grad_(True)
    res = (lap.operator.to_dense() @ x - lap.delta)[~fixed]
    energy = 0.5 * res.square().sum() + 1.5 * (x[index] - cons.targets).square().sum()  # mu/2 = 1.5
    (grad,) = torch.autograd.grad(energy, x)
    assert grad[~fixed].abs().max() < 1e-12  # stationary for exactly this objective
    assert torch.allclose(r.penalty, 1.5 * (r.verts[index] - cons.targets).square().sum()[None])
    assert torch.allclose(r.energies[0], (r.descriptor_energy + r.penalty).cpu())  # the history is on the host
    enc = mean_value_encoding(m)
    mve = decode_mve(enc, m, fixed, v, cons, jacobian="exact", tol=1e-14)
    x = mve.verts.clone().requires_grad_(True)
    energy = 0.5 * mve_residual(x, enc).square().sum() + 1.5 * (x[index] - cons.targets).square().sum()
    (grad,) = torch.autograd.grad(energy, x)
    assert grad[~fixed].abs().max() < 1e-10


# ---- typed errors ---------------------------------------------------------------------------

def test_boundary_only_mesh_has_no_mve():
    v, f = grid(2, 6)  # a strip: every vertex on the boundary
    with pytest.raises(InputError, match="no interior vertex"):
        mean_value_encoding(Meshes(v, f))


@pytest.mark.parametrize("model", ["lap", "ncc", "mve"])
def test_component_without_anchor_is_a_singular_system(model, device):
    (v0, f0), (v1, f1) = bumpy_grid(6), icosphere(1)
    batch = Meshes([v0, v1], [f0, f1], device=device)
    fixed = batch.topology.is_boundary_vertex.clone()  # mesh 1 (closed) gets no anchor
    v = batch.verts_packed()
    with pytest.raises(SolverError, match="component 0 of mesh 1"):
        if model == "lap":
            decode_laplacian(laplacian_coordinates(batch), batch, fixed, v)
        elif model == "ncc":
            decode_ncc(normal_controlled_coordinates(batch), batch, fixed, v)
        else:
            decode_mve(mean_value_encoding(batch), batch, fixed, v)
    # a soft constraint anchors the linear decoders
    cons = SoftConstraints(torch.tensor([40], device=device), v[40:41], mu=1.0)
    r = decode_laplacian(laplacian_coordinates(batch), batch, fixed, v, cons)
    assert max_rel(r.verts, v) < 1e-10


def test_mve_needs_three_non_collinear_anchors(device):
    v, f = on(device, icosphere(1))
    m = Meshes(v, f)
    enc = mean_value_encoding(m)
    fixed = torch.zeros(v.shape[0], dtype=torch.bool, device=device)
    fixed[[0, 1]] = True
    with pytest.raises(SolverError, match="non-collinear"):
        decode_mve(enc, m, fixed, v)
    positions = v.clone()
    positions[2] = 0.5 * (v[0] + v[1])  # three collinear anchors
    fixed[2] = True
    with pytest.raises(SolverError, match="non-collinear"):
        decode_mve(enc, m, fixed, positions)
    fixed[5] = True
    assert max_rel(decode_mve(enc, m, fixed, v).verts, v) < 1e-12


def test_mve_boundary_vertices_must_be_fixed(device):
    v, f = on(device, bumpy_grid(6))
    m = Meshes(v, f)
    fixed = m.topology.is_boundary_vertex.clone()
    fixed[0] = False
    with pytest.raises(InputError, match="must be fixed"):
        decode_mve(mean_value_encoding(m), m, fixed, v)


@pytest.mark.parametrize("case", ["fixed_length", "fixed_dtype", "positions_shape", "targets_shape", "index_range",
                                  "mu", "other_mesh", "boundary_rows", "weights", "normals", "decoder_verts",
                                  "jacobian", "init"])
def test_mismatched_inputs_raise_input_error(case, device):
    v, f = on(device, bumpy_grid(6))
    m = Meshes(v, f)
    n = v.shape[0]
    fixed = m.topology.is_boundary_vertex
    lap, enc = laplacian_coordinates(m), mean_value_encoding(m)
    with pytest.raises(InputError):
        if case == "fixed_length":
            decode_laplacian(lap, m, fixed[:-1], v)
        elif case == "fixed_dtype":
            decode_laplacian(lap, m, fixed.double(), v)
        elif case == "positions_shape":
            decode_ncc(normal_controlled_coordinates(m), m, fixed, v[:, :2])
        elif case == "targets_shape":
            decode_laplacian(lap, m, fixed, v, SoftConstraints(torch.tensor([7, 8]), v[:3], 1.0))
        elif case == "index_range":
            decode_mve(enc, m, fixed, v, SoftConstraints(torch.tensor([n]), v[:1], 1.0))
        elif case == "mu":
            decode_laplacian(lap, m, fixed, v, SoftConstraints(torch.tensor([7]), v[:1], -1.0))
        elif case == "other_mesh":
            decode_laplacian(laplacian_coordinates(Meshes(*bumpy_grid(7), device=device)), m, fixed, v)
        elif case == "boundary_rows":
            decode_laplacian(lap, m, fixed, v, boundary_rows="none")
        elif case == "weights":
            laplacian_coordinates(m, weights="cot")
        elif case == "normals":
            normal_controlled_coordinates(m, normals=v[:-1])
        elif case == "decoder_verts":
            mve_decoder(v[:-1], enc)
        elif case == "jacobian":
            decode_mve(enc, m, fixed, v, jacobian="newton")
        else:
            decode_mve(enc, m, fixed, v, init=v[:, :2])


def test_gram_is_sorted_and_exact(device):
    g = torch.Generator().manual_seed(0)
    i = torch.randint(0, 40, (2, 200), generator=g)
    A = torch.sparse_coo_tensor(i, torch.randn(200, generator=g, dtype=torch.float64), (40, 40)).coalesce().to(device)
    H = gram(A)
    key = H.indices()[0] * 40 + H.indices()[1]
    assert bool((key[1:] > key[:-1]).all())
    assert torch.allclose(H.to_dense(), A.to_dense().T @ A.to_dense(), atol=1e-13)
