"""Assembly of the output mesh ``M_T = (M_I \\ P) ∪ V*`` (spec §7 step 9).

Vertex order of ``M_T``: the base vertices that are not interior to ``P`` (input order), the
points inserted on ``b_P`` (refined-loop order), the centroids of the outer faces split around
a centre (see :mod:`torchsurf.texture.boundary`), then the interior texture vertices (texture
order). Faces: the outer faces (fan-split where they touch a refined edge), then ``T_S`` with
every ``b_S`` vertex identified with its matched refined ``b_P`` vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .boundary import RefinedLoop, fan_split
from .region import Region
from .textures import Texture


@dataclass(frozen=True)
class Assembly:
    """Connectivity and index maps of ``M_T``; positions come from :meth:`verts`.

    Attributes:
        faces: (F_T, 3) long.
        static_verts: (n_fixed, 3) positions of the first ``n_fixed`` vertices (kept base vertices,
            inserted ``b_P`` points, centroids), which do not depend on the solve.
        texture_interior: (n_S - n_bS,) long texture ids of the remaining vertices, in order.
        base_vertex: (V_T,) long base id of each vertex, -1 for new ones.
        texture_vertex: (V_T,) long texture id of each vertex (the matched ``b_S`` id on the seam),
            -1 for vertices outside the patch.
        texture_faces: (F_T,) bool, the faces of ``T_S``.
        seam: (n_bS,) long ``M_T`` ids of the refined ``b_P`` in loop order.
    """

    faces: torch.Tensor
    static_verts: torch.Tensor
    texture_interior: torch.Tensor
    base_vertex: torch.Tensor
    texture_vertex: torch.Tensor
    texture_faces: torch.Tensor
    seam: torch.Tensor

    @property
    def n_verts(self) -> int:
        return self.base_vertex.shape[0]

    def verts(self, texture_verts: torch.Tensor) -> torch.Tensor:
        """(V_T, 3) positions of ``M_T`` from the solved texture positions (n_S, 3)."""
        return torch.cat([self.static_verts.to(texture_verts), texture_verts[self.texture_interior]])


def assemble(base_verts: torch.Tensor, base_faces: torch.Tensor, region: Region, refined: RefinedLoop,
             offset: int, texture: Texture) -> Assembly:
    """Connectivity of ``M_T``.

    Args:
        base_verts: (V, 3), base_faces: (F, 3) of ``M_I``; region: ``P``.
        refined: ``b_P`` refined to ``n_bS`` vertices; offset: ``b_S[k] <-> refined[(k + offset) % n_bS]``.
        texture: ``M_S`` (its faces and ``b_S``).
    """
    n_v = base_verts.shape[0]
    keep = torch.ones(n_v, dtype=torch.bool)
    keep[region.interior] = False
    kept = torch.nonzero(keep).reshape(-1)
    new_id = torch.full((n_v,), -1, dtype=torch.long)
    new_id[kept] = torch.arange(kept.numel())
    inserted = refined.inserted
    n_kept, n_ins = kept.numel(), inserted.numel()
    seam = torch.empty(refined.source.shape[0], dtype=torch.long)
    original = refined.source >= 0
    seam[original] = new_id[refined.source[original]]
    seam[inserted] = n_kept + torch.arange(n_ins)
    # the ids of the points on edge t, ordered from loop[t]: the seam between original vertices t and t+1
    starts = torch.nonzero(original).reshape(-1)
    points = [seam[s + 1:s + 1 + int(c)] for s, c in zip(starts.tolist(), refined.counts.tolist())]
    static = torch.cat([base_verts[kept], refined.positions[inserted]])
    outer, centroids = fan_split(new_id[base_faces[~region.faces]], static, new_id[region.loop], points,
                                 n_kept + n_ins)
    static = torch.cat([static, centroids.to(static)])
    n_static = static.shape[0]
    n_b = texture.loop.shape[0]
    free = torch.ones(texture.n_verts, dtype=torch.bool)
    free[texture.loop] = False
    interior = torch.nonzero(free).reshape(-1)
    tex_id = torch.empty(texture.n_verts, dtype=torch.long)
    tex_id[interior] = n_static + torch.arange(interior.numel())
    tex_id[texture.loop] = seam[(torch.arange(n_b) + offset) % n_b]
    faces = torch.cat([outer, tex_id[texture.faces]])
    n_t = n_static + interior.numel()
    base_vertex = torch.full((n_t,), -1, dtype=torch.long)
    base_vertex[:n_kept] = kept
    texture_vertex = torch.full((n_t,), -1, dtype=torch.long)
    texture_vertex[tex_id] = torch.arange(texture.n_verts)
    texture_faces = torch.zeros(faces.shape[0], dtype=torch.bool)
    texture_faces[outer.shape[0]:] = True
    return Assembly(faces, static, interior, base_vertex, texture_vertex, texture_faces, seam)
