"""Reductions over the contiguous row segments of a packed batch.

Packed batch data (the vertices, faces or edges of :class:`~torchsurf.structures.Meshes`) stores
each item's rows as one contiguous run, in item order. A segment sum here gives every item
bit for bit the sum it gets when it is reduced alone: each segment is cut into chunks of
:data:`CHUNK` rows counted from its own start (the last one zero-padded), each chunk is summed
by the same vectorised kernel, and the chunk sums are added in order by a running sum (on the
CPU, whose ``cumsum`` is sequential). So a batched iterative scheme follows exactly the
trajectories of one call per item, at about three times the cost of a plain ``sum`` (less
than ``index_add_`` onto the item ids).
"""

from __future__ import annotations

import torch

from ..errors import InputError

#: Rows per chunk of a segment sum.
CHUNK = 512


#: Above this many elements a single segment's full chunks are summed in place and only the
#: tail is padded (a copy of the whole input costs more than the extra operations).
IN_PLACE_MIN = 1 << 15


def _chunk_sums(rows: torch.Tensor) -> torch.Tensor:
    """(..., chunks) sums of the CHUNK-row chunks of ``rows`` (..., N), the last zero-padded;
    the same values whether the full chunks are summed in place or from a padded copy."""
    n = rows.shape[-1]
    full = n // CHUNK * CHUNK
    if rows.numel() < IN_PLACE_MIN or full == 0:
        return torch.nn.functional.pad(rows, (0, max(-n % CHUNK, CHUNK - n))).unflatten(-1, (-1, CHUNK)).sum(-1)
    sums = rows[..., :full].unflatten(-1, (-1, CHUNK)).sum(-1)
    if full == n:
        return sums
    tail = torch.nn.functional.pad(rows[..., full:], (0, CHUNK - (n - full))).sum(-1, keepdim=True)
    return torch.cat([sums, tail], -1)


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
        chunks = (lengths + CHUNK - 1) // CHUNK  # (B,) chunks per segment
        padded = chunks * CHUNK
        self.n_padded = int(padded.sum())
        if self.n_items != 1:  # the scatters of a batch; one item pads its rows in place
            # row r of item b goes to row r + shift_b of the padded layout
            shift = (torch.cumsum(padded, 0) - padded) - (torch.cumsum(lengths, 0) - lengths)
            self.destination = (torch.arange(self.n_rows, device=lengths.device)
                                + torch.repeat_interleave(shift, lengths, output_size=self.n_rows))
            # chunk c of item b goes to column c of row b of a (B, most chunks) table
            self.width = max(int(chunks.max()) if self.n_items else 0, 1)
            start = torch.cumsum(chunks, 0) - chunks
            n_chunks = int(chunks.sum())
            owner = torch.repeat_interleave(torch.arange(self.n_items, device=lengths.device), chunks,
                                            output_size=n_chunks)
            self.chunk_destination = owner * self.width + torch.arange(n_chunks, device=lengths.device) - start[owner]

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
        rows = x.movedim(dim, -1).contiguous()  # rows last: a view for (N, k) column-major and (3, N) data
        lead = rows.shape[:-1]
        if self.n_items == 1:
            table = _chunk_sums(rows).unsqueeze(-2)
        else:
            chunked = rows.new_zeros(*lead, self.n_padded).index_copy_(-1, self.destination, rows)
            partial = chunked.view(*lead, -1, CHUNK).sum(-1)
            table = partial.new_zeros(*lead, self.n_items * self.width).index_copy_(-1, self.chunk_destination, partial)
            table = table.view(*lead, self.n_items, self.width)
        return table.cumsum(-1)[..., -1].movedim(-1, dim)  # trailing zeros leave the running sum as it is

    def expand(self, s: torch.Tensor, dim: int = 0) -> torch.Tensor:
        """Rows carrying their item's value of ``s``, whose ``dim`` (of size B) becomes N; a
        view for one item."""
        if self.n_items == 1:
            shape = list(s.shape)
            shape[dim] = self.n_rows
            return s.expand(shape)
        return torch.repeat_interleave(s, self.lengths, dim=dim, output_size=self.n_rows)
