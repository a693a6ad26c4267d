"""The vectorised topology and validation equal the loop / label-propagation versions they
replaced (tests/topology_reference.py) on meshes with boundaries, holes, non-manifold edges and
vertices, flipped faces, several components and fans longer than the walk's limit."""

import math

import pytest
import torch
from conftest import two_tetrahedra_sharing_vertex
from topology_reference import Topology as OldTopology
from topology_reference import validate as old_validate

from torchsurf.errors import MeshError
from torchsurf.ops.assembly import entry_pattern, vertex_pattern
from torchsurf.structures import Meshes, grid, icosphere, torus
from torchsurf.structures.topology import WALK_MAX_CORNERS, Topology, _stable_key_order
from torchsurf.structures.validation import validate

ATTRS = ("edges", "face_edges", "edge_face_count", "edge_faces", "face_adjacency", "is_boundary_edge",
         "is_boundary_vertex", "halfedge_slot", "valence", "is_referenced", "components",
         "non_manifold_vertices")


def _cone(m: int, z: float, apex: int = 0, first: int = 1, closed: bool = True):
    """A cone of ``m`` faces around ``apex`` over a ring ``first .. first+m-1`` at height z
    (closed: the ring is capped by a fan around one more vertex)."""
    a = torch.arange(m)
    ring = first + a
    side = torch.stack([torch.full((m,), apex), ring, first + (a + 1) % m], 1)
    if z < 0:
        side = side.flip(1)
    t = a * 2 * math.pi / m
    verts = torch.stack([torch.cos(t), torch.sin(t), torch.full((m,), z)], 1).double()
    if not closed:
        return verts, side
    cap = torch.stack([torch.full((m,), first + m), first + (a + 1) % m, ring], 1)
    if z < 0:
        cap = cap.flip(1)
    return torch.cat([verts, torch.tensor([[0.0, 0.0, 2 * z]], dtype=torch.float64)]), torch.cat([side, cap])


def _meshes():
    g = torch.Generator().manual_seed(0)
    v, f = icosphere(3)
    yield "icosphere", v, f
    holes = f[torch.rand(f.shape[0], generator=g) > 0.3]
    yield "random holes", v, holes
    flipped = f.clone()
    k = torch.randperm(f.shape[0], generator=g)[:40]
    flipped[k] = flipped[k].flip(1)
    yield "flipped faces", v, flipped
    hf = holes.clone()
    hf[:30] = hf[:30].flip(1)
    yield "holes and flips", v, hf
    yield "grid", *grid(7, 6)
    vg, fg = grid(4, 4)
    vg = vg.clone()
    vg[5] = (vg[4] + vg[9]) / 2  # collapses a face
    yield "zero-area face", vg, fg
    third = torch.stack([f[:10, 0], f[:10, 1], torch.full((10,), v.shape[0])], 1)  # a third face on 10 edges
    yield "non-manifold edges", torch.cat([v, torch.zeros(1, 3, dtype=v.dtype)]), torch.cat([f, third])
    m = WALK_MAX_CORNERS + 8  # fans past the walk's limit: counted by pointer doubling
    up, fu = _cone(m, 1.0)
    down, fd = _cone(m, -1.0, first=m + 2)
    apex = torch.zeros(1, 3, dtype=torch.float64)
    yield "two closed cones at one apex", torch.cat([apex, up, down]), torch.cat([fu, fd])
    yield "one closed cone", torch.cat([apex, up]), fu
    up, fu = _cone(m, 1.0, closed=False)
    down, fd = _cone(m, -1.0, first=m + 1, closed=False)
    yield "two open cones at one apex", torch.cat([apex, up, down]), torch.cat([fu, fd])
    yield "open cone minus a face", torch.cat([apex, up]), fu[:-1]
    vt, ft = torus(20, 10)
    for s in range(4):
        yield f"torus subset {s}", vt, ft[torch.rand(ft.shape[0], generator=g) > 0.2 + 0.1 * s]
    yield "bow-tie", *two_tetrahedra_sharing_vertex()


CASES = list(_meshes())


@pytest.mark.parametrize("name,v,f", CASES, ids=[c[0] for c in CASES])
def test_topology_and_validation_equal_the_old_path(name, v, f, device):
    v, f = v.to(device), f.to(device)
    new, old = Topology(f, v.shape[0]), OldTopology(f.cpu(), v.shape[0])
    for attr in ATTRS:
        assert torch.equal(getattr(new, attr).cpu(), getattr(old, attr)), attr
    ptr, fptr = torch.tensor([0, v.shape[0]], device=device), torch.tensor([0, f.shape[0]], device=device)
    # the old orientation check listed its edges in hash order; the new one ascending
    got = [{p.name: p.indices for p in r.problems} for r in validate(v, new, ptr, fptr)]
    want = [{p.name: sorted(p.indices) for p in r.problems}
            for r in old_validate(v.cpu(), old, ptr.cpu(), fptr.cpu())]
    assert got == want


def test_cases_cover_every_defect():
    seen = set()
    for _, v, f in CASES:
        seen |= {p.name for p in Meshes(v, f, validate=False).reports[0].problems}
    assert seen == {"degenerate_faces", "non_manifold_vertices", "non_manifold_edges", "inconsistent_orientation",
                    "unreferenced_vertices"}
    apexes = {name: bool((Topology(f, v.shape[0]).non_manifold_vertices == 0).any())
              for name, v, f in CASES if "cone" in name}
    assert apexes == {"two closed cones at one apex": True, "one closed cone": False,
                      "two open cones at one apex": True, "open cone minus a face": False}


def test_batch_equals_the_old_path(device):
    parts = [c for c in CASES if c[0] in ("random holes", "flipped faces", "bow-tie", "grid")]
    m = Meshes([v for _, v, _ in parts], [f for _, _, f in parts], validate=False, device=device)
    old = OldTopology(m.faces_packed().cpu(), m.verts_packed().shape[0], m.vertex_ptr.cpu())
    for attr in ATTRS:
        assert torch.equal(getattr(m.topology, attr).cpu(), getattr(old, attr)), attr
    got = [{p.name: p.indices for p in r.problems} for r in m.reports]
    want = [{p.name: sorted(p.indices) for p in r.problems}
            for r in old_validate(m.verts_packed().cpu(), old, m.vertex_ptr.cpu(), m.face_ptr.cpu())]
    assert got == want


@pytest.mark.parametrize("name", ["grid", "open cone minus a face", "random holes"])
def test_boundary_loops_equal_the_old_walk_on_oriented_manifolds(name, device):
    v, f = next((v, f) for n, v, f in CASES if n == name)
    if name == "random holes":  # keep the faces of one manifold piece: an oriented disk with holes
        keep = Meshes(v, f, validate=False)
        t = keep.topology
        bad = torch.isin(f, t.non_manifold_vertices).any(1)
        f = f[~bad]
        while True:  # removing faces can create new pinched vertices: repeat until manifold
            nm = Topology(f, v.shape[0]).non_manifold_vertices
            if not nm.numel():
                break
            f = f[~torch.isin(f, nm).any(1)]
    new = Topology(f.to(device), v.shape[0]).boundary_loops
    old = OldTopology(f, v.shape[0]).boundary_loops
    assert len(new) == len(old) > 0 and all(torch.equal(a.cpu(), b) for a, b in zip(new, old))


def test_boundary_loops_with_flipped_faces_are_the_boundary_cycles():
    v, f = grid(6, 6)
    f = f.clone()
    f[[0, 7, 20]] = f[[0, 7, 20]].flip(1)  # faces on the rim: the old walk broke its loop there
    t = Topology(f, v.shape[0])
    (loop,) = t.boundary_loops
    ring = torch.stack([loop, loop.roll(-1)], 1).sort(1).values
    assert loop.numel() == int(t.is_boundary_edge.sum()) == 20 and loop[0] == 0
    assert torch.equal(ring.unique(dim=0), t.edges[t.is_boundary_edge])


def test_boundary_loops_at_a_pinched_vertex_raise():
    up, fu = _cone(8, 1.0, closed=False)
    down, fd = _cone(8, -1.0, first=9, closed=False)
    t = Topology(torch.cat([fu[:-1], fd[:-1]]), 17)  # two open fans at the apex: four boundary edges
    with pytest.raises(MeshError) as err:
        t.boundary_loops
    assert err.value.problem == "non_manifold_vertices" and err.value.indices == [0]


def test_key_order_is_a_stable_sort(device):
    g = torch.Generator().manual_seed(3)
    lo, hi = torch.randint(0, 40, (2, 5000), generator=g)  # many equal keys: stability shows
    want = torch.sort(lo * 40 + hi, stable=True)[1]
    assert torch.equal(_stable_key_order(lo.to(device), hi.to(device), 40).cpu(), want)


def test_vertex_pattern_equals_a_sorted_pattern(device):
    v, f = icosphere(2)
    for faces in (f, f[torch.rand(f.shape[0], generator=torch.Generator().manual_seed(1)) > 0.3]):
        n = v.shape[0] + 2  # two isolated vertices: rows with the diagonal only
        t = Topology(faces.to(device), n)
        p = vertex_pattern(t)
        ar, e = torch.arange(n, device=device), t.edges
        ref = entry_pattern(torch.cat([ar, e[:, 0], e[:, 1]]), torch.cat([ar, e[:, 1], e[:, 0]]), (n, n))
        slots = torch.arange(e.shape[0], device=device)
        source = torch.cat([ar, n + 2 * slots, n + 2 * slots + 1])
        assert torch.equal(p.indices, ref.indices) and torch.equal(p.perm, source[ref.perm])
