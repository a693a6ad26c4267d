"""Classic denoising baselines, batched over a packed :class:`~torchsurf.Meshes`.

* :func:`taubin_smoothing`: lambda|mu smoothing (G. Taubin, *A signal processing approach to
  fair surface design*, SIGGRAPH 1995).
* :func:`bilateral_normal_filtering`: the local iterative scheme of Y. Zheng, H. Fu, O. K.-C. Au,
  C.-L. Tai, *Bilateral normal filtering for mesh denoising*, IEEE TVCG 17(10), 2011, with the
  defaults of its implementation in ``bldeng/GuidedDenoising`` (the code the thesis compared
  against; spec §4.3).

Both return new packed vertices (V, 3) with the input's connectivity (``meshes.with_verts(out)``
gives the batch); inputs are never modified. Every step is a gather / ``index_add`` over packed
tensors, so all meshes of the batch advance together and each mesh's result equals the result
of running it alone.
"""

from __future__ import annotations

import warnings

import torch

from ..errors import InputError
from ..linalg.pattern import SparsityPattern
from ..linalg.sparse import csr_mm
from ..ops.geometry import face_areas, face_normals, per_mesh_mean
from ..ops.laplacian import WEIGHTS, halfedge_weights
from ..structures.meshes import Meshes, check_meshes

NEIGHBOURS = ("vertex", "edge")


def _check_count(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


# ---- Taubin lambda|mu ----------------------------------------------------------------------
class Umbrella:
    """``K V = sum_j w_ij (v_j - v_i) / sum_j w_ij`` (zero where a vertex has no weight) as one
    CSR product ``W V`` over the half-edges sorted by origin, minus ``V``."""

    def __init__(self, origin: torch.Tensor, target: torch.Tensor, w: torch.Tensor, n_verts: int):
        order = torch.argsort(origin * n_verts + target)
        pattern = SparsityPattern(torch.stack([origin[order], target[order]]), (n_verts, n_verts))
        deg = w.new_zeros(n_verts).index_add(0, origin, w)
        self.weights = pattern.csr(w[order] / torch.where(deg != 0, deg, torch.ones_like(deg))[origin[order]])
        self.moves = (deg != 0)[:, None]

    def __call__(self, verts: torch.Tensor) -> torch.Tensor:
        return torch.where(self.moves, csr_mm(self.weights, verts) - verts, 0.0)


def taubin_smoothing(meshes: Meshes, iterations: int = 10, lam: float = 0.5, mu: float = -0.53,
                     weights: str = "uniform") -> torch.Tensor:
    """Taubin's lambda|mu smoothing: each iteration is ``V += lam * K V`` then ``V += mu * K V``.

    ``K V`` is the normalised umbrella ``sum_j w_ij (v_j - v_i) / sum_j w_ij``. The shrinking
    step (``lam > 0``) is followed by an inflating one (``mu < -lam``), a low-pass filter with
    pass-band ``k_PB = 1/lam + 1/mu`` (0.11 for the defaults) that removes noise without the
    shrinkage of plain Laplacian smoothing, which is the special case ``mu = 0``. The weights
    are those of :func:`~torchsurf.ops.halfedge_weights` (``"uniform"``, ``"scale_umbrella"``
    = Fujiwara, ``"cotan"``, ...) computed once on the input, so the filter is linear as in
    Taubin 1995. Boundary vertices move too (open meshes shrink along their boundary).

    Args:
        meshes: the batch (any number of meshes).
        iterations: number of lambda|mu pairs (>= 0).
        lam: positive shrinking factor; mu: non-positive inflating factor.

    Returns:
        (V, 3) smoothed packed vertices.
    """
    check_meshes(meshes, "taubin_smoothing")
    _check_count(iterations, "iterations", 0)
    if not lam > 0 or not mu <= 0:
        raise InputError(f"taubin_smoothing needs lam > 0 and mu <= 0 (typically mu < -lam), got lam={lam}, mu={mu}")
    if weights not in WEIGHTS:
        raise InputError(f"weights must be one of {WEIGHTS}, got {weights!r}")
    edges = meshes.topology.edges
    origin, target = edges.reshape(-1), edges.flip(1).reshape(-1)  # half-edge slot order
    verts = meshes.verts_packed().detach()
    umbrella = Umbrella(origin, target, halfedge_weights(meshes.detach(), weights).detach(), verts.shape[0])
    for _ in range(iterations):
        verts = verts + lam * umbrella(verts)
        verts = verts + mu * umbrella(verts)
    return verts


# ---- bilateral normal filtering --------------------------------------------------------------
def face_neighbour_pairs(meshes: Meshes, neighbours: str = "vertex") -> tuple[torch.Tensor, torch.Tensor]:
    """Directed pairs ``(i, j)`` of distinct neighbouring faces, sorted by ``i`` then ``j``.

    Args:
        neighbours: ``"vertex"`` (faces sharing at least one vertex; the 1-ring of the face)
            or ``"edge"`` (faces sharing an edge, at most three).

    Returns:
        i, j: (P,) long packed face indices; both directions are listed. Pairs never cross
        meshes of the batch.
    """
    check_meshes(meshes, "face_neighbour_pairs")
    if neighbours not in NEIGHBOURS:
        raise InputError(f"neighbours must be one of {NEIGHBOURS}, got {neighbours!r}")
    topo = meshes.topology
    n_faces = topo.faces.shape[0]
    if neighbours == "edge":
        ef = topo.edge_faces[topo.edge_faces[:, 1] >= 0]
        key = torch.cat([ef[:, 0] * n_faces + ef[:, 1], ef[:, 1] * n_faces + ef[:, 0]])
        key = torch.unique(key)
        return key // n_faces, key % n_faces
    # faces sharing a vertex: the off-diagonal pattern of (face-vertex incidence) times its
    # transpose, which a sparse product gives sorted and unique (4.5x faster than pairing the
    # corners of every vertex and sorting the pairs)
    faces = topo.faces
    rows = torch.arange(n_faces, device=faces.device).repeat_interleave(3)
    incidence = torch.sparse_coo_tensor(torch.stack([rows, faces.reshape(-1)]),
                                        torch.ones(rows.shape[0], device=faces.device), (n_faces, topo.n_verts),
                                        check_invariants=False)
    with warnings.catch_warnings():  # torch flags its sparse kernels as "beta" on first use
        warnings.simplefilter("ignore", UserWarning)
        ij = torch.sparse.mm(incidence, incidence.t()).coalesce().indices()
    distinct = ij[0] != ij[1]
    return ij[0][distinct], ij[1][distinct]


def _face_centroids(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    return verts[faces].mean(1)


def _mean_adjacent_centroid_distance(meshes: Meshes, centroid: torch.Tensor) -> torch.Tensor:
    """(B,) mean distance between the centroids of edge-adjacent faces, per mesh."""
    ef = meshes.topology.edge_faces
    inner = ef[:, 1] >= 0
    fa, fb = ef[inner, 0], ef[inner, 1]
    dist = (centroid[fa] - centroid[fb]).norm(dim=1)
    return per_mesh_mean(dist, meshes.face_batch[fa], len(meshes))


def _per_mesh_positive(value, meshes: Meshes, name: str) -> torch.Tensor:
    """(B,) from a positive scalar or one positive value per mesh."""
    t = torch.as_tensor(value, dtype=meshes.dtype).reshape(-1).to(meshes.device)
    if t.numel() not in (1, len(meshes)) or not bool(torch.isfinite(t).all()) or not bool((t > 0).all()):
        raise InputError(f"{name} must be positive and finite, one value or one per mesh ({len(meshes)}); "
                         f"got {t.tolist()}")
    return t.expand(len(meshes))


def _pair_sq_distance(x: torch.Tensor, i: torch.Tensor, j: torch.Tensor, a: torch.Tensor, b: torch.Tensor,
                      out: torch.Tensor) -> torch.Tensor:
    """``|x_i - x_j|²`` (P,) for rows ``x`` (N, 3) and pairs ``i, j`` (P,), into ``out``, with
    ``a`` and ``b`` (P,) as scratch; the coordinates are summed in order, as ``.sum(1)`` does."""
    for k, column in enumerate(x.t().contiguous()):
        torch.index_select(column, 0, i, out=a)
        torch.index_select(column, 0, j, out=b)
        a.sub_(b).square_()
        out.copy_(a) if k == 0 else out.add_(a)
    return out


def filter_face_normals(meshes: Meshes, iterations: int = 20, sigma_r=0.35, sigma_s=None,
                        neighbours: str = "vertex") -> torch.Tensor:
    """(F, 3) bilaterally filtered unit face normals (Zheng et al. 2011, local scheme).

    Jacobi iterations ``n_i <- normalize(sum_j A_j W_s(|c_i - c_j|) W_r(|n_i - n_j|) n_j)``
    over the neighbours ``j != i`` of face ``i`` (:func:`face_neighbour_pairs`), with Gaussians
    ``W(x) = exp(-x^2 / (2 sigma^2))``. Areas ``A_j`` and centroids ``c_j`` are those of the
    input mesh (fixed over the iterations). A face whose weights all vanish keeps its normal.

    Args:
        sigma_r: range width on normal differences (GuidedDenoising's "sigma_s", 0.35), a
            float or (B,) values.
        sigma_s: spatial width, a float or (B,) values; default (``None``) the mean distance
            between centroids of edge-adjacent faces of each mesh.
    """
    check_meshes(meshes, "filter_face_normals")
    _check_count(iterations, "normal iterations", 0)
    verts, faces = meshes.verts_packed().detach(), meshes.faces_packed()
    centroid = _face_centroids(verts, faces)
    if sigma_s is None:
        sigma_s = _mean_adjacent_centroid_distance(meshes, centroid)
    s_s = _per_mesh_positive(sigma_s, meshes, "sigma_s")
    s_r = _per_mesh_positive(sigma_r, meshes, "sigma_r")
    i, j = face_neighbour_pairs(meshes, neighbours)
    mesh_of_pair = meshes.face_batch[i]
    # pair-sized work in three reused buffers: at millions of pairs, fresh temporaries cost more
    # in page faults than the arithmetic; 1-D gathers are 3x faster than row gathers
    a, b, gap = (torch.empty(i.shape[0], dtype=verts.dtype, device=verts.device) for _ in range(3))
    spatial = _pair_sq_distance(centroid, i, j, a, b, gap).div_(s_s[mesh_of_pair] ** 2)
    base = face_areas(verts, faces)[j].mul_(spatial.mul_(-0.5).exp_())  # fixed part of the weight
    inv_range = 0.5 / s_r[mesh_of_pair] ** 2
    normals = face_normals(verts, faces)
    # the pairs are sorted by (i, j): the weighted neighbour sums are one CSR product
    pattern = SparsityPattern(torch.stack([i, j]), (faces.shape[0], faces.shape[0]))
    for _ in range(iterations):
        _pair_sq_distance(normals, i, j, a, b, gap)
        w = torch.mul(gap, inv_range, out=b).neg_().exp_().mul_(base)
        acc = csr_mm(pattern.csr(w), normals)
        length = acc.norm(dim=1, keepdim=True)
        normals = torch.where(length > 0, acc / length.clamp(min=torch.finfo(acc.dtype).tiny), normals)
    return normals


def update_vertices(meshes: Meshes, normals: torch.Tensor, iterations: int = 10,
                    fixed_boundary: bool = True) -> torch.Tensor:
    """(V, 3) vertices fitted to face normals (Sun et al. 2007, as used by Zheng et al. 2011).

    Jacobi iterations ``v_i += 1/|F_i| sum_{f in F_i} n_f (n_f . (c_f - v_i))`` with the face
    centroids ``c_f`` recomputed from the current vertices at each iteration.

    Args:
        normals: (F, 3) target unit face normals.
        fixed_boundary: keep boundary vertices in place (as GuidedDenoising does).
    """
    check_meshes(meshes, "update_vertices")
    _check_count(iterations, "vertex iterations", 0)
    faces = meshes.faces_packed()
    if tuple(normals.shape) != tuple(faces.shape):
        raise InputError(f"update_vertices: normals must have shape {tuple(faces.shape)}, got {tuple(normals.shape)}")
    verts = meshes.verts_packed().detach()
    corner_vert = faces.reshape(-1)
    corner_normal = normals.repeat_interleave(3, dim=0)  # (3F, 3), corner order
    count = torch.bincount(corner_vert, minlength=verts.shape[0]).to(verts.dtype)
    move = count > 0
    if fixed_boundary:
        move = move & ~meshes.topology.is_boundary_vertex
    scale = torch.where(move, 1 / count.clamp(min=1), torch.zeros_like(count))[:, None]
    for _ in range(iterations):
        centroid = _face_centroids(verts, faces).repeat_interleave(3, dim=0)
        offset = ((centroid - verts[corner_vert]) * corner_normal).sum(1, keepdim=True) * corner_normal
        verts = verts + scale * torch.zeros_like(verts).index_add(0, corner_vert, offset)
    return verts


def bilateral_normal_filtering(meshes: Meshes, normal_iterations: int = 20, vertex_iterations: int = 10,
                               sigma_r=0.35, sigma_s=None, neighbours: str = "vertex",
                               fixed_boundary: bool = True) -> torch.Tensor:
    """Bilateral normal filtering for mesh denoising (Zheng et al. 2011), local scheme.

    :func:`filter_face_normals` (``normal_iterations`` Jacobi passes of the bilateral filter on
    face normals), then :func:`update_vertices` (``vertex_iterations`` passes). Defaults are
    those of ``bldeng/GuidedDenoising``: vertex-sharing neighbours without the face itself,
    ``sigma_s`` = 1 x mean distance between centroids of edge-adjacent faces, ``sigma_r = 0.35``,
    20 normal and 10 vertex iterations, fixed boundary.

    Returns:
        (V, 3) denoised packed vertices.
    """
    normals = filter_face_normals(meshes, normal_iterations, sigma_r, sigma_s, neighbours)
    return update_vertices(meshes, normals, vertex_iterations, fixed_boundary)
