"""Operator benchmarks against peers measured in the same run.

1. cotangent Laplacian + Voronoi mass assembly on a ~650k-face torus vs libigl
   (``cotmatrix`` + ``massmatrix``); target: torchsurf <= 0.5x libigl's time;
2. 16 meshes in one batched call vs 16 separate calls (target <= 0.5x), for several sizes;
3. the sparse (n x 3) product vs scipy's CSR product (target: no slower), with GB/s next to a
   measured memory-copy bandwidth;
4. with a GPU: assembly, the (n x 3) product and a 3-column CG solve on CUDA vs the same calls on
   the CPU (no target: a record of what the device gives);
5. ``Meshes(V, F)`` with validation + cotmatrix + massmatrix on the 1.31M-face icosphere vs
   libigl's cotmatrix + massmatrix, interleaved in one process and each in a fresh process of
   its own (first call, then warm; target <= 1.0x, CPU s and wall; peak memory), beside
   ``Meshes(V, F)`` alone and the pre-issue-21 topology/validation;
6. ``torchsurf info`` on it vs ``python -c "import trimesh; trimesh.load(path)"`` (target <= 2x,
   wall and CPU of the whole process, peak RSS);
7. the work of ``info`` (read, build, validate, summarise) against size, 20k-1.31M faces, with the
   fitted exponent (target <= 1.1), beside the old reader, topology and validation;
8. locality: the (n x 3) cotangent product on the input order vs ``Meshes.reordered()``.

Times are medians over repeats; torch runs with ``--threads`` intra-op threads (default 1,
like libigl and scipy). Usage: ``python scripts/bench_operators.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from benchkit import copy_bandwidth, parse_args

from torchsurf.linalg import SparseMatrix, add_diagonal, cg, to_scipy
from torchsurf.ops import cotmatrix, massmatrix, stiffness_and_mass, vertex_areas
from torchsurf.structures import Meshes, icosphere, read_mesh, torus, write_mesh
from torchsurf.structures.summary import mesh_summary

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import topology_reference as old  # noqa: E402  (the pre-issue-21 reader, topology and validation)


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_assembly(n: int, repeats: int) -> None:
    v, f = torus(n, n, 1.0, 0.35)
    mesh = Meshes(v, f, validate=False)
    t0 = time.perf_counter()
    stiffness_and_mass(mesh)
    first = time.perf_counter() - t0
    # new positions on the same topology each call (a batch keeps its own face pass)
    fused = median_time(lambda: stiffness_and_mass(mesh.with_verts(v)), repeats)
    separate = median_time(lambda: (cotmatrix(m := mesh.with_verts(v)), vertex_areas(m)), repeats)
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
        vb = batch.verts_packed()
        tb = median_time(lambda: stiffness_and_mass(batch.with_verts(vb)), repeats)
        ts = median_time(lambda: [stiffness_and_mass(m.with_verts(m.verts_packed())) for m in singles], repeats)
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
        cases = {"stiffness_and_mass": lambda: stiffness_and_mass(m.with_verts(m.verts_packed())),
                 "SparseMatrix (n x 3) product": lambda: mat.matmul(xm),
                 "cg (M + t C) X = M X0, 3 columns": lambda: cg(mat, a[:, None] * xm, rtol=1e-8)}
        sync = torch.cuda.synchronize if m.device.type == "cuda" else (lambda: None)
        return {k: median_time(lambda fn=fn: (fn(), sync()), repeats) for k, fn in cases.items()}

    cpu = Meshes(v, f, validate=False)
    on_cpu, on_device = timed(cpu), timed(cpu.to(device))
    for k, t in on_device.items():
        print(f"    {k:34s} {device} {t * 1e3:8.2f} ms, CPU {on_cpu[k] * 1e3:8.2f} ms, ratio {t / on_cpu[k]:.3f}x")


def _timed(fn) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - t0


def _process(cmd: list[str]) -> dict:
    """Wall s, CPU s (user + system, all threads), peak RSS MB and stdout of one child process."""
    launcher = ("import json, os, subprocess, sys, time\n"
                "t0 = time.perf_counter()\n"
                "p = subprocess.Popen(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE)\n"
                "_, status, use = os.wait4(p.pid, 0)\n"
                "wall = time.perf_counter() - t0\n"
                "print(json.dumps(dict(wall=wall, cpu=use.ru_utime + use.ru_stime, peak_mb=use.ru_maxrss / 1024,"
                " rc=os.waitstatus_to_exitcode(status), out=p.stdout.read().decode(), err=p.stderr.read().decode())))\n")
    r = json.loads(subprocess.run([sys.executable, "-c", launcher, *cmd], capture_output=True, text=True,
                                  check=True).stdout)
    if r["rc"] != 0:
        raise RuntimeError(f"{cmd} failed: {r['err']}")
    return r


def _fresh(code: str, threads: int, repeats: int = 3) -> dict:
    """Run ``code`` (it defines ``work``) in a fresh interpreter after its imports: CPU s and
    wall s of the first call, the median CPU s of ``repeats`` more (the process's own warm
    state, nothing else run between them) and the peak RSS it adds to what the imports and
    inputs hold."""
    script = f"""
import json, time, numpy as np, torch
torch.set_num_threads({threads})
{code}
base = int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
c0, t0 = time.process_time(), time.perf_counter()
work()
cpu, wall = time.process_time() - c0, time.perf_counter() - t0
warm = []
for _ in range({repeats}):
    c0 = time.process_time()
    work()
    warm.append(time.process_time() - c0)
print(json.dumps(dict(cpu=cpu, wall=wall, warm=float(np.median(warm)), base=base)))
"""
    r = _process([sys.executable, "-c", script])
    inner = json.loads(r["out"].strip().splitlines()[-1])
    return dict(cpu=inner["cpu"], wall=inner["wall"], warm=inner["warm"], peak_mb=r["peak_mb"] - inner["base"])


def _old_meshes(v, f) -> Meshes:
    """A batch whose topology and reports come from the pre-issue-21 implementation."""
    m = Meshes(v, f, validate=False)
    m._topology = old.Topology(m.faces_packed(), m.verts_packed().shape[0], m.vertex_ptr)
    m.__dict__["reports"] = old.validate(m.verts_packed(), m.topology, m.vertex_ptr, m.face_ptr)
    return m


def bench_construction(level: int, repeats: int, threads: int, tmp: Path) -> None:
    v, f = (x.numpy() for x in icosphere(level))
    print(f"\n[5] Meshes(V, F) + validation + cotmatrix + massmatrix, icosphere({level}): "
          f"{v.shape[0]:,} V / {f.shape[0]:,} F; THP_MEM_ALLOC_ENABLE={os.environ.get('THP_MEM_ALLOC_ENABLE')}")

    def ours():
        m = Meshes(v, f)
        return cotmatrix(m), massmatrix(m)

    def fused():
        m = Meshes(v, f)
        return stiffness_and_mass(m)

    def before():  # pre-issue-21 topology and validation, today's operators
        m = _old_meshes(v, f)
        m.reports[0].raise_if_invalid()
        return cotmatrix(m), massmatrix(m)

    try:
        import igl
    except ImportError:
        igl = None
    cases = {"ours": ours, "ours, one pass (stiffness_and_mass)": fused,
             "Meshes(V, F) alone (checks, topology, validation)": lambda: Meshes(v, f)}
    if igl is not None:
        cases["libigl"] = lambda: (igl.cotmatrix(v, f), igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI))
    times = {k: [] for k in cases}
    for _ in range(repeats):  # interleaved: the machine's load falls on both sides alike
        for k, fn in cases.items():
            times[k].append(_timed(fn))
    cpu_before, wall_before = _timed(before)
    med = {k: np.median(np.array(t), axis=0) for k, t in times.items()}
    for k, (c, w) in med.items():
        print(f"    {k:50s} CPU {c:6.3f} s  wall {w:6.3f} s")
    print(f"    {'before (old topology + validation)':50s} CPU {cpu_before:6.3f} s  wall {wall_before:6.3f} s (once)")
    np.save(tmp / "v.npy", v)
    np.save(tmp / "f.npy", f)
    load = f"v, f = np.load({str(tmp / 'v.npy')!r}), np.load({str(tmp / 'f.npy')!r})\n"
    fresh = {"ours": _fresh(load + "import scipy.sparse  # imported by libigl's bindings before its timing\n"
                            "from torchsurf.structures import Meshes\n"
                            "from torchsurf.ops import cotmatrix, massmatrix\n"
                            "def work():\n    m = Meshes(v, f); cotmatrix(m); massmatrix(m)", threads)}
    if igl is not None:
        fresh["libigl"] = _fresh(load + "import igl\ndef work():\n    igl.cotmatrix(v, f); "
                                 "igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI)", threads)
    mesh_mb = (v.nbytes + f.nbytes) / 2**20
    for k, r in fresh.items():
        print(f"    {k + ', fresh process':50s} CPU {r['cpu']:6.3f} s  wall {r['wall']:6.3f} s  "
              f"peak +{r['peak_mb']:.0f} MB ({r['peak_mb'] / mesh_mb:.1f}x the {mesh_mb:.0f} MB of V and F); "
              f"then CPU {r['warm']:6.3f} s per call in that process")
    if igl is None:
        print("    libigl not installed (pip install libigl): no peer ratio")
        return
    c, a = ours()
    ref_c = igl.cotmatrix(v, f)
    ref_a = igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    dc = abs(to_scipy(c) + ref_c).max() / abs(ref_c).max()
    da = np.abs(a.values().numpy() - ref_a).max() / ref_a.max()
    for k in ("ours", "ours, one pass (stiffness_and_mass)", "Meshes(V, F) alone (checks, topology, validation)"):
        print(f"    ratio {k} / libigl: CPU {med[k][0] / med['libigl'][0]:.2f}x, wall {med[k][1] / med['libigl'][1]:.2f}x "
              f"(target <= 1.0x)")
    print(f"    ratio fresh process: CPU {fresh['ours']['cpu'] / fresh['libigl']['cpu']:.2f}x, "
          f"wall {fresh['ours']['wall'] / fresh['libigl']['wall']:.2f}x; each warm in its own process: CPU "
          f"{fresh['ours']['warm'] / fresh['libigl']['warm']:.2f}x; before / now CPU {cpu_before / med['ours'][0]:.1f}x")
    print("    (interleaved in one process, each side's allocations change the other's page faults)")
    print(f"    largest difference from libigl (relative to its largest entry): cotmatrix {dc:.1e}, mass {da:.1e}")


def bench_info(level: int, repeats: int, tmp: Path) -> None:
    path = tmp / f"icosphere{level}.obj"
    v, f = icosphere(level)
    write_mesh(path, v.numpy(), f.numpy(), overwrite=True)
    cmds = {"torchsurf info": [sys.executable, "-m", "torchsurf", "info", str(path)],
            "trimesh.load (import included)": [sys.executable, "-c", f"import trimesh; trimesh.load({str(path)!r})"]}
    runs = {k: [] for k in cmds}
    for _ in range(repeats):
        for k, cmd in cmds.items():
            r = _process(cmd)
            runs[k].append((r["wall"], r["cpu"], r["peak_mb"]))
    print(f"\n[6] torchsurf info vs trimesh read, icosphere({level}) OBJ {path.stat().st_size / 2**20:.0f} MB, "
          f"{f.shape[0]:,} faces (whole process; median of {repeats})")
    med = {k: np.median(np.array(r), axis=0) for k, r in runs.items()}
    for k, (w, c, mb) in med.items():
        print(f"    {k:32s} wall {w:6.2f} s  CPU {c:6.2f} s  peak RSS {mb:5.0f} MB")
    (wi, ci, _), (wt, ct, _) = med["torchsurf info"], med["trimesh.load (import included)"]
    print(f"    ratio info / trimesh: wall {wi / wt:.2f}x, CPU {ci / ct:.2f}x (target <= 2x)")


def _info_work(path: Path) -> dict:
    return mesh_summary(Meshes.load(path, validate=False))


def _old_info_work(path: Path) -> dict:
    v, f = old._read_obj(path, False)
    return mesh_summary(_old_meshes(v, f))


def bench_scaling(levels: list[int], tmp: Path) -> None:
    print("\n[7] info's work (read OBJ, build, validate, summarise) against size, CPU s (median of 3)")
    faces, ours, before = [], [], []
    for level in levels:
        path = tmp / f"icosphere{level}.obj"
        if not path.exists():
            v, f = icosphere(level)
            write_mesh(path, v.numpy(), f.numpy())
        ts = [_timed(lambda: _info_work(path))[0] for _ in range(3)]
        cb = _timed(lambda: _old_info_work(path))[0]
        same = _info_work(path) == _old_info_work(path)
        faces.append(20 * 4**level)
        ours.append(float(np.median(ts)))
        before.append(cb)
        print(f"    {faces[-1]:>9,} faces: {ours[-1]:7.3f} s   before {cb:7.3f} s  ({cb / ours[-1]:4.1f}x)  "
              f"summary equal to the old path: {same}")
    k_new = np.polyfit(np.log(faces), np.log(ours), 1)[0]
    k_old = np.polyfit(np.log(faces), np.log(before), 1)[0]
    print(f"    fitted exponent t ~ F^k: k = {k_new:.2f} (target <= 1.1); before {k_old:.2f}")


def bench_locality(levels: list[int], repeats: int) -> None:
    print("\n[8] locality: (n x 3) cotangent product, input vertex order vs Meshes.reordered() (RCM)")
    for level in levels:
        v, f = icosphere(level)
        m = Meshes(v, f, validate=False)
        m.topology.edges
        c0 = time.process_time()
        r, order = m.reordered(min_verts=0)
        cost = time.process_time() - c0
        a, b = SparseMatrix.from_coo(cotmatrix(m)), SparseMatrix.from_coo(cotmatrix(r))
        x = torch.randn(v.shape[0], 3, dtype=torch.float64)
        xr = order.verts_from_input(x)
        ta, tb = median_time(lambda: a.matmul(x), repeats), median_time(lambda: b.matmul(xr), repeats)
        diff = float((order.verts_to_input(b.matmul(xr)) - a.matmul(x)).abs().max())
        print(f"    {f.shape[0]:>9,} faces: input {ta * 1e3:7.2f} ms, reordered {tb * 1e3:7.2f} ms, "
              f"speed-up {ta / tb:.2f}x; reordering {cost:.2f} s once per topology; largest difference {diff:.1e}")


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
    level = 4 if args.quick else 8  # 8: 1,310,720 faces
    with tempfile.TemporaryDirectory() as tmp:
        bench_construction(level, 3 if args.quick else 5, args.threads, Path(tmp))
        bench_info(level, 1 if args.quick else 3, Path(tmp))
        bench_scaling([3, 4] if args.quick else [5, 6, 7, 8], Path(tmp))
    bench_locality([4] if args.quick else [7, 8], repeats * 3)


if __name__ == "__main__":
    main()
