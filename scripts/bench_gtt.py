"""GTT-MVE Gauss-Newton on a ~65k-unknown problem beside the thesis's MATLAB timings (Fig. 3.10).

The problem: a 150 x 150 texture of 4 x 4 smooth bumps (peak 5 % of its side) on a (t, s)
square patch of a sphere, thesis defaults (r = 20 %, lambda = 1, mu = 2, tol 1e-4, start
V^(0) = V_S): 21,904 interior texture vertices, 65,712 unknowns. Prints the stages of one
transfer, seconds per Gauss-Newton iteration and their parts (Jacobian, J^T J, factorization,
solve at V^(0)), for the thesis's frozen-normal Jacobian and the block-diagonal option, and
GTT-LAP / GTT-NCC for context, then the best of three default transfers. Thesis (MATLAB R2021a, 2.1 GHz quad-core laptop): the two
150 x 150 columns of Fig. 3.10 average 17.99 s / 4.5 iterations and 33.17 s / 8 iterations
(about 4 s per iteration); all columns span 5.56-33.17 s per transfer.
Usage: ``python scripts/bench_gtt.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import math
import time

import torch
from benchkit import parse_args

from torchsurf.descriptors import mean_value_encoding, mve_jacobian
from torchsurf.linalg import (
    Restriction,
    add_diagonal,
    cholmod_available,
    clear_cache,
    factorize,
    gram,
)
from torchsurf.texture import TransferParams, prepare_transfer, transfer
from torchsurf.texture.examples import egg_crate, parametric_surface

#: Fig. 3.10, the 150 x 150 columns: (mean seconds per transfer, mean GN iterations)
THESIS_150 = ((17.99, 4.5), (33.17, 8.0))
THESIS_RANGE = (5.56, 33.17)
#: transfers of the default path timed for the summary line (each factors from scratch)
REPEATS = 3


def gn_parts(base, mask, texture, jacobian: str) -> dict:
    """Seconds of the pieces of one Gauss-Newton iteration at V^(0), rebuilt from public APIs:
    the Jacobian, ``J^T J + mu S^T S`` (S^T S taken as the identity: the same pattern), its
    factorization and one solve."""
    s = prepare_transfer(base, mask, texture, TransferParams(model="mve", jacobian=jacobian))
    enc = mean_value_encoding(s.texture.meshes())
    v = torch.where(s.fixed[:, None], s.fixed_positions, s.texture.verts)
    free3 = (~s.fixed).repeat_interleave(3)
    out, t0 = {}, time.perf_counter()
    A = mve_jacobian(v, enc, jacobian)
    J, Jt = Restriction(A.indices(), free3, free3)(A)
    out["jacobian"], t0 = time.perf_counter() - t0, time.perf_counter()
    H = add_diagonal(gram(J, Jt), torch.full((J.shape[0],), s.params.mu, dtype=torch.float64))
    out["J^T J"], t0 = time.perf_counter() - t0, time.perf_counter()
    clear_cache()
    f = factorize(H)
    out["factorize"], t0 = time.perf_counter() - t0, time.perf_counter()
    f.solve(torch.ones(H.shape[0], dtype=torch.float64))
    out["solve"] = time.perf_counter() - t0
    out["backend"], out["nnz"], out["unknowns"] = f.backend, H.values().numel(), H.shape[0]
    return out


def main() -> None:
    args = parse_args(__doc__)
    n = 60 if args.quick else 150
    surface = parametric_surface("sphere", 64, 31)
    base = surface.mesh
    mask = surface.patch_mask((-math.pi / 4, math.pi / 4), (-math.pi / 4, math.pi / 4))
    texture = egg_crate(n, bumps=4, height=0.05)
    print(f"texture {n}x{n}, sphere patch; CHOLMOD via scikit-sparse: {cholmod_available()}")
    totals = {}
    for jacobian, gn_solver in (("frozen_normal", "direct"), ("block_diagonal", "direct"),
                                ("frozen_normal", "pcg"), ("block_diagonal", "pcg")):
        clear_cache()  # every transfer factors from scratch (the PCG runs share a preconditioner)
        r = transfer(base, mask, texture, model="mve", jacobian=jacobian, gn_solver=gn_solver)
        totals[jacobian, gn_solver] = r.timings["total"]
        rep = r.report()
        times = r.history.times
        per_it = torch.diff(times, prepend=times.new_zeros(1))
        setup = sum(r.timings[k] for k in ("region", "boundary", "parametrize", "constraints", "assemble"))
        parts = gn_parts(base, mask, texture, jacobian)
        print(f"\nGTT-MVE, jacobian={jacobian}, gn_solver={gn_solver}: {parts['unknowns']} unknowns, J^T J + mu S^T S with "
              f"{parts['nnz']} non-zeros ({parts['backend']})")
        print(f"  total {r.timings['total']:.2f} s = setup {setup:.2f} s + encode {r.timings['encode']:.2f} s + "
              f"Gauss-Newton {r.timings['solve']:.2f} s ({rep['iterations']} iterations, {rep['stop_reason']}, "
              f"E {rep['energy'][0]:.3e} -> {rep['energy'][-1]:.3e})")
        print(f"  seconds per iteration: median {float(per_it.median()):.2f}, first {float(per_it[0]):.2f}, "
              f"all {' '.join(f'{x:.2f}' for x in per_it.tolist())}")
        print("  one iteration's parts at V^(0): " + ", ".join(f"{k} {parts[k]:.2f} s" for k in
                                                              ("jacobian", "J^T J", "factorize", "solve")))
        for secs, its in () if args.quick else THESIS_150:
            print(f"  thesis 150x150 column: {secs:.2f} s / {its:g} it = {secs / its:.2f} s/it -> here "
                  f"{secs / r.timings['total']:.1f}x faster per transfer, "
                  f"{secs / its / float(per_it.median()):.1f}x per iteration")
    for model in ("lap", "ncc"):
        r = transfer(base, mask, texture, model=model)
        print(f"\nGTT-{model.upper()}: total {r.timings['total']:.2f} s (solve {r.timings['solve']:.2f} s, "
              f"{r.report()['iterations']} iterations)")
    runs = [totals["frozen_normal", "pcg"]]
    for _ in range(REPEATS - 1):  # this machine's timings vary by 10-20 % from run to run
        clear_cache()
        runs.append(transfer(base, mask, texture, model="mve").timings["total"])
    default = min(runs)
    print(f"\ndefault GTT-MVE (frozen-normal Jacobian, PCG), {REPEATS} transfers: "
          f"{' '.join(f'{t:.2f}' for t in runs)} s, best {default:.2f} s; Fig. 3.10's columns "
          f"span {THESIS_RANGE[0]}-{THESIS_RANGE[1]} s: here {THESIS_RANGE[0] / default:.1f}x faster than the "
          f"fastest and {THESIS_RANGE[1] / default:.1f}x than the slowest (target: >= 5x faster than every "
          f"column, i.e. <= {THESIS_RANGE[0] / 5:.2f} s)")


if __name__ == "__main__":
    main()
