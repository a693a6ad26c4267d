"""Restoration benchmarks, peers measured in the same run or on this kind of machine.

1. Every shared denoising pair with its preset: CPU and wall seconds of the ``denoise`` call and
   per ADMM iteration, MSAE, beside the C++ BNF / GNF CPU seconds of
   ``shared/bench/denoising-peers.md`` (same machine kind, one thread); and the same preset run
   on the reference path (autograd V-step gradient, trial vertices evaluated directly: the
   iteration as the thesis writes it), with the largest vertex difference after 5 iterations
   and the MSAE of the full run.
2. Fandisk0.3 (or a synthetic box of its size): bytes read and written per ADMM iteration
   (every aten operator's tensor operands and results, counted by a dispatch mode), the
   machine's measured copy bandwidth, the floor they give and the iteration's ratio to it.
3. Cost against size, noisy icospheres of 20k to 1.3M faces: CPU seconds per iteration, the
   fitted exponent, peak resident memory; from ``REORDER_MIN_VERTS`` vertices on (where
   ``restore`` renumbers the mesh for locality) also the input order's cost and the largest
   vertex difference between the two.
4. 8 noisy meshes of different sizes: one batched ``denoise`` call against 8 separate calls.
5. Bilateral normal filtering on the shared pairs: the filter against its first (``index_add``)
   form with the largest difference, and the whole BNF against the C++ BNF CPU seconds.

CPU seconds are ``time.process_time`` of this process with torch at ``--threads`` threads
(default 1, like the C++ peers); wall time swings with the machine's load.
Usage: ``python scripts/bench_restoration.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import math
import re
import resource
import time
from pathlib import Path

import numpy as np
import torch
from benchkit import copy_bandwidth, data_dir, parse_args
from torch.utils._python_dispatch import TorchDispatchMode

from torchsurf.ops.geometry import face_areas, face_normals
from torchsurf.restoration import add_noise, bilateral_normal_filtering, denoise, load_params, msae, pipeline
from torchsurf.restoration.baselines import face_neighbour_pairs, filter_face_normals
from torchsurf.restoration import admm as admm_module
from torchsurf.restoration.admm import RestorationScheme
from torchsurf.structures import Meshes, box, icosphere

PAIRS = ("Fandisk0.3", "Block0.4", "SharpSphere0.3", "Twelve0.5Impulsive", "TrimStar0.5")


def timed(fn, repeats: int = 1):
    """``(value, cpu s, wall s)``: the minimum of ``repeats`` calls."""
    cpu, wall, value = float("inf"), float("inf"), None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        value = fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return value, cpu, wall


class ReferenceScheme(RestorationScheme):
    """The V-step as the thesis writes it: the gradient of ``J_V`` by autograd, and every
    Armijo trial evaluated on its trial vertices (no search-line polynomials)."""

    def vstep_gradient(self, verts, z, frame=None):
        with torch.enable_grad():
            x = verts.detach().requires_grad_(True)
            (grad,) = torch.autograd.grad(self.vstep_energy(x, z).sum(), x)
        return grad

    @torch.no_grad()
    def armijo_steps(self, verts, grad, line, step, active):
        p = self.p0
        start = self.vstep_energy(verts, self._z)
        gsq = self.vert_segments.sum((grad * grad).sum(0))
        trial_step = torch.minimum(2 * step, torch.full_like(step, p.step_max))
        pending = active & (gsq > 0)
        taken = torch.zeros_like(step)
        for _ in range(admm_module.MAX_BACKTRACKS):
            if not bool(pending.any()):
                break
            trial = verts - self.vert_segments.expand(trial_step * pending) * grad
            ok = self.vstep_energy(trial, self._z) - start <= -p.armijo_c1 * trial_step * gsq
            accept = pending & ok
            taken = torch.where(accept, trial_step, taken)
            step = torch.where(accept, trial_step, step)
            pending = pending & ~ok
            trial_step = torch.where(pending, trial_step * p.armijo_shrink, trial_step)
        return taken, step

    def v_step(self, verts, z, step, active, frame=None):
        self._z = z  # the trials need J_V's weights
        return super().v_step(verts, z, step, active, frame)


def run_reference(meshes: Meshes, params):
    """``denoise`` with :class:`ReferenceScheme` in place of the scheme."""
    original = admm_module.RestorationScheme
    pipeline.RestorationScheme = ReferenceScheme
    try:
        return denoise(meshes, params)
    finally:
        pipeline.RestorationScheme = original


def peer_cpu_seconds(path: Path) -> dict:
    """``{mesh: (BNF CPU s, GNF CPU s)}`` from the peers file's CPU-seconds table."""
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        m = re.match(r"\| (\S+) \| ([\d.]+) \| ([\d.]+) \| [\d.]+ \|$", line)
        if m:
            out[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return out


def preset_of(name: str) -> str:
    return "denoise-impulsive" if "Impulsive" in name else "denoise-gaussian"


def bench_pairs(data: Path, quick: bool) -> None:
    peers = peer_cpu_seconds(data.parent / "bench" / "denoising-peers.md")
    pairs = [p for p in PAIRS if (data / "denoising" / p / "Noisy.obj").is_file()]
    if not pairs:
        print("\n[1] no shared denoising pairs under", data / "denoising")
        return
    print("\n[1] shared pairs, preset runs (CPU s, 1 thread); C++ from the peers table (same machine kind)")
    print(f"    {'pair':20s} {'CPU s':>6s} {'wall s':>6s} {'ms/it':>6s} {'MSAE':>7s} | {'BNF s':>6s} {'GNF s':>6s} "
          f"{'/GNF':>5s} {'/BNF':>5s} | {'ref CPU s':>9s} {'ref MSAE':>8s} {'|dV| 5 it':>9s}")
    for name in pairs:
        noisy = Meshes.load(data / "denoising" / name / "Noisy.obj")
        gt = Meshes.load(data / "denoising" / name / "Original.obj").verts_packed()
        params = load_params(preset_of(name))
        result, cpu, wall = timed(lambda: denoise(noisy, params), 1 if quick else 2)
        score = 100 * float(msae(result.meshes.verts_packed(), gt, noisy)[0])
        iters = int(result.iterations[0])
        bnf, gnf = peers.get(name, (math.nan, math.nan))
        five = params.replace(max_iter=5, tol=0.0)
        diff = float((denoise(noisy, five).meshes.verts_packed() - run_reference(noisy, five).meshes.verts_packed())
                     .abs().max())
        if quick:
            ref_cpu, ref_score = math.nan, math.nan
        else:
            ref, ref_cpu, _ = timed(lambda: run_reference(noisy, params))
            ref_score = 100 * float(msae(ref.meshes.verts_packed(), gt, noisy)[0])
        print(f"    {name:20s} {cpu:6.2f} {wall:6.2f} {cpu / iters * 1e3:6.1f} {score:7.3f} | {bnf:6.3f} {gnf:6.3f} "
              f"{cpu / gnf:5.2f} {cpu / bnf:5.1f} | {ref_cpu:9.2f} {ref_score:8.3f} {diff:9.1e}")


_VIEWS = {"view", "_unsafe_view", "t", "transpose", "select", "slice", "unbind", "expand", "as_strided", "detach",
          "alias", "unsqueeze", "squeeze", "permute", "_reshape_alias", "split", "chunk", "diagonal", "values",
          "crow_indices", "col_indices", "indices", "_values", "_indices", "lift_fresh", "_nested_view_from_buffer"}


def _nbytes(t: torch.Tensor) -> int:
    if t.layout == torch.sparse_csr:
        return sum(x.numel() * x.element_size() for x in (t.crow_indices(), t.col_indices(), t.values()))
    if t.layout == torch.sparse_coo:
        return t._indices().numel() * 8 + t._values().numel() * t.element_size()
    return t.numel() * t.element_size()


class ByteCounter(TorchDispatchMode):
    """Sums the bytes of every aten operator's tensor arguments and results (views excluded):
    the data an operator reads and writes if nothing stays in cache."""

    def __init__(self):
        super().__init__()
        self.bytes = 0
        self.ops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        if func.overloadpacket.__name__ not in _VIEWS:
            self.ops += 1
            for x in torch.utils._pytree.tree_leaves((args, kwargs, out)):
                if isinstance(x, torch.Tensor):
                    self.bytes += _nbytes(x)
        return out


def bench_floor(data: Path, quick: bool) -> None:
    pair = data / "denoising" / "Fandisk0.3" / "Noisy.obj"
    if pair.is_file():
        mesh, name = Meshes.load(pair), "Fandisk0.3"
    else:
        v, f = box(46)
        mesh, name = Meshes(add_noise(Meshes(v, f), 0.3, generator=torch.Generator().manual_seed(0)), f), "box(46)"
    n = 10 if quick else 40
    params = load_params("denoise-gaussian", {"tol": 0.0})
    _, cpu_a, _ = timed(lambda: denoise(mesh, params.replace(max_iter=n)), 3)
    _, cpu_b, _ = timed(lambda: denoise(mesh, params.replace(max_iter=2 * n)), 3)
    per_iter = (cpu_b - cpu_a) / n  # setup cancels
    counters = []
    for iters in (n, 2 * n):
        with ByteCounter() as c:
            denoise(mesh, params.replace(max_iter=iters))
        counters.append(c)
    traffic = (counters[1].bytes - counters[0].bytes) / n
    ops = (counters[1].ops - counters[0].ops) / n
    bandwidth = copy_bandwidth()
    floor = traffic / (bandwidth * 1e9)
    print(f"\n[2] {name} ({mesh.faces_packed().shape[0]:,} faces): one ADMM iteration {per_iter * 1e3:.2f} ms CPU, "
          f"{ops:.0f} aten operators")
    print(f"    bytes read + written {traffic / 1e6:.1f} MB per iteration; copy bandwidth {bandwidth:.1f} GB/s "
          f"-> floor {floor * 1e3:.2f} ms; iteration / floor {per_iter / floor:.2f}x (target <= 3)")


def bench_sizes(quick: bool) -> None:
    levels = (5, 6, 7) if quick else (5, 6, 7, 8)
    iters = 3 if quick else 5
    g = torch.Generator().manual_seed(0)
    rows = []
    print(f"\n[3] cost against size: noisy icospheres (noise 0.3 mean edge lengths), {iters} vs {2 * iters} iterations")
    for level in levels:
        v, f = icosphere(level)
        mesh = Meshes(add_noise(Meshes(v, f), 0.3, generator=g), f)
        params = load_params("denoise-gaussian", {"tol": 0.0})
        for reorder in (None, False):  # the topology's caches (and the locality order) built before timing
            denoise(mesh, params.replace(max_iter=1), reorder=reorder)
        _, cpu_a, _ = timed(lambda: denoise(mesh, params.replace(max_iter=iters)))
        result, cpu_b, wall_b = timed(lambda: denoise(mesh, params.replace(max_iter=2 * iters)))
        per_iter = (cpu_b - cpu_a) / iters
        rows.append((f.shape[0], per_iter))
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        clean = Meshes(v, f)
        err = float(msae(result.meshes.verts_packed(), v, clean)[0]) / float(msae(mesh.verts_packed(), v, clean)[0])
        print(f"    {f.shape[0]:>9,} faces: {per_iter * 1e3:8.1f} ms CPU per iteration ({per_iter / f.shape[0] * 1e9:5.0f} "
              f"ns per face), peak RSS so far {rss:.2f} GB, MSAE / input {err:.2f}")
        if v.shape[0] >= pipeline.REORDER_MIN_VERTS:  # the input order: the path before the locality reordering
            _, cpu_a, _ = timed(lambda: denoise(mesh, params.replace(max_iter=iters), reorder=False))
            plain, cpu_b, _ = timed(lambda: denoise(mesh, params.replace(max_iter=2 * iters), reorder=False))
            old = (cpu_b - cpu_a) / iters
            diff = float((plain.meshes.verts_packed() - result.meshes.verts_packed()).abs().max())
            print(f"    {'':>9} input order (reorder=False): {old * 1e3:8.1f} ms CPU per iteration, reordered / "
                  f"input {per_iter / old:.2f}x; largest vertex difference after {2 * iters} iterations {diff:.1e}")
    faces, seconds = np.log([r[0] for r in rows]), np.log([r[1] for r in rows])
    slope = np.polyfit(faces, seconds, 1)[0]
    print(f"    fitted exponent (CPU s per iteration ~ faces^k): k = {slope:.2f} (target <= 1.1)")


def bench_batch(levels: list[int], iterations: int) -> None:
    g = torch.Generator().manual_seed(0)
    parts = []
    for i, level in enumerate(levels):
        v, f = box(level) if i % 2 == 0 else icosphere(level // 4 + 1)
        parts.append((add_noise(Meshes(v, f), 0.3, generator=g), f))
    params = load_params("denoise-gaussian", {"max_iter": iterations})
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    out_b, tb, _ = timed(lambda: denoise(batch, params))
    outs, ts, _ = timed(lambda: [denoise(Meshes(*p), params) for p in parts])
    diff = max(float((x - y.meshes.verts_packed()).abs().max()) for x, y in zip(out_b.meshes.verts_list(), outs))
    faces = [p[1].shape[0] for p in parts]
    print(f"    {len(parts)} meshes ({min(faces):,}..{max(faces):,} faces), {iterations} iterations: batched "
          f"{tb:6.2f} s CPU, separate {ts:6.2f} s, ratio {tb / ts:.2f}x (target < 1); max |difference| {diff:.1e}")


def filter_normals_by_index_add(meshes: Meshes, iterations: int = 20, sigma_r: float = 0.35) -> torch.Tensor:
    """The bilateral normal filter as first written here (row gathers, ``index_add`` sums), the
    reference :func:`filter_face_normals` must equal."""
    verts, faces = meshes.verts_packed(), meshes.faces_packed()
    centroid = verts[faces].mean(1)
    ef = meshes.topology.edge_faces[meshes.topology.edge_faces[:, 1] >= 0]
    sigma_s = (centroid[ef[:, 0]] - centroid[ef[:, 1]]).norm(dim=1).mean()
    i, j = face_neighbour_pairs(meshes)
    base = face_areas(verts, faces)[j] * torch.exp(-0.5 * ((centroid[i] - centroid[j]) ** 2).sum(1) / sigma_s ** 2)
    normals = face_normals(verts, faces)
    for _ in range(iterations):
        w = base * torch.exp(-(0.5 / sigma_r ** 2) * ((normals[i] - normals[j]) ** 2).sum(1))
        acc = torch.zeros_like(normals).index_add(0, i, w[:, None] * normals[j])
        length = acc.norm(dim=1, keepdim=True)
        normals = torch.where(length > 0, acc / length.clamp(min=torch.finfo(acc.dtype).tiny), normals)
    return normals


def bench_bnf(data: Path, quick: bool) -> None:
    """The bilateral normal filter (BNF's normal stage, the guidance of the presets) against the
    index_add form, and BNF against the C++ BNF of the peers table."""
    peers = peer_cpu_seconds(data.parent / "bench" / "denoising-peers.md")
    pairs = [p for p in PAIRS if (data / "denoising" / p / "Noisy.obj").is_file()]
    print("\n[5] bilateral normal filtering (20 normal passes; CPU s, 1 thread)")
    meshes = [(p, Meshes.load(data / "denoising" / p / "Noisy.obj")) for p in pairs] or [
        ("box(40) noisy", Meshes(*box(40)))]
    for name, m in meshes[:1] if quick else meshes:
        new, t_new, _ = timed(lambda: filter_face_normals(m), 3)
        old, t_old, _ = timed(lambda: filter_normals_by_index_add(m), 3)
        _, t_bnf, _ = timed(lambda: bilateral_normal_filtering(m), 3)
        cpp = peers.get(name, (math.nan,))[0]
        print(f"    {name:20s} filter {t_new:6.3f} s, index_add form {t_old:6.3f} s ({t_old / t_new:4.1f}x), max |difference| "
              f"{float((new - old).abs().max()):.1e}; whole BNF {t_bnf:6.3f} s against C++ BNF {cpp:6.3f} s")


def main() -> None:
    args = parse_args(__doc__)
    data = data_dir()
    bench_pairs(data, args.quick)
    bench_floor(data, args.quick)
    bench_sizes(args.quick)
    print("\n[4] one batched call against separate calls")
    for levels in ([8, 9, 10, 11, 12, 13, 14, 15], [4, 5, 6, 8, 10, 12, 14, 16]):  # similar / very mixed sizes
        bench_batch([max(3, n // 2) for n in levels] if args.quick else levels, 10 if args.quick else 50)
    bench_bnf(data, args.quick)


if __name__ == "__main__":
    main()
