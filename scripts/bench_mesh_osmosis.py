"""Implicit graph osmosis on meshes (thesis §5.5): torchsurf against a scipy port of the MATLAB
loop, and a batch of meshes in one call against one call per mesh, in the same run.

Problem: an RGB vertex field (3 channels) on an icosphere of 40,962 vertices (or the shared
bunny with ``--mesh``), canonical drift of a positive reference, ``tau = 1e3``, 20 steps.
* torchsurf: :func:`torchsurf.osmosis.evolve_graph` (``I - tau A`` factored once per channel
  by SuperLU, the channels solved on threads, the loop's per-step bookkeeping);
* peer: ``scipy.sparse.linalg.spsolve(I - tau A, u)`` per step and channel, the direct port of
  the authors' ``u = (I - tau A) \\ u`` loop (COLAMD, partial pivoting, refactored every step);
* batch: 8 meshes of 2,562-10,242 vertices in one ``evolve_graph`` call against 8 calls.
Results agree to the printed max difference. Usage:
``python scripts/bench_mesh_osmosis.py [--quick] [--threads N] [--mesh PATH]``.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch
from benchkit import parse_args

from torchsurf.ops import mesh_graph
from torchsurf.osmosis import GraphOsmosis, evolve_graph, graph_theta
from torchsurf.structures import Meshes, icosphere

TAU, STEPS = 1e3, 20


def field(v: torch.Tensor, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    phase = torch.rand(3, generator=g, dtype=torch.float64) * 6
    return 1.0 + 0.5 * torch.sin(3 * v[:, :1] + phase) * torch.cos(2 * v[:, 1:2] - phase)


def problem(meshes: Meshes):
    g = mesh_graph(meshes)
    v = meshes.verts_packed()
    return g, field(v, 1), graph_theta(g, field(v, 0))


def ours(g, u0, theta) -> tuple[float, torch.Tensor]:
    t0 = time.perf_counter()
    u = evolve_graph(g, u0, theta, tau=TAU, tol=0.0, max_steps=STEPS).u
    return time.perf_counter() - t0, u


def peer(g, u0, theta) -> tuple[float, np.ndarray]:
    model = GraphOsmosis(g, theta, 3)
    mats = [model.matrix(c) for c in range(3)]  # assembly is not timed (the peer's is MATLAB's)
    u = u0.numpy().copy()
    eye = scipy.sparse.identity(g.n_verts, format="csc")
    t0 = time.perf_counter()
    for _ in range(STEPS):
        for c in range(3):
            u[:, c] = scipy.sparse.linalg.spsolve((eye - TAU * mats[c]).tocsc(), u[:, c])
    return time.perf_counter() - t0, u


def main() -> None:
    args = parse_args(__doc__, mesh=(str, None, "mesh file instead of the icosphere"))
    mesh = Meshes.load(args.mesh) if args.mesh else Meshes(*icosphere(4 if args.quick else 6))
    g, u0, theta = problem(mesh)
    t_ours, u = ours(g, u0, theta)
    t_peer, u_peer = peer(g, u0, theta)
    diff = float(np.abs(u.numpy() - u_peer).max())
    print(f"{g.n_verts} vertices x 3 channels, {STEPS} implicit steps, tau = {TAU:g}")
    print(f"  torchsurf evolve_graph {t_ours:7.2f} s | scipy spsolve per step {t_peer:7.2f} s | "
          f"ratio {t_ours / t_peer:.2f}x | max diff {diff:.1e}")

    sizes = (1, 1, 2, 2, 2, 3, 3, 3) if args.quick else (3, 3, 4, 4, 4, 5, 5, 5)
    parts = [icosphere(s, radius=1.0 + 0.1 * i) for i, s in enumerate(sizes)]
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    gb, ub, thb = problem(batch)
    t_batch, u_batch = ours(gb, ub, thb)
    t_single, pieces = 0.0, []
    for b in range(len(batch)):
        gi, ui, thi = problem(batch[b])
        t, u_i = ours(gi, ui, thi)
        t_single += t
        pieces.append(u_i)
    diff = float((u_batch - torch.cat(pieces)).abs().max())
    print(f"{len(batch)} meshes of {batch.num_verts_per_mesh().min()}-{batch.num_verts_per_mesh().max()} vertices")
    print(f"  one batched call {t_batch:7.2f} s | {len(batch)} calls {t_single:7.2f} s | "
          f"ratio {t_batch / t_single:.2f}x | max diff {diff:.1e}")


if __name__ == "__main__":
    main()
