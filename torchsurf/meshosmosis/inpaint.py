"""Mesh inpainting by osmosis on Normal-Controlled Coordinates (thesis Algorithm 6, spec ch. 7 §2).

Pipeline on one mesh ``M`` with a region of interest ``ROI`` (V,) bool (in repair mode ``M`` is the
input with its ROI replaced by a bi-Laplacian fairing by default, ``initial="faired"``: the
reconstruction's ``N_w`` then comes from a smooth patch, as in hole filling, not from the damage):

1. NCC of ``M``: ``delta_N = N_w V`` (:func:`~torchsurf.descriptors.normal_controlled_coordinates`);
2. offset (7.15) ``u_R = delta_N - m``, ``m_c = min_i delta_ic - eps range_c`` (per channel, over
   all of ``M``), so ``u_R > 0``;
3. drift (7.16): the canonical ``theta = (u_Rj - u_Ri) / (u_Rj + u_Ri)`` on edges with both ends
   outside the ROI, 0 on edges touching it (pure diffusion there), one drift per channel;
4. osmosis from ``u_0 = u_R`` (7.17) until the stop rule (7.14), then ``delta* = u* + m`` (7.18);
5. reconstruction (1.33): ``min |N_w V - delta*|^2`` with ``N_w`` of ``M`` (not updated).

Two modes. Sub-mesh (default, §2.5): ``M_S`` = ROI plus ``r_S`` rings; osmosis on the graph of
``M_S`` with ``u = u_R`` held on ``∂M_S`` (its vertices with a neighbour outside), and the square
reconstruction ``N_FF V_F = delta*_F - N_FB V_B`` on the free vertices ``F = M_S \\ ∂M_S``; all
other vertices stay bit-identical. Whole mesh (``submesh_rings=None``): Neumann osmosis, whose
steady state is only fixed up to its mass, and the least-squares reconstruction with one anchor
per component (§2.4). The mass bias (pitfall 2): outside the ROI ``u* ~ c u_R``, so
``delta* ~ c delta_N + (1 - c) m``, a constant field that bends the whole reconstruction; ``c``
(the median of ``u*/u_R`` on the preserved free vertices) is reported in both modes, and is 1
up to the boundary layer of the ROI under Dirichlet data.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from ..descriptors import normal_controlled_coordinates
from ..descriptors.constraints import no_constraints
from ..descriptors.linear import LinearDecoder
from ..errors import InputError
from ..ops.graphs import mesh_graph
from ..osmosis.drift import canonical_theta, edge_drift_mask
from ..osmosis.graph import evolve_graph
from ..restoration.holes import check_single_manifold, close_holes, fair
from ..restoration.metrics import hausdorff
from ..structures.meshes import Meshes
from .inpaint_params import InpaintParams, load_inpaint_params
from .inpaint_region import anchors, check_roi, dilate, outer_rim

#: ``roi`` value that closes every boundary loop with a coarse patch and inpaints patch + rim.
HOLES = "holes"


@dataclass
class InpaintResult:
    """Outcome of :func:`inpaint_mesh`.

    Attributes:
        mesh: the repaired mesh ``M*`` (a batch of one; with ``roi="holes"`` it has the patches).
        source: the input in the output's connectivity (with ``roi="holes"``: with its coarse
            patches); the "before" of the Hausdorff distances.
        initial: ``M``, whose NCC the osmosis and the reconstruction use: ``source``, or with
            ``initial="faired"`` the source with a faired ROI.
        roi: (V,) bool ROI over ``mesh``'s vertices.
        submesh: (V,) bool the vertices that were solved for (``M_S \\ ∂M_S``, or all but the
            anchors in whole-mesh mode); every other vertex equals the input's.
        delta: (V, 3) NCC ``delta_N`` of ``M``; delta_star: (V, 3) ``delta*`` after the osmosis.
        offset: (3,) ``m`` of (7.15).
        info: ``iterations``, ``converged``, ``residual`` (``|A u| / |u|`` on free rows), ``c``
            (3,) the mass bias per channel (1 when no preserved vertex is free, e.g. ``r_S = 1``),
            ``mass0`` / ``mass`` (3,) over the osmosis graph, ``vertices`` / ``roi_vertices`` /
            ``free`` counts, ``seconds``; with a reference also ``hausdorff_before`` / ``hausdorff_after``
            (symmetric, over the ROI's faces) and ``ratio`` (before / after).
    """

    mesh: Meshes
    source: Meshes
    initial: Meshes
    roi: torch.Tensor
    submesh: torch.Tensor
    delta: torch.Tensor
    delta_star: torch.Tensor
    offset: torch.Tensor
    info: dict = field(default_factory=dict)


def roi_hausdorff(mesh: Meshes, reference: Meshes, roi: torch.Tensor, samples: int = 2000) -> float:
    """Symmetric Hausdorff distance between the ROI's closed stars (the faces with a corner in
    ``roi`` (V,) bool) of ``mesh`` and of ``reference`` (same connectivity, one mesh each)."""
    if not torch.equal(mesh.faces_packed(), reference.faces_packed()):
        raise InputError("inpaint_mesh: the reference must have the inpainted mesh's connectivity (same faces)")
    f = mesh.faces_packed()
    star = f[roi[f].any(1)]
    if star.shape[0] == 0:
        return 0.0
    used, local = torch.unique(star, return_inverse=True)  # only the star's vertices are query points
    a = Meshes(mesh.verts_packed().detach()[used], local, validate=False)
    b = Meshes(reference.verts_packed().detach()[used], local, validate=False)
    return float(hausdorff(a, b, samples=samples).max[0])


def mass_bias(u: torch.Tensor, u_ref: torch.Tensor, where: torch.Tensor) -> torch.Tensor:
    """(C,) ``c``: the median of ``u / u_ref`` (n, C) over the rows ``where`` (n,) bool (ones
    when empty), spec pitfall 2."""
    if not bool(where.any()):
        return u.new_ones(u.shape[1])
    return (u[where] / u_ref[where]).median(0).values


def ncc_offset(delta: torch.Tensor, eps: float) -> torch.Tensor:
    """(C,) ``m`` of (7.15): per channel ``min - eps * (max - min)`` of ``delta`` (n, C), so that
    ``delta - m >= eps * range > 0`` (a flat channel uses range 1)."""
    lo, hi = delta.min(0).values, delta.max(0).values
    span = hi - lo
    return lo - eps * torch.where(span > 0, span, torch.ones_like(span))


def inpaint_drift(u_ref: torch.Tensor, edges: torch.Tensor, roi: torch.Tensor) -> torch.Tensor:
    """(C, E) drift (7.16) on ``edges`` (E, 2): canonical for ``u_ref`` (n, C) > 0 where both
    ends lie outside ``roi`` (n,) bool, 0 on edges touching the ROI."""
    return canonical_theta(u_ref.T, edges.T) * edge_drift_mask(~roi, edges.T, "both")


def _prepare(meshes: Meshes, roi, params: InpaintParams) -> tuple[Meshes, Meshes, torch.Tensor]:
    """``(source, M, roi mask)`` (see :class:`InpaintResult`)."""
    check_single_manifold(meshes, "inpaint_mesh")
    repair = not isinstance(roi, str)
    if not repair:
        if roi != HOLES:
            raise InputError(f"inpaint_mesh: roi must be a vertex mask, vertex ids or {HOLES!r}, got {roi!r}")
        if not meshes.topology.boundary_loops:
            raise InputError("inpaint_mesh: roi='holes' needs a mesh with holes; this one is closed")
        filled = close_holes(meshes, keep_longest_open=params.keep_longest_open, fairing=params.patch_fairing)
        meshes, roi = filled.meshes, filled.damaged_vertices
    mask = check_roi(meshes, roi)
    if params.roi_rings:
        mask = check_roi(meshes, dilate(meshes, mask, params.roi_rings))
    if not (repair and params.initial == "faired" and bool(mask.any())):
        return meshes, meshes, mask
    v = meshes.verts_packed().detach()  # the ROI rebuilt like a hole's patch
    faired = fair(v.cpu().numpy(), meshes.faces_packed().cpu().numpy(), mask.cpu().numpy(), "bilaplacian", "cotan")
    return meshes, meshes.with_verts(torch.from_numpy(faired).to(v)), mask


def _evolve(sub: Meshes, u_ref: torch.Tensor, roi: torch.Tensor, fixed: torch.Tensor | None,
            params: InpaintParams, progress: bool):
    g = mesh_graph(sub, params.weights)
    theta = inpaint_drift(u_ref, g.edges, roi)
    return evolve_graph(g, u_ref, theta, tau=params.tau, scheme=params.scheme, tol=params.tol,
                        max_steps=params.max_steps, fixed=fixed, progress=progress)


def inpaint_mesh(meshes: Meshes, roi, params: InpaintParams | str | dict | None = None,
                 reference: Meshes | None = None, progress: bool = False) -> InpaintResult:
    """Repair the region ``roi`` of one mesh by osmosis on its NCC (thesis Algorithm 6).

    Args:
        meshes: a batch of one manifold, consistently oriented mesh ``M_1``.
        roi: the corrupted vertices **with their rim**: a (V,) bool mask or (k,) vertex ids
            (repair mode, ``M = M_1``), or ``"holes"``: close every boundary loop with a coarse
            patch (:func:`~torchsurf.restoration.holes.close_holes`) and inpaint patch + rim.
            An empty ROI returns ``M_1`` unchanged.
        params: :class:`InpaintParams`, a mapping or a YAML path (``None``: the defaults).
        reference: the undamaged mesh (the output's connectivity): adds the ROI Hausdorff
            distances before and after to ``info``.
        progress: show the osmosis progress bar.

    Returns:
        :class:`InpaintResult`.

    Raises:
        InputError: a batch, bad ``roi`` or parameters, an ROI covering a whole component.
        MeshError: non-manifold input, ROI on an open border or not disk-like
            (``roi_on_border``, ``roi_not_disk``).
    """
    t0 = time.perf_counter()
    params = load_inpaint_params(params)
    source, mesh, mask = _prepare(meshes, roi, params)
    v = mesh.verts_packed()
    n = v.shape[0]
    if params.anchor is not None and not 0 <= params.anchor < n:
        raise InputError(f"inpaint_mesh: anchor must be a vertex id in [0, {n}), got {params.anchor}")
    ncc = normal_controlled_coordinates(mesh)
    delta = ncc.delta
    m = ncc_offset(delta, params.eps)
    info = {"vertices": n, "roi_vertices": int(mask.sum())}
    if not bool(mask.any()):
        info.update(iterations=0, converged=True, residual=0.0, c=[1.0] * 3, free=0)
        result = InpaintResult(mesh, source, mesh, mask, torch.zeros_like(mask), delta, delta.clone(), m, info)
        return _finish(result, reference, params, t0)
    u_ref = delta - m
    if params.submesh_rings is None:
        region = torch.ones_like(mask)
        rim = torch.zeros_like(mask)
        if params.anchor is None:
            fixed_rec = anchors(mesh, mask)
        elif bool(mask[params.anchor]):
            raise InputError(f"inpaint_mesh: the anchor {params.anchor} lies in the ROI")
        else:
            fixed_rec = torch.zeros_like(mask).index_fill(0, torch.tensor([params.anchor], device=v.device), True)
        rows = torch.ones_like(mask)
    else:
        region = dilate(mesh, mask, params.submesh_rings)
        rim = outer_rim(mesh, region)
        fixed_rec = ~(region & ~rim)
        rows = ~fixed_rec
        if not params.restrict:  # the same Dirichlet problem on the whole graph
            region, rim = torch.ones_like(mask), fixed_rec
    ids = torch.nonzero(region).reshape(-1)
    local = torch.full((n,), -1, dtype=torch.long, device=v.device)
    local[ids] = torch.arange(ids.numel(), device=v.device)
    f = mesh.faces_packed()
    sub = Meshes(v.detach()[ids], local[f[region[f].all(1)]], validate=False)
    res = _evolve(sub, u_ref[ids], mask[ids], rim[ids] if params.submesh_rings is not None else None,
                  params, progress)
    u = res.u
    kept = ~mask[ids] & ~rim[ids]
    c = mass_bias(u, u_ref[ids], kept)
    if params.rescale and params.submesh_rings is None:
        u = u / c
    delta_star = delta.clone()
    delta_star[ids] = u + m
    decoder = LinearDecoder(ncc.operator, rows, fixed_rec, v.detach(), no_constraints(v))
    verts = decoder.solve(delta_star)
    verts = torch.where(fixed_rec[:, None], v.detach(), verts)
    info.update(iterations=int(res.iterations[0]), converged=bool(res.converged[0]),
                residual=float(res.residual[0]), c=c.tolist(), mass0=res.mass0[0].tolist(),
                mass=res.mass[0].tolist(), free=int((~fixed_rec).sum()))
    result = InpaintResult(mesh.with_verts(verts), source, mesh, mask, ~fixed_rec, delta, delta_star, m, info)
    return _finish(result, reference, params, t0)


def _finish(result: InpaintResult, reference: Meshes | None, params: InpaintParams, t0: float) -> InpaintResult:
    """Add the ROI Hausdorff distances of ``M`` and of the result to ``reference``."""
    result.info["seconds"] = time.perf_counter() - t0
    if reference is not None:
        before = roi_hausdorff(result.source, reference, result.roi, params.samples)
        after = roi_hausdorff(result.mesh, reference, result.roi, params.samples)
        result.info.update(hausdorff_before=before, hausdorff_after=after,
                           ratio=before / after if after > 0 else float("inf"))
    return result
