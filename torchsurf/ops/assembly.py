"""Sparsity patterns built once per topology, so operators only refresh their values.

A naive ``sparse_coo_tensor(...).coalesce()`` sorts every entry on every call (measured ~8x
slower than libigl). Here the sort runs once per topology; afterwards an operator is a gather of
per-element values into the coalesced order, differentiable in those values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..linalg.pattern import SparsityPattern
from ..structures.topology import Topology


@dataclass(frozen=True)
class Pattern:
    """Sparsity pattern of an operator whose values are ``source[perm]``."""

    sparsity: SparsityPattern
    perm: torch.Tensor  # (nnz,) long into the source value vector

    @property
    def indices(self) -> torch.Tensor:
        return self.sparsity.indices

    def build(self, source: torch.Tensor) -> torch.Tensor:
        """Coalesced COO tensor with values ``source[perm]`` (autograd flows into ``source``)."""
        return self.sparsity.coo(source.index_select(0, self.perm))


def entry_pattern(rows: torch.Tensor, cols: torch.Tensor, shape: tuple[int, int]) -> Pattern:
    """Pattern of the distinct entries ``(rows[k], cols[k])``; ``build(values)`` takes the
    values in that entry order."""
    keys = rows * shape[1] + cols
    if keys.device.type == "cpu":  # numpy's stable sort uses the presorted runs: ~2x torch's here
        perm = torch.from_numpy(np.argsort(keys.numpy(), kind="stable"))
    else:
        perm = torch.argsort(keys)
    return Pattern(SparsityPattern(torch.stack([rows[perm], cols[perm]]), shape), perm)


def _cached(topo: Topology, name: str, make):
    if name not in topo.cache:
        topo.cache[name] = make()
    return topo.cache[name]


#: Faces per chunk of the cotangent pass: small enough for the temporaries to stay in cache.
FACE_CHUNK = 32768


def face_chunks(topo: Topology) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Contiguous ``(faces_t, face_edges_t)`` blocks of (3, <=FACE_CHUNK) for the face pass,
    int32 where the indices fit (half the memory and the index traffic of int64)."""
    def make():
        small = max(topo.n_verts, topo.n_edges) < 2**31
        ft, fet = (x.T.to(torch.int32) if small else x.T for x in (topo.faces, topo.face_edges))
        return [(ft[:, s:s + FACE_CHUNK].contiguous(), fet[:, s:s + FACE_CHUNK].contiguous())
                for s in range(0, ft.shape[1], FACE_CHUNK)]

    return _cached(topo, "face_chunks", make)


def vertex_pattern(topo: Topology) -> Pattern:
    """(V, V) pattern of diagonal + both half-edges of every edge.

    Source layout: ``V`` diagonal values, then the ``2E`` half-edge slots (slot ``2e`` is entry
    ``(edges[e,0], edges[e,1])``, slot ``2e+1`` the transposed entry). Built by counting on the
    host, not by sorting all ``V + 2E`` keys: row ``r`` holds its lower entries, the diagonal,
    then its upper entries; the sorted edge list is already the upper triangle's CSR, and
    scipy's CSR-to-CSC conversion (a counting sort in C) orders the lower ones (0.32 -> 0.05 s
    at 1.31M faces against torch's stable sort and scatters).
    """
    def make():
        from scipy.sparse import csr_matrix

        n = topo.n_verts
        edges = topo.edges.cpu().numpy()
        lo, hi = edges[:, 0], edges[:, 1]
        n_edges = lo.size
        ar_e = np.arange(n_edges)
        n_up = np.bincount(lo, minlength=n)
        up_ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(n_up, out=up_ptr[1:])
        csc = csr_matrix((ar_e, hi, up_ptr), shape=(n, n)).tocsc()  # column hi: its edges by lo
        n_lo = np.diff(csc.indptr)
        row_ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(n_up + n_lo + 1, out=row_ptr[1:])
        pos_diag = row_ptr[:-1] + n_lo
        indices = np.empty((2, row_ptr[-1]), dtype=np.int64)
        rows, cols = indices
        perm = np.empty(row_ptr[-1], dtype=np.int64)
        rows.fill(0)
        rows[row_ptr[1:-1]] = 1
        np.cumsum(rows, out=rows)
        # every write runs through ascending positions: upper entries in edge order, lower ones
        # in order of their row, then the diagonal
        pos_up = ar_e + (pos_diag + 1 - up_ptr[:-1])[lo]
        pos_lo = ar_e + np.repeat(row_ptr[:-1] - csc.indptr[:-1], n_lo)
        cols[pos_up], perm[pos_up] = hi, n + 2 * ar_e
        cols[pos_lo], perm[pos_lo] = csc.indices, n + 2 * csc.data + 1
        cols[pos_diag] = perm[pos_diag] = np.arange(n)
        return Pattern(SparsityPattern(torch.from_numpy(indices).to(topo.device), (n, n)),
                       torch.from_numpy(perm).to(topo.device))

    return _cached(topo, "vertex_pattern", make)


def symmetric_vertex_pattern(topo: Topology) -> Pattern:
    """:func:`vertex_pattern` for symmetric matrices: source layout ``V`` diagonal values, then
    one value per edge (both half-edge entries read it)."""
    def make():
        p = vertex_pattern(topo)
        perm = p.perm.cpu().numpy()
        half = (perm + topo.n_verts) >> 1  # diagonal slots stay, slot n + 2e(+1) -> n + e
        return Pattern(p.sparsity, torch.from_numpy(np.minimum(perm, half, out=half)).to(topo.device))

    return _cached(topo, "symmetric_vertex_pattern", make)


def _face_xyz_and_vertex(topo: Topology) -> tuple[torch.Tensor, torch.Tensor]:
    """Row ``3f + x`` and vertex ``faces[f, c]`` of every ``(f, c, x)``, flattened."""
    f = topo.faces
    nf = f.shape[0]
    face_xyz = (3 * torch.arange(nf, device=f.device)[:, None, None]
                + torch.arange(3, device=f.device)[None, None, :]).expand(nf, 3, 3)
    return face_xyz.reshape(-1), f[:, :, None].expand(nf, 3, 3).reshape(-1)


def gradient_pattern(topo: Topology) -> Pattern:
    """(3F, V) pattern of the per-face gradient; source layout ``(F, 3 corners, 3 xyz)`` flattened."""
    def make():
        face_xyz, vertex = _face_xyz_and_vertex(topo)
        return entry_pattern(face_xyz, vertex, (3 * topo.faces.shape[0], topo.n_verts))

    return _cached(topo, "gradient_pattern", make)


def divergence_pattern(topo: Topology) -> Pattern:
    """(V, 3F) pattern, the transpose of :func:`gradient_pattern`; same source layout."""
    def make():
        face_xyz, vertex = _face_xyz_and_vertex(topo)
        return entry_pattern(vertex, face_xyz, (topo.n_verts, 3 * topo.faces.shape[0]))

    return _cached(topo, "divergence_pattern", make)


def normal_jump_pattern(topo: Topology) -> Pattern:
    """(E, F) pattern with entries at both faces of every interior edge; source layout
    ``(E_interior, 2)`` flattened (lower face first)."""
    def make():
        ef = topo.edge_faces
        interior = torch.nonzero(ef[:, 1] >= 0).reshape(-1)
        rows = interior[:, None].expand(-1, 2).reshape(-1)
        return entry_pattern(rows, ef[interior].reshape(-1), (topo.n_edges, topo.faces.shape[0]))

    return _cached(topo, "normal_jump_pattern", make)


def diagonal(values: torch.Tensor) -> torch.Tensor:
    """(n, n) coalesced sparse diagonal matrix from ``values`` (n,)."""
    n = values.shape[0]
    ar = torch.arange(n, device=values.device)
    return SparsityPattern(torch.stack([ar, ar]), (n, n)).coo(values)
