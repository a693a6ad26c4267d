import torch

from torchsurf.structures import Meshes, grid, icosphere, torus, uv_sphere
from torchsurf.structures.summary import mesh_summary


def test_icosphere_counts_and_euler(device):
    v, f = icosphere(3)
    m = Meshes(v, f, device=device)
    t = m.topology
    assert t.edges.device == m.device and t.one_rings[1].device == m.device
    assert t.n_edges * 2 == 3 * f.shape[0]
    assert v.shape[0] - t.n_edges + f.shape[0] == 2
    assert (t.edges[:, 0] < t.edges[:, 1]).all()
    assert not t.is_boundary_edge.any()
    assert mesh_summary(m)["genus"] == 0


def test_torus_genus_one(device):
    m = Meshes(*torus(24, 12), device=device)
    s = mesh_summary(m)
    assert s["euler_characteristic"] == 0 and s["genus"] == 1 and s["closed"]


def test_face_edges_are_opposite_corners(device):
    v, f = uv_sphere(8, 12)
    t = Meshes(v, f, device=device).topology
    e = (t.edges[t.face_edges]).cpu()  # (F, 3, 2)
    for c in range(3):
        pair = torch.sort(torch.stack([f[:, (c + 1) % 3], f[:, (c + 2) % 3]], 1), dim=1).values
        assert torch.equal(e[:, c], pair)
        assert not (e[:, c] == f[:, c:c + 1]).any()


def test_edge_faces_and_face_adjacency(device):
    v, f = icosphere(2)
    t = Meshes(v, f, device=device).topology
    ef = t.edge_faces
    assert (ef[:, 0] < ef[:, 1]).all()
    adj = t.face_adjacency.cpu()
    # adjacency is symmetric and neighbours share exactly the opposite edge
    for c in range(3):
        g = adj[:, c]
        shared = (f[g][:, :, None] == f[:, None, :]).any(1).sum(1)
        assert (shared == 2).all()
        assert ((adj[g] == torch.arange(f.shape[0])[:, None]).any(1)).all()


def test_grid_boundary_loop_in_order(device):
    v, f = grid(5, 4)
    t = Meshes(v, f, device=device).topology
    loops = t.boundary_loops
    assert len(loops) == 1 and loops[0].device == t.device
    loop = loops[0].cpu()
    assert loop.numel() == 2 * (5 + 4) - 4
    # consecutive loop vertices are boundary edges; counter-clockwise: positive signed area
    p = v[loop, :2]
    q = p.roll(-1, 0)
    assert float((p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]).sum()) > 0
    d = (p - q).norm(dim=1)
    assert torch.allclose(d, torch.full_like(d, d.min()), atol=0.34)  # unit steps along the sides


def test_one_rings_cyclic(device):
    for v, f in (icosphere(2), grid(6, 5, jitter=0.3)):
        m = Meshes(v, f, device=device)
        t = m.topology
        ptr, idx = (x.cpu() for x in t.one_rings)
        face_set = {tuple(sorted(x)) for x in f.tolist()}
        for i in range(v.shape[0]):
            ring = idx[ptr[i]:ptr[i + 1]].tolist()
            assert sorted(ring) == sorted(set(ring)) and len(ring) == int(t.valence[i])
            closed = not bool(t.is_boundary_vertex[i])
            pairs = zip(ring, ring[1:] + ring[:1]) if closed else zip(ring, ring[1:])
            for a, b in pairs:
                assert tuple(sorted((i, a, b))) in face_set
        # counter-clockwise: faces (i, ring[m], ring[m+1]) keep the face orientation
        i = 0 if not bool(t.is_boundary_vertex[0]) else int(torch.nonzero(~t.is_boundary_vertex)[0])
        ring = idx[ptr[i]:ptr[i + 1]].tolist()
        oriented = {tuple(x[k:] + x[:k]) for x in f.tolist() for k in range(3)}
        assert (i, ring[0], ring[1]) in oriented


def test_components_and_batch_offsets(device):
    a = icosphere(1)
    b = torus(6, 4)
    m = Meshes([a[0], b[0]], [a[1], b[1]], device=device)
    t = m.topology
    assert t.n_components == 2 and t.components.device == m.device
    assert torch.equal(t.components[: a[0].shape[0]].cpu(), torch.zeros(a[0].shape[0], dtype=torch.long))
    assert (m.edge_batch[:-1] <= m.edge_batch[1:]).all()
    assert torch.equal(m.faces_list()[1].cpu(), b[1])
