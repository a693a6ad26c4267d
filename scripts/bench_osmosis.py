"""Semi-implicit osmosis timing: the 640 x 480 RGB shadow case against the authors' step, and the
megapixel backends against the old SuperLU path, measured in the same run.

Part 1 (``--part case``): the shadow case ISTD ``97-4`` from the shared data (band thickened by
5 px, tau = 1e3, eps = 1e-7, offset 0.01; a synthetic shadow of the same size when the data is
absent). Prints, for the non-linear and the linear model: seconds per semi-implicit step (all 3
channels), seconds for the authors' 11 steps (``T = 1e4``) and seconds to convergence with the
thesis's rule for real images ("relative change" 1e-3, computed as the authors' code does: the
mean absolute change ``sum |u^{k+1} - u^k| / (C H W)``). The peer is a direct numpy / scipy port of
the authors' step (pixel arrays, ``scipy.sparse.diags`` assembly, ``spsolve`` with scipy's default
COLAMD ordering and partial pivoting, like MATLAB's backslash), one step of 3 channels, checked
to give our iterate. Beside them: the thesis's MATLAB times (Table 6.2) and the authors' code under
Octave on this kind of machine (shared/bench/osmosis-peers.md).

Part 2 (``--part large``): the same case scaled up (bilinear image, nearest band) to
``--sizes`` (default 960x720, 1280x960, 1920x1440, 2560x1920), run to convergence (mean absolute change
1e-3) by the default ``solver="auto"`` (PARDISO for the non-linear model, AMG-BiCGStab for the
linear one, when installed) and by the old path (``solver="superlu"``, up to ``--old_max``
pixels), each in its own process: CPU seconds (all threads), wall seconds, peak resident memory,
steps, the ratio new / old, and the largest relative difference ``max|new - old| / max|old|``.
Then the fitted exponent of CPU seconds per step against pixels for each path.

Part 3 (``--part accuracy``): the first step's system of channel 0 at 640 x 480 and at the sizes
the old path runs, solved by SuperLU, PARDISO and (linear model) AMG, each against SuperLU's
solution refined with long-double residuals (the exact solution to double precision): the
non-linear model's ``g`` up to 1e7 spreads the matrix over ten decades, so the old path itself
is only good to about 1e-10 to 1e-7 there, which bounds what "new - old" can show.
Usage: ``python scripts/bench_osmosis.py [--quick] [--threads 1] [--part case|large|accuracy|all]``.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch
from benchkit import data_dir, parse_args

from torchsurf.osmosis import load_params, read_image, read_mask, remove_shadow, thicken

THESIS_TABLE_6_2 = "1.25-27.08 s non-linear, 3.98-105.55 s linear (3-30 iterations)"
OCTAVE_97_4 = {"nonlinear": 137.6, "linear": 126.9}
PRESETS = {"nonlinear": "shadow", "linear": "shadow-linear"}


def shadow_case(quick: bool = False):
    root = data_dir() / "osmosis" / "dataset_removal"
    if (root / "input" / "97-4.png").is_file():
        f, band = read_image(root / "input" / "97-4.png"), thicken(~read_mask(root / "mask" / "97-4.png"), 5)
        name = "97-4"
    else:
        i, j = torch.meshgrid(torch.arange(480.0), torch.arange(640.0), indexing="ij")
        f = torch.stack([0.3 + 0.4 * j / 640, 0.5 + 0.1 * torch.sin(i / 9), 0.4 + 0.2 * i / 480])[None].double()
        inside = torch.zeros(1, 1, 480, 640, dtype=torch.bool)
        inside[..., 120:360, 160:480] = True
        f = f * torch.where(inside, 0.5, 1.0)
        band, name = thicken(inside, 3) & ~thicken(inside, -3), "synthetic"
    if quick:
        f, band = f[..., 160:320, 200:440], band[..., 160:320, 200:440]
    return name, f, band


def scaled_case(width: int, height: int):
    """The shadow case resized to ``width x height`` (bilinear image, nearest band)."""
    name, f, band = shadow_case()
    f = torch.nn.functional.interpolate(f, size=(height, width), mode="bilinear", align_corners=False).clamp(0, 1)
    band = torch.nn.functional.interpolate(band.double(), size=(height, width), mode="nearest") > 0.5
    return name, f, band


def peer_step(u: np.ndarray, v: np.ndarray, active: np.ndarray, tau: float, eps: float, linear: bool) -> np.ndarray:
    """One semi-implicit step of one channel ``(H, W)`` as the authors' code does it."""
    H, W = u.shape
    n = H * W

    def centred(x):
        gx, gy = np.zeros_like(x), np.zeros_like(x)
        gx[:, 1:-1] = (x[:, 2:] - x[:, :-2]) / 2
        gy[1:-1, :] = (x[2:, :] - x[:-2, :]) / 2
        return gx, gy

    if linear:
        g = np.ones_like(u)
    else:
        (ux, uy), (vx, vy) = centred(u), centred(v)
        sx, sy = ux - active * vx / v * u, uy - active * vy / v * u
        g = 1.0 / (np.sqrt(sx ** 2 + sy ** 2) + eps)
    # right / lower half-grid edges of every pixel (0 where no neighbour)
    c_r, c_d = np.zeros_like(u), np.zeros_like(u)
    c_r[:, :-1], c_d[:-1, :] = (g[:, :-1] + g[:, 1:]) / 2, (g[:-1, :] + g[1:, :]) / 2
    t_r, t_d = np.zeros_like(u), np.zeros_like(u)
    t_r[:, :-1] = active[:, :-1] * (v[:, 1:] - v[:, :-1]) / (v[:, 1:] + v[:, :-1])
    t_d[:-1, :] = active[:-1, :] * (v[1:, :] - v[:-1, :]) / (v[1:, :] + v[:-1, :])
    cr, cd, tr, td = (a.ravel() for a in (c_r, c_d, t_r, t_d))
    diag = -(cr * (1 + tr) + cd * (1 + td))
    diag[1:] -= cr[:-1] * (1 - tr[:-1])
    diag[W:] -= cd[:-W] * (1 - td[:-W])
    A = scipy.sparse.diags([diag, (cr * (1 + tr))[:-1], (cr * (1 - tr))[:-1], (cd * (1 + td))[:-W],
                            (cd * (1 - td))[:-W]], [0, -1, 1, -W, W], shape=(n, n), format="csc")
    return scipy.sparse.linalg.spsolve(scipy.sparse.identity(n, format="csc") - tau * A, u.ravel()).reshape(H, W)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def bench_model(f, band, params) -> None:
    """Time one model on the 640 x 480 case and print the rows."""
    C = f.shape[1]
    one, t_one = timed(lambda: remove_shadow(f, band, params.replace(T=params.tau / 10), progress=False))  # 1 step
    fixed, t_fixed = timed(lambda: remove_shadow(f, band, params, progress=False))
    conv, t_conv = timed(lambda: remove_shadow(f, band, params.replace(stop="change", tol=1e-3, T=1e5),
                                               progress=False))
    u = (f + params.offset).numpy()[0]
    active = (~band).numpy()[0, 0].astype(float)
    peer, t_peer = timed(lambda: [peer_step(u[c], u[c], active, params.tau, params.eps, params.model == "linear")
                                  for c in range(C)])
    gap = float(np.abs(np.stack(peer) - one.run.state["u"].numpy()[0]).max())
    steps_fixed, steps_conv = int(fixed.run.iterations[0]), int(conv.run.iterations[0])
    print(f"\n{params.model} semi-implicit ({C} channels per step, solver {params.solver})")
    print(f"    torchsurf one step (incl. set-up)  {t_one:8.2f} s   peer numpy/scipy step {t_peer:8.2f} s   "
          f"ratio {t_one / t_peer:.2f}x   max |ours - peer| {gap:.1e}")
    print(f"    torchsurf per step ({steps_fixed}-step run)   {t_fixed / steps_fixed:8.2f} s")
    print(f"    torchsurf {steps_fixed} steps (T = 1e4)      {t_fixed:8.2f} s   authors' code in Octave here (97-4): "
          f"{OCTAVE_97_4[params.model]} s")
    print(f"    torchsurf to convergence           {t_conv:8.2f} s   ({steps_conv} steps, mean abs change 1e-3)")


def run_job(spec: dict) -> None:
    """One large run in this (child) process; prints a JSON line and saves the image."""
    torch.set_num_threads(spec["threads"])
    _, f, band = scaled_case(spec["width"], spec["height"])
    params = load_params(PRESETS[spec["model"]]).replace(stop="change", tol=1e-3, T=1e5, solver=spec["solver"])
    c0, w0 = time.process_time(), time.perf_counter()
    result = remove_shadow(f, band, params, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    np.save(spec["out"], result.image.numpy())
    print(json.dumps({"cpu": cpu, "wall": wall, "steps": int(result.run.iterations[0]),
                      "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9}))  # KiB -> GB


def step_accuracy(spec: dict) -> None:
    """One semi-implicit step's system (first step, first channel) solved by SuperLU and by each
    optional backend, against the SuperLU solution refined with long-double residuals; prints JSON."""
    from torchsurf.linalg.amg import AMGSolver, amg_available
    from torchsurf.linalg.pardiso import PardisoLU, pardiso_available
    from torchsurf.osmosis import build_model
    from torchsurf.osmosis.images import positive
    from torchsurf.osmosis.schemes import lu_factor

    torch.set_num_threads(spec["threads"])
    _, f, band = scaled_case(spec["width"], spec["height"])
    params = load_params(PRESETS[spec["model"]])
    v = positive(f, params.offset)
    model = build_model(v, ~band, params)
    c, theta = model.coefficients(v)
    M = model.flux.implicit_system(c[0, 0], theta[0, 0], params.tau)
    b = v[0, 0].reshape(-1).numpy()
    lu = lu_factor(M)
    solutions = {"superlu": lu.solve(b)}
    if pardiso_available():
        solutions["pardiso"] = PardisoLU(M).solve(b)
    if amg_available() and model.constant:
        solutions["amg"] = AMGSolver(M, b, params.krylov_rtol).solve(b)
    data, x = M.data.astype(np.longdouble), solutions["superlu"].astype(np.longdouble)
    for _ in range(4):  # refinement with residuals in long double: the exact solution to double precision
        residual = b - np.add.reduceat(data * x[M.indices], M.indptr[:-1])
        x = x + lu.solve(residual.astype(np.float64))
    x = x.astype(np.float64)
    print(json.dumps({k: float(np.abs(s - x).max() / np.abs(x).max()) for k, s in solutions.items()}))


def measure(model: str, solver: str, width: int, height: int, threads: int, tmp: str, job: str = "--job") -> dict:
    """:func:`run_job` (or, ``job="--accuracy"``, :func:`step_accuracy`) in a fresh process (its
    own peak memory); the result image's path under ``out``."""
    spec = {"model": model, "solver": solver, "width": width, "height": height, "threads": threads,
            "out": os.path.join(tmp, f"{model}-{solver}-{width}x{height}.npy")}
    proc = subprocess.run([sys.executable, __file__, job, json.dumps(spec)], capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:120], "out": None}
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "out": spec["out"] if job == "--job" else None}


def fit_exponent(pixels: list[int], seconds: list[float]) -> float:
    """Least-squares slope of log(seconds) against log(pixels)."""
    return float(np.polyfit(np.log(pixels), np.log(seconds), 1)[0])


def bench_large(sizes: list[tuple[int, int]], old_max: int, threads: int) -> None:
    print(f"\nlarge images ({'x'.join(map(str, sizes[0]))} ... {'x'.join(map(str, sizes[-1]))} RGB, to convergence; "
          f"each run in its own process; old path = SuperLU, up to {old_max} pixels)")
    print(f"{'model':9s} {'size':>10s} {'path':8s} {'steps':>5s} {'CPU s':>8s} {'wall s':>8s} {'peak GB':>8s} "
          f"{'CPU/step':>8s} {'new/old CPU':>11s} {'max rel diff':>12s}")
    with tempfile.TemporaryDirectory() as tmp:
        for model in PRESETS:
            costs = {"auto": ([], []), "superlu": ([], [])}
            for width, height in sizes:
                rows = {}
                for solver in ("superlu", "auto"):
                    if solver == "superlu" and width * height > old_max:
                        continue
                    rows[solver] = r = measure(model, solver, width, height, threads, tmp)
                    if "error" in r:
                        print(f"{model:9s} {width:>5d}x{height:<4d} {solver:8s} failed: {r['error']}")
                        continue
                    costs[solver][0].append(width * height)
                    costs[solver][1].append(r["cpu"] / r["steps"])
                    ratio = diff = ""
                    if solver == "auto" and "cpu" in rows.get("superlu", {}):
                        old, new = np.load(rows["superlu"]["out"]), np.load(r["out"])
                        ratio = f"{r['cpu'] / rows['superlu']['cpu']:.2f}x"
                        diff = f"{np.abs(new - old).max() / np.abs(old).max():.1e}"
                    print(f"{model:9s} {width:>5d}x{height:<4d} {'new' if solver == 'auto' else 'old':8s} "
                          f"{r['steps']:5d} {r['cpu']:8.1f} {r['wall']:8.1f} {r['peak_gb']:8.2f} "
                          f"{r['cpu'] / r['steps']:8.2f} {ratio:>11s} {diff:>12s}", flush=True)
                for r in rows.values():
                    if r.get("out"):
                        os.remove(r["out"])
            for solver, (pixels, seconds) in costs.items():
                if len(pixels) >= 2:
                    print(f"{model:9s} {'new' if solver == 'auto' else 'old'} path: CPU s per step ~ pixels^"
                          f"{fit_exponent(pixels, seconds):.2f} ({len(pixels)} sizes)")


def bench_accuracy(sizes: list[tuple[int, int]], threads: int) -> None:
    print("\none step's system (first step, channel 0) against SuperLU refined with long-double residuals: "
          "max relative error")
    for model in PRESETS:
        for width, height in sizes:
            r = measure(model, "", width, height, threads, "", job="--accuracy")
            r.pop("out")
            print(f"{model:9s} {width:>5d}x{height:<4d} " + "   ".join(f"{k} {v:.1e}" if isinstance(v, float) else
                                                              f"{k} {v}" for k, v in r.items()), flush=True)


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] in ("--job", "--accuracy"):
        return (run_job if sys.argv[1] == "--job" else step_accuracy)(json.loads(sys.argv[2]))
    args = parse_args(__doc__, part=(str, "all", "case, large, accuracy or all"),
                      sizes=(str, "960x720,1280x960,1920x1440,2560x1920", "large image sizes WxH, comma-separated"),
                      old_max=(int, 1920 * 1440, "largest pixel count run by the old SuperLU path"))
    from torchsurf.linalg.amg import amg_available
    from torchsurf.linalg.pardiso import pardiso_available

    print(f"optional backends: pypardiso {'yes' if pardiso_available() else 'no'}, "
          f"pyamg {'yes' if amg_available() else 'no'}")
    if args.part in ("case", "all"):
        name, f, band = shadow_case(args.quick)
        _, C, H, W = f.shape
        print(f"case {name}: {W} x {H} x {C}, band {int(band.sum())} px")
        for preset in PRESETS.values():
            bench_model(f, band, load_params(preset))
        print(f"\nthesis Table 6.2 (MATLAB, 2.1 GHz laptop, its smaller cases): {THESIS_TABLE_6_2}")
    sizes = [(320, 240), (640, 480)] if args.quick else \
        [tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",")]
    if args.part in ("large", "all"):
        bench_large(sizes, args.old_max, args.threads)
    if args.part in ("accuracy", "all"):
        bench_accuracy([(640, 480)] + [s for s in sizes if s[0] * s[1] <= args.old_max], args.threads)


if __name__ == "__main__":
    main()
