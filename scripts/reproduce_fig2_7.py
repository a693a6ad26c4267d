"""Thesis Fig. 2.7 on the shared denoising pairs: the ADMM restoration beside two baselines
implemented here (Taubin smoothing; bilateral normal filtering, Zheng et al. 2011) and the C++
references of ``shared/bench/denoising-peers.md`` (BNF, GNF), one preset per noise family.

Prints MSAE (rad², x100 as in the thesis), mean normal angle (degrees), E_V = ||V - V_GT||_F / n_V
and seconds per mesh. Usage: ``python scripts/reproduce_fig2_7.py [--data DIR] [--threads N]``.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from benchkit import data_dir, parse_args

from torchsurf.restoration import (
    bilateral_normal_filtering,
    denoise,
    mean_normal_angle,
    msae,
    taubin_smoothing,
    vertex_error,
)
from torchsurf.structures import Meshes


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


def main() -> None:
    args = parse_args(__doc__, quick=False, data=(Path, data_dir(), "shared data folder (default: $TORCHSURF_DATA)"))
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
