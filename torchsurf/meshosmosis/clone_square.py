"""S2 of mesh cloning (spec §1.3): the common parametrisation of a disk patch onto
``Omega = [0, 1]^2``.

The boundary loop, walked from ``v1`` in face orientation, is mapped counter-clockwise onto the
square: ``v1 -> (0, 0)``, the vertices whose cumulative arc-length fractions are nearest 1/4, 1/2,
3/4 are pinned to ``(1, 0)``, ``(1, 1)``, ``(0, 1)``, and the rest of each side is spread by arc
length. Pinning the corners in both patches makes both planar meshes tile the same square.
Interior vertices come from the fixed-boundary (Tutte-type) map of
:func:`torchsurf.texture.param.fixed_boundary_map`: cotangent weights (the discrete harmonic
map) by default, with an automatic fall-back to Floater's mean-value weights, which are
positive and so bijective on the convex square, when a cotangent triangle flips.

A triangle with all three corners on one side of the square would be flat; its interior edge
is split at the 3-D midpoint first (both neighbours 1 -> 2), which leaves the surface unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError, MeshError, SolverError
from ..texture.boundary import loop_edges
from ..texture.param import PARAM_WEIGHTS, fixed_boundary_map, signed_areas

SQUARE = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=torch.float64)


def square_boundary(positions: torch.Tensor, what: str = "patch") -> tuple[torch.Tensor, torch.Tensor]:
    """Map a closed polygon (n_b, 3) (its walk order, starting at ``v1``) onto ``dOmega``.

    Returns:
        uv: (n_b, 2) positions on the square's boundary, counter-clockwise from ``(0, 0)``;
        corners: (4,) long, the loop positions pinned at the four corners (``corners[0] = 0``).
    Raises:
        MeshError: ``problem="too_few_boundary_vertices"`` for fewer than 4 boundary vertices.
    """
    n = positions.shape[0]
    if n < 4:
        raise MeshError("too_few_boundary_vertices", f"the {what} boundary has {n} vertices; pinning the four "
                        "corners of the square needs at least 4")
    step = loop_edges(positions, torch.arange(n))
    s = torch.cat([step.new_zeros(1), step.cumsum(0)[:-1]])
    frac = s / step.sum()
    corners = [0]
    for j in (1, 2, 3):  # nearest fraction, kept strictly increasing with room for the rest
        k = int((frac - j / 4).abs().argmin())
        corners.append(min(max(k, corners[-1] + 1), n - 4 + j))
    ends = corners + [n]
    uv = positions.new_zeros(n, 2)
    total = float(step.sum())
    for j in range(4):
        a, b = ends[j], ends[j + 1]
        s_end = total if j == 3 else float(s[b])
        t = (s[a:b] - s[a]) / (s_end - float(s[a]))
        c0, c1 = SQUARE[j].to(positions), SQUARE[(j + 1) % 4].to(positions)
        uv[a:b] = c0 + t[:, None] * (c1 - c0)
    return uv, torch.tensor(corners, dtype=torch.long)


def split_flat_faces(verts: torch.Tensor, faces: torch.Tensor, loop: torch.Tensor, loop_uv: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Split the interior edge of every face whose three corners are collinear on ``dOmega``.

    Args:
        verts: (n, 3); faces: (F, 3); loop: (n_b,) walk order; loop_uv: (n_b, 2) its square map.
    Returns:
        verts (n + k, 3) (midpoints appended), faces (F + 2k... , 3) and ``k``, the edges split.
    """
    verts, faces = verts.clone(), faces.clone()
    on_rim = torch.full((verts.shape[0],), -1, dtype=torch.long)
    on_rim[loop] = torch.arange(loop.numel())
    nb = loop.numel()
    split = 0
    while True:
        rim = on_rim[faces]
        cand = torch.nonzero((rim >= 0).all(1)).reshape(-1)
        if cand.numel():
            area = signed_areas(loop_uv, rim[cand])
            cand = cand[area.abs() <= 1e-14]
        if not cand.numel():
            return verts, faces, split
        f = faces[int(cand[0])].tolist()
        r = [int(on_rim[v]) for v in f]
        c = next(c for c in range(3) if (r[(c + 1) % 3] - r[c]) % nb not in (1, nb - 1))
        a, b = f[c], f[(c + 1) % 3]  # an edge of the face that is no boundary edge
        mid = verts.shape[0]
        verts = torch.cat([verts, 0.5 * (verts[a] + verts[b])[None]])
        on_rim = torch.cat([on_rim, on_rim.new_full((1,), -1)])
        new, keep = [], torch.ones(faces.shape[0], dtype=torch.bool)
        for fi in torch.nonzero((faces == a).any(1) & (faces == b).any(1)).reshape(-1).tolist():
            g = faces[fi].tolist()
            k = g.index(a)
            g = g[k:] + g[:k]  # a first; then the face is (a, b, x) or (a, x, b)
            if g[1] == b:
                new += [[a, mid, g[2]], [mid, b, g[2]]]
            else:
                new += [[a, g[1], mid], [mid, g[1], b]]
            keep[fi] = False
        faces = torch.cat([faces[keep], torch.tensor(new, dtype=torch.long)])
        split += 1


@dataclass(frozen=True)
class SquareMap:
    """A disk patch mapped onto ``[0, 1]^2``.

    Attributes:
        verts: (n, 3) positions (the input's, then any midpoints of split edges).
        faces: (F, 3) long, local ids, counter-clockwise in the plane.
        loop: (n_b,) long, the boundary walk from ``v1``.
        uv: (n, 2) parametric positions.
        corners: (4,) long vertex ids pinned at ``(0,0), (1,0), (1,1), (0,1)``.
        weights: the weights used (``"mean_value"`` after a cotangent fall-back).
        n_split: interior edges split to remove flat boundary triangles.
    """

    verts: torch.Tensor
    faces: torch.Tensor
    loop: torch.Tensor
    uv: torch.Tensor
    corners: torch.Tensor
    weights: str
    n_split: int


def square_map(verts: torch.Tensor, faces: torch.Tensor, loop: torch.Tensor, weights: str = "cotan",
               what: str = "patch") -> SquareMap:
    """S2 for one patch: boundary onto the square (:func:`square_boundary`), flat boundary
    triangles split (:func:`split_flat_faces`), interior by the fixed-boundary map.

    Args:
        verts: (n, 3); faces: (F, 3) long local ids; loop: (n_b,) walk order from ``v1``.
        weights: ``"cotan"`` (falls back to ``"mean_value"`` if a triangle flips),
            ``"mean_value"`` or ``"uniform"``.
    Raises:
        SolverError: a flipped triangle even with positive weights (not a valid disk).
    """
    if weights not in PARAM_WEIGHTS:
        raise InputError(f"parametrisation weights must be one of {PARAM_WEIGHTS}, got {weights!r}")
    loop_uv, corners = square_boundary(verts[loop], what)
    verts, faces, n_split = split_flat_faces(verts, faces, loop, loop_uv)
    uv = fixed_boundary_map(verts, faces, loop, loop_uv, weights)
    if weights == "cotan" and not bool((signed_areas(uv, faces) > 0).all()):
        weights = "mean_value"
        uv = fixed_boundary_map(verts, faces, loop, loop_uv, weights)
    if not bool((signed_areas(uv, faces) > 0).all()):
        raise SolverError(f"the {what} parametrisation has flipped or flat triangles even with {weights} weights")
    return SquareMap(verts, faces, loop, uv, loop[corners], weights, n_split)
