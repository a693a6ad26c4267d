"""Restoration benchmarks, peers measured in the same run.

1. 8 noisy meshes of different sizes: one batched ``denoise`` call against 8 separate calls
   (target: less total time, the same results);
2. seconds per ADMM iteration on Fandisk0.3 (shared data, else a synthetic box of similar size)
   against one whole run of the bilateral-normal-filtering baseline (Zheng et al. 2011, the
   torch implementation here), with the C++ BNF time of ``shared/bench/denoising-peers.md``.

Usage: ``python scripts/bench_restoration.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from benchkit import data_dir, parse_args

from torchsurf.restoration import (
    add_noise,
    bilateral_normal_filtering,
    denoise,
    load_params,
)
from torchsurf.structures import Meshes, box, icosphere


def timed(fn, repeats: int = 1):
    best, value = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t0)
    return value, best


def bench_batch(levels: list[int], iterations: int) -> None:
    g = torch.Generator().manual_seed(0)
    parts = []
    for i, level in enumerate(levels):
        v, f = box(level) if i % 2 == 0 else icosphere(level // 4 + 1)
        parts.append((add_noise(Meshes(v, f), 0.3, generator=g), f))
    params = load_params("denoise-gaussian", {"max_iter": iterations})
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    out_b, tb = timed(lambda: denoise(batch, params))
    outs, ts = timed(lambda: [denoise(Meshes(*p), params) for p in parts])
    diff = max(float((x - y.meshes.verts_packed()).abs().max()) for x, y in zip(out_b.meshes.verts_list(), outs))
    faces = [p[1].shape[0] for p in parts]
    print(f"\n[1] {len(parts)} noisy meshes ({min(faces):,}..{max(faces):,} faces), {iterations} ADMM iterations")
    print(f"    one batched call {tb:7.2f} s, {len(parts)} separate calls {ts:7.2f} s, ratio {tb / ts:.2f}x "
          f"(target < 1); max |difference| {diff:.1e}")


def bench_iteration(data: Path, iterations: int) -> None:
    pair = data / "denoising" / "Fandisk0.3" / "Noisy.obj"
    if pair.is_file():
        mesh, name = Meshes.load(pair), "Fandisk0.3"
    else:
        v, f = box(46)
        mesh, name = Meshes(add_noise(Meshes(v, f), 0.3, generator=torch.Generator().manual_seed(0)), f), "box(46)"
    params = load_params("denoise-gaussian", {"max_iter": iterations, "tol": 0.0})
    result, t = timed(lambda: denoise(mesh, params))
    per_iter = t / int(result.iterations[0])
    _, t_bnf = timed(lambda: bilateral_normal_filtering(mesh), 3)
    print(f"\n[2] {name}: {mesh.faces_packed().shape[0]:,} faces")
    print(f"    torchsurf ADMM        {per_iter * 1e3:8.1f} ms per iteration ({iterations} iterations: {t:.2f} s)")
    print(f"    torchsurf BNF (whole) {t_bnf * 1e3:8.1f} ms  -> one ADMM iteration = {per_iter / t_bnf:.2f}x a BNF run")
    peers = data.parent / "bench" / "denoising-peers.md"
    if name == "Fandisk0.3" and peers.is_file():
        cell = next(line for line in peers.read_text().splitlines() if line.startswith("| Fandisk0.3"))
        print(f"    C++ BNF (peers table) {float(cell.split('|')[3].split('/')[-1].strip(' s')) * 1e3:8.1f} ms "
              "(measured earlier on this kind of machine)")


def main() -> None:
    args = parse_args(__doc__)
    data = data_dir()
    for levels in ([8, 9, 10, 11, 12, 13, 14, 15], [4, 5, 6, 8, 10, 12, 14, 16]):  # similar / very mixed sizes
        bench_batch([max(3, n // 2) for n in levels] if args.quick else levels, 10 if args.quick else 50)
    bench_iteration(data, 5 if args.quick else 30)


if __name__ == "__main__":
    main()
