"""Thesis ch. 6 anchors on the authors' shared data: every shadow / spot-light removal output and
every compact-data output in ``$TORCHSURF_DATA/osmosis``, re-run with the parameters in its file
name (semi-implicit, direct solves).

For each case it prints the MATLAB-volumetric SSIM of our 8-bit result, of the authors' published
output and of the input against the ground truth (compact data: against the grey image), the
gain ratio ``(SSIM ours - SSIM input) / (SSIM published - SSIM input)`` (acceptance: >= 0.9), the
number of 8-bit values that differ from the published PNG, the thesis's number where the spec maps
the case to a figure (Figs. 6.7, 6.8, 6.10), and our seconds. Then the Table 6.2 cases (c) and
(e)-(g) (the mapping to files is the spec's "probable" one) are run to convergence, at most 101
steps, with the thesis's rule for real images, "relative change" 1e-3, computed as the authors'
code does: the mean absolute change ``sum |u^{k+1} - u^k| / (C H W)`` (``||u^{k+1}-u^k|| / ||u^k||``
stalls near 1.4e-3 under the non-linear flow). The thesis stops (a)-(d) on an MSE tolerance it
does not give; the authors' default 7e-4 is never reached on 17_soft (MSE of their own outputs:
5.6e-3 linear, 2.6e-3 non-linear), so (c) uses the same rule. Our seconds and steps are printed
beside the thesis's MATLAB seconds (iterations).
Usage: ``python scripts/reproduce_osmosis.py [--quick | --all 1 | --cases A,B] [--part cases|table|both] [--json FILE]``.
"""

from __future__ import annotations

import json
import time

from benchkit import data_dir, parse_args

from torchsurf.osmosis import (
    compact_representation,
    from_output_name,
    quantize,
    read_image,
    read_mask,
    remove_shadow,
    rgb_to_gray,
    ssim,
)

#: ground truth of each removal case (``16_clean`` is shifted against ``16``, spec §5.6: unused)
TRUTH = {"97-4": "97-4.png", "100-5": "100-5.png", "110-8": "110-8.png", "17": "17_clean.png",
         "17_soft": "17_clean.png", "44_0": "44_clean.png", "44_1": "44_clean.png", "44_2": "44_clean.png",
         **{f"desk6_{k}": "desk6.jpeg" for k in (0, 2, 5, 8)}}
#: thesis SSIM per (case, model) where the spec maps it (Fig. 6.8 "ours", Fig. 6.7 (c), Fig. 6.10)
THESIS_SSIM = {("97-4", "nonlinear"): 0.9676, ("100-5", "nonlinear"): 0.9726, ("110-8", "nonlinear"): 0.9733,
               ("17_soft", "nonlinear"): 0.9931, ("17_soft", "linear"): 0.9712,
               ("5", "linear"): 0.8581, ("5", "nonlinear"): 0.8632, ("svalbard", "linear"): 0.9432,
               ("svalbard", "nonlinear"): 0.9626, ("lisa2", "linear"): 0.9058, ("lisa2", "nonlinear"): 0.9453,
               ("fry2000", "linear"): 0.8827, ("fry2000", "nonlinear"): 0.9160}
#: Table 6.2 (probable files): case -> (column, file, stop rule, tol, {model: (seconds, iterations)})
TABLE_6_2 = {"(c)": ("17_soft", 4, "change", 1e-3, {"linear": (11.54, 20), "nonlinear": (1.80, 3)}),
             "(e)": ("14", 0, "change", 1e-3, {"linear": (31.63, 9), "nonlinear": (10.37, 3)}),
             "(f)": ("15", 2, "change", 1e-3, {"linear": (105.55, 30), "nonlinear": (27.08, 7)}),
             "(g)": ("image", -1, "change", 1e-3, {"linear": (19.14, 9), "nonlinear": (8.62, 4)})}
QUICK = ("17", "17_soft", "44_0", "44_1", "44_2", "svalbard", "5")
#: the cases of the acceptance lines (``--all 1`` adds 14, 15, 16, 16_soft, desk6_* and image)
ACCEPTANCE = ("97-4", "100-5", "110-8", "17_soft", "44_0", "44_1", "44_2", "5", "svalbard", "fry2000", "lisa2")


def selected(name, args):
    if args.cases:
        return name in args.cases.split(",")
    return name in QUICK if args.quick else (args.all or name in ACCEPTANCE)


def removal_cases(root, args):
    for folder in sorted((root / "dataset_removal" / "output").iterdir()):
        if not selected(folder.name, args):
            continue
        for out in sorted(folder.glob(f"{folder.name}_edge*_p*SI_*.png")):
            yield folder.name, out


def compact_cases(root, args):
    for folder in sorted((root / "dataset_cdr" / "output").iterdir()):
        if not selected(folder.name, args):
            continue
        for out in sorted(folder.glob(f"{folder.name}_edge*_p*SI_*.png")):
            yield folder.name, out


def row(kind, case, params, ours, pub, inp, seconds, steps, diff):
    """One printed table row (``pub`` / ``inp`` ``None``: no ground truth, ``ours`` is then the SSIM
    against the published output)."""
    gain = (ours - inp) / (pub - inp) if inp is not None and pub != inp else float("nan")
    thesis = THESIS_SSIM.get((case, params.model)) if params.p == 1.0 else None
    tag = f"{params.model}{'' if params.p == 1.0 else f' p={params.p:g}'}"
    print(f"| {kind} | {case} | {tag} | {ours:.4f}{'' if pub is not None else ' (vs published)'} | "
          f"{'-' if pub is None else f'{pub:.4f}'} | "
          f"{'-' if inp is None else f'{inp:.4f}'} | {'-' if inp is None else f'{gain:.3f}'} | "
          f"{'-' if thesis is None else f'{thesis:.4f}'} | {diff} | {steps} | {seconds:.1f} |", flush=True)
    return {"kind": kind, "case": case, "model": params.model, "p": params.p, "ssim": ours, "ssim_published": pub,
            "ssim_input": inp, "gain_ratio": gain, "thesis": thesis, "values_differing": diff, "steps": steps,
            "seconds": seconds}


def cases(root, args, rows):
    print("| task | case | model | SSIM ours | SSIM published | SSIM input | gain ratio | thesis | "
          "8-bit values != published | steps | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case, out in removal_cases(root, args):
        params = from_output_name(out.name, offset=0.01)
        f = read_image(root / "dataset_removal" / "input" / f"{case}.png")
        band = ~read_mask(root / "dataset_removal" / "mask" / f"{case.split('_')[0]}.png")
        t0 = time.perf_counter()
        result = remove_shadow(f, band, params, progress=False)
        seconds = time.perf_counter() - t0
        ours, pub = quantize(result.image), read_image(out)
        diff = int((levels(ours) != levels(pub)).sum())
        truth = TRUTH.get(case)
        if truth is None:  # no ground truth: agreement with the published output only
            rows.append(row("removal", case, params, float(ssim(ours, pub)), None, None, seconds,
                            int(result.run.iterations[0]), diff))
            continue
        ref = read_image(root / "dataset_removal" / "original" / truth)
        rows.append(row("removal", case, params, float(ssim(ours, ref)), float(ssim(pub, ref)), float(ssim(f, ref)),
                        seconds, int(result.run.iterations[0]), diff))
    for case, out in compact_cases(root, args):
        params = from_output_name(out.name, offset=1.0).replace(thickening=0)  # the masks are dilated already
        v = rgb_to_gray(read_image(root / "dataset_cdr" / "input" / f"{case}.png"))
        edge_file = next((root / "dataset_cdr" / "output" / case).glob(f"{case}_edge?.png"))
        t0 = time.perf_counter()
        result = compact_representation(v, ~read_mask(edge_file), params, progress=False)
        seconds = time.perf_counter() - t0
        ours, pub = quantize(result.image), read_image(out)
        rows.append(row("compact", case, params, float(ssim(ours, v)), float(ssim(pub, v)), None, seconds,
                        int(result.run.iterations[0]), int((levels(ours) != levels(pub)).sum())))


def table_6_2(root, args, rows):
    print("\nTable 6.2 cases to convergence (thesis stopping rules; MATLAB seconds on a 2.1 GHz laptop)")
    print("| case | file | model | stop | steps | s | thesis s (iterations) |")
    print("|---|---|---|---|---|---|---|")
    for label, (case, edge, stop, tol, thesis) in TABLE_6_2.items():
        if args.quick and case not in QUICK:
            continue
        f = read_image(root / "dataset_removal" / "input" / f"{case}.png")
        band = ~read_mask(root / "dataset_removal" / "mask" / f"{case.split('_')[0]}.png")
        ref = read_image(root / "dataset_removal" / "original" / TRUTH[case]) if case in TRUTH else None
        for model in ("linear", "nonlinear"):
            params = from_output_name(f"x_edge{edge}_p1_{'gSI' if model == 'nonlinear' else 'linSI'}"
                                      f"_tau1000_T100000_eps1e-07.png", 0.01).replace(stop=stop, tol=tol)
            t0 = time.perf_counter()
            result = remove_shadow(f, band, params, reference=ref, progress=False)
            seconds = time.perf_counter() - t0
            steps = int(result.run.iterations[0])
            print(f"| {label} | {case} | {model} | {stop} {tol:g} | {steps} | {seconds:.1f} | "
                  f"{thesis[model][0]} ({thesis[model][1]}) |", flush=True)
            rows.append({"kind": "table6.2", "case": label, "file": case, "model": model, "steps": steps,
                         "seconds": seconds, "thesis_seconds": thesis[model][0], "thesis_iterations": thesis[model][1]})


def levels(x):
    """8-bit levels of an image in [0, 1] that was already quantised."""
    return (255 * x).round()


def main():
    args = parse_args(__doc__, json=(str, None, "also write the rows as JSON"),
                      all=(int, 0, "1: every shared case, not only the acceptance cases"),
                      cases=(str, "", "comma-separated case names (overrides --quick / --all)"),
                      part=(str, "both", "'cases' (the SSIM table), 'table' (Table 6.2 timings) or 'both'"))
    root = data_dir() / "osmosis"
    rows = []
    if args.part != "table":
        cases(root, args, rows)
    if args.part != "cases":
        table_6_2(root, args, rows)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
