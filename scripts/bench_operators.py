"""Operator benchmarks against peers measured in the same run.

1. cotangent Laplacian + Voronoi mass assembly on a ~650k-face torus vs libigl
   (``cotmatrix`` + ``massmatrix``); target: torchsurf <= 0.5x libigl's time;
2. 16 meshes in one batched call vs 16 separate calls (target <= 0.5x), for several sizes;
3. the sparse (n x 3) product vs scipy's CSR product (target: no slower), with GB/s next to a
   measured memory-copy bandwidth;
4. with a GPU: assembly, the (n x 3) product and a 3-column CG solve on CUDA vs the same calls on
   the CPU (no target: a record of what the device gives).

Times are medians over repeats; torch runs with ``--threads`` intra-op threads (default 1,
like libigl and scipy). Usage: ``python scripts/bench_operators.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from benchkit import parse_args

from torchsurf.linalg import SparseMatrix, add_diagonal, cg, to_scipy
from torchsurf.ops import cotmatrix, stiffness_and_mass, vertex_areas
from torchsurf.structures import Meshes, icosphere, torus


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def copy_bandwidth(n_bytes: int = 512 * 2**20) -> float:
    """GB/s of a numpy array copy, counting read + write."""
    src = np.ones(n_bytes // 8)
    dst = np.empty_like(src)
    t = median_time(lambda: np.copyto(dst, src), 5)
    return 2 * n_bytes / t / 1e9


def bench_assembly(n: int, repeats: int) -> None:
    v, f = torus(n, n, 1.0, 0.35)
    mesh = Meshes(v, f, validate=False)
    t0 = time.perf_counter()
    stiffness_and_mass(mesh)
    first = time.perf_counter() - t0
    fused = median_time(lambda: stiffness_and_mass(mesh), repeats)
    separate = median_time(lambda: (cotmatrix(mesh), vertex_areas(mesh)), repeats)
    print(f"\n[1] cot Laplacian + Voronoi mass, torus {v.shape[0]:,} V / {f.shape[0]:,} F")
    print(f"    torchsurf stiffness_and_mass (one pass)      {fused * 1e3:9.1f} ms")
    print(f"    torchsurf cotmatrix + vertex_areas           {separate * 1e3:9.1f} ms")
    print(f"    torchsurf first call (+ topology, pattern)   {first * 1e3:9.1f} ms  (once per topology)")
    try:
        import igl
    except ImportError:
        print("    libigl not installed (pip install libigl): no peer ratio")
        return
    vn, fn = v.numpy(), f.numpy()
    ref = median_time(lambda: (igl.cotmatrix(vn, fn), igl.massmatrix(vn, fn, igl.MASSMATRIX_TYPE_VORONOI)),
                      max(3, repeats // 2))
    print(f"    libigl cotmatrix + massmatrix(VORONOI)       {ref * 1e3:9.1f} ms")
    print(f"    ratio torchsurf / libigl: one pass {fused / ref:.2f}x, separate {separate / ref:.2f}x "
          f"(target <= 0.5x)")


def bench_batching(levels: list[int], repeats: int) -> None:
    print("\n[2] 16 meshes: one batched call vs 16 separate calls (stiffness_and_mass)")
    g = torch.Generator().manual_seed(0)
    for level in levels:
        parts = []
        for _ in range(16):
            v, f = icosphere(level)
            parts.append((v * (1 + 0.2 * torch.rand(1, generator=g)), f))
        batch = Meshes([p[0] for p in parts], [p[1] for p in parts], validate=False)
        singles = [Meshes(*p, validate=False) for p in parts]
        tb = median_time(lambda: stiffness_and_mass(batch), repeats)
        ts = median_time(lambda: [stiffness_and_mass(m) for m in singles], repeats)
        print(f"    16 x {parts[0][1].shape[0]:>6,} faces: batched {tb * 1e3:8.2f} ms, separate {ts * 1e3:8.2f} ms, "
              f"ratio {tb / ts:.2f}x (target <= 0.5x)")


def bench_product(n: int, repeats: int, bandwidth: float) -> None:
    v, f = torus(n, n, 1.0, 0.35)
    mesh = Meshes(v, f, validate=False)
    c = cotmatrix(mesh)
    x = torch.randn(v.shape[0], 3, dtype=torch.float64)
    mat = SparseMatrix.from_coo(c)
    s = to_scipy(c)
    xn = x.numpy()
    ours = median_time(lambda: mat.matmul(x), repeats)
    ref = median_time(lambda: s @ xn, repeats)
    nnz, rows = c.values().numel(), v.shape[0]
    traffic = nnz * (8 + 4) + (rows + 1) * 4 + 2 * rows * 3 * 8  # values, cols, ptr, X and Y once
    print(f"\n[3] sparse (n x 3) product, cot Laplacian of {f.shape[0]:,} faces, nnz {nnz:,}")
    print(f"    torchsurf SparseMatrix.matmul  {ours * 1e3:8.2f} ms  {traffic / ours / 1e9:5.2f} GB/s")
    print(f"    scipy CSR @ ndarray            {ref * 1e3:8.2f} ms  {traffic / ref / 1e9:5.2f} GB/s")
    print(f"    memory copy bandwidth          {bandwidth:5.2f} GB/s (numpy copy, read + write)")
    print(f"    ratio torchsurf / scipy {ours / ref:.2f}x (target <= 1.0x)")


def bench_device(n: int, repeats: int, device: str) -> None:
    v, f = torus(n, n, 1.0, 0.35)
    x = torch.randn(v.shape[0], 3, dtype=torch.float64)
    name = torch.cuda.get_device_name(0) if device == "cuda" else device
    print(f"\n[4] {name} vs CPU ({torch.get_num_threads()} thread(s)), torus {f.shape[0]:,} faces")

    def timed(m: Meshes) -> dict:
        xm = x.to(m.device)
        c, a = stiffness_and_mass(m)
        mat = SparseMatrix.from_coo(add_diagonal(c, a, 1e-3))  # M + t C, t = 1e-3
        cases = {"stiffness_and_mass": lambda: stiffness_and_mass(m),
                 "SparseMatrix (n x 3) product": lambda: mat.matmul(xm),
                 "cg (M + t C) X = M X0, 3 columns": lambda: cg(mat, a[:, None] * xm, rtol=1e-8)}
        sync = torch.cuda.synchronize if m.device.type == "cuda" else (lambda: None)
        return {k: median_time(lambda fn=fn: (fn(), sync()), repeats) for k, fn in cases.items()}

    cpu = Meshes(v, f, validate=False)
    on_cpu, on_device = timed(cpu), timed(cpu.to(device))
    for k, t in on_device.items():
        print(f"    {k:34s} {device} {t * 1e3:8.2f} ms, CPU {on_cpu[k] * 1e3:8.2f} ms, ratio {t / on_cpu[k]:.3f}x")


def main() -> None:
    args = parse_args(__doc__)
    n, repeats = (60, 3) if args.quick else (570, 9)
    bandwidth = copy_bandwidth(64 * 2**20 if args.quick else 512 * 2**20)
    bench_assembly(n, repeats)
    bench_batching([1, 2] if args.quick else [2, 3, 5], repeats)
    bench_product(n, repeats * 3, bandwidth)
    if torch.cuda.is_available():
        bench_device(n, repeats, "cuda")
    else:
        print("\n[4] no CUDA device: GPU timings skipped")


if __name__ == "__main__":
    main()
