"""Geometric Texture Transfer, thesis Algorithm 1 (spec §7): :func:`transfer`.

The descriptors of the scaled texture ``M_S`` are computed once (step 7) and decoded with the
``b_S`` vertices fixed on the refined ``b_P`` and the soft constraints ``mu/2 ||S V - v̄||²``
(step 8): GTT-LAP one linear least-squares solve (3.9), GTT-NCC the least-squares solve with
the normal update (3.10), GTT-MVE Gauss-Newton with Armijo backtracking (3.11). The result is
assembled into ``M_T`` (step 9).

Devices: the set-up (region, boundary refinement, disk maps, constraint draw, assembly) is
combinatorial and runs once on the host; encode and decode run on the base mesh's device, and the
result comes back there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from ..descriptors import (
    DecodeResult,
    SoftConstraints,
    decode_laplacian,
    decode_mve,
    decode_ncc,
    laplacian_coordinates,
    mean_value_encoding,
    normal_controlled_coordinates,
)
from ..structures.meshes import Meshes
from .params import MODEL_DEFAULTS, TransferParams, from_mapping
from .setup import TransferSetup, prepare_transfer


@dataclass(frozen=True)
class TransferResult:
    """Output of :func:`transfer`.

    Attributes:
        mesh: ``M_T`` (batch of one, float64, on the base's device); index maps in ``setup.assembly``.
        texture_verts: (n_S, 3) solved texture positions ``V*`` (``b_S`` rows on ``b_P``), on the
            base's device.
        setup: the prepared problem (region, scale, bijection, parametrisations, constraints).
        decode: the decoder's ``DecodeResult`` (``.run`` holds the loop's history for NCC / MVE).
        timings: seconds per stage (``region``, ``boundary``, ``parametrize``, ``constraints``,
            ``assemble``, ``encode``, ``solve``, ``total``).
    """

    mesh: Meshes
    texture_verts: torch.Tensor
    setup: TransferSetup
    decode: DecodeResult
    timings: dict

    @property
    def params(self) -> TransferParams:
        return self.setup.params

    @property
    def history(self):
        """The decoder's :class:`~torchsurf.loop.History` (``None`` for GTT-LAP)."""
        return None if self.decode.run is None else self.decode.run.history

    def patch_mesh(self) -> Meshes:
        """The transferred texture alone, ``(V*, T_S)``."""
        return Meshes(self.texture_verts, self.setup.texture.faces, validate=False)

    def report(self) -> dict:
        """JSON-ready summary: model, ``lambda``/``mu``, counts, iterations, energy history (row 0 the
        initial iterate), final descriptor energy and penalty, stop rule values, timings."""
        s, p, a, d = self.setup, self.params, self.setup.assembly, self.decode
        energy = d.energies[:, 0]
        out = {"model": p.model, "lam": p.lam_value, "mu": p.mu, "penalty_convention": p.penalty_convention,
               "rate": p.rate, "seed": p.seed, "start_offset": s.offset, "scale": s.scale,
               "region_vertices": int(s.region.vertices.numel()), "region_interior": int(s.region.interior.numel()),
               "boundary_region": int(s.region.loop.numel()), "boundary_texture": int(s.texture.loop.numel()),
               "inserted_boundary_vertices": int(s.refined.inserted.numel()),
               "constraints_drawn": s.constraints.drawn, "constraints": int(s.constraints.texture_vertex.numel()),
               "texture_vertices": s.texture.n_verts, "output_vertices": a.n_verts,
               "output_faces": int(a.faces.shape[0]), "iterations": int(d.iterations[0]),
               "energy": energy[~energy.isnan()].tolist(), "descriptor_energy": float(d.descriptor_energy[0]),
               "penalty": float(d.penalty[0]), "seconds": self.timings}
        if d.run is not None:
            change = d.run.history.residuals[:, 0]
            out.update({"stop_reason": d.run.stop_reason, "converged": bool(d.run.converged[0]),
                        "relative_change": change[~change.isnan()].tolist()})
        return out


def _soft(setup: TransferSetup, mu: float) -> SoftConstraints | None:
    c = setup.constraints
    return SoftConstraints(c.texture_vertex, c.targets, mu) if c.texture_vertex.numel() else None


def _decode(setup: TransferSetup, params: TransferParams, progress: bool, timings: dict, device: torch.device):
    """Encode ``M_S`` (step 7) and decode (step 8) with the model of ``params``, on ``device``
    (the decoders move the fixed data and constraints to the mesh's device)."""
    mesh_s = setup.texture.meshes().to(device)
    fixed, fixed_pos = setup.fixed, setup.fixed_positions
    soft = _soft(setup, params.mu)
    t0 = time.perf_counter()
    if params.model == "lap":
        coords = laplacian_coordinates(mesh_s, weights=params.lap_weights)
        timings["encode"] = time.perf_counter() - t0
        return decode_laplacian(coords, mesh_s, fixed, fixed_pos, soft, boundary_rows=params.boundary_rows)
    if params.model == "ncc":
        coords = normal_controlled_coordinates(mesh_s)
        timings["encode"] = time.perf_counter() - t0
        return decode_ncc(coords, mesh_s, fixed, fixed_pos, soft, max_iter=params.max_iter_value,
                          tol=params.tol_value, progress=progress)
    enc = mean_value_encoding(mesh_s)
    timings["encode"] = time.perf_counter() - t0
    init = None
    if params.init == "ncc":  # the GTT-NCC solution with the NCC defaults (spec §6.3)
        ncc = params.replace(model="ncc", lam=MODEL_DEFAULTS["ncc"]["lam"], penalty_convention="thesis",
                             tol=None, max_iter=None)
        coords = normal_controlled_coordinates(mesh_s)
        init = decode_ncc(coords, mesh_s, fixed, fixed_pos, _soft(setup, ncc.mu), max_iter=ncc.max_iter_value,
                          tol=ncc.tol_value, progress=progress).verts
    return decode_mve(enc, mesh_s, fixed, fixed_pos, soft, init=init, jacobian=params.jacobian,
                      max_iter=params.max_iter_value, tol=params.tol_value, armijo_c=params.armijo_c,
                      progress=progress, gn_solver=params.gn_solver)


def run_transfer(base: Meshes, region, texture, params: TransferParams, progress: bool = False) -> TransferResult:
    """:func:`transfer` with a ready :class:`~torchsurf.texture.params.TransferParams`."""
    t0 = time.perf_counter()
    setup = prepare_transfer(base, region, texture, params)
    timings = dict(setup.timings)
    t_decode = time.perf_counter()
    result = _decode(setup, params, progress, timings, base.device)
    timings["solve"] = time.perf_counter() - t_decode - timings["encode"]
    fixed, fixed_positions = setup.fixed.to(base.device), setup.fixed_positions.to(base.device)
    verts = torch.where(fixed[:, None], fixed_positions, result.verts.detach().to(fixed_positions))
    t1 = time.perf_counter()
    # the base outside P stitched to the texture along the matched boundary: valid by
    # construction (tests validate it), so the result skips the O(F) checks
    mesh = Meshes(setup.assembly.verts(verts), setup.assembly.faces, validate=False, allow=("degenerate_faces",))
    timings["assemble"] += time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return TransferResult(mesh, verts, setup, result, timings)


def transfer(base: Meshes, region, texture, model: str = "ncc", rate: float = 20.0, lam: float | None = None,
             seed: int = 0, *, progress: bool = False, **options) -> TransferResult:
    """Transfer a geometric texture onto a disk patch of a base mesh (thesis Algorithm 1).

    Args:
        base: ``M_I``, one valid mesh (any genus).
        region: ``P``: a :class:`~torchsurf.texture.region.Region`, or a bool mask over the base
            vertices (the faces with three selected corners) or over its faces.
        texture: ``M_S``: a :class:`~torchsurf.texture.textures.Texture`, a height-field mesh, an
            (H, W) height array or an (H, W, 3) geometry image.
        model: ``"lap"``, ``"ncc"`` or ``"mve"``.
        rate: percent of the interior vertices of ``P`` drawn as soft constraints.
        lam: ``lambda`` (``None``: 10 for LAP/NCC, 1 for MVE); ``mu`` follows spec §4.2.
        seed: seed of the constraint draw and of the random boundary offset.
        progress: show the decoder's progress bar.
        **options: any other :class:`~torchsurf.texture.params.TransferParams` field
            (``start_offset``, ``refine``, ``jacobian``, ``tol``, ...).

    Returns:
        :class:`TransferResult`; ``result.report()`` gives ``lambda``, ``mu``, history and timings.
    """
    params = from_mapping({"model": model, "rate": rate, "lam": lam, "seed": seed, **options}, "transfer()")
    return run_transfer(base, region, texture, params, progress)
