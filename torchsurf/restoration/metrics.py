"""Restoration metrics of ch. 2 (spec §4.2) and an exact surface-to-surface Hausdorff distance.

The per-mesh metrics compare two vertex sets ``verts`` (result) and ``verts_gt`` (ground truth),
both (V, 3) packed over the batch ``meshes``, which supplies the shared connectivity. Each
returns one value per mesh, (B,):

* :func:`msae`: mean over faces of the squared normal angle, **in rad²** (the thesis' MSAE);
* :func:`mean_normal_angle`: mean normal angle **in degrees** (what GuidedDenoising's
  ``getMeanSquareAngleError`` really returns);
* :func:`vertex_error`: ``E_V = ||V - V_GT||_F / n_V`` (divided by ``n_V``, not its root).

:func:`hausdorff` compares two surfaces of any connectivity with exact point-to-triangle
distances (KD-tree on triangle centroids with a bound that makes the candidate search exact).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from scipy.spatial import cKDTree

from ..errors import InputError
from ..ops.geometry import face_areas, face_normals, per_mesh_mean
from ..structures.meshes import Meshes, check_meshes

# candidate pairs (points x triangles) evaluated at once, to bound memory
_PAIR_CHUNK = 1 << 21


def _check_pair(verts, verts_gt, meshes, where: str) -> Meshes:
    meshes = check_meshes(meshes, where)
    shape = tuple(meshes.verts_packed().shape)
    for name, v in (("verts", verts), ("verts_gt", verts_gt)):
        if not isinstance(v, torch.Tensor) or tuple(v.shape) != shape or not v.is_floating_point():
            got = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
            raise InputError(f"{where}: {name} must be a floating {shape} tensor (packed like meshes), got {got}")
    return meshes


def normal_angles(verts: torch.Tensor, verts_gt: torch.Tensor, meshes: Meshes) -> torch.Tensor:
    """(F,) angle in radians between the face normals of ``verts`` and of ``verts_gt``:
    ``arccos(clamp(<N_gt, N>, -1, 1))``. A zero-area face (zero normal) counts as pi/2."""
    meshes = _check_pair(verts, verts_gt, meshes, "normal_angles")
    faces = meshes.faces_packed()
    cos = (face_normals(verts, faces) * face_normals(verts_gt, faces)).sum(1)
    return torch.arccos(cos.clamp(-1.0, 1.0))


def msae(verts: torch.Tensor, verts_gt: torch.Tensor, meshes: Meshes) -> torch.Tensor:
    """(B,) mean squared angular error in **rad²**: ``mean_faces arccos²(clamp(<N_gt, N>))``
    (spec §4.2; tables print it x100)."""
    return per_mesh_mean(normal_angles(verts, verts_gt, meshes) ** 2, meshes.face_batch, len(meshes))


def mean_normal_angle(verts: torch.Tensor, verts_gt: torch.Tensor, meshes: Meshes) -> torch.Tensor:
    """(B,) mean angle between result and ground-truth face normals, in **degrees**."""
    angle = normal_angles(verts, verts_gt, meshes)
    return per_mesh_mean(torch.rad2deg(angle), meshes.face_batch, len(meshes))


def vertex_error(verts: torch.Tensor, verts_gt: torch.Tensor, meshes: Meshes) -> torch.Tensor:
    """(B,) ``E_V = ||V - V_GT||_F / n_V`` per mesh (Frobenius norm over the mesh's vertices,
    divided by the vertex count; in the mesh's own length unit)."""
    meshes = _check_pair(verts, verts_gt, meshes, "vertex_error")
    sq = ((verts - verts_gt) ** 2).sum(1)
    total = sq.new_zeros(len(meshes)).index_add(0, meshes.vertex_batch, sq)
    return total.sqrt() / meshes.num_verts_per_mesh().clamp(min=1).to(sq)


# ---- point-to-surface distances -----------------------------------------------------------
# Component-wise (x, y, z tuples of tensors): elementwise ops only, ~2x faster than
# reductions over a trailing dimension of size 3.
def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u, v):
    return u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]


def _sub(u, v):
    return u[0] - v[0], u[1] - v[1], u[2] - v[2]


def _segment_sq_distance(p, a, e) -> torch.Tensor:
    """Squared distance from ``p`` to the segment ``a + t e``, ``t in [0, 1]``."""
    ee = _dot(e, e)
    pa = _sub(p, a)
    t = (_dot(pa, e) / torch.where(ee > 0, ee, torch.ones_like(ee))).clamp(0.0, 1.0)
    return (pa[0] - t * e[0]) ** 2 + (pa[1] - t * e[1]) ** 2 + (pa[2] - t * e[2]) ** 2


def point_triangle_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Exact Euclidean distance from points to (solid) triangles, broadcasting over ``...``.

    Args:
        p, a, b, c: (..., 3) query points and triangle corners.

    Returns:
        (...,) distances. If the orthogonal projection of ``p`` falls inside the triangle the
        distance is the plane distance, otherwise the nearest of the three edges; degenerate
        (zero-area) triangles are treated as their edges.
    """
    p, a, b, c = (x.unbind(-1) for x in (p, a, b, c))
    ab, bc, ca = _sub(b, a), _sub(c, b), _sub(a, c)
    n = _cross(ab, _sub(c, a))
    nn = _dot(n, n)
    # (e x (p - q)) . n >= 0 for all three edges <=> the projection is inside (when nn > 0)
    inside = nn > 0
    for e, q in ((ab, a), (bc, b), (ca, c)):
        inside = inside & (_dot(_cross(e, _sub(p, q)), n) >= 0)
    plane = _dot(_sub(p, a), n) ** 2 / torch.where(nn > 0, nn, torch.ones_like(nn))
    edge = torch.minimum(torch.minimum(_segment_sq_distance(p, a, ab), _segment_sq_distance(p, b, bc)),
                         _segment_sq_distance(p, c, ca))
    return torch.where(inside, plane, edge).sqrt()


def point_surface_distance(points: torch.Tensor, verts: torch.Tensor, faces: torch.Tensor,
                           k0: int = 8) -> torch.Tensor:
    """(P,) exact distance from each point (P, 3) to the triangle surface ``(verts, faces)``.

    Candidates are the ``k`` triangles with the nearest centroids (``scipy.spatial.cKDTree``);
    with ``R`` the largest centroid-to-corner distance, a triangle whose centroid is farther
    than ``r_k`` is at least ``r_k - R`` away, so a point is final once its best exact
    distance is ``<= r_k - R``. ``k`` doubles (up to all triangles) for the other points, so the
    result equals the brute-force minimum over all triangles. A few very large triangles make
    ``R`` large and cost more candidates, never a wrong distance. CPU, float64.
    """
    tri = verts.detach().to("cpu", torch.float64)[faces.cpu()]  # (F, 3, 3)
    n_tri = tri.shape[0]
    if n_tri == 0:
        raise InputError("point_surface_distance: the target surface has no faces")
    centroid = tri.mean(1)
    radius = float((tri - centroid[:, None]).norm(dim=-1).max())
    tree = cKDTree(centroid.numpy())
    pts = points.detach().to("cpu", torch.float64)
    out = torch.empty(pts.shape[0], dtype=torch.float64)
    pending = torch.arange(pts.shape[0])
    k = min(k0, n_tri)
    while pending.numel():
        unresolved = []
        for chunk in torch.split(pending, max(1, _PAIR_CHUNK // k)):
            r, idx = tree.query(pts[chunk].numpy(), k)
            r = torch.as_tensor(r).reshape(-1, k)
            t = tri[torch.as_tensor(idx).reshape(-1, k)]  # (n, k, 3 corners, 3)
            d = point_triangle_distance(pts[chunk][:, None], t[:, :, 0], t[:, :, 1], t[:, :, 2]).min(1).values
            final = (r[:, -1] - radius >= d) | (k == n_tri)
            out[chunk[final]] = d[final]
            unresolved.append(chunk[~final])
        pending = torch.cat(unresolved)
        k = min(2 * k, n_tri)
    return out


def sample_surface(verts: torch.Tensor, faces: torch.Tensor, n: int, generator: torch.Generator | None = None
                   ) -> torch.Tensor:
    """(n, 3) points uniform in area on the triangles ``(verts, faces)`` (faces drawn with
    probability proportional to area, then ``sqrt``-warped barycentric coordinates)."""
    v = verts.detach().to("cpu", torch.float64)
    f = faces.cpu()
    area = face_areas(v, f)
    if n == 0 or not bool((area > 0).any()):
        return v.new_zeros(0, 3)
    pick = torch.multinomial(area, n, replacement=True, generator=generator)
    r1, r2 = torch.rand(2, n, dtype=torch.float64, generator=generator)
    s = r1.sqrt()
    bary = torch.stack([1 - s, s * (1 - r2), s * r2], 1)  # (n, 3) uniform on the triangle
    return (bary[:, :, None] * v[f[pick]]).sum(1)


@dataclass(frozen=True)
class SurfaceDistance:
    """Distances between two surfaces, one value per mesh pair of the batches.

    Attributes:
        max: (B,) Hausdorff distance (largest point-to-surface distance over the query points).
        mean: (B,) mean point-to-surface distance over the area-uniform samples (over the
            vertices when ``samples == 0``). Symmetric: the average of the two one-sided means.
    """

    max: torch.Tensor
    mean: torch.Tensor


def _one_sided(va, fa, vb, fb, samples: int, generator: torch.Generator) -> tuple[float, float]:
    """(max, mean) distance from the vertices and ``samples`` surface samples of A to surface B."""
    extra = sample_surface(va, fa, samples, generator)
    d_vert = point_surface_distance(va, vb, fb)
    d_samp = point_surface_distance(extra, vb, fb) if extra.shape[0] else d_vert.new_zeros(0)
    mean = d_samp.mean() if d_samp.numel() else d_vert.mean()
    return float(torch.cat([d_vert, d_samp]).max()), float(mean)


def hausdorff(mesh_a: Meshes, mesh_b: Meshes, symmetric: bool = True, samples: int = 10_000,
              seed: int = 0) -> SurfaceDistance:
    """Hausdorff (max) and mean distance from surface A to surface B, pair by pair.

    The query points of A are its vertices plus ``samples`` area-uniform samples on its faces
    (seeded by ``seed``, so results are reproducible); each point's distance to B is the exact
    point-to-triangle minimum over all of B's faces (:func:`point_surface_distance`). The max
    is therefore a lower bound of the continuous one-sided Hausdorff distance that tightens
    with ``samples``; it is exact when the farthest point of A is a vertex (e.g. a plane vs a
    shifted plane). ``symmetric=True`` takes the max of both directions.

    Args:
        mesh_a, mesh_b: batches of equal length (typically one mesh each); mesh ``b`` of A is
            compared with mesh ``b`` of B. Connectivities may differ. Each pair builds its own
            KD-tree (a Python loop over pairs; the per-pair work is vectorised).
        samples: surface samples per mesh (>= 0) in addition to the vertices.

    Returns:
        :class:`SurfaceDistance` of (B,) float64 CPU tensors.
    """
    check_meshes(mesh_a, "hausdorff")
    check_meshes(mesh_b, "hausdorff")
    if len(mesh_a) != len(mesh_b):
        raise InputError(f"hausdorff compares batches of equal length, got {len(mesh_a)} and {len(mesh_b)}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise InputError(f"samples must be an integer >= 0, got {samples!r}")
    gen = torch.Generator().manual_seed(seed)
    worst, mean = [], []
    for va, fa, vb, fb in zip(mesh_a.verts_list(), mesh_a.faces_list(), mesh_b.verts_list(), mesh_b.faces_list()):
        ab = _one_sided(va, fa, vb, fb, samples, gen)
        ba = _one_sided(vb, fb, va, fa, samples, gen) if symmetric else ab
        worst.append(max(ab[0], ba[0]))
        mean.append(0.5 * (ab[1] + ba[1]))
    return SurfaceDistance(torch.tensor(worst, dtype=torch.float64), torch.tensor(mean, dtype=torch.float64))


def restoration_scores(meshes: Meshes, reference: Meshes, samples: int = 10_000) -> list[dict]:
    """Per mesh: ``msae_rad2``, ``mean_angle_deg``, ``E_V``, ``hausdorff_max`` and
    ``hausdorff_mean`` (symmetric) of a result against a reference of the same connectivity."""
    if not torch.equal(meshes.faces_packed(), reference.faces_packed()):
        raise InputError("the reference must have the result's connectivity (same faces)")
    v, gt = meshes.verts_packed(), reference.verts_packed()
    angle2, angle, ev = msae(v, gt, reference), mean_normal_angle(v, gt, reference), vertex_error(v, gt, reference)
    surface = hausdorff(meshes, reference, samples=samples)
    return [{"msae_rad2": float(angle2[b]), "mean_angle_deg": float(angle[b]), "E_V": float(ev[b]),
             "hausdorff_max": float(surface.max[b]), "hausdorff_mean": float(surface.mean[b])}
            for b in range(len(meshes))]
