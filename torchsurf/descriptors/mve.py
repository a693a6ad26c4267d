"""Mean value encoding (Kraevoy & Sheffer; thesis (1.34)-(1.39), spec ch. 3 §2.3-§2.4, §6.3).

Per interior vertex ``i`` with ring ``v_j`` (counter-clockwise, ``j = 1..d_i``):

* ``n_i``: the ring normal (1.34), from the neighbours only; ``N_i = I - n_i n_i^T``;
* ``w_ij``: mean-value weights of ``v'_i`` in the ring projected on the plane through the ring
  centroid ``l_i`` normal to ``n_i`` (signed angles, §2.4);
* ``b_ij = <v_i - v_j, n_i> / |N_i (v_i - v_j)|``: the cotangent of the angle between the edge
  and the normal, so ``b_ij |v'_i - v'_j| = <v_i - v_j, n_i>``.

The decoder (1.38) ``F_i(V) = u_i + (sum_j w_ij b_ij |N_i (u_i - v_j)|) n_i``,
``u_i = sum_k w_ik v_k``, recomputes ``n_i`` from the current ring and does not depend on
``v_i``; ``F(V_S) = V_S`` exactly, and ``F(sRV + t) = sR F(V) + t`` for fixed ``(w, b)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..errors import InputError, format_indices
from ..linalg.pattern import SparsityPattern
from ..ops.assembly import Pattern, entry_pattern
from ..ops.geometry import _safe_norm, _safe_sqrt, gather_rows
from ..structures.meshes import Meshes, check_meshes
from .rings import (
    PaddedRings,
    closed_ring_vertices,
    padded_rings,
    ring_normal,
    ring_normal_parts,
)
from .weights import projected_mean_value_weights, row_normalize

JACOBIANS = ("frozen_normal", "exact", "block_diagonal")


@dataclass(frozen=True)
class MeanValueEncoding:
    """The MVE of a packed batch: half-edge data ``(w, b)`` on the rings of interior vertices.

    Attributes:
        interior: (V,) bool, encoded vertices (closed manifold rings). The others have no
            descriptor: decoders copy them and decodes need them fixed.
        rings: :class:`~torchsurf.descriptors.rings.PaddedRings` of the ``n`` interior
            vertices (``rings.center``), ``K`` = largest valence.
        weights: (n, K) ``w_ij`` (rows sum to one), zero on padding.
        cotangents: (n, K) ``b_ij``, zero on padding.
        normals: (V, 3) source ring normals ``n_i`` (zero on non-interior rows).
        delta: (V, 3) ``delta_M = <v_i - l_i, n_i> n_i = v_i - v'_i`` (1.37), zero off the interior.
        fallback: (V,) bool, interior rows whose signed weights summed to (almost) zero and
            were made uniform (decode exactness is lost on them).
    """

    interior: torch.Tensor
    rings: PaddedRings
    weights: torch.Tensor
    cotangents: torch.Tensor
    normals: torch.Tensor
    delta: torch.Tensor
    fallback: torch.Tensor
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_verts(self) -> int:
        return self.interior.shape[0]


def mean_value_encoding(meshes: Meshes) -> MeanValueEncoding:
    """Encode the vertices of ``meshes`` by MVE (computed once on the source, then frozen).

    Raises:
        InputError: a mesh of the batch has no interior vertex (e.g. a boundary-only strip), or
            an interior ring has zero vector area (its normal (1.34) is undefined).
    """
    check_meshes(meshes, "mean_value_encoding")
    topo, v = meshes.topology, meshes.verts_packed()
    interior = closed_ring_vertices(topo)
    per_mesh = torch.zeros(len(meshes), dtype=torch.long, device=v.device).index_add_(
        0, meshes.vertex_batch, interior.long())
    if bool((per_mesh == 0).any()):
        bad = torch.nonzero(per_mesh == 0).reshape(-1).tolist()
        raise InputError(f"mean_value_encoding: mesh(es) {format_indices(bad)} have no interior vertex (every "
                         "vertex is on the boundary or non-manifold), so there is nothing to encode")
    center = torch.nonzero(interior).reshape(-1)
    rings = padded_rings(topo, center)
    ring = gather_rows(v, rings.neighbor)
    centroid, n = ring_normal(ring, rings.mask, rings.nxt)
    flat = _safe_norm(n) == 0
    if bool(flat.any()):
        raise InputError(f"mean_value_encoding: the rings of vertices {format_indices(center[flat].tolist())} "
                         "have zero vector area, so their MVE normal (1.34) is undefined")
    normals = torch.zeros_like(v).index_copy(0, center, n)
    w, fallback = row_normalize(projected_mean_value_weights(v, topo, normals), topo, signed=True)
    mask = rings.mask.to(v.dtype)
    weights = w[rings.slot] * mask
    d = v[center][:, None, :] - ring
    height = (d * n[:, None, :]).sum(-1)
    planar = _safe_norm(d - height[..., None] * n[:, None, :]).clamp(min=torch.finfo(v.dtype).tiny)
    cotangents = height / planar * mask
    offset = ((v[center] - centroid) * n).sum(-1, keepdim=True) * n
    delta = torch.zeros_like(v).index_copy(0, center, offset)
    return MeanValueEncoding(interior, rings, weights, cotangents, normals, delta, fallback & interior)


def _check_verts(verts: torch.Tensor, enc: MeanValueEncoding, where: str) -> None:
    if not isinstance(enc, MeanValueEncoding):
        raise InputError(f"{where} takes a MeanValueEncoding, got {type(enc).__name__}")
    if not isinstance(verts, torch.Tensor) or verts.shape != (enc.n_verts, 3):
        raise InputError(f"{where}: verts must have shape ({enc.n_verts}, 3) like the encoded batch, got "
                         f"{tuple(verts.shape) if isinstance(verts, torch.Tensor) else type(verts).__name__}")
    if verts.dtype != enc.weights.dtype or verts.device != enc.weights.device:
        raise InputError(f"{where}: verts are {verts.dtype} on {verts.device}, the encoding "
                         f"{enc.weights.dtype} on {enc.weights.device}")


def _tangential_edges(ring: torch.Tensor, w: torch.Tensor, n: torch.Tensor):
    """``u_i = sum_k w_ik v_k`` (3 tensors (...,)), ``e_ij = N_i (u_i - v_j)`` (3 tensors
    (..., K)) and the heights ``<u_i - v_j, n_i>`` (..., K) of padded rings, per coordinate (see
    :func:`~torchsurf.descriptors.rings.ring_normal`)."""
    x, y, z = ring.unbind(-1)
    nx, ny, nz = (c[..., None] for c in n.unbind(-1))
    u = [(w * c).sum(-1) for c in (x, y, z)]
    ex, ey, ez = u[0][..., None] - x, u[1][..., None] - y, u[2][..., None] - z
    height = ex * nx + ey * ny + ez * nz
    return u, (ex - height * nx, ey - height * ny, ez - height * nz), height


@dataclass(frozen=True)
class RingTerms:
    """What one decoder pass computed per ring: the normals ``n_i`` (n, 3), the tangential
    edges ``e_ij = N_i (u_i - v_j)`` (3 tensors (n, K)), the heights ``h_ij = <u_i - v_j, n_i>``
    (n, K), the offsets ``s_i = sum_j w_ij b_ij |e_ij|`` (n,) and the lengths ``|m_i|`` (n,) of
    the unnormalised normals (1.34). The frozen-normal Jacobian and :func:`mve_residual_vjp`
    reuse them."""

    normals: torch.Tensor
    edges: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
    heights: torch.Tensor
    offsets: torch.Tensor
    areas: torch.Tensor

    def detach(self) -> RingTerms:
        return RingTerms(self.normals.detach(), tuple(c.detach() for c in self.edges), self.heights.detach(),
                         self.offsets.detach(), self.areas.detach())


def _decode_parts(ring: torch.Tensor, ring_for_normal: torch.Tensor, w: torch.Tensor, b: torch.Tensor,
                  mask: torch.Tensor, nxt: torch.Tensor) -> tuple[torch.Tensor, RingTerms]:
    """:func:`ring_decode` with the :class:`RingTerms` of its rings."""
    _, n, area = ring_normal_parts(ring_for_normal, mask, nxt)
    u, e, h = _tangential_edges(ring, w, n)
    s = (w * b * _safe_sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])).sum(-1)
    return torch.stack(u, -1) + s[..., None] * n, RingTerms(n, e, h, s, area)


def ring_decode(ring: torch.Tensor, ring_for_normal: torch.Tensor, w: torch.Tensor, b: torch.Tensor,
                mask: torch.Tensor, nxt: torch.Tensor) -> torch.Tensor:
    """``F_i`` (1.38) of padded rings over any leading dims: ring (..., K, 3) -> (..., 3).

    The normal comes from ``ring_for_normal`` (pass ``ring`` twice; a separate argument lets
    autograd hold the normal constant, the thesis' frozen-normal Jacobian).
    """
    return _decode_parts(ring, ring_for_normal, w, b, mask, nxt)[0]


def mve_decoder(verts: torch.Tensor, enc: MeanValueEncoding) -> torch.Tensor:
    """(V, 3) ``F(V; w, b)`` on interior rows, a copy of ``verts`` elsewhere; differentiable.

    Args:
        verts: (V, 3) positions of the encoded batch's vertices (any, e.g. a decode iterate).
    """
    _check_verts(verts, enc, "mve_decoder")
    return _decoder_pass(verts, enc)[0]


def _decoder_pass(verts: torch.Tensor, enc: MeanValueEncoding) -> tuple[torch.Tensor, RingTerms]:
    """``F(V)`` (V, 3) with the :class:`RingTerms` of its rings."""
    r = enc.rings
    ring = gather_rows(verts, r.neighbor)
    F, terms = _decode_parts(ring, ring, enc.weights, enc.cotangents, r.mask, r.nxt)
    return verts.index_copy(0, r.center, F), terms


def mve_residual(verts: torch.Tensor, enc: MeanValueEncoding) -> torch.Tensor:
    """(V, 3) ``r = V - F(V)`` (3.20); exactly zero on non-interior rows; differentiable."""
    return verts - mve_decoder(verts, enc)


def mve_residual_terms(verts: torch.Tensor, enc: MeanValueEncoding) -> tuple[torch.Tensor, RingTerms]:
    """:func:`mve_residual` (differentiable) and its :class:`RingTerms` (detached), from one
    pass over the rings (:func:`frozen_normal_blocks` and :func:`mve_residual_vjp` then skip
    recomputing them)."""
    _check_verts(verts, enc, "mve_residual_terms")
    F, terms = _decoder_pass(verts, enc)
    return verts - F, terms.detach()


def frozen_normal_blocks(terms: RingTerms, enc: MeanValueEncoding, out: torch.Tensor | None = None) -> torch.Tensor:
    """(n, K, 3, 3) frozen-normal blocks of :func:`mve_ring_jacobian` from a pass's terms,
    written into ``out`` when given (any (n, K, 3, 3) view, e.g. of a flat value buffer)."""
    w, b, e = enc.weights, enc.cotangents, terms.edges
    length = _safe_sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    inverse = torch.where(length > 0, 1 / length.clamp(min=torch.finfo(length.dtype).tiny), 0.0)
    e_hat = [c * inverse for c in e]
    q = [b * c - (w * b * c).sum(-1, keepdim=True) for c in e_hat]  # b_ij ê_ij - g_i
    normal = terms.normals.unbind(-1)
    out = w.new_empty(w.shape + (3, 3)) if out is None else out
    for a in range(3):
        for c in range(3):
            block = normal[a][:, None] * q[c]
            torch.mul(w, block - 1 if a == c else block, out=out[..., a, c])
    return out


def mve_residual_vjp(verts: torch.Tensor, enc: MeanValueEncoding, terms: RingTerms,
                     cotangent: torch.Tensor) -> torch.Tensor:
    """(V, 3) ``(d r / d V)^T c`` of :func:`mve_residual` at ``verts`` for a cotangent ``c``
    (V, 3): the exact product, with the derivative of the ring normals that the frozen-normal
    Jacobian leaves out, in closed form (no autograd graph; a few times cheaper).

    With ``F_i = u_i + s_i n_i``: the frozen-normal blocks ``-w_ij [I - n_i q_ij^T]`` (see
    :func:`mve_ring_jacobian`) give ``w_ij (q_ij <n_i, c_i> - c_i)``; ``d F_i / d n_i = s_i I +
    n_i γ_i^T`` with ``γ_i = -sum_j w_ij b_ij h_ij ê_ij`` (``e_ij`` is orthogonal to ``n_i``);
    ``n_i = m_i / |m_i|`` and ``d <σ, m_i> / d v_j = (v_next(j) - v_prev(j)) x σ`` around the ring.

    Args:
        terms: the :class:`RingTerms` of the pass at ``verts`` (:func:`mve_residual_terms`).
        cotangent: (V, 3); its non-interior rows do not count (``r`` is zero there).
    """
    _check_verts(verts, enc, "mve_residual_vjp")
    if not isinstance(terms, RingTerms) or terms.normals.shape != (enc.rings.center.shape[0], 3):
        raise InputError("mve_residual_vjp: terms must be the RingTerms of this encoding's pass "
                         "(mve_residual_terms)")
    if not isinstance(cotangent, torch.Tensor) or cotangent.shape != verts.shape or cotangent.dtype != verts.dtype:
        raise InputError(f"mve_residual_vjp: the cotangent must be a {verts.dtype} tensor of shape "
                         f"{tuple(verts.shape)} like verts, got "
                         f"{(cotangent.dtype, tuple(cotangent.shape)) if isinstance(cotangent, torch.Tensor) else type(cotangent).__name__}")
    r = enc.rings
    w, e = enc.weights, terms.edges
    wb = w * enc.cotangents
    # coordinate-major (3, .) slabs: contiguous gathers and scatters
    cT = cotangent.detach().t()
    c = [cT[k].index_select(0, r.center) for k in range(3)]
    n = [x.contiguous() for x in terms.normals.unbind(-1)]
    nc = n[0] * c[0] + n[1] * c[1] + n[2] * c[2]
    length = _safe_sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    tiny = torch.finfo(length.dtype).tiny
    wbe = wb * torch.where(length > 0, 1 / length.clamp(min=tiny), 0.0)
    a = [wbe * x for x in e]  # w_ij b_ij ê_ij
    # rho_i = (d F_i / d n_i)^T c_i, sigma_i = (d n_i / d m_i)^T rho_i
    rho = [terms.offsets * c[k] - (a[k] * terms.heights).sum(-1) * nc for k in range(3)]
    n_rho = n[0] * rho[0] + n[1] * rho[1] + n[2] * rho[2]
    inverse_area = torch.where(terms.areas > 0, 1 / terms.areas.clamp(min=tiny), 0.0)
    sigma = [((rho[k] - n[k] * n_rho) * inverse_area)[:, None] for k in range(3)]
    if "previous" not in enc.cache:  # the ring's inverse cycle (padding: itself, like nxt)
        enc.cache["previous"] = torch.empty_like(r.nxt).scatter_(
            1, r.nxt, torch.arange(r.nxt.shape[1], device=r.nxt.device).expand_as(r.nxt).contiguous())
    vT, flat = verts.detach().t().contiguous(), r.neighbor.reshape(-1)
    ring = [vT[k].index_select(0, flat).view(r.neighbor.shape) for k in range(3)]
    d = [x.gather(-1, r.nxt) - x.gather(-1, enc.cache["previous"]) for x in ring]  # zero on padding
    cross = (d[1] * sigma[2] - d[2] * sigma[1], d[2] * sigma[0] - d[0] * sigma[2], d[0] * sigma[1] - d[1] * sigma[0])
    out = torch.zeros_like(vT)
    for k in range(3):  # frozen part w_ij (q_ij <n_i, c_i> - c_i), q_ij = b_ij ê_ij - sum_l w_il b_il ê_il
        out[k].index_copy_(0, r.center, c[k])  # d r_i / d v_i = I
        frozen = a[k] * nc[:, None] - w * (a[k].sum(-1) * nc + c[k])[:, None]
        out[k].index_add_(0, flat, (frozen - cross[k]).reshape(-1))
    return out.t().contiguous()


def mve_ring_jacobian(verts: torch.Tensor, enc: MeanValueEncoding, kind: str = "frozen_normal",
                      autograd: bool = False) -> torch.Tensor:
    """(n, K, 3, 3) blocks ``d r_i / d v_j`` for ``j = rings.neighbor[i, k]`` (zero on padding).

    Block ``[i, k, a, c]`` is the derivative of coordinate ``a`` of ``r_i`` by coordinate ``c``
    of ``v_j``; ``d r_i / d v_i = I`` is not included (Prop. 3.3.1).

    Args:
        kind: ``"frozen_normal"``: ``n_i`` held constant, the thesis' (3.23)-(3.24) in the
            simplified form ``-w_ij [I - n_i (b_ij ê_ij - g_i)^T]`` with ``e_ij = N_i(u_i - v_j)``
            and ``g_i = sum_k w_ik b_ik ê_ik``; ``"exact"``: also differentiates ``n_i`` (1.34).
        autograd: compute by ``torch.func`` (vmap of jacrev over the rings) instead of the
            closed form; required for ``"exact"`` and the test oracle of ``"frozen_normal"``.
    """
    _check_verts(verts, enc, "mve_ring_jacobian")
    if kind not in ("frozen_normal", "exact"):
        raise InputError(f"mve_ring_jacobian: kind must be 'frozen_normal' or 'exact', got {kind!r}")
    r = enc.rings
    ring = gather_rows(verts.detach(), r.neighbor)
    w, b = enc.weights, enc.cotangents
    if kind == "exact" or autograd:
        jac = torch.func.vmap(torch.func.jacrev(ring_decode, argnums=(0, 1)))(ring, ring, w, b, r.mask, r.nxt)
        dF = jac[0] + jac[1] if kind == "exact" else jac[0]  # (n, 3, K, 3)
        return -dF.permute(0, 2, 1, 3)
    return frozen_normal_blocks(_decode_parts(ring, ring, w, b, r.mask, r.nxt)[1], enc)


def jacobian_pattern(enc: MeanValueEncoding, kind: str) -> tuple[Pattern, torch.Tensor]:
    """(3V, 3V) pattern of :func:`mve_jacobian` (cached on ``enc``) and the flat positions, in
    the (n, K, 3, 3) ring blocks, of the entries it stores: all 9 (or the 3 diagonal ones for
    ``"block_diagonal"``) of every real ring entry, in that order, then the identity of the
    interior rows."""
    diagonal_blocks = kind == "block_diagonal"
    key = "jacobian_diagonal" if diagonal_blocks else "jacobian_full"
    if key not in enc.cache:
        r = enc.rings
        a = torch.arange(3, device=r.center.device)
        # the stored (a, c) of a block, then every real slot (i K + k) broadcast against them:
        # flat positions and arithmetic, not boolean indexing (several times slower here)
        entry = (a * 4) if diagonal_blocks else torch.arange(9, device=a.device)
        slot = r.mask.reshape(-1).nonzero()[:, 0]
        position = (9 * slot[:, None] + entry).reshape(-1)
        rows = (3 * r.center[slot // r.neighbor.shape[1], None] + entry // 3).reshape(-1)
        cols = (3 * r.neighbor.reshape(-1)[slot][:, None] + entry % 3).reshape(-1)
        diag = (3 * r.center[:, None] + a).reshape(-1)
        n3 = 3 * enc.n_verts
        enc.cache[key] = (entry_pattern(torch.cat([rows, diag]), torch.cat([cols, diag]), (n3, n3)), position)
    return enc.cache[key]


def _free_rings(enc: MeanValueEncoding, free: torch.Tensor):
    """Per ring of a ``free`` centre (F of them, in id order): its free neighbours and the
    centre sorted by free column, ``cols`` (F, K + 1) (``F`` past the real ones), ``order`` the
    sort's permutation (``K`` is the centre), and the flat ring entry of each sorted column in
    its own ring and in the column's ring (the twin, on the opposite half-edge); the centre's
    entry is ``n K``, one past the ring entries."""
    r = enc.rings
    n_rings, k = r.neighbor.shape
    dev = r.center.device
    rows = torch.nonzero(free[r.center]).reshape(-1)  # the free centres' rings, in id order
    n = rows.numel()
    local = torch.full(free.shape, -1, dtype=torch.long, device=dev).index_copy_(
        0, r.center[rows], torch.arange(n, device=dev))  # free index, -1 if fixed
    slot = rows[:, None] * k + torch.arange(k, device=dev)  # flat ring entries of those rows
    entry_of = torch.full((int(r.slot.max()) + 2 if r.slot.numel() else 0,), -1, dtype=torch.long, device=dev)
    entry_of[r.slot[r.mask]] = torch.arange(n_rings * k, device=dev).reshape(n_rings, k)[r.mask]
    twin = entry_of[r.slot.reshape(-1)[slot] ^ 1]
    cols = torch.cat([torch.where(r.mask[rows], local[r.neighbor[rows]], -1), torch.arange(n, device=dev)[:, None]], 1)
    cols, order = torch.sort(torch.where(cols >= 0, cols, n), 1)
    centre = slot.new_full((n, 1), n_rings * k)
    entry, entry_t = (torch.cat([e, centre], 1).gather(1, order) for e in (slot, twin))
    return cols, order, entry, entry_t


def free_ring_layout(enc: MeanValueEncoding, free: torch.Tensor) -> tuple[SparsityPattern, torch.Tensor, torch.Tensor]:
    """The (F, F) pattern of a ring matrix (an entry per ring entry and one at the centre, e.g.
    ``I - W``) restricted to the ``free`` (V,) bool vertices (all interior, in id order) and two
    gathers from its value buffer (the (n, K) ring entries flattened, then the centre's value):
    the matrix's values and its transpose's, both on that symmetric pattern (see
    :func:`free_jacobian_layout`)."""
    cols, _, entry, entry_t = _free_rings(enc, free)
    n = cols.shape[0]
    real = cols < n
    keep = real.reshape(-1).nonzero()[:, 0]
    row = torch.repeat_interleave(torch.arange(n, device=cols.device), real.sum(1), output_size=keep.numel())
    flat = (cols.reshape(-1)[keep], entry.reshape(-1)[keep], entry_t.reshape(-1)[keep])
    return SparsityPattern(torch.stack([row, flat[0]]), (n, n)), flat[1], flat[2]


def free_jacobian_layout(enc: MeanValueEncoding, free: torch.Tensor,
                         kind: str) -> tuple[SparsityPattern, torch.Tensor, torch.Tensor]:
    """The (3F, 3F) pattern of :func:`mve_jacobian` restricted to the ``free`` (V,) bool
    vertices (all interior; F of them, in id order) and two gathers from the value buffer:
    ``J_FF``'s values and ``J_FF^T``'s, both on that pattern. The buffer holds 9 slabs, one per
    block entry ``(a, c)``, of ``n K + 1`` values: entry ``(a, c)`` of every ring block (n, K),
    then the identity's (contiguous slabs: the blocks are written several times faster).

    The pattern is symmetric (``j`` is in ``i``'s ring exactly when ``i`` is in ``j``'s), so
    ``J^T`` shares it: its entry ``(3j + c, 3i + a)`` is entry ``(c, a)`` of the twin block, on
    the opposite half-edge. Built from per-ring sorts of at most ``K + 1`` columns: no sort of
    the ~1M entries, no full pattern and no restriction of it.
    """
    cols, order, block, block_t = _free_rings(enc, free)
    (n, k1), dev = cols.shape, cols.device
    size = enc.rings.neighbor.numel() + 1  # one slab
    # entries (row i, coordinate a, sorted column t, coordinate c), row-major
    a = torch.arange(3, device=dev)[None, :, None, None]
    c = torch.arange(3, device=dev)[None, None, None, :]
    real = (cols < n)[:, None, :, None]
    stored = real & ((a == c) if kind == "block_diagonal" else (a == c) | (order != k1 - 1)[:, None, :, None])
    keep = stored.reshape(-1).nonzero()[:, 0]
    row = torch.repeat_interleave(torch.arange(3 * n, device=dev), stored.sum((2, 3)).reshape(-1), output_size=keep.numel())
    col = (3 * cols[:, None, :, None] + c).expand(n, 3, k1, 3).reshape(-1)[keep]
    j_index = (block[:, None, :, None] + (3 * a + c) * size).reshape(-1)[keep]
    jt_index = (block_t[:, None, :, None] + (3 * c + a) * size).reshape(-1)[keep]
    return SparsityPattern(torch.stack([row, col]), (3 * n, 3 * n)), j_index, jt_index


def mve_jacobian(verts: torch.Tensor, enc: MeanValueEncoding, kind: str = "frozen_normal") -> torch.Tensor:
    """(3V, 3V) coalesced sparse COO Jacobian of :func:`mve_residual`, vertex-interleaved.

    Row ``3i + a`` is coordinate ``a`` of ``r_i``, column ``3j + c`` coordinate ``c`` of
    ``v_j``. Interior rows hold ``I`` on the diagonal block and one block per neighbour (at
    most ``3 d_i + 1`` entries, Prop. 3.3.1); non-interior rows are empty (``r_i = 0``).

    Args:
        kind: ``"frozen_normal"`` (thesis (3.23), closed form; default), ``"exact"`` (autograd,
            with ``d n_i / d V``) or ``"block_diagonal"`` (the frozen-normal Jacobian without
            the ``a != c`` entries: three decoupled coordinate systems, spec §6.3).
    """
    if kind not in JACOBIANS:
        raise InputError(f"mve_jacobian: kind must be one of {JACOBIANS}, got {kind!r}")
    blocks = mve_ring_jacobian(verts, enc, "exact" if kind == "exact" else "frozen_normal")
    pattern, position = jacobian_pattern(enc, kind)
    eye = blocks.new_ones(3 * enc.rings.center.shape[0])
    return pattern.build(torch.cat([blocks.reshape(-1)[position], eye]))
