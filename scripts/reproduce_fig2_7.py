"""Thesis Fig. 2.7 on the shared denoising pairs: the ADMM restoration beside two baselines
implemented here (Taubin smoothing; bilateral normal filtering, Zheng et al. 2011) and the C++
references of ``shared/bench/denoising-peers.md`` (BNF, GNF), one preset per noise family.

Prints MSAE (rad², x100 as in the thesis), mean normal angle (degrees), E_V = ||V - V_GT||_F / n_V
and seconds per mesh. Usage: ``python scripts/reproduce_fig2_7.py [--data DIR] [--threads N]``.

``--leave-one-out``: the shared pairs plus the held-out meshes of ``heldout_meshes.py``, each
denoised with every candidate setting of :data:`CANDIDATES` (on top of its noise family's
preset); every mesh is then scored with the candidate that is best on all the *other* meshes
(:func:`_choose`: the acceptance lines on the other meshes, then the smallest worst MSAE /
MSAE of torchsurf's BNF), beside the input, BNF, today's preset and,
for the shared pairs, the C++ figures; the checks of the study are printed at the end
(``--jobs N`` runs N meshes at once, one thread each).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import re
import time
from pathlib import Path

import torch
from benchkit import data_dir, parse_args
from heldout_meshes import heldout_cases

from torchsurf.restoration import (
    bilateral_normal_filtering,
    denoise,
    mean_normal_angle,
    msae,
    taubin_smoothing,
    vertex_error,
)
from torchsurf.restoration.params import RestorationParams, load_params
from torchsurf.structures import Meshes

#: Constants the leave-one-out study chooses, over each family's preset as it was before the
#: study (the first candidate: noisy sharp-edge test, vertex-change stop rule, no safeguard).
#: The others share the safeguard and the energy stop rule.
BEFORE = {"denoise-gaussian": {"lam": 0.3, "a": 1.5, "eps": 1.2, "beta2": 14.0, "threshold": 20.0, "max_iter": 100},
          "denoise-impulsive": {"lam": 0.3, "a": 0.5, "eps": 1.1, "beta2": 12.0, "threshold": 15.0, "max_iter": 100}}
COMMON = {"safeguard": True, "stop_rule": "energy", "tol": 1e-4}
CANDIDATES = [{}, COMMON] + [
    {**COMMON, "feature_guidance": True, "threshold": 15.0, "guidance_ratio": ratio, "guidance_rings": rings,
     "smooth_weight": w} for ratio in (0.5, 1.0) for rings in (1, 2) for w in (3.0, 10.0)]


def peer_table(path: Path) -> dict:
    """``{mesh: {method: (msae x100, angle, E_V, seconds)}}`` from the peers markdown table."""
    if not path.is_file():
        return {}
    lines = path.read_text().splitlines()
    header = next(line for line in lines if line.startswith("| mesh"))
    methods = [c.strip() for c in header.strip("|").split("|")][2:]
    out = {}
    for line in lines:
        m = re.match(r"\| (\S+) \(\d+ / \d+\) \|(.*)\|$", line)
        if m:
            cells = [c.strip() for c in m.group(2).split("|")][1:]
            out[m.group(1)] = {k: [float(x.strip(" °s")) for x in c.split("/")] for k, c in zip(methods, cells)}
    return out


def _score_all(job):
    """One mesh, job = (name, clean vertices, noisy mesh, preset): per candidate (MSAE x100,
    iterations, converged, input kept), then the MSAE of BNF and of the input."""
    torch.set_num_threads(1)
    name, gt, noisy, preset = job
    scores = []
    for candidate in CANDIDATES:
        result = denoise(noisy, RestorationParams(**{**BEFORE[preset], **candidate}))
        scores.append((100 * float(msae(result.meshes.verts_packed(), gt, noisy)[0]), int(result.iterations[0]),
                       bool(result.run.converged[0]), bool(result.fell_back[0])))
    bnf = 100 * float(msae(bilateral_normal_filtering(noisy), gt, noisy)[0])
    return name, scores, bnf, 100 * float(msae(noisy.verts_packed(), gt, noisy)[0])


def _geomean(xs) -> float:
    return math.exp(sum(math.log(max(x, 1e-12)) for x in xs) / len(xs))


def _choose(rows: dict, names, shared: set) -> int:
    """The candidate for the meshes ``names``: among those that keep every one of them at or
    below its input and each shared pair within 10 % of the presets before the study (all
    candidates if none does), the smallest worst MSAE / BNF, ties (within 1 %) broken by the
    geometric mean: the study's own acceptance lines, judged without the mesh left out."""
    def ok(c):
        return all(rows[n][1][c][0] <= rows[n][3] and (n not in shared or rows[n][1][c][0] <= 1.1 * rows[n][1][0][0])
                   for n in names)

    allowed = [c for c in range(len(CANDIDATES)) if ok(c)] or list(range(len(CANDIDATES)))
    ratio = {c: [rows[n][1][c][0] / rows[n][2] for n in names] for c in allowed}
    least = min(max(r) for r in ratio.values())
    return min((c for c in allowed if max(ratio[c]) <= 1.01 * least), key=lambda c: _geomean(ratio[c]))


def leave_one_out(args) -> None:
    jobs, shared = [], set()
    for pair in sorted(p for p in (args.data / "denoising").glob("*") if (p / "Noisy.obj").is_file()):
        preset = "denoise-impulsive" if "Impulsive" in pair.name else "denoise-gaussian"
        jobs.append((pair.name, Meshes.load(pair / "Original.obj").verts_packed(), Meshes.load(pair / "Noisy.obj"),
                     preset))
        shared.add(pair.name)
    for case in heldout_cases():
        jobs.append((case.name, case.clean.verts_packed(), case.noisy,
                     "denoise-impulsive" if case.impulsive else "denoise-gaussian"))
    t0 = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(_score_all, jobs, chunksize=1)
    print(f"{len(jobs)} meshes x {len(CANDIDATES)} candidates in {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"candidates": CANDIDATES, "rows": rows}, indent=1))
    peers = peer_table(args.data.parent / "bench" / "denoising-peers.md")
    ratio = {name: [s[0] / bnf for s in scores] for name, scores, bnf, _ in rows}
    by_name = {row[0]: row for row in rows}
    print(f"{'mesh':20s} {'input':>7s} {'BNF':>7s} {'C++ BNF':>7s} {'C++ GNF':>7s} {'before':>7s} {'LOO':>7s} "
          f"{'iters':>5s} {'conv':>5s} {'kept':>5s}  candidate chosen without the mesh")
    fails = []
    for name, scores, bnf, noisy in rows:
        best = _choose(by_name, [n for n in ratio if n != name], shared)
        loo, iters, converged, kept = scores[best]
        cpp = peers.get(name, {})
        cb, cg = (cpp[k][0] if k in cpp else float("nan") for k in ("BNF", "GNF"))
        print(f"{name:20s} {noisy:7.2f} {bnf:7.2f} {cb:7.2f} {cg:7.2f} {scores[0][0]:7.2f} {loo:7.2f} "
              f"{iters:5d} {converged!s:>5s} {kept!s:>5s}  {best}")
        checks = {"below BNF": loo < bnf, "not above input": loo <= noisy}
        if name in shared:
            checks.update({"below C++ BNF and GNF": loo < min(cb, cg),
                           "within 10% of before": loo <= 1.1 * scores[0][0]})
        fails += [f"{name}: {k}" for k, ok in checks.items() if not ok]
    for c, candidate in enumerate(CANDIDATES):
        print(f"candidate {c}: {candidate or 'the presets before the study'}; geometric mean of MSAE / BNF "
              f"{_geomean([r[c] for r in ratio.values()]):.3f}")
    overall = _choose(by_name, list(ratio), shared)
    same = all(load_params(p) == RestorationParams(**{**BEFORE[p], **CANDIDATES[overall]}) for p in BEFORE)
    print(f"best on all meshes: candidate {overall}; the presets {'are' if same else 'are NOT'} this candidate")
    print("checks: all hold" if not fails else "checks that fail:\n  " + "\n  ".join(fails))


def main() -> None:
    args = parse_args(__doc__, quick=False, data=(Path, data_dir(), "shared data folder (default: $TORCHSURF_DATA)"),
                      leave_one_out=(bool, False, "the leave-one-out study over the shared and held-out meshes"),
                      jobs=(int, 1, "meshes run at once in --leave-one-out (default 1)"),
                      json=(str, None, "--leave-one-out: also write every score to this JSON file"))
    if args.leave_one_out:
        return leave_one_out(args)
    pairs = sorted(p for p in (args.data / "denoising").glob("*") if (p / "Noisy.obj").is_file())
    if not pairs:
        raise SystemExit(f"no denoising pairs under {args.data / 'denoising'}")
    peers = peer_table(args.data.parent / "bench" / "denoising-peers.md")
    print(f"{'mesh':20s} {'method':26s} {'MSAE x100':>9s} {'angle':>7s} {'E_V':>10s} {'seconds':>8s}")
    for pair in pairs:
        noisy = Meshes.load(pair / "Noisy.obj")
        gt = Meshes.load(pair / "Original.obj").verts_packed()
        preset = "denoise-impulsive" if "Impulsive" in pair.name else "denoise-gaussian"
        runs = {"noisy input": (noisy.verts_packed(), None)}
        methods = ((f"torchsurf ADMM ({preset[8:]})", lambda m, p=preset: denoise(m, p).meshes.verts_packed()),
                   ("torchsurf BNF (Zheng 11)", bilateral_normal_filtering),
                   ("torchsurf Taubin", taubin_smoothing))
        for name, fn in methods:
            t0 = time.perf_counter()
            v = fn(noisy)
            runs[name] = (v, time.perf_counter() - t0)
        for name, (v, seconds) in runs.items():
            row = (100 * float(msae(v, gt, noisy)[0]), float(mean_normal_angle(v, gt, noisy)[0]),
                   float(vertex_error(v, gt, noisy)[0]))
            t = f"{seconds:8.2f}" if seconds is not None else f"{'':8s}"
            print(f"{pair.name:20s} {name:26s} {row[0]:9.2f} {row[1]:7.2f} {row[2]:10.3e} {t}")
        for method in ("BNF", "GNF"):
            if method in peers.get(pair.name, {}):
                m, a, e, s = peers[pair.name][method]
                print(f"{pair.name:20s} {'C++ ' + method + ' (peers table)':26s} {m:9.2f} {a:7.2f} {e:10.3e} {s:8.2f}")
        print()


if __name__ == "__main__":
    main()
