"""The restoration on a batch renumbered for locality: the same iterates up to rounding, every
result in the input's order, the per-mesh order independent of the batch."""

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.restoration import add_noise, load_params, restore
from torchsurf.restoration import pipeline
from torchsurf.structures import Meshes, box, icosphere

PARAMS = load_params("denoise-gaussian").replace(max_iter=5)


def bumpy(level=3, seed=0):
    """A noisy icosphere with a step (sharp edges) whose file order is not the RCM order."""
    v, f = icosphere(level)
    v = v.double() * (1 + 0.2 * torch.sign(v[:, :1]))
    return Meshes(add_noise(Meshes(v, f), 0.3, generator=torch.Generator().manual_seed(seed)), f)


def test_reordered_solve_equals_the_plain_one_in_the_input_order():
    m = bumpy()
    a, b = restore(m, PARAMS, reorder=False), restore(m, PARAMS, reorder=True)
    assert not torch.equal(m.reordered(0)[1].vertex, torch.arange(m.verts_packed().shape[0]))  # it does reorder
    torch.testing.assert_close(b.meshes.verts_packed(), a.meshes.verts_packed(), rtol=0, atol=1e-12)
    assert torch.equal(b.meshes.faces_packed(), m.faces_packed())
    assert torch.equal(b.sharp_edges, a.sharp_edges) and 0 < int(a.sharp_edges.sum()) < a.sharp_edges.numel()
    assert torch.equal(b.edge_batch, a.edge_batch)
    for key, x in a.run.state.items():  # rho1 carries the sign of N_a - N_b, faces a < b of the input
        torch.testing.assert_close(b.run.state[key], x, rtol=0, atol=1e-10, msg=key)


def test_edge_locks_follow_the_renumbering():
    m = bumpy()
    lock = torch.full((m.topology.n_edges,), -1)
    lock[::7], lock[3::7] = 1, 0
    a = restore(m, PARAMS, edge_lock=lock, reorder=False)
    b = restore(m, PARAMS, edge_lock=lock, reorder=True)
    assert torch.equal(b.sharp_edges, a.sharp_edges)
    torch.testing.assert_close(b.meshes.verts_packed(), a.meshes.verts_packed(), rtol=0, atol=1e-12)
    ids = torch.nonzero(m.topology.edge_faces[:, 1] >= 0).reshape(-1)  # interior edges, ascending
    assert bool(b.sharp_edges[lock[ids] == 1].all()) and not bool(b.sharp_edges[lock[ids] == 0].any())


def test_a_mesh_gets_the_same_bits_in_a_batch_as_alone(monkeypatch):
    big, (vs, fs) = bumpy(3), box(4)
    small = Meshes(add_noise(Meshes(vs, fs), 0.3, generator=torch.Generator().manual_seed(1)), fs)
    # the big mesh is reordered, the small one is not, in the batch as alone
    monkeypatch.setattr(pipeline, "REORDER_MIN_VERTS", big.verts_packed().shape[0])
    batch = Meshes([big.verts_packed(), small.verts_packed()], [big.faces_packed(), fs])
    out = restore(batch, PARAMS).meshes.verts_list()
    assert torch.equal(out[0], restore(big, PARAMS).meshes.verts_packed())
    assert torch.equal(out[1], restore(small, PARAMS).meshes.verts_packed())
    assert not torch.equal(out[0], restore(big, PARAMS, reorder=False).meshes.verts_packed())  # rounding differs


def test_small_meshes_keep_their_order_in_a_reordered_batch():
    big, (vs, fs) = bumpy(3), box(3)
    batch = Meshes([big.verts_packed(), vs.double()], [big.faces_packed(), fs])
    n_big, f_big = big.verts_packed().shape[0], big.faces_packed().shape[0]
    r, order = batch.reordered(min_verts=n_big)
    assert torch.equal(order.vertex[n_big:], torch.arange(n_big, n_big + vs.shape[0]))
    assert torch.equal(order.face[f_big:], torch.arange(f_big, f_big + fs.shape[0]))
    assert torch.equal(order.vertex[:n_big], big.reordered(0)[1].vertex)
    assert torch.equal(r.verts_list()[1], vs.double()) and torch.equal(r.faces_list()[1], fs)


def test_unrolled_gradients_through_the_renumbering():
    m = bumpy(2)
    params = PARAMS.replace(n_solver="direct", max_iter=2)

    def grad(reorder):
        x = m.verts_packed().clone().requires_grad_(True)
        out = restore(m.with_verts(x), params, differentiable=True, reorder=reorder).meshes.verts_packed()
        (out ** 2).sum().backward()
        return x.grad

    torch.testing.assert_close(grad(True), grad(False), rtol=1e-9, atol=1e-9)


def test_reorder_must_be_a_flag():
    with pytest.raises(InputError, match="reorder"):
        restore(bumpy(2), PARAMS, reorder="yes")
