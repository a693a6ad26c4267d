"""Reductions over the contiguous row segments of a packed batch.

Packed batch data (the vertices, faces or edges of :class:`~torchsurf.structures.Meshes`) stores
each item's rows as one contiguous run, in item order. A segment sum over such runs is several
times cheaper than ``index_add_`` onto the item ids, and for a single item it is a plain sum.
"""

from __future__ import annotations

import torch

from ..errors import InputError


class Segments:
    """Item ``i`` owns rows ``offsets[i]:offsets[i+1]`` of every tensor it reduces.

    Args:
        lengths: (B,) long, rows per item (zeros allowed).

    Attributes:
        n_items: B; lengths: (B,) long on the data's device; n_rows: their sum.
    """

    def __init__(self, lengths: torch.Tensor):
        if not isinstance(lengths, torch.Tensor) or lengths.dim() != 1 or lengths.dtype != torch.long:
            raise InputError("Segments needs a (B,) long tensor of segment lengths")
        if bool((lengths < 0).any()):
            raise InputError("segment lengths must be >= 0")
        self.lengths = lengths
        self.n_items = lengths.shape[0]
        self.n_rows = int(lengths.sum())

    @classmethod
    def of(cls, index: torch.Tensor, n_items: int) -> Segments:
        """Segments of a sorted (N,) long item map ``index`` (e.g. ``Meshes.face_batch``)."""
        if index.numel() and bool((index[1:] < index[:-1]).any()):
            raise InputError("the item map is not sorted: its rows are not contiguous per item")
        return cls(torch.bincount(index, minlength=n_items))

    def sum(self, x: torch.Tensor, dim: int = 0) -> torch.Tensor:
        """Per-item sums of ``x`` over its rows along ``dim`` (of size N), which becomes B."""
        if x.shape[dim] != self.n_rows:
            raise InputError(f"Segments.sum: {x.shape[dim]} rows along dim {dim}, expected {self.n_rows}")
        if self.n_items == 1:
            return x.sum(dim, keepdim=True)
        dim = dim % x.dim()
        lengths = self.lengths.expand(*x.shape[:dim], self.n_items).contiguous()  # one row per leading index
        return torch.segment_reduce(x, "sum", lengths=lengths, axis=dim)

    def expand(self, s: torch.Tensor, dim: int = 0) -> torch.Tensor:
        """Rows carrying their item's value of ``s``, whose ``dim`` (of size B) becomes N; a
        view for one item."""
        if self.n_items == 1:
            shape = list(s.shape)
            shape[dim] = self.n_rows
            return s.expand(shape)
        return torch.repeat_interleave(s, self.lengths, dim=dim, output_size=self.n_rows)
