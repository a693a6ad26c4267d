"""The two non-trivial sub-steps of M-ADMM (spec §4.4-§4.5): the projection onto the q-sphere
(thesis Algorithm 3, "Sq-GPM") and the per-edge 2-D proximal map of
``H_p(z) = |psi_p^{-1}(z_1) - psi_p^{-1}(z_2)|^p``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..loop import item_sum
from .plaplacian import psi


def project_q_sphere(c: Tensor, q: Tensor, owner: Tensor, n_items: int, y0: Tensor | None = None,
                     alpha: float = 1.0, tol: float = 1e-12, max_iter: int = 100) -> Tensor:
    """``(N,)`` a nearest point of ``c`` on ``S_q = {||y||_q = 1}`` per item (Algorithm 3, Sq-GPM).

    Projected gradient on ``S_q`` from ``y0`` (a warm start, e.g. the previous ADMM ``g1``;
    default ``c / ||c||_q``): ``d`` is the tangent part of ``y - c`` (normal ``psi_q(y)``; the
    thesis writes ``psi_p``, spec §2.5), ``y <- (y - alpha d) / ||y - alpha d||_q``. A step that
    does not bring ``y`` closer to ``c`` is refused and halves that item's ``alpha`` (the fixed
    step ``alpha = 1`` cycles when ``c`` lies far from the sphere); stops when every item's
    accepted relative change is ``< tol``. ``q = 2`` is the closed form ``c / ||c||_2``.

    Args:
        c: ``(N,)`` packed points; q: ``(n_items,)`` exponents ``>= 2``; owner: ``(N,)`` item map.
    """
    qv = q[owner]

    def normalise(y):
        return y / (item_sum(y.abs() ** qv, owner, n_items) ** (1 / q))[owner]

    curved = q != 2
    y = normalise(c) if y0 is None or not bool(curved.any()) else torch.where(curved[owner], normalise(y0), normalise(c))
    if not bool(curved.any()):
        return y
    step = torch.full_like(q, alpha)
    dist = item_sum((y - c) ** 2, owner, n_items)
    done = ~curved
    for _ in range(max_iter):
        gam = y - c
        nu = psi(y, qv)
        d = gam - nu * (item_sum(nu * gam, owner, n_items) / item_sum(nu * nu, owner, n_items))[owner]
        trial = normalise(y - step[owner] * d)
        new_dist = item_sum((trial - c) ** 2, owner, n_items)
        ok = (new_dist <= dist) & ~done
        change = item_sum((trial - y) ** 2, owner, n_items).sqrt() / item_sum(y * y, owner, n_items).sqrt()
        y = torch.where(ok[owner], trial, y)
        dist = torch.where(ok, new_dist, dist)
        done = done | (ok & (change < tol))
        step = torch.where(ok | done, step, step / 2)
        if bool(done.all()):
            break
    return y


def edge_energy(z1: Tensor, z2: Tensor, p: Tensor, q: Tensor) -> Tensor:
    """``H_p(z) = |psi_q(z1) - psi_q(z2)|^p`` elementwise (``q = p / (p - 1)``)."""
    return (psi(z1, q) - psi(z2, q)).abs() ** p


def _cone_newton(z1: Tensor, z2: Tensor, a: Tensor, b: Tensor, gamma: Tensor, p: float, r: float):
    """``E(z) = H_p(z) + gamma/2 |z - (a, b)|²`` and its Newton step ``(n1, n2)`` at ``z`` in the cone
    ``z1 >= |z2|`` (the Hessian shifted to positive definite where ``E`` is not convex; 0 where it is
    not finite). Powers as exponentials of shared logarithms: a ``pow`` costs about five ``exp``."""
    l1, l2 = torch.log(z1), torch.log(z2.abs())
    z1r, d2 = torch.exp(r * l1), r * torch.exp((r - 1) * l2)  # z1^r, r |z2|^(r-1)
    d1 = r * z1r / z1
    sg = torch.sign(z2)
    x = (z1r - sg * torch.exp(r * l2)).clamp_min(0)  # psi_r(z1) - psi_r(z2) >= 0 in the cone
    lx = torch.log(x)
    px = p * torch.exp((p - 1) * lx)  # H' = p x^(p-1)
    energy = x * px / p + 0.5 * gamma * ((z1 - a).square() + (z2 - b).square())
    pxx = (p - 1) * px / x
    g1, g2 = px * d1 + gamma * (z1 - a), gamma * (z2 - b) - px * d2
    h11 = pxx * d1 * d1 + px * (r - 1) * d1 / z1 + gamma
    h22 = pxx * d2 * d2 - px * (r * (r - 1)) * sg * torch.exp((r - 2) * l2) + gamma
    h12 = -pxx * d1 * d2
    low = 0.5 * (h11 + h22) - torch.sqrt(0.25 * (h11 - h22).square() + h12 * h12)
    shift = (gamma - low).clamp_min(0) * (low <= 0)
    h11, h22 = h11 + shift, h22 + shift
    det = h11 * h22 - h12 * h12
    n1, n2 = (h22 * g1 - h12 * g2) / det, (h11 * g2 - h12 * g1) / det
    bad = ~(torch.isfinite(n1) & torch.isfinite(n2))
    return energy.nan_to_num(float("inf")), n1.masked_fill(bad, 0), n2.masked_fill(bad, 0)


def _polish(z1: Tensor, z2: Tensor, a: Tensor, b: Tensor, gamma: Tensor, p: float, r: float, steps: int):
    """Damped Newton from ``z`` in the cone, all ``(n,)``: each step evaluates one trial ``z - h n``,
    kept when it lowers ``E`` and stays in the cone (then ``h = 1``), otherwise ``h`` halves. A point
    leaves the iteration once its Newton step is below ``1e-8 z1`` (or ``h`` below ``2^-30``), so
    the steps cost what the unconverged points need. Returns ``z1``, ``z2`` and ``E``."""
    energy, n1, n2 = _cone_newton(z1, z2, a, b, gamma, p, r)
    out = [z1.clone(), z2.clone(), energy.clone()]
    idx = torch.arange(z1.shape[0], device=z1.device)
    h = torch.ones_like(z1)
    for _ in range(steps):
        c1, c2 = z1 - h * n1, z2 - h * n2
        ec, m1, m2 = _cone_newton(c1, c2, a, b, gamma, p, r)
        ok = (ec < energy) & (c1 >= c2.abs())
        z1, z2, energy = torch.where(ok, c1, z1), torch.where(ok, c2, z2), torch.where(ok, ec, energy)
        n1, n2 = torch.where(ok, m1, n1), torch.where(ok, m2, n2)
        h = torch.where(ok, 1.0, 0.5 * h)
        done = (n1.abs() + n2.abs() <= 1e-8 * z1) | (h < 2.0 ** -30)
        for o, x in zip(out, (z1, z2, energy)):
            o[idx] = x
        if bool(done.all()):
            break
        if 2 * int(done.sum()) >= done.shape[0]:  # compact once half has left
            keep = ~done
            z1, z2, energy, n1, n2, h, a, b, gamma, idx = (x[keep] for x in (z1, z2, energy, n1, n2, h, a, b,
                                                                             gamma, idx))
    return tuple(out)


def curve_samples(n: int, p: float, like: dict) -> tuple[Tensor, Tensor, Tensor]:
    """Ratios ``s = z2 / z1`` in ``(-1, 1]`` sampling the stationarity curve (see :func:`edge_prox`),
    ``n`` uniform on each side and ``n / 2`` clustering at 0 and at ``|s| = 1`` (where the
    curve's basins are narrow), with ``S = |s|^(r-1)`` and ``C = |1 - psi_{r+1}(s)|^p``."""
    r = 1 / (p - 1)
    ends = torch.logspace(-12, -0.5, n // 2, **like)
    pos = torch.cat([torch.linspace(0, 1, n + 1, **like)[1:], ends, 1 - ends])
    s = torch.cat([-pos[pos < 1], pos])
    return s, s.abs() ** (r - 1), (1 - torch.sign(s) * s.abs() ** r).abs() ** p


#: edges per pass of :func:`edge_prox`'s curve sampling: ~30 values per edge, kept cache-sized
PROX_CHUNK = 4096


def edge_prox(v1: Tensor, v2: Tensor, gamma: Tensor, p: Tensor, z0: tuple[Tensor, Tensor] | None = None,
              samples: int = 8, newton_steps: int = 12) -> tuple[Tensor, Tensor]:
    """Per-edge ``argmin_z H_p(z) + gamma/2 |z - v|²`` (4.73), all inputs ``(M,)`` (``p`` in (1, 2]).

    ``p = 2``: closed form ``z = v - (2 delta / gamma) (1, -1)``, ``delta = gamma (v1 - v2) / (gamma + 4)``.
    Otherwise (spec §4.5): map ``v`` into the cone ``a >= |b|`` by the symmetries of ``H_p`` (the
    minimiser then lies in the cone ``z1 >= |z2|``: the reflections that map it there lower the
    energy). With ``r = 1/(p-1)`` the two stationarity equations are ``z1 + k z1^(r-1) = a`` and
    ``z2 - k |z2|^(r-1) = b`` for one ``k >= 0``; eliminating ``k`` with ``s = z2 / z1`` gives the
    stationarity curve ``z1(s) = (b + a |s|^(r-1)) / (s + |s|^(r-1))``, ``z2 = s z1``, on which
    ``H_p = C(s) z1^q`` with ``C(s) = |1 - psi_{r+1}(s)|^p`` (``q = p/(p-1)``). The minimiser is the
    lowest point of that curve: sample it at fixed ratios (:func:`curve_samples`, whose powers are
    shared by all edges of one ``p``: one power per sample and edge), then polish by damped Newton
    the lowest sample and the warm start ``z0`` (a previous solution, folded into the cone), or
    without one ``v`` itself (the basin at ``v`` is too narrow in ``s`` for a fixed sampling), and
    keep the lower. Edges of each ``p`` are solved together (the sampling in passes of
    :data:`PROX_CHUNK`, the polish in one: most points leave it after a few steps, and a pass's
    last steps on a handful of points would cost their op overhead once per pass).
    ``samples`` sets the sampling (:func:`curve_samples`), ``newton_steps`` the polish's steps.
    """
    p = p.to(v1).expand_as(v1)
    gamma = gamma.to(v1).expand_as(v1)
    d = gamma * (v1 - v2) / (gamma + 4)
    z1, z2 = v1 - 2 * d / gamma, v2 + 2 * d / gamma
    for pv in p.unique().tolist():
        if pv == 2:
            continue
        idx = torch.nonzero(p == pv).flatten()
        w = None if z0 is None else (z0[0][idx], z0[1][idx])
        c1, c2 = _cone_prox(v1[idx], v2[idx], gamma[idx], pv, w, samples, newton_steps)
        z1, z2 = z1.index_copy(0, idx, c1), z2.index_copy(0, idx, c2)
    return z1, z2


def _fold(x1: Tensor, x2: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(x1, x2)`` mapped into the cone ``y1 >= |y2|`` by a swap and a sign; returns ``y1, y2``
    and the swap and sign masks (the map is an involution)."""
    swap = x2.abs() > x1.abs()
    y1, y2 = torch.where(swap, x2, x1), torch.where(swap, x1, x2)
    neg = y1 < 0
    return torch.where(neg, -y1, y1), torch.where(neg, -y2, y2), swap, neg


def _lowest_sample(a: Tensor, b: Tensor, gamma: Tensor, p: float, samples: int) -> tuple[Tensor, Tensor]:
    """The lowest of the curve samples (:func:`curve_samples`) per edge, ``z1, z2`` ``(M,)``, in
    passes of :data:`PROX_CHUNK` edges."""
    q = p / (p - 1)
    s, S, C = curve_samples(samples, p, {"dtype": a.dtype, "device": a.device})
    out1, out2 = torch.empty_like(a), torch.empty_like(a)
    for k in range(0, a.shape[0], PROX_CHUNK):
        A, B, G = (x[k:k + PROX_CHUNK, None] for x in (a, b, gamma))
        z1 = (B + A * S) / (s + S)
        energy = C * torch.exp(q * torch.log(z1)) + 0.5 * G * ((z1 - A).square() + (s * z1 - B).square())
        best = energy.nan_to_num(float("inf")).argmin(1, keepdim=True)
        out1[k:k + PROX_CHUNK] = z1.gather(1, best)[:, 0]
        out2[k:k + PROX_CHUNK] = s[best[:, 0]] * out1[k:k + PROX_CHUNK]
    return out1, out2


def _cone_prox(v1: Tensor, v2: Tensor, gamma: Tensor, p: float, z0: tuple[Tensor, Tensor] | None,
               samples: int, newton_steps: int) -> tuple[Tensor, Tensor]:
    """:func:`edge_prox` for edges of one exponent ``p < 2``."""
    a, b, swap, neg = _fold(v1, v2)
    y1, y2 = _lowest_sample(a, b, gamma, p, samples)
    w1, w2 = (a, b) if z0 is None else _fold(*z0)[:2]
    m = a.shape[0]
    wide = [x.repeat(2) for x in (a, b, gamma)]
    y1, y2, energy = (x.reshape(2, m) for x in _polish(torch.cat([y1, w1]), torch.cat([y2, w2]), *wide, p,
                                                       1 / (p - 1), newton_steps))
    pick = energy[1] < energy[0]
    y1, y2 = torch.where(pick, y1[1], y1[0]), torch.where(pick, y2[1], y2[0])
    y1, y2 = torch.where(neg, -y1, y1), torch.where(neg, -y2, y2)  # undo the fold
    return torch.where(swap, y2, y1), torch.where(swap, y1, y2)
