"""Boundary setting of GTT (spec §5): refinement of ``b_P``, fan splits, the bijection offset.

``b_P`` (``n_bP`` vertices) is refined to the ``n_bS`` vertices of the texture boundary by
inserting points on its edges, evenly spaced along each edge. The faces outside ``P`` that
touch a refined edge would then have T-junctions; each is split: from its opposite corner
when one of its edges was refined (a fan), from a new vertex at its centroid when two or
three were (a fan around the centroid; a collinear fan from a corner would be degenerate).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import torch

from ..errors import InputError, MeshError

REFINE_RULES = ("length", "equal_per_edge")


def loop_edges(verts: torch.Tensor, loop: torch.Tensor) -> torch.Tensor:
    """(n,) lengths of the closed polygon ``verts[loop]``; edge ``t`` joins ``loop[t]`` and ``loop[t+1]``."""
    p = verts[loop]
    return (p.roll(-1, 0) - p).norm(dim=1)


def allocate(lengths: torch.Tensor, count: int, rule: str = "length") -> torch.Tensor:
    """(n,) long: how many points each of the ``n`` edges receives, summing to ``count``.

    ``"length"``: in proportion to the edge lengths (spec §5 [D]), rounding the *cumulative*
    shares ``count * s_t / L`` (``s_t`` the length up to the end of edge ``t``), so every original
    vertex of ``b_P`` lands within half a point of its proportional place along the refined
    loop. (Rounding each edge's share on its own, largest remainders first, lets the errors add
    up along the loop: two sides differing in length by 0.04 % can get 46 and 32 points.)
    ``"equal_per_edge"``: ``count // n`` each, the remainder to the longest edges (the literal
    "uniformly distributed among its edges"), ties to the earlier edge.
    """
    if rule not in REFINE_RULES:
        raise InputError(f"refine rule must be one of {REFINE_RULES}, got {rule!r}")
    n = lengths.shape[0]
    if rule == "length":
        cumulative = torch.floor(count * lengths.cumsum(0) / lengths.sum() + 0.5).long()
        cumulative[-1] = count
        return torch.diff(cumulative, prepend=cumulative.new_zeros(1))
    base = torch.full((n,), count // n, dtype=torch.long)
    base[torch.sort(-lengths, stable=True).indices[:count - int(base.sum())]] += 1
    return base


@dataclass(frozen=True)
class RefinedLoop:
    """``b_P`` refined to ``n`` vertices, in loop order starting at the original ``loop[0]``.

    Attributes:
        positions: (n, 3) positions.
        source: (n,) long, base vertex id of an original ``b_P`` vertex, -1 for an inserted one.
        counts: (n_bP,) long, points inserted on edge ``t`` (``loop[t] -> loop[t+1]``).
    """

    positions: torch.Tensor
    source: torch.Tensor
    counts: torch.Tensor

    @property
    def inserted(self) -> torch.Tensor:
        """(n - n_bP,) long positions in the refined loop of the inserted points."""
        return torch.nonzero(self.source < 0).reshape(-1)


def refine_loop(verts: torch.Tensor, loop: torch.Tensor, n_target: int, rule: str = "length") -> RefinedLoop:
    """Insert ``n_target - len(loop)`` points on the edges of ``b_P`` (spec §5, P13).

    Args:
        verts: (V, 3) base positions; loop: (n_bP,) ``b_P``; n_target: ``n_bS``.
    Raises:
        MeshError: ``problem="boundary_count_mismatch"`` when ``n_target < n_bP`` (the texture
            boundary has fewer vertices than ``b_P``; use a finer texture or a coarser patch).
    """
    n = loop.shape[0]
    if n_target < n:
        raise MeshError("boundary_count_mismatch", f"the texture boundary has {n_target} vertices but the region "
                        f"boundary has {n}; b_P can only be refined, so use a texture of at least {n} boundary "
                        "vertices (e.g. a larger image) or a smaller region")
    counts = allocate(loop_edges(verts, loop), n_target - n, rule)
    p0, p1 = verts[loop], verts[loop.roll(-1)]
    positions, source = [], []
    for t in range(n):
        k = int(counts[t])
        s = torch.arange(k + 1, dtype=verts.dtype)[:, None] / (k + 1)
        positions.append(p0[t] + s * (p1[t] - p0[t]))
        source.append(torch.cat([loop[t:t + 1], torch.full((k,), -1, dtype=torch.long)]))
    return RefinedLoop(torch.cat(positions), torch.cat(source), counts)


def fan_split(faces: torch.Tensor, verts: torch.Tensor, loop: torch.Tensor, points: list[torch.Tensor],
              first_new: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Split the faces that touch refined ``b_P`` edges (the faces outside ``P``).

    Args:
        faces: (F, 3) long faces of ``M_I \\ P`` (ids into ``verts``; any numbering).
        verts: (V, 3) positions of those ids (for centroids).
        loop: (n_bP,) ``b_P`` ids in face orientation of ``P``, so a face outside ``P`` on edge
            ``t`` holds the half-edge ``loop[t+1] -> loop[t]``.
        points: per edge ``t`` the (k_t,) ids of its inserted points, ordered from ``loop[t]``.
        first_new: id of the first centroid vertex to create.
    Returns:
        faces (F', 3) with every touched face replaced by its fan (same orientation), and
        (c, 3) positions of the centroid vertices created (ids ``first_new ...``).
    """
    nxt = loop.roll(-1)
    edge_of = {(int(nxt[t]), int(loop[t])): t for t in range(loop.shape[0]) if points[t].numel()}
    # the faces holding a refined half-edge, found in one pass before the per-face loop
    n = int(max(faces.max(), loop.max())) + 1 if faces.numel() else 0
    refined = torch.tensor([a * n + b for a, b in edge_of], dtype=torch.long)
    touched = torch.isin(faces * n + faces.roll(-1, 1), refined).any(1)
    keep, fans, centroids = ~touched, [], []
    for face in faces[touched].tolist():
        split = [edge_of.get((face[c], face[(c + 1) % 3])) for c in range(3)]
        polygon = []
        for c in range(3):
            polygon.append(face[c])
            if split[c] is not None:
                polygon.extend(points[split[c]].flip(0).tolist())
        if sum(t is not None for t in split) == 1:
            apex = face[(next(c for c in range(3) if split[c] is not None) + 2) % 3]
            start = polygon.index(apex)
            chain = polygon[start + 1:] + polygon[:start]
        else:
            apex = first_new + len(centroids)
            centroids.append(verts[face].mean(0))
            chain = polygon + polygon[:1]
        fans.extend([apex, a, b] for a, b in pairwise(chain))
    new = torch.tensor(fans, dtype=torch.long).reshape(-1, 3)
    cen = torch.stack(centroids) if centroids else verts.new_zeros(0, 3)
    return torch.cat([faces[keep], new]), cen


def boundary_offset(n: int, start_offset: int | str = "random", seed: int = 0, positions: torch.Tensor | None = None,
                    start_point=None) -> int:
    """The cyclic offset ``o`` of the bijection ``b_S[k] <-> refined b_P[(k + o) mod n]`` (spec §5).

    Args:
        n: common number of boundary vertices.
        start_offset: an int (taken mod ``n``), ``"random"`` (uniform, drawn from ``seed``) or
            ``"nearest"`` (the refined ``b_P`` vertex nearest to ``start_point`` receives ``b_S[0]``).
        positions: (n, 3) refined ``b_P`` positions (for ``"nearest"``).
        start_point: (3,) point (for ``"nearest"``).
    """
    if isinstance(start_offset, bool):
        raise InputError(f"start_offset must be an int, 'random' or 'nearest', got {start_offset!r}")
    if isinstance(start_offset, int):
        return start_offset % n
    if start_offset == "random":
        return int(torch.randint(n, (1,), generator=torch.Generator().manual_seed(int(seed))))
    if start_offset == "nearest":
        if start_point is None or positions is None:
            raise InputError("start_offset='nearest' needs start_point (a 3-D point near where b_S[0] should go)")
        q = torch.as_tensor(start_point, dtype=positions.dtype).reshape(-1)
        if q.shape != (3,) or not bool(torch.isfinite(q).all()):
            raise InputError(f"start_point must be three finite coordinates, got {start_point!r}")
        return int((positions - q).norm(dim=1).argmin())
    raise InputError(f"start_offset must be an int, 'random' or 'nearest', got {start_offset!r}")
