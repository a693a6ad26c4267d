"""S3 of mesh cloning (spec §1.4): the mixed triangulation ``C_Omega`` of both parametric
point sets, and point location in planar triangulations.

Start from ``P_Omega`` and insert the ROI points one at a time, in ascending ROI vertex order
(the result depends on the order: there are no Delaunay flips). A point strictly inside a
triangle splits it 1 -> 3; a point on an interior edge splits both neighbours 1 -> 2; on a
boundary edge the one triangle 1 -> 2; a point on a vertex (within ``tol`` in barycentric
coordinates) is merged with it, the merged vertex keeping both identities. Each triangle holds
a bucket of the points still to insert that it contains; a split hands its bucket to its
children, so every point is located once against the input and then against a few children.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..errors import SolverError
from ..texture.param import signed_areas


def barycentric(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(..., 3) barycentric coordinates of ``points`` (..., 2) in triangles ``tri`` (..., 3, 2)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    def cross(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
    area = cross(a, b, c)
    return np.stack([cross(points, b, c), cross(a, points, c), cross(a, b, points)], -1) / area[..., None]


def locate_points(points: torch.Tensor, uv: torch.Tensor, faces: torch.Tensor, pad: float = 1e-9
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Containing triangle of each point of a planar triangulation.

    Triangles are binned by bounding box on a uniform grid of about ``F`` cells, so each point
    is tested against the few triangles of its cell.

    Args:
        points: (k, 2); uv: (n, 2); faces: (F, 3) long, counter-clockwise; pad: bounding-box
            margin (points a round-off outside still find their triangle).
    Returns:
        face: (k,) long, the triangle whose smallest barycentric coordinate is largest (the
        containing one; the nearest for points a round-off outside); bary: (k, 3) there,
        clamped at 0 and renormalised.
    """
    p, tri = points.detach().cpu().numpy(), uv.detach().cpu().numpy()[faces.cpu().numpy()]
    lo, hi = tri.min(1) - pad, tri.max(1) + pad
    origin, size = lo.min(0), np.maximum(hi.max(0) - lo.min(0), 1e-300)
    g = max(1, int(np.sqrt(tri.shape[0])))
    def cell(x):
        return np.clip(((x - origin) / size * g).astype(np.int64), 0, g - 1)
    c0, c1 = cell(lo), cell(hi)
    span = c1 - c0 + 1
    count = span[:, 0] * span[:, 1]
    owner = np.repeat(np.arange(tri.shape[0]), count)
    k = np.arange(owner.size) - np.repeat(np.cumsum(count) - count, count)  # cell rank within its box
    cells = (c0[owner, 0] + k // span[owner, 1]) * g + c0[owner, 1] + k % span[owner, 1]
    order = np.argsort(cells, kind="stable")
    ptr = np.searchsorted(cells[order], np.arange(g * g + 1))
    members = owner[order]
    pc = cell(p)
    pc = pc[:, 0] * g + pc[:, 1]
    n_cand = ptr[pc + 1] - ptr[pc]
    if (n_cand == 0).any():
        raise SolverError("point location: a point lies outside the triangulation")
    who = np.repeat(np.arange(p.shape[0]), n_cand)
    cand = members[np.repeat(ptr[pc], n_cand) + np.arange(who.size) - np.repeat(np.cumsum(n_cand) - n_cand, n_cand)]
    b = barycentric(p[who], tri[cand])
    inside = ((p[who] >= lo[cand]) & (p[who] <= hi[cand])).all(1)
    score = np.where(inside, b.min(1), -np.inf)
    start = np.cumsum(n_cand) - n_cand
    best_score = np.maximum.reduceat(score, start)
    first = np.flatnonzero(score == best_score[who])
    pick = first[np.unique(who[first], return_index=True)[1]]
    face, bary = cand[pick], np.clip(b[pick], 0, None)
    bary /= bary.sum(1, keepdims=True)
    return torch.from_numpy(face), torch.from_numpy(bary).to(uv.dtype)


@dataclass(frozen=True)
class MixedTriangulation:
    """``C_Omega``: the patch's vertices first (ids ``0 .. n_P - 1``), then the ROI points not
    merged with one, in insertion order.

    Attributes:
        uv: (n, 2) parametric positions; faces: (F, 3) long, counter-clockwise.
        roi_id: (n,) long, the ROI (local) vertex of each node, -1 for a patch-only node.
        patch_id: (n,) long, the patch (local) vertex, -1 for a ROI-only node.
        counts: ``patch_faces`` (``|T_P|``) and the ``interior``, ``interior_edge``,
            ``boundary_edge`` and ``merged`` insertions.
    """

    uv: torch.Tensor
    faces: torch.Tensor
    roi_id: torch.Tensor
    patch_id: torch.Tensor
    counts: dict

    @property
    def expected_faces(self) -> int:
        """``|T_P| + 2 #interior + 2 #interior-edge + #boundary-edge`` (spec §1.4), the count
        :func:`mixed_triangulation` checks ``faces`` against."""
        c = self.counts
        return c["patch_faces"] + 2 * c["interior"] + 2 * c["interior_edge"] + c["boundary_edge"]


def mixed_triangulation(patch_uv: torch.Tensor, patch_faces: torch.Tensor, roi_uv: torch.Tensor,
                        tol: float = 1e-12) -> MixedTriangulation:
    """Insert the ROI points ``roi_uv`` (n_R, 2) into ``P_Omega`` = ``(patch_uv (n_P, 2),
    patch_faces (F_P, 3))`` (spec §1.4).

    Raises:
        SolverError: two ROI points on one spot, or a result that fails the triangle-count or
            positive-area check (broken parametrisations).
    """
    uv = [tuple(x) for x in patch_uv.tolist()]
    n_p = len(uv)
    faces = [list(f) for f in patch_faces.tolist()]
    alive = [True] * len(faces)
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for fi, f in enumerate(faces):
        for c in range(3):
            edge_faces.setdefault(tuple(sorted((f[c], f[(c + 1) % 3]))), []).append(fi)
    roi_pts = roi_uv.detach().cpu().numpy()
    where, _ = locate_points(roi_uv, patch_uv, patch_faces)
    where = where.tolist()
    bucket: dict[int, list[int]] = {}
    for r, fi in enumerate(where):
        bucket.setdefault(fi, []).append(r)
    roi_id = [-1] * n_p
    counts = {"patch_faces": len(faces), "interior": 0, "interior_edge": 0, "boundary_edge": 0, "merged": 0}

    def remove(fi):
        alive[fi] = False
        f = faces[fi]
        for c in range(3):
            edge_faces[tuple(sorted((f[c], f[(c + 1) % 3])))].remove(fi)

    def add(f):
        faces.append(f)
        alive.append(True)
        fi = len(faces) - 1
        for c in range(3):
            edge_faces.setdefault(tuple(sorted((f[c], f[(c + 1) % 3]))), []).append(fi)
        return fi

    for r in range(roi_pts.shape[0]):
        fi = where[r]
        f = faces[fi]
        b = barycentric(roi_pts[r], np.asarray([uv[v] for v in f]))
        zero = np.abs(b) <= tol
        if zero.sum() >= 2:  # on a vertex: merge
            v = f[int(np.argmax(b))]
            if roi_id[v] >= 0:
                raise SolverError(f"ROI points {roi_id[v]} and {r} share one parametric position; the ROI "
                                  "parametrisation is degenerate")
            roi_id[v] = r
            counts["merged"] += 1
            bucket[fi].remove(r)
            continue
        new = len(uv)
        uv.append(tuple(roi_pts[r]))
        roi_id.append(r)
        if zero.any():  # on the edge opposite corner k
            k = int(np.argmax(zero))
            a, c = f[(k + 1) % 3], f[(k + 2) % 3]
            split = list(edge_faces[tuple(sorted((a, c)))])
            counts["interior_edge" if len(split) == 2 else "boundary_edge"] += 1
        else:
            split = [fi]
            counts["interior"] += 1
        pending, children = [], []
        for sf in split:
            g = faces[sf]
            pending += bucket.pop(sf, [])
            remove(sf)
            if len(split) == 1 and not zero.any():
                children += [add([g[0], g[1], new]), add([g[1], g[2], new]), add([g[2], g[0], new])]
            else:
                k = next(i for i in range(3) if {g[i], g[(i + 1) % 3]} == {a, c})
                x, y, z = g[k], g[(k + 1) % 3], g[(k + 2) % 3]
                children += [add([x, new, z]), add([new, y, z])]
        pending.remove(r)
        if pending:
            tri = np.asarray([[uv[v] for v in faces[ch]] for ch in children])
            best = barycentric(roi_pts[pending][:, None], tri[None]).min(-1).argmax(1)
            for p, ch in zip(pending, best.tolist()):
                where[p] = children[ch]
                bucket.setdefault(children[ch], []).append(p)
    out = torch.tensor([f for f, ok in zip(faces, alive) if ok], dtype=torch.long)
    uv_t = torch.tensor(uv, dtype=patch_uv.dtype)
    roi_t = torch.tensor(roi_id, dtype=torch.long)
    patch_t = torch.cat([torch.arange(n_p), torch.full((len(uv) - n_p,), -1, dtype=torch.long)])
    mix = MixedTriangulation(uv_t, out, roi_t, patch_t, counts)
    if out.shape[0] != mix.expected_faces:
        raise SolverError(f"mixed triangulation has {out.shape[0]} triangles, expected {mix.expected_faces}")
    if not bool((signed_areas(uv_t, out) > 0).all()):
        raise SolverError("mixed triangulation has triangles of non-positive parametric area (the two "
                          "parametrisations do not tile the same square)")
    return mix
