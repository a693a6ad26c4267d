"""Descriptor round trips on the shared meshes: encode, then decode from Dirichlet anchors
(the boundary plus three spread vertices per connected component) returns the mesh."""

import pytest
import torch
from conftest import MESH_DIR, shared_mesh_params

from torchsurf.descriptors import (
    decode_laplacian,
    decode_mve,
    decode_ncc,
    laplacian_coordinates,
    mean_value_encoding,
    mve_residual,
    normal_controlled_coordinates,
)
from torchsurf.errors import InputError
from torchsurf.ops import mean_edge_length
from torchsurf.structures import Meshes, read_mesh

#: Above this many vertices the MVE round trip uses the block-diagonal Jacobian: the CHOLMOD
#: factorization of the interleaved 3V system (bunny: 8.5 s) would dominate the test run.
FULL_JACOBIAN_MAX_VERTS = 10_000


def load_manifold(path):
    """The mesh without unreferenced vertices; skips non-manifold or inconsistently oriented
    meshes (rings are undefined there). Zero-area faces are accepted."""
    v, f = read_mesh(path, triangulate=True)
    m = Meshes(v, f, validate=False)
    errors = [p for p in m.reports[0].errors if p.name != "degenerate_faces"]
    if errors:
        pytest.skip(f"{path.name}: {errors[0].message}")
    return Meshes(v, f, allow=("degenerate_faces",)).drop_unreferenced()


def anchors(m):
    """(V,) bool: boundary vertices and three spread vertices of every component."""
    topo = m.topology
    comp = topo.components
    order = torch.argsort(comp, stable=True)
    size = torch.bincount(comp)
    start = torch.cumsum(size, 0) - size
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.numel()) - start[comp[order]]
    s = size[comp]
    return topo.is_boundary_vertex | (rank == 0) | (rank == s // 3) | (rank == 2 * s // 3)


def rel(a, b):
    return float((a - b).abs().max() / b.abs().max())


@pytest.mark.parametrize("path", shared_mesh_params())
def test_encode_decode_round_trip(path):
    m = load_manifold(path)
    v = m.verts_packed()
    fixed = anchors(m)
    lap = decode_laplacian(laplacian_coordinates(m), m, fixed, v)
    assert rel(lap.verts, v) < 1e-9
    ncc = decode_ncc(normal_controlled_coordinates(m), m, fixed, v)
    assert rel(ncc.verts, v) < 1e-9 and ncc.iterations.item() <= 2
    if bool(fixed.all()):  # a boundary-only mesh (wallhole): nothing to solve, no MVE
        assert torch.equal(lap.verts, v) and torch.equal(ncc.verts, v)
        with pytest.raises(InputError, match="no interior vertex"):
            mean_value_encoding(m)
        return
    enc = mean_value_encoding(m)
    assert not bool(enc.fallback.any())
    assert mve_residual(v, enc).abs().max() < 1e-12 * v.abs().max()  # F(V_S) = V_S
    jacobian = "frozen_normal" if v.shape[0] <= FULL_JACOBIAN_MAX_VERTS else "block_diagonal"
    mve = decode_mve(enc, m, fixed, v, jacobian=jacobian)
    assert rel(mve.verts, v) < 1e-9 and mve.iterations.item() <= 2


def test_mve_decode_from_a_perturbed_start_on_a_scanned_mesh():
    path = MESH_DIR / "woody.obj"
    if not path.is_file():
        pytest.skip(f"no {path}")
    m = load_manifold(path)
    v = m.verts_packed()
    fixed = m.topology.is_boundary_vertex
    h = float(mean_edge_length(v, m.topology)[0])
    g = torch.Generator().manual_seed(0)
    start = v + 0.1 * h * torch.randn(v.shape, generator=g, dtype=v.dtype)
    r = decode_mve(mean_value_encoding(m), m, fixed, v, init=start, jacobian="exact", tol=1e-13)
    assert rel(r.verts, v) < 1e-9
    e = r.energies[:, 0]
    assert bool((e[1:] <= e[:-1]).all()) and r.iterations.item() <= 15
