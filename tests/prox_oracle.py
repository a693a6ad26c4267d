"""The M-ADMM edge prox as it was before issue 21 (a sampled stationarity curve, ~50 samples
and three 8-step Newton polishes per edge), kept only as the oracle that
``tests/test_spectral_prox.py`` (and ``scripts/bench_plaplacian.py``) compare the library's prox
against, and the prox inputs of an M-ADMM run to compare them on."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torchsurf.ops import mesh_graph
from torchsurf.spectral import admm, laplacian_eigenpairs
from torchsurf.spectral.examples import three_lobes
from torchsurf.spectral.plaplacian import psi
from torchsurf.spectral.prox import edge_energy, edge_prox
from torchsurf.spectral.subspace import append_orthonormal
from torchsurf.structures import Meshes


def _energy(z1: Tensor, z2: Tensor, a: Tensor, b: Tensor, gamma: Tensor, p: Tensor, q: Tensor) -> Tensor:
    """``H_p(z) + gamma/2 |z - (a, b)|²`` elementwise."""
    return edge_energy(z1, z2, p, q) + 0.5 * gamma * ((z1 - a) ** 2 + (z2 - b) ** 2)


def _newton_polish(z1, z2, a, b, gamma, p, r, q, iters: int):
    """Damped Newton on ``grad E = 0`` in the cone ``z1 >= |z2|`` (Hessian shifted to positive
    definite where ``E`` is not convex); a step is kept only when it lowers ``E`` (full, half or
    quarter step). Returns ``z1``, ``z2`` and their energy ``E``."""
    E = _energy(z1, z2, a, b, gamma, p, q)
    for _ in range(iters):
        x = psi(z1, q) - psi(z2, q)
        px, pxx = p * psi(x, p), p * (p - 1) * x.abs() ** (p - 2)
        d1, d2 = r * z1.abs() ** (r - 1), r * z2.abs() ** (r - 1)
        s1, s2 = r * (r - 1) * psi(z1, r - 1), r * (r - 1) * psi(z2, r - 1)  # d/dz of r|z|^(r-1)
        g1, g2 = px * d1 + gamma * (z1 - a), -px * d2 + gamma * (z2 - b)
        h11 = pxx * d1 * d1 + px * s1 + gamma
        h22 = pxx * d2 * d2 - px * s2 + gamma
        h12 = -pxx * d1 * d2
        # shift an indefinite Hessian to positive definite (E is non-convex)
        low = 0.5 * (h11 + h22) - torch.sqrt(0.25 * (h11 - h22) ** 2 + h12 ** 2)
        shift = torch.where(low > 0, torch.zeros_like(low), gamma - low)
        h11, h22 = h11 + shift, h22 + shift
        det = h11 * h22 - h12 * h12
        ok = (det > 0) & torch.isfinite(det)
        safe = torch.where(ok, det, torch.ones_like(det))
        n1 = torch.where(ok, (h22 * g1 - h12 * g2) / safe, torch.zeros_like(g1))
        n2 = torch.where(ok, (h11 * g2 - h12 * g1) / safe, torch.zeros_like(g2))
        for scale in (1.0, 0.5, 0.25):
            c1, c2 = z1 - scale * n1, z2 - scale * n2
            Ec = _energy(c1, c2, a, b, gamma, p, q)
            better = torch.isfinite(Ec) & (Ec < E) & (c1 >= c2.abs())
            z1, z2, E = torch.where(better, c1, z1), torch.where(better, c2, z2), torch.where(better, Ec, E)
    return z1, z2, E


def _polar_lower(a: Tensor, nb: Tensor, r: Tensor, tau: Tensor) -> tuple[Tensor, Tensor]:
    """Lower branch of ``C_p`` (``z2 = -w <= 0``) in polar form ``z = rho (cos t, -sin t)``,
    ``rho = (s^(r-1) A - c^(r-1) |B|) / (s^(r-1) c - c^(r-1) s)``, sampled over its angle range
    from ``atan(|B|/A)`` (at ``v``) to ``atan((|B|/A)^(1/(r-1)))`` (at the origin). At ``r = 2``
    the range is empty: the branch is the segment ``[0, v]``, sampled by the caller."""
    ratio = (nb / a.clamp_min(1e-300)).clamp(0, 1)
    t0, t1 = torch.atan(ratio), torch.atan(ratio ** (1 / (r - 1)))
    th = t0[:, None] + tau[None, :] * (t1 - t0)[:, None]
    cs, sn, rr = torch.cos(th), torch.sin(th), r[:, None]
    sp, cp = sn ** (rr - 1), cs ** (rr - 1)
    rho = (sp * a[:, None] - cp * nb[:, None]) / (sp * cs - cp * sn)
    return rho * cs, -rho * sn


#: edges per pass of :func:`edge_prox`: its candidate tensors hold ~100 samples per edge, so a
#: pass over 120k edges thrashes the cache (5.5 s against 1.3 s in passes of 8192 edges)
OLD_CHUNK = 8192


def old_edge_prox(v1: Tensor, v2: Tensor, gamma: Tensor, p: Tensor, z0: tuple[Tensor, Tensor] | None = None,
              n_angles: int = 8, newton_steps: int = 8) -> tuple[Tensor, Tensor]:
    """Per-edge ``argmin_z H_p(z) + gamma/2 |z - v|²`` (4.73), all inputs ``(M,)`` (``p`` in (1, 2]),
    in passes of :data:`OLD_CHUNK` edges (the edges are independent); see :func:`_edge_prox`."""
    p = p.to(v1).expand_as(v1)
    gamma = gamma.to(v1).expand_as(v1)
    parts = [_edge_prox(v1[k:k + OLD_CHUNK], v2[k:k + OLD_CHUNK], gamma[k:k + OLD_CHUNK], p[k:k + OLD_CHUNK],
                        None if z0 is None else (z0[0][k:k + OLD_CHUNK], z0[1][k:k + OLD_CHUNK]), n_angles,
                        newton_steps) for k in range(0, v1.shape[0], OLD_CHUNK)]
    return torch.cat([a for a, _ in parts]), torch.cat([b for _, b in parts])


def _edge_prox(v1: Tensor, v2: Tensor, gamma: Tensor, p: Tensor, z0: tuple[Tensor, Tensor] | None,
               n_angles: int, newton_steps: int) -> tuple[Tensor, Tensor]:
    """One pass of :func:`edge_prox` (``p``, ``gamma`` expanded to ``(M,)``).

    ``p = 2``: closed form ``z = v - (2 delta / gamma) (1, -1)``, ``delta = gamma (v1 - v2) / (gamma + 4)``.
    Otherwise (spec §4.5): map ``v`` into the cone ``A >= |B|`` by the symmetries of ``H_p``,
    sample the stationarity curve ``C_p`` by explicit families -- the upper branch (``z2 >= 0``)
    ``rho(theta)`` at uniform angles and at angles clustering at both ends and at ``|z2| = |B|``, the lower branch
    (``z2 <= 0``) in polar form over its angle range and the segment ``[0, v]`` -- plus ``v``,
    the bisector foot ``m (1, 1)`` and the warm start ``z0`` (a previous solution), polish the
    lowest sample of each family (the upper branch, the lower branch, the rest) by damped Newton,
    keep the lowest and map back. The energy along the curve is multimodal with narrow basins, so
    the lowest sample alone often lies in the wrong one: over 10^5 random ``v`` (|v| 0.01-2) and
    ``gamma`` in {0.5, 5, 50, 160} against 48 angles, polishing it alone missed the minimiser for
    38 / 35 / 236 at p = 1.2 / 1.5 / 1.8 (up to 2 % above it, 16 angles); polishing one per family
    misses 31 / 7 / 0 with 8 angles in the same time (each within 4e-2). Checked against multi-start
    Nelder-Mead for p in {1.2, 1.5, 1.7, 1.8, 1.95} (excess energy <= 1e-14 relative); for p close
    to 1 (1.05) and |v| > 1 the sampling can miss the minimiser.
    """
    lin = (p == 2)
    d = gamma * (v1 - v2) / (gamma + 4)
    lin1, lin2 = v1 - 2 * d / gamma, v2 + 2 * d / gamma
    if bool(lin.all()):
        return lin1, lin2
    # symmetry reduction (4.75): the map is an involution, applied again to the solution
    swap = v2.abs() > v1.abs()
    neg = torch.where(swap, v2, v1) < 0

    def to_cone(x1, x2):
        y1, y2 = torch.where(swap, x2, x1), torch.where(swap, x1, x2)
        return torch.where(neg, -y1, y1), torch.where(neg, -y2, y2)

    a, b = to_cone(v1, v2)
    pc = torch.where(lin, torch.full_like(p, 1.5), p)  # p = 2 entries take the closed form below
    r, q = 1 / (pc - 1), pc / (pc - 1)
    col = (a[:, None], b[:, None], gamma[:, None], pc[:, None], q[:, None])
    like = {"dtype": a.dtype, "device": a.device}
    tau = torch.cat([torch.linspace(0.05, 1, n_angles // 2, **like), torch.logspace(-10, -1.5, n_angles // 2, **like)])
    ends = math.pi / 4 * torch.logspace(-9, -0.5, n_angles // 2, **like)
    th = torch.cat([torch.linspace(1e-6, math.pi / 4, n_angles, **like), ends, math.pi / 4 - ends]).expand(a.shape[0], -1)
    th = torch.cat([th, torch.atan2(b.abs()[:, None], tau * a[:, None]).clamp_min(1e-12)], 1)
    cs, sn, rr = torch.cos(th), torch.sin(th), r[:, None]
    sp, cp = sn ** (rr - 1), cs ** (rr - 1)
    rho = (sp * a[:, None] + cp * b[:, None]) / (cp * sn + sp * cs)
    u1, u2 = rho * cs, rho * sn
    lower = (b < 0)[:, None]
    l1, l2 = _polar_lower(a, b.clamp_max(0).abs(), r, torch.cat([tau, 1 - tau]))
    lam = torch.linspace(0, 1, n_angles, **like)
    s1, s2 = lam * a[:, None], lam * b[:, None]
    m = 0.5 * (a + b)[:, None]
    yes = torch.ones_like(s1, dtype=torch.bool)
    families = [(u1, u2, rho >= 0), (l1, l2, lower & (l1 >= 0) & (l1 <= a[:, None]) & (l2 <= 0)),
                (s1, s2, yes), (m, m, yes[:, :1])]
    if z0 is not None:
        families.append((*(w[:, None] for w in to_cone(*z0)), yes[:, :1]))
    z1s, z2s, valid = (torch.cat(parts, 1) for parts in zip(*families))
    group = torch.cat([torch.full((f[0].shape[1],), min(k, 2), device=a.device) for k, f in enumerate(families)])
    Es = torch.where(valid, _energy(z1s, z2s, *col), torch.full_like(z1s, float("inf"))).nan_to_num(float("inf"))
    polished = []
    for k in range(3):  # the upper branch, the lower branch, the rest: polish the lowest sample of each
        best = torch.where(group == k, Es, float("inf")).argmin(1, keepdim=True)
        c1, c2, Ec = _newton_polish(z1s.gather(1, best)[:, 0], z2s.gather(1, best)[:, 0], a, b, gamma, pc, r, q,
                                    newton_steps)
        polished.append((c1, c2, Ec.nan_to_num(float("inf"))))
    z1, z2, E = polished[0]
    for c1, c2, Ec in polished[1:]:
        keep = Ec < E
        z1, z2, E = torch.where(keep, c1, z1), torch.where(keep, c2, z2), torch.where(keep, Ec, E)
    z1, z2 = to_cone(z1, z2)
    return torch.where(lin, lin1, z1), torch.where(lin, lin2, z2)


def admm_prox_inputs(level: int, iterations: tuple[int, ...]) -> tuple[int, list]:
    """The vertex count of ``three_lobes(level)`` and the prox inputs ``(v1, v2, gamma, p, z0)`` of
    the given M-ADMM iterations (1-based) on it: p = 1.2 from psi_p of the p = 2 f2, residual
    balancing, the library's prox."""
    v, f, _ = three_lobes(level)
    g = mesh_graph(Meshes([v], [f]), "cotan")
    f2 = laplacian_eigenpairs(g, 2)[1][:, 1]
    ones = torch.ones(g.n_verts, dtype=torch.float64)
    basis = append_orthonormal(ones[:, None][:, :0], ones, g.vertex_batch, 1)
    seen = []

    def record(*a, **kw):
        seen.append(a)
        return edge_prox(*a, **kw)

    admm.edge_prox = record
    try:
        scheme = admm.ADMMScheme(g, torch.tensor([1.2], dtype=torch.float64), basis, psi(f2, 1.2),
                                 residual_balancing=True)
        state = scheme.init()
        for _ in range(max(iterations)):
            state = scheme.step(state, None)
    finally:
        admm.edge_prox = edge_prox
    return g.n_verts, [seen[i - 1] for i in iterations]
