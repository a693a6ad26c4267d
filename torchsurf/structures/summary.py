"""Counts and topological invariants of one mesh, as printed by ``torchsurf info``."""

from __future__ import annotations

import torch

from .meshes import Meshes


def mesh_summary(mesh: Meshes) -> dict:
    """Counts, boundary loops, Euler characteristic, genus, manifoldness, mean edge length and
    the validation report of a single-mesh batch (JSON-serialisable)."""
    topo = mesh.topology
    v, f = mesh.verts_packed().detach(), mesh.faces_packed()
    rep = mesh.reports[0]
    names = {p.name for p in rep.problems}
    manifold = not names & {"non_manifold_edges", "non_manifold_vertices"}
    n_v = int(topo.is_referenced.sum())
    chi = n_v - topo.n_edges + f.shape[0]
    loops = topo.boundary_loops if manifold else []
    # every unreferenced vertex is a component of its own; the others lie on faces
    comps = topo.n_components - (v.shape[0] - n_v)
    # chi = sum over components of (2 - 2 g - b): total genus from chi, components and loops.
    genus = (2 * comps - chi - len(loops)) // 2 if manifold and "inconsistent_orientation" not in names else None
    e = topo.edges
    x = v.T.contiguous()  # one 1-D gather per coordinate: the fast layout on the CPU
    lengths = sum((x[k].index_select(0, e[:, 0]) - x[k].index_select(0, e[:, 1])) ** 2 for k in range(3)).sqrt_()
    return {
        "vertices": int(v.shape[0]),
        "faces": int(f.shape[0]),
        "edges": int(topo.n_edges),
        "components": comps,
        "boundary_loops": len(loops) if manifold else None,
        "boundary_loop_sizes": [int(loop.numel()) for loop in loops],
        "euler_characteristic": chi,
        "genus": genus,
        "closed": manifold and not loops,
        "manifold": manifold,
        "oriented": "inconsistent_orientation" not in names,
        "mean_edge_length": float(lengths.mean()),
        "bounding_box": [v.min(0).values.tolist(), v.max(0).values.tolist()],
        "valid": rep.ok,
        "problems": rep.to_dict(),
    }
