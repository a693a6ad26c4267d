"""The non-local graph osmosis operator approaches the local one as the kernel shrinks (thesis
§5.4, Props. 5.4.1-5.4.2; Conjecture 5.4.1 is about the solutions and stays a conjecture).

On a fine grid graph of spacing ``h = eps / 5`` (the support ``3 eps`` holds 15 grid steps), the
graph of the rescaled kernel (:func:`torchsurf.osmosis.nonlocal_graph`, weights
``h² W_eps²``) with the canonical drift of ``v`` is applied to a smooth ``u`` and compared, at the
nodes of the inner box ``[0.4, 0.6]²`` (whose whole support lies in the graph), with the local
operator ``Δu - div(u ∇ log v)`` evaluated by autograd. The printed order is
``log2(err(2 eps) / err(eps))``; Taylor expansion predicts 2.

Usage: ``python scripts/osmosis_nonlocal_limit.py [--eps 0.16 0.08 0.04 0.02]``
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from torchsurf.osmosis import GraphOsmosis, graph_theta, nonlocal_graph

SUPPORT, STEPS_PER_EPS, INNER = 3.0, 5, (0.4, 0.6)


def u_fn(x):
    return 1.0 + 0.3 * torch.sin(2 * math.pi * x[..., 0]) * torch.cos(math.pi * x[..., 1])


def v_fn(x):
    return 2.0 + torch.cos(1.5 * math.pi * x[..., 0] + 0.3) * torch.sin(math.pi * x[..., 1] + 0.2)


def local_operator(x: torch.Tensor) -> torch.Tensor:
    """``Δu - div(u ∇ log v)`` at points ``x (T, 2)`` by autograd (torch.func)."""
    from torch.func import hessian, jacrev, vmap

    lap = vmap(lambda p: torch.trace(hessian(u_fn)(p)))(x)
    flux = lambda p: u_fn(p) * jacrev(lambda q: torch.log(v_fn(q)))(p)
    div = vmap(lambda p: torch.trace(jacrev(flux)(p)))(x)
    return lap - div


def error_at(eps: float) -> tuple[float, int, int, float]:
    h = eps / STEPS_PER_EPS
    lo, hi = INNER[0] - SUPPORT * eps - h, INNER[1] + SUPPORT * eps + h
    ticks = torch.arange(lo, hi + h / 2, h, dtype=torch.float64)
    x = torch.stack(torch.meshgrid(ticks, ticks, indexing="ij"), -1).reshape(-1, 2)
    t0 = time.perf_counter()
    graph = nonlocal_graph(x, eps, h ** 2, support=SUPPORT)
    v, u = v_fn(x)[:, None], u_fn(x)[:, None]
    Au = GraphOsmosis(graph, graph_theta(graph, v), 1).apply(u)[:, 0]
    seconds = time.perf_counter() - t0
    inner = ((x >= INNER[0] - 1e-12) & (x <= INNER[1] + 1e-12)).all(1)
    err = (Au[inner] - local_operator(x[inner])).abs().max()
    return float(err), x.shape[0], graph.edges.shape[0], seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--eps", type=float, nargs="+", default=[0.16, 0.08, 0.04, 0.02])
    args = ap.parse_args()
    print(f"{'eps':>7} {'h':>8} {'nodes':>7} {'edges':>9} {'max |A_eps u - L u|':>20} {'order':>6} {'s':>5}")
    prev = None
    for eps in args.eps:
        err, n, m, s = error_at(eps)
        order = "" if prev is None else f"{math.log(prev[1] / err) / math.log(prev[0] / eps):6.2f}"
        print(f"{eps:7.3f} {eps / STEPS_PER_EPS:8.4f} {n:7d} {m:9d} {err:20.3e} {order:>6} {s:5.1f}")
        prev = (eps, err)


if __name__ == "__main__":
    main()
