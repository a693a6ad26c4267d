"""p-Laplacian eigenpairs (thesis ch. 4): M-PGD and M-ADMM on a batch of 4 meshes of 10,242
vertices in one call against one call per mesh, in the same run.

Problem: the second eigenpair (f2) at p = 1.5 of four icospheres (level 5) deformed by different
smooth radial bumps, ``"kernel"`` edge weights (positive, geometry dependent, so the four graphs
differ). Each mesh starts from ``psi_p`` of its exact p = 2 eigenvector (what ``init: p2``
does; the eigensolve is timed separately, once): from Gaussian starts neither method gets near
f2 in a bench-sized budget on meshes this fine.
* seconds per iteration: :data:`TIMED` iterations with the stop rule off (``tol = 0``);
* seconds to convergence: the library's stop rule at ``tol`` (relative change, M-ADMM also the
  primal residual), at most :data:`CAPS` iterations (M-ADMM's per-edge prox costs about 0.4 s
  per iteration per mesh); the batch stops when its last graph does; ``R_p`` and the RMSR reached
  are printed beside, since the relative-change rule says little about the eigen-residual;
* peer: the same call once per mesh, in a Python loop.
M-PGD runs with Armijo backtracking, renormalisation (``alpha = 1``) and the p = 2 Laplacian
preconditioner. M-ADMM runs from the thesis's ``beta = 5`` with residual balancing: on meshes this
fine the fixed ``beta = 5`` moves so little per iteration (relative change 2e-5) that the stop
rule fires after 3 iterations at the start's RMSR. The batched and the one-at-a-time eigenvalues
agree to the printed difference. Usage:
``python scripts/bench_plaplacian.py [--quick] [--threads N] [--tol T]``.
"""

from __future__ import annotations

import time

import torch
from benchkit import parse_args

from torchsurf.ops import mesh_graph
from torchsurf.spectral import laplacian_eigenpairs, p_eigenpairs, psi
from torchsurf.structures import Meshes, icosphere

P, N_MESHES, TIMED = 1.5, 4, 20
CAPS = {"M-PGD": 1000, "M-ADMM": 1000}
METHODS = {"M-PGD": {"method": "pgd", "alpha": 1.0, "line_search": True, "renormalize": True,
                     "precondition": "laplacian"},
           "M-ADMM": {"method": "admm", "beta": 5.0, "residual_balancing": True}}


def meshes(level: int) -> Meshes:
    """``N_MESHES`` icospheres with different radial bumps ``1 + 0.2 sin(a x) cos(b y)``."""
    v, f = icosphere(level)
    out = []
    for k in range(N_MESHES):
        r = 1 + 0.2 * torch.sin((2 + k) * v[:, 0]) * torch.cos((1 + k) * v[:, 1])
        out.append(v * r[:, None])
    return Meshes(out, [f] * N_MESHES)


def solve(graphs, start: torch.Tensor, kw: dict, max_iter: int, tol: float):
    t0 = time.perf_counter()
    r = p_eigenpairs(graphs, P, 2, max_iter=max_iter, tol=tol, starts=[start], **kw)
    return time.perf_counter() - t0, r


def compare(graphs, starts: list[torch.Tensor], kw: dict, max_iter: int, tol: float):
    """(batched seconds, one-at-a-time seconds, batched result, per-mesh results)."""
    sec_b, batched = solve(graphs, torch.cat(starts), kw, max_iter, tol)
    singles = [solve(graphs[b], starts[b], kw, max_iter, tol) for b in range(len(graphs))]
    return sec_b, sum(s for s, _ in singles), batched, [r for _, r in singles]


def main() -> None:
    args = parse_args(__doc__, tol=(float, 1e-4, "stop rule (relative change)"))
    graphs = mesh_graph(meshes(3 if args.quick else 5), weights="kernel")
    tic = time.perf_counter()
    f2 = psi(laplacian_eigenpairs(graphs, 2)[1][:, 1], P)
    setup = time.perf_counter() - tic
    starts = list(f2.split(graphs.num_verts_per_graph.tolist()))
    timed = 5 if args.quick else TIMED
    print(f"{N_MESHES} graphs of {graphs.num_verts_per_graph.tolist()} vertices, "
          f"{graphs.edges.shape[0] // N_MESHES} edges each; f2 at p = {P} from psi_p of the p = 2 f2 "
          f"(eigensolve, all {N_MESHES}: {setup:.2f} s)")
    for name, kw in METHODS.items():
        sec_b, sec_s, _, _ = compare(graphs, starts, kw, timed, 0.0)
        print(f"{name}: seconds per iteration, all {N_MESHES} graphs: batched {sec_b / timed:.4f}, one at a time "
              f"{sec_s / timed:.4f} (ratio {sec_s / sec_b:.2f}x)")
        cap = CAPS[name] // (10 if args.quick else 1)
        sec_b, sec_s, batched, singles = compare(graphs, starts, kw, cap, args.tol)
        its_b = batched.iterations[:, 1].tolist()
        its_s = [int(r.iterations[0, 1]) for r in singles]
        diff = max(abs(float(batched.lam_rp[b, 1]) - float(r.lam_rp[0, 1])) for b, r in enumerate(singles))
        conv = bool(batched.converged[:, 1].all())
        print(f"{name}: to convergence (tol {args.tol:g}, cap {cap}): batched {sec_b:.2f} s, one at a time "
              f"{sec_s:.2f} s (ratio {sec_s / sec_b:.2f}x); iterations {its_b} / {its_s}, all converged {conv}; "
              f"lambda_Rp {[round(float(x), 7) for x in batched.lam_rp[:, 1]]}, max batched - single {diff:.1e}; "
              f"RMSR {[float(f'{x:.2e}') for x in batched.rmsr[:, 1]]}")


if __name__ == "__main__":
    main()
