"""Stitching ``ROI*`` into ``M1 \\ ROI`` (spec §1.9 [D]): ``M* = (M1 \\ ROI) u ROI*``.

``dROI*`` holds the ROI boundary vertices (identified with ``M1``'s) plus the patch's boundary
points, which lie on ROI boundary edges. The outer faces of ``M1 \\ ROI`` on those edges are
split at the extra points (:func:`torchsurf.texture.boundary.fan_split`), so ``M*`` has no
T-junction. Vertex ids: ``M1``'s vertices keep theirs (ROI vertices take their new position), the
other nodes of ``C_Omega`` follow in node order, then the fan centroids.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import SolverError
from ..structures.topology import Topology
from ..texture.boundary import fan_split


@dataclass(frozen=True)
class Stitched:
    """``M*`` as arrays.

    Attributes:
        verts: (n*, 3); faces: (F*, 3) long.
        node_ids: (n_C,) long, the output vertex of each node of ``C_Omega``.
        boundary_nodes: (b*,) long, the nodes of ``dROI*`` (``dOmega``), in walk order.
        n_centroids: vertices added by fans split around a centroid.
    """

    verts: torch.Tensor
    faces: torch.Tensor
    node_ids: torch.Tensor
    boundary_nodes: torch.Tensor
    n_centroids: int


def stitch(target_verts: torch.Tensor, outer_faces: torch.Tensor, roi_loop: torch.Tensor, node_global: torch.Tensor,
           node_positions: torch.Tensor, mix_faces: torch.Tensor) -> Stitched:
    """Assemble ``M*``.

    Args:
        target_verts: (n1, 3) positions of ``M1``; outer_faces: (F_out, 3) faces of ``M1 \\ ROI``.
        roi_loop: (b,) ``M1`` ids of ``dROI`` in its walk order (from ``v1``, face orientation of
            the ROI).
        node_global: (n_C,) ``M1`` id of each node of ``C_Omega`` that is a ROI vertex, else -1.
        node_positions: (n_C, 3) the new positions ``V*``; mix_faces: (F_C, 3) faces of ``C_Omega``.
    Raises:
        SolverError: the boundary of ``C_Omega`` does not pass the ROI boundary in loop order.
    """
    n1, n_c = target_verts.shape[0], node_global.shape[0]
    new = node_global < 0
    node_ids = node_global.clone()
    node_ids[new] = n1 + torch.arange(int(new.sum()))
    verts = torch.cat([target_verts.clone(), node_positions[new]])
    verts[node_global[~new]] = node_positions[~new]
    walk = Topology(mix_faces, n_c).boundary_loops[0]
    start = torch.nonzero(node_global[walk] == roi_loop[0]).reshape(-1)
    if start.numel() != 1:
        raise SolverError("the boundary of the mixed triangulation misses the ROI's first boundary vertex")
    walk = walk.roll(-int(start[0]))
    position = {int(v): t for t, v in enumerate(roi_loop.tolist())}
    points, t = [[] for _ in range(roi_loop.numel())], -1
    for node in walk.tolist():
        g = int(node_global[node])
        if g >= 0 and g in position:
            if position[g] != t + 1:
                raise SolverError("the boundary of the mixed triangulation passes the ROI boundary out of order")
            t += 1
        else:
            points[t].append(int(node_ids[node]))
    if t != roi_loop.numel() - 1:
        raise SolverError("the boundary of the mixed triangulation misses ROI boundary vertices")
    split, centroids = fan_split(outer_faces, verts, roi_loop, [torch.tensor(p, dtype=torch.long) for p in points],
                                 verts.shape[0])
    faces = torch.cat([split, node_ids[mix_faces]])
    return Stitched(torch.cat([verts, centroids]), faces, node_ids, walk, int(centroids.shape[0]))
