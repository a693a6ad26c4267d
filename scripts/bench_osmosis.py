"""Semi-implicit osmosis timing on a 640 x 480 RGB shadow case (ISTD ``97-4`` from the shared data,
band thickened by 5 px, tau = 1e3, eps = 1e-7, offset 0.01; a synthetic shadow of the same size
when the data is absent), against a peer measured in the same run.

Prints, for the non-linear and the linear model: seconds per semi-implicit step (all 3 channels),
seconds for the authors' 11 steps (``T = 1e4``) and seconds to convergence with the thesis's rule
for real images ("relative change" 1e-3, computed as the authors' code does: the mean absolute
change ``sum |u^{k+1} - u^k| / (C H W)``). The peer is a direct numpy /
scipy port of the authors' step (pixel arrays, ``scipy.sparse.diags`` assembly, ``spsolve`` with
scipy's default COLAMD ordering and partial pivoting, like MATLAB's backslash), one step of 3
channels, checked to give our iterate. Beside them: the thesis's MATLAB times (Table 6.2, 1.25-27 s
to convergence for its smaller cases on a 2.1 GHz laptop) and the authors' code under Octave on this
kind of machine (shared/bench/osmosis-peers.md: 137.6 s non-linear, 126.9 s linear for 97-4).
Usage: ``python scripts/bench_osmosis.py [--quick] [--threads 1]``.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch
from benchkit import data_dir, parse_args

from torchsurf.osmosis import load_params, read_image, read_mask, remove_shadow, thicken

THESIS_TABLE_6_2 = "1.25-27.08 s non-linear, 3.98-105.55 s linear (3-30 iterations)"
OCTAVE_97_4 = {"nonlinear": 137.6, "linear": 126.9}


def shadow_case(quick: bool):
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
    """Time one model on the case and print the rows."""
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
    print(f"\n{params.model} semi-implicit ({C} channels per step)")
    print(f"    torchsurf one step (incl. set-up)  {t_one:8.2f} s   peer numpy/scipy step {t_peer:8.2f} s   "
          f"ratio {t_one / t_peer:.2f}x   max |ours - peer| {gap:.1e}")
    print(f"    torchsurf per step ({steps_fixed}-step run)   {t_fixed / steps_fixed:8.2f} s")
    print(f"    torchsurf {steps_fixed} steps (T = 1e4)      {t_fixed:8.2f} s   authors' code in Octave here (97-4): "
          f"{OCTAVE_97_4[params.model]} s")
    print(f"    torchsurf to convergence           {t_conv:8.2f} s   ({steps_conv} steps, mean abs change 1e-3)")


def main() -> None:
    args = parse_args(__doc__)
    name, f, band = shadow_case(args.quick)
    _, C, H, W = f.shape
    print(f"case {name}: {W} x {H} x {C}, band {int(band.sum())} px")
    for preset in ("shadow", "shadow-linear"):
        bench_model(f, band, load_params(preset))
    print(f"\nthesis Table 6.2 (MATLAB, 2.1 GHz laptop, its smaller cases): {THESIS_TABLE_6_2}")


if __name__ == "__main__":
    main()
