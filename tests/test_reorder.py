"""Meshes.reordered: results equal the input's up to the permutation, the inverse restores the
input's order, mesh blocks and face orientation are kept, and the bandwidth drops."""

import torch

from torchsurf.ops import cotmatrix, vertex_areas
from torchsurf.structures import Meshes, icosphere, torus
from torchsurf.structures.reorder import REORDER_MIN_VERTS


def _shuffled_batch(device):
    """An icosphere with its vertices numbered at random, and a torus with holes."""
    g = torch.Generator().manual_seed(0)
    v, f = icosphere(3)
    p = torch.randperm(v.shape[0], generator=g)
    inv = torch.empty_like(p).scatter_(0, p, torch.arange(p.numel()))
    vt, ft = torus(16, 8)
    ft = ft[torch.rand(ft.shape[0], generator=g) > 0.1]
    return Meshes([v[p], vt], [inv[f], ft], device=device, allow=("non_manifold_vertices",))


def _bandwidth(m: Meshes) -> int:
    e = m.topology.edges
    return int((e[:, 1] - e[:, 0]).max())


def test_reordered_equals_input_up_to_the_permutation(device):
    m = _shuffled_batch(device)
    r, order = m.reordered(min_verts=0)
    p = order.vertex
    assert torch.equal(m.vertex_batch[p], m.vertex_batch) and torch.equal(m.face_batch[order.face], m.face_batch)
    assert torch.equal(r.vertex_ptr, m.vertex_ptr) and torch.equal(r.face_ptr, m.face_ptr)
    # same faces, same corner order (orientation), renumbered
    assert torch.equal(r.faces_packed(), order.vertex_inverse[m.faces_packed()][order.face])
    assert torch.equal(order.verts_to_input(r.verts_packed()), m.verts_packed())
    assert torch.equal(order.faces_to_input(order.faces_from_input(m.face_batch)), m.face_batch)
    c, cr = cotmatrix(m).to_dense(), cotmatrix(r).to_dense()
    assert torch.allclose(cr, c[p][:, p], rtol=0, atol=1e-13)
    assert torch.allclose(order.verts_to_input(vertex_areas(r)), vertex_areas(m), rtol=1e-13, atol=0)
    def problems(b):
        return [sorted((p.name, len(p.indices)) for p in rep.problems) for rep in b.reports]

    assert problems(r) == problems(m) and problems(m)[1]  # the holed torus has pinched vertices
    assert _bandwidth(r) * 5 < _bandwidth(m)


def test_reordering_is_cached_per_topology_and_keeps_autograd():
    m = _shuffled_batch("cpu")
    r, order = m.reordered(min_verts=0)
    x = m.verts_packed().clone().requires_grad_()
    r2, order2 = m.with_verts(x).reordered(min_verts=0)
    assert r2.topology is r.topology and order2 is order
    w = torch.arange(x.numel(), dtype=x.dtype).view_as(x)
    (r2.verts_packed() * w).sum().backward()
    assert torch.equal(x.grad, order.verts_to_input(w))


def test_small_batches_keep_their_order():
    v, f = icosphere(2)
    m = Meshes(v, f)
    assert v.shape[0] < REORDER_MIN_VERTS
    r, order = m.reordered()
    assert r is m and torch.equal(order.vertex, torch.arange(v.shape[0]))
    assert torch.equal(order.face_inverse, torch.arange(f.shape[0]))
