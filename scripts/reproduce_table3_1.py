"""Thesis Table 3.1 (Example 1, shape preservation): a flat 150 x 150 texture transferred by
GTT-NCC and GTT-MVE onto a cylinder, a sphere and a free-form surface made in code, for the
constraint rates r in {1, 5, 20, 50, 80, 95, 99} %, thesis defaults (NCC lambda = 10, mu = 100;
MVE lambda = 1, mu = 2), seed 0. On the two square (t, s) patches the boundary bijection puts the
texture's corner on the patch's ``(t0, s0)`` corner (``--offset corner``, the user-prescribed
orientation of spec §5); ``--offset random`` uses the seeded random start everywhere (the free-form
cap has no corners and always uses it). A square texture whose corners land mid-side on a square
patch is sheared around the patch's corners, where no constraint can hold it (about 10x larger
d_H at high r on the cylinder).

Prints d_H(M_I, M_T) beside the thesis's values. d_H is the symmetric surface Hausdorff
distance (every vertex plus 10,000 area samples per side, exact point-to-triangle distances;
spec P9), in units of the unit cylinder / sphere. The thesis's meshes, units and patch sizes
are not given, so compare trends and orders of magnitude, not digits.
Usage: ``python scripts/reproduce_table3_1.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import math
import time
from itertools import pairwise

import torch
from benchkit import parse_args

from torchsurf.restoration.metrics import hausdorff
from torchsurf.texture import height_field_texture, transfer
from torchsurf.texture.examples import (
    cap_mask,
    free_form,
    parametric_surface,
    surface_point,
)

RATES = (1, 5, 20, 50, 80, 95, 99)
#: Table 3.1, copied from the spec: {model: {base: values per rate}}
THESIS = {
    "ncc": {"cylinder": (5.83e-3, 1.42e-3, 6.45e-4, 3.87e-4, 3.23e-4, 2.93e-4, 2.93e-4),
            "sphere": (1.59e-2, 4.67e-3, 2.09e-3, 1.25e-3, 1.06e-3, 1.01e-3, 1.01e-3),
            "free-form": (1.03e-1, 4.36e-2, 2.14e-2, 8.25e-3, 5.40e-3, 4.59e-3, 4.47e-3)},
    "mve": {"cylinder": (5.89e-3, 1.49e-3, 6.27e-4, 2.81e-4, 2.43e-4, 2.05e-4, 1.99e-4),
            "sphere": (1.59e-2, 4.67e-3, 2.09e-3, 1.07e-3, 1.07e-3, 1.07e-3, 1.07e-3),
            "free-form": (9.73e-2, 2.46e-2, 1.55e-2, 3.28e-3, 2.64e-3, 2.02e-3, 2.02e-3)},
}


def bases(quick: bool) -> dict:
    """{name: (M_I, vertex mask of P, corner of P or None)}: (t, s) squares of side pi/2 on the
    cylinder and sphere (grid lines every pi/128), a cap of half-angle ~41 degrees on the
    free-form surface. P is resolved about like the 150 x 150 texture (~4-5k vertices), so
    that r % of P's vertices are as many constraints as the texture can use: with a 4x coarser
    P the low-r errors are 4-7x larger (the thesis does not give its base resolutions)."""
    n = 64 if quick else 256
    square = ((-math.pi / 4, math.pi / 4), (-math.pi / 4, math.pi / 4))
    corner = torch.tensor(-math.pi / 4, dtype=torch.float64)
    out = {}
    for kind, n_s in (("cylinder", n // 2 + 1), ("sphere", n // 2 - 1)):
        surface = parametric_surface(kind, n, n_s)
        out[kind] = (surface.mesh, surface.patch_mask(*square), surface_point(kind, corner, corner).tolist())
    ff = free_form(3 if quick else 6)
    out["free-form"] = (ff, cap_mask(ff, (1.0, 0.3, 0.4), 0.75), None)
    return out


def main() -> None:
    args = parse_args(__doc__, offset=(str, "corner", "boundary bijection on the square patches: corner or random"))
    size = 50 if args.quick else 150
    rates = (5, 80) if args.quick else RATES
    texture = height_field_texture(torch.zeros(size, size))
    cases = bases(args.quick)
    results = {m: {b: [] for b in cases} for m in THESIS}
    for name, (base, mask, corner) in cases.items():
        start = {"start_offset": "nearest", "start_point": corner} if corner and args.offset == "corner" else {}
        for model in THESIS:
            for rate in rates:
                t0 = time.perf_counter()
                r = transfer(base, mask, texture, model=model, rate=rate, seed=0, **start)
                d = float(hausdorff(base, r.mesh, samples=10_000).max[0])
                results[model][name].append(d)
                rep = r.report()
                print(f"  {name:9s} {model} r={rate:2d}%: d_H {d:.3e}, {rep['constraints']:4d} constraints of "
                      f"{rep['region_interior']} interior P vertices, {rep['iterations']} it, "
                      f"{time.perf_counter() - t0:.1f} s", flush=True)
    print(f"\nTable 3.1, d_H(M_I, M_T), flat {size}x{size} texture, seed 0, offset {args.offset} (here | thesis)")
    for model in THESIS:
        print(f"\nGTT-{model.upper()}" + "".join(f" | {b + '+flat':>21s}" for b in cases))
        for k, rate in enumerate(rates):
            cells = "".join(f" | {results[model][b][k]:9.2e} {THESIS[model][b][RATES.index(rate)]:9.2e}"
                            f"{'':1s}" for b in cases)
            print(f"r={rate:2d}%  " + cells)
        falls = {b: all(y <= x * 1.01 for x, y in pairwise(v)) for b, v in results[model].items()}
        print("non-increasing in r (1 % slack): " + ", ".join(f"{b} {'yes' if f else 'no'}" for b, f in falls.items()))
    ratio = [n / m for n, m in zip(results["ncc"]["free-form"], results["mve"]["free-form"])]
    print("\nfree-form NCC / MVE per rate (thesis: about 2): " + " ".join(f"{x:.2f}" for x in ratio))


if __name__ == "__main__":
    main()
