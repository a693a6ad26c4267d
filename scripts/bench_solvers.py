"""Implicit-step solver benchmark against scipy, measured in the same run.

Solves the implicit smoothing step ``(M + t C) X = M X0`` (t = 1e-3, three right-hand sides) on
an icosphere with torchsurf's cached direct solve (first factorization, refactorization after
the values change, solve) and batched Jacobi CG, against scipy's SuperLU (``splu``) and scipy's
CG run column by column. Usage: ``python scripts/bench_solvers.py [--level 7] [--threads 1]``.
"""

from __future__ import annotations

import time

import scipy.sparse.linalg as spl
import torch
from benchkit import parse_args

from torchsurf.linalg import add_diagonal, cg, clear_cache, factorize, to_scipy
from torchsurf.ops import stiffness_and_mass
from torchsurf.structures import Meshes, icosphere


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    args = parse_args(__doc__, quick=False, level=(int, 7, "icosphere subdivision level (default 7)"))
    v, f = icosphere(args.level)
    mesh = Meshes(v, f, validate=False)
    c, a = stiffness_and_mass(mesh)
    system = add_diagonal(c, a, 1e-3)
    rhs = a[:, None] * v
    system2 = add_diagonal(c, a * 1.01, 1e-3)  # same pattern, new values
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); icosphere level {args.level}: "
          f"{v.shape[0]:,} V, {f.shape[0]:,} F, nnz {system.values().numel():,}")

    clear_cache()
    fac, t_first = timed(lambda: factorize(system))
    _, t_solve = timed(lambda: fac.solve(rhs))
    fac2, t_refactor = timed(lambda: factorize(system2))
    others = {}
    for backend in ("cholespy", "cholmod"):
        if backend != fac.backend:
            try:
                others[backend] = timed(lambda: factorize(system, backend=backend))[1]
            except Exception as exc:  # backend not installed
                others[backend] = f"unavailable ({type(exc).__name__})"
    ours_cg, t_cg = timed(lambda: cg(system, rhs, rtol=1e-8))

    s = to_scipy(system).tocsc()
    b = rhs.numpy()
    lu, t_lu = timed(lambda: spl.splu(s))
    _, t_lu_solve = timed(lambda: lu.solve(b))
    d = s.diagonal()
    jacobi = spl.LinearOperator(s.shape, matvec=lambda x: x / d)
    _, t_scipy_cg = timed(lambda: [spl.cg(s, b[:, j], rtol=1e-8, M=jacobi) for j in range(3)])

    print(f"\ndirect ({fac.backend})")
    print(f"    torchsurf factorize (analyse + factor)  {t_first * 1e3:9.1f} ms   scipy splu {t_lu * 1e3:9.1f} ms"
          f"   ratio {t_first / t_lu:.2f}x")
    print(f"    torchsurf refactor (same pattern)       {t_refactor * 1e3:9.1f} ms   ({fac2.backend})")
    for backend, t in others.items():
        shown = f"{t * 1e3:9.1f} ms   ratio {t / t_lu:.2f}x" if isinstance(t, float) else t
        print(f"    backend={backend!r} factorize            {shown}")
    print(f"    torchsurf solve, 3 RHS                  {t_solve * 1e3:9.1f} ms   scipy    {t_lu_solve * 1e3:9.1f} ms"
          f"   ratio {t_solve / t_lu_solve:.2f}x")
    print("\nconjugate gradients, Jacobi, rtol 1e-8, 3 RHS")
    print(f"    torchsurf cg (batched columns)          {t_cg * 1e3:9.1f} ms   scipy cg x3 {t_scipy_cg * 1e3:8.1f} ms"
          f"   ratio {t_cg / t_scipy_cg:.2f}x   iterations {ours_cg.iterations.tolist()}")


if __name__ == "__main__":
    main()
