"""Steps 1-6 and 9 of Algorithm GTT (spec §7): everything before and around the decoders.

:func:`prepare_transfer` extracts ``P`` and ``b_P``, scales ``M_S`` by ``|b_P| / |b_S|`` (boundary
lengths of ``M_I`` and of ``V_S``), refines ``b_P`` to ``n_bS`` vertices, fixes the boundary
bijection, maps ``P`` (original vertices only) and the texture's flat rest grid onto the unit
circle with matched boundary angles (``theta_k`` from the arc length of ``b_S`` on the rest grid),
draws the soft constraints and builds the connectivity of ``M_T``. The decoders then only need
:attr:`TransferSetup.fixed`, :attr:`~TransferSetup.fixed_positions` and the constraints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from ..errors import InputError, MeshError
from ..ops.geometry import vertex_normals
from ..structures.meshes import Meshes, check_meshes
from .assemble import Assembly, assemble
from .boundary import RefinedLoop, boundary_offset, loop_edges, refine_loop
from .constraints import (
    ConstraintSet,
    constraint_targets,
    local_displacement,
    select_constraints,
    tangent_frames,
)
from .param import circle_angles, signed_areas, tutte_disk
from .params import TransferParams
from .region import Region, region_from
from .textures import (
    Texture,
    geometry_image_texture,
    height_field_texture,
    texture_from_mesh,
)


@dataclass(frozen=True)
class TransferSetup:
    """A prepared transfer (all float64 on the CPU; ids as in the docs of the fields' types).

    Attributes:
        params: the parameters.
        region: ``P``.
        texture: ``M_S`` scaled by ``scale`` (in its own place: ``V^(0) = V_S``).
        scale: ``|b_P| / |b_S|``.
        refined: ``b_P`` refined to ``n_bS`` vertices.
        offset: ``b_S[k] <-> refined[(k + offset) % n_bS]``.
        uv_region: (n_P, 2) ``Omega`` positions of ``region.vertices``.
        uv_texture: (n_S, 2) ``Omega`` positions of the texture vertices.
        constraints: the soft constraints ``C`` and targets ``v̄``.
        fixed: (n_S,) bool, the ``b_S`` vertices (Dirichlet).
        fixed_positions: (n_S, 3), the matched refined ``b_P`` positions on ``fixed`` rows, 0 elsewhere.
        assembly: connectivity and index maps of ``M_T``.
        timings: seconds per stage.
    """

    params: TransferParams
    region: Region
    texture: Texture
    scale: float
    refined: RefinedLoop
    offset: int
    uv_region: torch.Tensor
    uv_texture: torch.Tensor
    constraints: ConstraintSet
    fixed: torch.Tensor
    fixed_positions: torch.Tensor
    assembly: Assembly
    timings: dict


def texture_of(texture) -> Texture:
    """A :class:`Texture` from a Texture, a height-field :class:`Meshes`, an (H, W) height array
    or an (H, W, 3) geometry image."""
    if isinstance(texture, Texture):
        return texture
    if isinstance(texture, Meshes):
        return texture_from_mesh(texture)
    a = torch.as_tensor(texture)
    if a.ndim == 3:
        return geometry_image_texture(a)
    return height_field_texture(a)


def _check_bijective(uv: torch.Tensor, faces: torch.Tensor, what: str, weights: str) -> None:
    bad = torch.nonzero(signed_areas(uv, faces) <= 0).reshape(-1)
    if bad.numel():
        raise MeshError("parametrisation_folded", f"the disk map of {what} folds {bad.numel()} of {faces.shape[0]} "
                        f"faces with param_weights={weights!r}; use 'mean_value' (always bijective)", bad.tolist())


def prepare_transfer(base: Meshes, region, texture, params: TransferParams) -> TransferSetup:
    """Steps 1-6 and the connectivity of step 9 of Algorithm GTT (see the module doc).

    Args:
        base: ``M_I``, a batch of one valid mesh; region: a :class:`Region` or a bool vertex /
            face mask (:func:`~torchsurf.texture.region.region_from`); texture: see :func:`texture_of`.
    Raises:
        MeshError: ``region_not_disk``, ``texture_not_disk``, ``texture_without_boundary``,
            ``texture_folded``, ``boundary_count_mismatch``, ``parametrisation_folded``.
    """
    check_meshes(base, "transfer")
    if len(base) != 1:
        raise InputError(f"transfer takes a base batch of one mesh, got {len(base)}")
    if not isinstance(params, TransferParams):
        raise InputError(f"params must be TransferParams, got {type(params).__name__}")
    clock, timings = time.perf_counter(), {}

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    verts = base.verts_packed().detach().to("cpu", torch.float64)
    faces = base.faces_packed().cpu()
    reg = region_from(base, region)
    tex = texture_of(texture)
    lap("region")
    scale = float(loop_edges(verts, reg.loop).sum() / loop_edges(tex.verts, tex.loop).sum())
    tex = tex.scaled(scale)
    n_b = tex.loop.shape[0]
    refined = refine_loop(verts, reg.loop, n_b, params.refine)
    offset = boundary_offset(n_b, params.start_offset, params.seed, refined.positions, params.start_point)
    lap("boundary")
    theta = circle_angles(tex.rest[tex.loop])
    uv_tex = tutte_disk(tex.meshes(tex.rest), None, tex.loop, theta, params.param_weights)
    _check_bijective(uv_tex, tex.faces, "the texture", params.param_weights)
    local = torch.full((verts.shape[0],), -1, dtype=torch.long)
    local[reg.vertices] = torch.arange(reg.vertices.numel())
    p_faces = local[faces[reg.faces]]
    refined_theta = theta[(torch.arange(n_b) - offset) % n_b]
    original = refined.source >= 0
    uv_reg = tutte_disk(verts[reg.vertices], p_faces, local[refined.source[original]], refined_theta[original],
                        params.param_weights)
    _check_bijective(uv_reg, p_faces, "the region", params.param_weights)
    lap("parametrize")
    normals = vertex_normals(verts, faces)
    t_p, b_p = tangent_frames(verts[reg.vertices], p_faces, uv_reg, normals[reg.vertices])
    up = torch.zeros_like(tex.rest)
    up[:, 2] = 1.0
    t_s, b_s = tangent_frames(tex.rest, tex.faces, uv_tex, up)
    d_local = local_displacement(tex.displacement, t_s, b_s, up, tex.loop)
    fixed = torch.zeros(tex.n_verts, dtype=torch.bool)
    fixed[tex.loop] = True
    k, j, dist, drawn = select_constraints(reg.interior, uv_reg[local[reg.interior]], uv_tex, ~fixed,
                                           params.rate, params.seed)
    lk = local[k]
    targets = constraint_targets(verts[k], normals[k], t_p[lk], b_p[lk], d_local[j])
    constraints = ConstraintSet(k, j, targets, dist, drawn)
    fixed_positions = torch.zeros_like(tex.rest)
    fixed_positions[tex.loop] = refined.positions[(torch.arange(n_b) + offset) % n_b]
    lap("constraints")
    assembly = assemble(verts, faces, reg, refined, offset, tex)
    lap("assemble")
    return TransferSetup(params, reg, tex, scale, refined, offset, uv_reg, uv_tex, constraints, fixed,
                         fixed_positions, assembly, timings)
