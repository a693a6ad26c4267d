"""Disk parametrisation onto the common unit circle ``Omega`` (spec §7 step 5).

Both ``P`` and the texture's flat rest grid are mapped by a Tutte-type fixed-boundary map
(thesis (1.9)): the boundary loop is pinned on the unit circle at prescribed angles and every
interior vertex is the weighted mean of its neighbours, ``(I - W) u = 0`` with row-stochastic
``W``. Floater's mean-value weights (the default) are positive, so with the convex (circular)
boundary the map is a bijection (Tutte / Floater); cotangent weights are the harmonic choice
and may fold on obtuse triangles.
"""

from __future__ import annotations

import math

import torch

from ..errors import InputError
from ..linalg import Restriction, solve, spmm
from ..ops.laplacian import laplacian
from ..structures.meshes import Meshes

PARAM_WEIGHTS = ("mean_value", "cotan", "uniform")


def circle_angles(positions: torch.Tensor) -> torch.Tensor:
    """(n,) angles ``theta_k = 2 pi s_k / L`` of a closed polygon (n, 3): ``s_k`` the arc length
    from vertex 0 to vertex ``k``, ``L`` the perimeter (spec §7 step 5)."""
    step = (positions.roll(-1, 0) - positions).norm(dim=1)
    s = torch.cat([step.new_zeros(1), step.cumsum(0)[:-1]])
    return 2 * math.pi * s / step.sum()


def tutte_disk(verts: torch.Tensor | Meshes, faces: torch.Tensor | None, loop: torch.Tensor, angles: torch.Tensor,
               weights: str = "mean_value") -> torch.Tensor:
    """(V, 2) fixed-boundary map of a disk mesh onto the unit circle.

    Args:
        verts: (V, 3) float64 positions; faces: (F, 3) long (every vertex used). Or ``verts`` a
            one-mesh :class:`Meshes` (its cached topology is reused) and ``faces`` ``None``.
        loop: (n_b,) the boundary loop; angles: (n_b,) its angles on the circle (increasing for
            a counter-clockwise image).
        weights: ``"mean_value"``, ``"cotan"`` or ``"uniform"``, normalised per row.
    """
    rim = torch.stack([torch.cos(angles), torch.sin(angles)], 1)
    return fixed_boundary_map(verts, faces, loop, rim, weights)


def fixed_boundary_map(verts: torch.Tensor | Meshes, faces: torch.Tensor | None, loop: torch.Tensor,
                       loop_uv: torch.Tensor, weights: str = "mean_value") -> torch.Tensor:
    """(V, 2) Tutte-type map (thesis (1.9)) of a disk mesh with ``loop`` (n_b,) pinned at
    ``loop_uv`` (n_b, 2): every other vertex is the ``weights``-weighted (row-normalised) mean of
    its neighbours. Bijective for positive weights and a convex boundary polygon. ``verts`` and
    ``faces`` as in :func:`tutte_disk`."""
    if weights not in PARAM_WEIGHTS:
        raise InputError(f"parametrisation weights must be one of {PARAM_WEIGHTS}, got {weights!r}")
    if isinstance(verts, Meshes):
        if faces is not None or len(verts) != 1:
            raise InputError("a disk map of a Meshes takes one mesh and faces=None (the mesh's own)")
        mesh = verts
    else:
        mesh = Meshes(verts, faces, validate=False)
    verts = mesh.verts_packed()
    n = verts.shape[0]
    L = laplacian(mesh, weights, "row")
    uv = verts.new_zeros(n, 2)
    uv[loop] = loop_uv.to(verts)
    free = torch.ones(n, dtype=torch.bool, device=verts.device)
    free[loop] = False
    if not bool(free.any()):
        return uv
    inner, _ = Restriction(L.indices(), free, free)(L)
    rim, _ = Restriction(L.indices(), free, ~free)(L)
    uv[free] = solve(inner, -spmm(rim, uv[~free]))  # the fixed boundary moved to the right-hand side
    return uv


def signed_areas(uv: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F,) signed areas of the faces in the plane (positive: counter-clockwise)."""
    p = uv[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
