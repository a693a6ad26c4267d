"""p-Laplacian eigenpairs (thesis ch. 4): M-PGD and M-ADMM on a batch of 4 meshes of 10,242
vertices in one call against one call per mesh, in the same run.

Problem: the second eigenpair (f2) at p = 1.5 of four icospheres (level 5) deformed by different
smooth radial bumps, ``"kernel"`` edge weights (positive, geometry dependent, so the four graphs
differ). Each mesh starts from ``psi_p`` of its exact p = 2 eigenvector (what ``init: p2``
does; the eigensolve is timed separately, once): from Gaussian starts neither method gets near
f2 in a bench-sized budget on meshes this fine.
* seconds per iteration: :data:`TIMED` iterations with the stop rule off (``tol = 0``);
* seconds to convergence: the library's stop rule at ``tol`` (relative change, M-ADMM also the
  primal residual), at most :data:`CAPS` iterations (M-ADMM's per-edge prox costs about 0.06 s
  per iteration per mesh); the batch stops when its last graph does; ``R_p`` and the RMSR reached
  are printed beside, since the relative-change rule says little about the eigen-residual;
* peer: the same call once per mesh, in a Python loop.
M-PGD runs with Armijo backtracking, renormalisation (``alpha = 1``) and the p = 2 Laplacian
preconditioner. M-ADMM runs from the thesis's ``beta = 5`` with residual balancing: on meshes this
fine the fixed ``beta = 5`` moves so little per iteration (relative change 2e-5) that the stop
rule fires after 3 iterations at the start's RMSR. The batched and the one-at-a-time eigenvalues
agree to the printed difference.

``--part prox``: the per-edge prox on the inputs M-ADMM hands it (three lobes, ``--level``
icosphere subdivisions, 10,242 vertices at 5; p = 1.2 from psi_p of the p = 2 f2, residual
balancing), iterations 1, 10 and 50: CPU microseconds per edge of the library's prox beside the one
it replaced (``tests/prox_oracle.py``, the same inputs in the same run), and their largest
difference. ``--part segment``: ``torchsurf segment --k 3`` (the preset) on the three-lobe meshes
of ``--sizes`` (:data:`SEGMENT_MESHES`), in a child process at one thread: CPU and wall seconds,
iterations, and the fraction of vertices in their true lobe (best relabelling). Usage:
``python scripts/bench_plaplacian.py [--part batch|prox|segment|all] [--level 5] [--sizes 10k,100k]
[--quick] [--threads N] [--tol T]``.
"""

from __future__ import annotations

import itertools
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from benchkit import parse_args

from torchsurf.ops import mesh_graph
from torchsurf.spectral import laplacian_eigenpairs, p_eigenpairs, psi
from torchsurf.spectral.examples import three_lobes
from torchsurf.spectral.prox import edge_energy, edge_prox
from torchsurf.structures import Meshes, icosphere, write_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from prox_oracle import admm_prox_inputs, old_edge_prox  # noqa: E402  (the replaced prox: the tests' oracle)

P, N_MESHES, TIMED = 1.5, 4, 20
#: the three-lobe meshes of ``--part segment`` (``three_lobes`` arguments): an icosphere, a geodesic sphere
SEGMENT_MESHES = {"10k": {"subdivisions": 5}, "100k": {"frequency": 100}}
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


def batch(args) -> None:
    """Batched against one-at-a-time M-PGD and M-ADMM (the module docstring)."""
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


def timed(fn, *a):
    c, w = time.process_time(), time.perf_counter()
    out = fn(*a)
    return out, time.process_time() - c, time.perf_counter() - w


def prox(args) -> None:
    """The library's prox beside the one it replaced, on M-ADMM's inputs."""
    its = (1, 10) if args.quick else (1, 10, 50)
    n, cases = admm_prox_inputs(args.level, its)
    print(f"prox on M-ADMM inputs, three lobes ({n} vertices, {cases[0][0].shape[0]} edges), p = 1.2")
    for it, (v1, v2, gamma, p, z0) in zip(its, cases):
        m = v1.shape[0]
        new, cn, wn = timed(edge_prox, v1, v2, gamma, p, z0)
        old, co, wo = timed(old_edge_prox, v1, v2, gamma, p, z0)
        scale = float(torch.maximum(v1.abs(), v2.abs()).max())
        diff = max(float((a - b).abs().max()) for a, b in zip(new, old)) / scale
        q = p / (p - 1)
        e_new, e_old = (edge_energy(*z, p, q) + 0.5 * gamma * ((z[0] - v1) ** 2 + (z[1] - v2) ** 2) for z in (new, old))
        print(f"  iteration {it}: us per edge CPU new {cn / m * 1e6:.2f}, old {co / m * 1e6:.2f} ({co / cn:.1f}x); "
              f"wall new {wn / m * 1e6:.2f}, old {wo / m * 1e6:.2f} ({wo / wn:.1f}x); max |z new - z old| / max |v| "
              f"{diff:.1e}; energy sum new - old {float((e_new - e_old).sum()):.1e} (old {float(e_old.sum()):.3e})")


def segment(args) -> None:
    """``torchsurf segment --k 3`` (the preset) on three-lobe meshes, in a child process."""
    sizes = {"quick": {"subdivisions": 3}} if args.quick else {s: SEGMENT_MESHES[s] for s in args.sizes.split(",")}
    with tempfile.TemporaryDirectory() as tmp:
        for name, shape in sizes.items():
            v, f, lobe = three_lobes(**shape)
            mesh, out, report = Path(tmp) / f"lobes{name}.ply", Path(tmp) / f"seg{name}", Path(tmp) / f"r{name}.json"
            write_mesh(mesh, v.numpy(), f.numpy())
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            tic = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "torchsurf", "segment", str(mesh), str(out), "--k", "3",
                                   "--threads", "1", "--report", str(report), "--quiet"], capture_output=True, text=True)
            wall = time.perf_counter() - tic
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if proc.returncode:
                print(f"segment on {name}: failed: {proc.stderr.strip()}")
                continue
            cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
            rep = json.loads(report.read_text())
            labels = torch.as_tensor(np.load(str(out) + ".npy"))
            right = max(float((torch.tensor(perm)[labels] == lobe).double().mean())
                        for perm in itertools.permutations(range(3)))
            print(f"segment --k 3, three lobes, {v.shape[0]} vertices: CPU {cpu:.1f} s, wall {wall:.1f} s "
                  f"(target <= 60 s at 10k, <= 600 s at 100k); iterations {rep['iterations']}, converged "
                  f"{rep['converged']}; parts {rep['segment_sizes']} against {torch.bincount(lobe).tolist()}, "
                  f"{100 * right:.1f} % of vertices in their lobe")


def main() -> None:
    args = parse_args(__doc__, tol=(float, 1e-4, "stop rule (relative change)"),
                      part=(str, "all", "batch, prox, segment or all"),
                      level=(int, 5, "icosphere subdivisions of --part prox's three-lobe mesh (5: 10,242 vertices)"),
                      sizes=(str, "10k,100k", "--part segment's meshes: 10k (10,242 vertices), 100k (100,002)"))
    for name, fn in (("batch", batch), ("prox", prox), ("segment", segment)):
        if args.part in (name, "all"):
            fn(args)


if __name__ == "__main__":
    main()
