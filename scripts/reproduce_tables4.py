"""Thesis ch. 4, Examples 1-2: graph p-Laplacian eigenpairs by M-PGD and M-ADMM beside the thesis.

* Example 1 (Fig 4.5): p = 2, the first eight eigenpairs of the square graph beside scipy's
  ``eigsh`` of ``D - W`` and the thesis's lambda_GT row. The graph (spec §6.1): a 15 x 15 vertex
  grid, every cell cut by its (y, x)-(y+1, x+1) diagonal (all parallel), unit weights: 225
  vertices, 616 edges; its ``D - W`` eigenvalues truncated to 4 decimals are the thesis's row.
  Also on the 258-vertex octahedron sphere (unit weights).
* Example 2 (Tables 4.1, 4.2): p in {1.8, 1.5, 1.2} on the square (f2-f4) and on the sphere
  (f2, f6, f8), both methods, all p in one batch. Starts (not in the thesis, whose random starts
  are not given; random starts stall at small p): ``--init p2`` (default) starts eigenvector j
  from psi_p of the p = 2 eigenvectors j and j+1 and keeps the lower R_p (at p = 1.8 the
  continuation's f3 is another critical point, 0.15593 against the thesis's 0.152901, which
  the p = 2 f3 start reaches); ``--init continuation`` steps p down from 2 (spec §7.6); the
  thesis's sphere mesh is unknown (ours: the octahedron sphere, same vertex count), so Table
  4.2 is a trend comparison. ``--nodal_every 50`` adds the nodal-vertex descent (not in the
  thesis, :mod:`torchsurf.spectral.nodal`) to both methods; ``--tol`` sets the stop rule (4.49),
  whose Tol the thesis does not give (its iteration counts show that its runs stopped).

Prints lambda_OLS, lambda_Rp, RMSR, pOrth (at ||f||_p = 1) and iterations beside the thesis, and
(``--only 3``) the iterations each method needs for f2 to reach each RMSR of a ladder from one start.
Usage: ``python scripts/reproduce_tables4.py [--quick] [--threads N] [--only 1|41|42|3] [--iters N]
[--level_iters N] [--step DP] [--methods pgd,admm] [--init p2|continuation] [--n_starts S]
[--beta B] [--edge_penalty fixed|adaptive] [--relaxation A] [--nodal_every N] [--tol T]
[--residual_balancing 0|1] [--pgd armijo|thesis]``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp
import torch
from benchkit import parse_args
from scipy.sparse.linalg import eigsh

from torchsurf.loop import Callback, run
from torchsurf.spectral import (
    grid_graph,
    mesh_graph,
    ols_eigenvalue,
    p_eigenpairs,
    psi,
    psi_inv,
)
from torchsurf.spectral.admm import ADMMScheme
from torchsurf.spectral.examples import octahedron_sphere
from torchsurf.spectral.pgd import PGDScheme
from torchsurf.structures import Meshes

LAMBDA_GT = (0.0463, 0.1114, 0.1143, 0.2361, 0.3067, 0.3294, 0.4410)
#: Table 4.1 (square) and 4.2 (sphere), copied from the spec: {p: {metric: (PGD..., ADMM...)}}
TABLE41 = {
    1.8: {"lam_ols": (0.0702935, 0.152202, 0.15915, 0.0706232, 0.152895, 0.159909),
          "lam_rp": (0.0707049, 0.153215, 0.160195, 0.0706232, 0.152901, 0.159909),
          "rmsr": (4.62e-4, 1.04e-3, 1.11e-3, 8.27e-8, 7.89e-5, 1.12e-6),
          "porth": (8.86e-16, 2.04e-16, 9.33e-17, 1.45e-16, 1.86e-15, 1.92e-09),
          "iters": (1e5, 1e5, 1e5, 1571, 1447, 1374)},
    1.5: {"lam_ols": (0.125676, 0.232494, 0.250887, 0.129046, 0.238016, 0.321386),
          "lam_rp": (0.129981, 0.241249, 0.261726, 0.129046, 0.238181, 0.272558),
          "rmsr": (3.57e-3, 6.39e-3, 1.02e-2, 1.31e-4, 5.50e-6, 9.46e-4),
          "porth": (9.37e-17, 1.47e-16, 5.16e-17, 1.84e-16, 1.60e-11, 1.84e-07),
          "iters": (1e5, 1e5, 30681, 1398, 5e3, 1802)},
    1.2: {"lam_ols": (0.214728, 0.351384, 0.375077, 0.220319, 0.34469, 0.396112),
          "lam_rp": (0.220989, 0.359384, 0.398689, 0.220311, 0.356279, 0.393743),
          "rmsr": (3.73e-2, 6.42e-2, 4.47e-2, 2.28e-3, 3.94e-2, 2.62e-2),
          "porth": (1.02e-15, 4.31e-16, 1.75e-16, 2.44e-16, 2.23e-11, 1.17e-08),
          "iters": (5e5, 5e5, 5e5, 1793, 5e3, 5e3)},
}
TABLE42 = {
    1.8: {"lam_ols": (0.215205, 0.565198, 0.625266, 0.215883, 0.567494, 0.627531),
          "lam_rp": (0.21605, 0.567618, 0.62815, 0.215879, 0.567275, 0.62683),
          "rmsr": (1.38e-3, 3.74e-3, 4.28e-3, 4.22e-4, 2.24e-3, 2.87e-3),
          "porth": (1.77e-15, 1.54e-15, 1.66e-15, 3.88e-16, 2.91e-7, 5.21e-7)},
    1.5: {"lam_ols": (0.311952, 0.736322, 0.790814, 0.315339, 0.718229, 0.785175),
          "lam_rp": (0.317441, 0.734007, 0.802354, 0.315302, 0.716472, 0.784318),
          "rmsr": (1.46e-2, 4.14e-2, 3.21e-2, 1.59e-3, 6.89e-3, 6.52e-3),
          "porth": (1.16e-15, 2.34e-15, 3.13e-15, 2.77e-16, 2.72e-7, 6.10e-7)},
    1.2: {"lam_ols": (0.415395, 0.903748, 1.05252, 0.41965, 0.848454, 0.955792),
          "lam_rp": (0.420532, 0.860773, 0.950283, 0.41854, 0.844079, 0.922103),
          "rmsr": (5.11e-2, 1.32e-1, 1.62e-1, 2.77e-2, 4.88e-2, 8.67e-2),
          "porth": (1.83e-15, 8.59e-16, 1.36e-15, 6.10e-16, 6.64e-7, 6.79e-7)},
}
PGD = {"method": "pgd", "alpha": 1.0, "line_search": True, "renormalize": True}
#: the thesis's M-PGD: a fixed step (hand-tuned in [1e-4, 1e-1]), no line search (spec §3)
PGD_THESIS = {"method": "pgd", "alpha": 0.05}
ADMM = {"method": "admm", "beta": 5.0}


def scipy_eigenvalues(graphs, k: int) -> np.ndarray:
    L = graphs.laplacian()
    i = L.indices().numpy()
    A = sp.coo_matrix((L.values().numpy(), (i[0], i[1])), shape=L.shape).tocsc()
    return np.sort(eigsh(A, k=k, sigma=-1e-3, which="LM")[0])


def example1(name: str, graphs, iters: int, betas: tuple[float, ...]) -> None:
    ref = scipy_eigenvalues(graphs, 8)
    print(f"\n== Example 1, p = 2, {name} ({graphs.n_verts} vertices, {graphs.edges.shape[0]} edges)")
    print("eigsh      " + " ".join(f"{x:10.7f}" for x in ref[1:]))
    if name == "square":
        print("thesis GT  " + " ".join(f"{x:10.4f}" for x in LAMBDA_GT))
        trunc = np.floor(ref[1:] * 1e4) / 1e4
        print(f"eigsh truncated to 4 decimals equals the thesis row: {bool(np.allclose(trunc, LAMBDA_GT))}")
    runs = [("M-PGD", PGD)] + [(f"M-ADMM, beta {b:g}", {**ADMM, "beta": b}) for b in betas]
    for label, kw in runs:
        tic = time.perf_counter()
        r = p_eigenpairs(graphs, 2.0, 8, max_iter=iters, tol=1e-13, **kw)
        sec = time.perf_counter() - tic
        err = (r.lam_rp[0, 1:].numpy() - ref[1:])
        print(f"{label}\n        R_p  " + " ".join(f"{x:10.7f}" for x in r.lam_rp[0, 1:].tolist()) + f"   ({sec:.1f} s)")
        print("        |R_p - eigsh|  " + " ".join(f"{abs(x):.1e}" for x in err))
        print("        |OLS - eigsh|  " + " ".join(f"{abs(x):.1e}" for x in r.lam_ols[0, 1:].numpy() - ref[1:]))
        print("        RMSR           " + " ".join(f"{x:.1e}" for x in r.rmsr[0, 1:].tolist()))
        print("        pOrth          " + " ".join(f"{x:.1e}" for x in r.porth[0, 1:].tolist()))
        print("        iterations     " + " ".join(f"{x:7d}" for x in r.iterations[0, 1:].tolist()))


def example2(name: str, graphs, columns: tuple[int, ...], table: dict, iters: int, level_iters: int, step: float,
             methods: tuple[str, ...], init: str = "p2", n_starts: int = 2, admm: dict | None = None,
             pgd: dict | None = None, tol: float = 1e-12) -> dict:
    ps = torch.tensor(sorted(table, reverse=True), dtype=torch.float64)
    K = max(columns) + 1
    out = {}
    print(f"\n== Example 2, {name}: eigenvectors f{', f'.join(str(c + 1) for c in columns)}, p in {ps.tolist()}, "
          f"init {init}" + (f" ({n_starts} starts per eigenvector)" if init == "p2" else "")
          + f", M-ADMM beta {(admm or ADMM)['beta']:g}, edge penalty {(admm or ADMM).get('edge_penalty', 'fixed')}"
          + f", relaxation {(admm or ADMM).get('relaxation', 1.0):g}"
          + f", residual balancing {'on' if (admm or ADMM).get('residual_balancing') else 'off'}"
          + f", nodal descent every {(admm or ADMM).get('nodal_every', 0)} iterations (0: off)")
    for label, kw in (("M-PGD", pgd or PGD), ("M-ADMM", admm or ADMM)):
        if kw["method"] not in methods:
            continue
        tic = time.perf_counter()
        r = p_eigenpairs(graphs.repeat(len(ps)), ps, K, init=init, continuation_iter=level_iters,
                         continuation_step=step, n_starts=n_starts, max_iter=iters, tol=tol, **kw)
        out[label] = r
        print(f"-- {label}: {time.perf_counter() - tic:.1f} s (all p together)")
        off = 0 if label == "M-PGD" else 3
        for b, p in enumerate(ps.tolist()):
            th = table[p]
            for metric, fmt in (("lam_ols", "{:10.6f}"), ("lam_rp", "{:10.6f}"), ("rmsr", "{:10.2e}"), ("porth", "{:10.2e}")):
                ours = getattr(r, metric)[b, list(columns)].tolist()
                ref = th[metric][off:off + 3]
                print(f"p={p:<4} {metric:7s} ours " + " ".join(fmt.format(x) for x in ours)
                      + "   thesis " + " ".join(fmt.format(x) for x in ref))
            print(f"p={p:<4} iters   ours " + " ".join(f"{x:10d}" for x in r.iterations[b, list(columns)].tolist())
                  + ("   thesis " + " ".join(f"{x:10.0f}" for x in th["iters"][off:off + 3]) if "iters" in th else ""))
    return out


def iterations_to_rmsr(graphs, cases, cap: int) -> None:
    """Iterations each method needs for f2 to reach each RMSR of a ladder, from the same start
    psi_p(f2 at p = 2) (checked every 25 iterations)."""
    print(f"\n== iterations to reach an RMSR, f2 on the square, start psi_p(eigsh f2), cap {cap}")
    vec = eigsh(graphs.laplacian().to_dense().numpy(), k=2, sigma=-1e-3, which="LM")[1][:, 1]
    ones = torch.ones(graphs.n_verts, dtype=torch.float64)
    basis = ones[:, None] / math.sqrt(graphs.n_verts)
    p_t = torch.tensor
    for p, targets in cases:
        t0 = psi(torch.as_tensor(vec), p)
        schemes = {"M-PGD, fixed alpha 0.05 (thesis)": PGDScheme(graphs, p_t([p]), basis, t0, alpha=0.05),
                   "M-PGD, Armijo + renormalise": PGDScheme(graphs, p_t([p]), basis, t0, alpha=1.0, line_search=True,
                                                            renormalize=True),
                   "M-PGD, Armijo + renormalise + degree preconditioner": PGDScheme(
                       graphs, p_t([p]), basis, t0, alpha=1.0, line_search=True, renormalize=True,
                       precondition="degree"),
                   "M-PGD, Armijo + renormalise + Laplacian preconditioner": PGDScheme(
                       graphs, p_t([p]), basis, t0, alpha=1.0, line_search=True, renormalize=True,
                       precondition="laplacian"),
                   "M-ADMM, beta 5 (thesis)": ADMMScheme(graphs, p_t([p]), basis, t0, beta=5.0),
                   "M-ADMM, beta 5, adaptive edge penalties": ADMMScheme(graphs, p_t([p]), basis, t0, beta=5.0,
                                                                         edge_penalty="adaptive"),
                   "M-ADMM, beta 5, adaptive, relaxation 1.6": ADMMScheme(graphs, p_t([p]), basis, t0, beta=5.0,
                                                                          edge_penalty="adaptive", relaxation=1.6),
                   "M-ADMM, beta 5, adaptive, residual balancing, relaxation 1.6": ADMMScheme(
                       graphs, p_t([p]), basis, t0, beta=5.0, edge_penalty="adaptive", residual_balancing=True,
                       relaxation=1.6)}
        print(f"p={p:<4} RMSR <= " + " ".join(f"{x:>7.0e}" for x in targets))
        for label, scheme in schemes.items():
            stop = RMSRStop(graphs, p, targets)
            tic = time.perf_counter()
            run(scheme, max_iter=cap, tol=0.0, progress=False, callbacks=[stop])
            hits = " ".join(f"{h:7d}" if h else f"{'>' + str(cap):>7s}" for h in stop.hits)
            print(f"         {hits}  {label} ({time.perf_counter() - tic:.1f} s, best RMSR {stop.best:.1e})")


class RMSRStop(Callback):
    """Record the first iteration at which ``RMSR(psi_p^{-1}(t))`` is at or below each target
    (checked every ``every`` iterations); stop once the smallest is reached."""

    def __init__(self, graphs, p: float, targets, every: int = 25):
        self.graphs, self.p, self.targets, self.every = graphs, p, targets, every
        self.hits, self.best = [None] * len(targets), math.inf

    def on_step(self, iteration, state, info):
        if iteration % self.every:
            return None
        rmsr = float(ols_eigenvalue(self.graphs, psi_inv(state["t"], self.p), self.p)[1][0])
        self.best = min(self.best, rmsr)
        self.hits = [h or (iteration if rmsr <= x else None) for h, x in zip(self.hits, self.targets)]
        return True if all(self.hits) else None


def main() -> None:
    args = parse_args(__doc__, only=(int, 0, ("run only Example 1 (1), Table 4.1 (41), 4.2 (42) or the iteration "
                                         "comparison (3); 0: all")),
                      iters=(int, 5000, "Example 2: iterations at the final p; the iteration comparison's cap"),
                      level_iters=(int, 400, "Example 2: iterations per intermediate p of the continuation"),
                      step=(float, 0.1, "Example 2: continuation step in p"),
                      methods=(str, "pgd,admm", "Example 2: comma list of methods"),
                      init=(str, "p2", "Example 2 starts: p2 (from the p = 2 eigenvectors) or continuation"),
                      n_starts=(int, 2, "Example 2, init p2: candidate starts per eigenvector"),
                      beta=(float, 5.0, "Example 2: M-ADMM penalty (thesis 5)"),
                      edge_penalty=(str, "fixed", "Example 2: M-ADMM edge penalties, fixed (thesis) or adaptive"),
                      relaxation=(float, 1.0, "Example 2: M-ADMM over-relaxation (thesis 1)"),
                      tol=(float, 1e-12, "Example 2: stop rule (4.49) tolerance (the thesis does not give it)"),
                      nodal_every=(int, 0, "Example 2: period of the nodal-vertex descent, both methods (0: off, "
                                           "the thesis)"),
                      residual_balancing=(int, 0, "Example 2: M-ADMM residual balancing (1: on; 0: off, the thesis)"),
                      pgd=(str, "armijo", "Example 2: M-PGD with Armijo and renormalisation (armijo) or the thesis's "
                                          "fixed step 0.05 (thesis)"))
    square = grid_graph(15, diagonal="parallel")
    v, f = octahedron_sphere(3)
    sphere = mesh_graph(Meshes([v], [f]))
    p2_iters = 3000 if args.quick else 40000
    iters, level = (500, 100) if args.quick else (args.iters, args.level_iters)
    methods = tuple(args.methods.split(","))
    admm = {**ADMM, "beta": args.beta, "edge_penalty": args.edge_penalty, "relaxation": args.relaxation,
            "nodal_every": args.nodal_every, "residual_balancing": bool(args.residual_balancing)}
    if args.pgd not in ("armijo", "thesis"):
        raise SystemExit(f"--pgd must be armijo or thesis, got {args.pgd!r}")
    pgd = {**(PGD if args.pgd == "armijo" else PGD_THESIS), "nodal_every": args.nodal_every}
    if args.only in (0, 1):
        example1("square", square, p2_iters, (5.0,))
        example1("sphere", sphere, p2_iters, (5.0, 1.0))
    if args.only in (0, 41):
        r = example2("square (Table 4.1)", square, (1, 2, 3), TABLE41, iters, level, args.step, methods, args.init,
                     args.n_starts, admm, pgd, args.tol)
        if "M-ADMM" in r:
            for b, p in enumerate(sorted(TABLE41, reverse=True)):
                lam = r["M-ADMM"].lam_rp[b, 1:].tolist()
                within = [abs(x / y - 1) for x, y in zip(lam, TABLE41[p]["lam_rp"][3:])]
                print(f"p={p}: M-ADMM lambda_Rp relative to the thesis: " + " ".join(f"{x:.2%}" for x in within)
                      + (f" (f2 vs the spec's corrected 0.129296: {abs(lam[0] / 0.129296 - 1):.3%})"
                         if math.isclose(p, 1.5) else ""))
    if args.only in (0, 3):
        ladder = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
        iterations_to_rmsr(square, ((1.8, ladder), (1.5, ladder), (1.2, ladder)), iters)
    if args.only in (0, 42):
        example2("sphere (Table 4.2)", sphere, (1, 5, 7), TABLE42, iters, level, args.step, methods, args.init,
                 args.n_starts, admm, pgd, args.tol)


if __name__ == "__main__":
    main()
