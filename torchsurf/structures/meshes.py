"""The :class:`Meshes` batch: packed, list and padded views of triangle meshes of any sizes."""

from __future__ import annotations

import os
from functools import cached_property
from typing import Iterable, Sequence

import numpy as np
import torch

from ..errors import InputError, MeshError
from .io import read_mesh, write_mesh
from .reorder import REORDER_MIN_VERTS, Reordering, locality_order
from .topology import Topology
from .validation import ERRORS, ValidationReport, check_arrays, validate


def _as_tensor(x, dtype, device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device=device if device is not None else x.device, dtype=dtype)
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)


class Meshes:
    """A batch of triangle meshes stored packed (PyTorch3D style).

    Vertices of all meshes are concatenated into ``verts_packed()`` (sum V, 3) and faces into
    ``faces_packed()`` (sum F, 3) with *global* vertex indices, so one vectorised operation
    covers the batch and operators are block-diagonal. ``vertex_ptr`` / ``face_ptr`` (B+1,) hold
    the offsets. Topology is computed once and shared by :meth:`with_verts`, so geometry can be
    recomputed from new (e.g. optimised, grad-requiring) vertex positions at no topology cost.

    Args:
        verts: list of (V_i, 3) arrays/tensors, or one (V, 3) array for a single mesh.
        faces: list of (F_i, 3) integer arrays/tensors (local indices), or one (F, 3) array.
        dtype: floating dtype of the vertices (float64 by default).
        device: target device (default: that of the inputs).
        validate: check every mesh and raise :class:`~torchsurf.errors.MeshError` on defects.
        allow: names of defects to accept (e.g. ``("degenerate_faces",)``); see
            :data:`torchsurf.structures.validation.ERRORS`.
    """

    def __init__(self, verts, faces, *, dtype: torch.dtype = torch.float64, device=None,
                 validate: bool = True, allow: Sequence[str] = ()):
        if not dtype.is_floating_point:
            raise InputError(f"dtype must be floating point, got {dtype}")
        single = not isinstance(verts, (list, tuple))
        verts_l = [verts] if single else list(verts)
        faces_l = [faces] if single else list(faces)
        if len(verts_l) != len(faces_l):
            raise InputError(f"got {len(verts_l)} vertex arrays but {len(faces_l)} face arrays")
        if not verts_l:
            raise InputError("a Meshes batch needs at least one mesh")
        unknown = sorted(set(allow) - set(ERRORS))
        if unknown:
            raise InputError(f"allow names unknown defects {unknown}; choose from {list(ERRORS)}")
        vs = [_as_tensor(v, dtype, device) for v in verts_l]
        dev = vs[0].device
        if any(v.device != dev for v in vs):
            raise InputError(f"meshes on different devices {sorted({str(v.device) for v in vs})}; pass device=")
        fs = []
        for b, (v, f) in enumerate(zip(vs, faces_l)):
            f = f.to(dev) if isinstance(f, torch.Tensor) else torch.as_tensor(np.asarray(f), device=dev)
            check_arrays(v.detach(), f, None if single else b)
            fs.append(f.long())
        nv = torch.tensor([v.shape[0] for v in vs])
        nf = torch.tensor([f.shape[0] for f in fs])
        self.vertex_ptr = torch.cat([torch.zeros(1, dtype=torch.long), nv.cumsum(0)]).to(dev)
        self.face_ptr = torch.cat([torch.zeros(1, dtype=torch.long), nf.cumsum(0)]).to(dev)
        self._verts = torch.cat(vs) if len(vs) > 1 else vs[0]
        offsets = self.vertex_ptr[:-1].tolist()
        self._faces = torch.cat([f + o for f, o in zip(fs, offsets)]) if len(fs) > 1 else fs[0].clone()
        self._topology: Topology | None = None
        self.allow = tuple(allow)
        if validate:
            for b, rep in enumerate(self.reports):
                rep.raise_if_invalid(b if len(self) > 1 else None, self.allow)

    # ---- construction --------------------------------------------------------------------
    @classmethod
    def _from_packed(cls, verts: torch.Tensor, faces: torch.Tensor, vertex_ptr, face_ptr,
                     topology: Topology | None, allow=()) -> "Meshes":
        m = cls.__new__(cls)
        m._verts, m._faces = verts, faces
        m.vertex_ptr, m.face_ptr = vertex_ptr, face_ptr
        m._topology, m.allow = topology, tuple(allow)
        return m

    @classmethod
    def from_trimesh(cls, meshes, **kwargs) -> "Meshes":
        """From one ``trimesh.Trimesh`` or a list of them."""
        ms = meshes if isinstance(meshes, (list, tuple)) else [meshes]
        return cls([np.asarray(m.vertices) for m in ms], [np.asarray(m.faces) for m in ms], **kwargs)

    @classmethod
    def load(cls, paths: str | os.PathLike | Iterable[str | os.PathLike], triangulate: bool = False,
             **kwargs) -> "Meshes":
        """Read OBJ / PLY / STL / OFF files (one path or several) into a batch."""
        ps = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
        data = [read_mesh(p, triangulate) for p in ps]
        try:
            return cls([v for v, _ in data], [f for _, f in data], **kwargs)
        except MeshError as exc:
            b = exc.mesh_index if exc.mesh_index is not None else 0
            message = exc.args[0].removeprefix(f"mesh {exc.mesh_index}: ")  # the path names the mesh
            raise MeshError(exc.problem, f"{ps[b]}: {message}", exc.indices,
                            exc.mesh_index if len(ps) > 1 else None) from None

    def save(self, paths: str | os.PathLike | Sequence[str | os.PathLike], overwrite: bool = False,
             inputs: tuple = ()) -> None:
        """Write each mesh to its path atomically (never over an existing file unless asked)."""
        ps = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
        if len(ps) != len(self):
            raise InputError(f"{len(ps)} paths for a batch of {len(self)} meshes")
        for p, v, f in zip(ps, self.verts_list(), self.faces_list()):
            write_mesh(p, v.detach().cpu().numpy(), f.cpu().numpy(), overwrite, inputs)

    def to_trimesh(self) -> list:
        import trimesh

        return [trimesh.Trimesh(v.detach().cpu().numpy(), f.cpu().numpy(), process=False)
                for v, f in zip(self.verts_list(), self.faces_list())]

    # ---- views ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.vertex_ptr.numel() - 1

    def __getitem__(self, b: int) -> "Meshes":
        if not -len(self) <= b < len(self):
            raise InputError(f"mesh index {b} out of range for a batch of {len(self)}")
        b %= len(self)
        return Meshes(self.verts_list()[b], self.faces_list()[b], dtype=self.dtype, validate=False,
                      allow=self.allow)

    def __repr__(self) -> str:
        return (f"Meshes(n={len(self)}, verts={self.num_verts_per_mesh().tolist()}, "
                f"faces={self.num_faces_per_mesh().tolist()}, dtype={self.dtype}, device={self.device})")

    @property
    def dtype(self) -> torch.dtype:
        return self._verts.dtype

    @property
    def device(self) -> torch.device:
        return self._verts.device

    def verts_packed(self) -> torch.Tensor:
        """(sum V, 3) vertex positions."""
        return self._verts

    def faces_packed(self) -> torch.Tensor:
        """(sum F, 3) long, global vertex indices."""
        return self._faces

    def num_verts_per_mesh(self) -> torch.Tensor:
        return self.vertex_ptr.diff()

    def num_faces_per_mesh(self) -> torch.Tensor:
        return self.face_ptr.diff()

    def verts_list(self) -> list[torch.Tensor]:
        return list(torch.split(self._verts, self.num_verts_per_mesh().tolist()))

    def faces_list(self) -> list[torch.Tensor]:
        """Faces per mesh with *local* vertex indices."""
        parts = torch.split(self._faces, self.num_faces_per_mesh().tolist())
        return [f - o for f, o in zip(parts, self.vertex_ptr[:-1].tolist())]

    def verts_padded(self) -> torch.Tensor:
        """(B, max V, 3), zero padded."""
        return torch.nn.utils.rnn.pad_sequence(self.verts_list(), batch_first=True)

    def faces_padded(self) -> torch.Tensor:
        """(B, max F, 3) local indices, padded with -1."""
        return torch.nn.utils.rnn.pad_sequence(self.faces_list(), batch_first=True, padding_value=-1)

    @cached_property
    def vertex_batch(self) -> torch.Tensor:
        """(sum V,) long: mesh index of each vertex."""
        return torch.repeat_interleave(torch.arange(len(self), device=self.device), self.num_verts_per_mesh())

    @cached_property
    def face_batch(self) -> torch.Tensor:
        """(sum F,) long: mesh index of each face."""
        return torch.repeat_interleave(torch.arange(len(self), device=self.device), self.num_faces_per_mesh())

    @property
    def edge_batch(self) -> torch.Tensor:
        """(E,) long: mesh index of each unique edge."""
        return self.vertex_batch[self.topology.edges[:, 0]]

    # ---- topology and validation ---------------------------------------------------------
    @property
    def topology(self) -> Topology:
        if self._topology is None:
            self._topology = Topology(self._faces, self._verts.shape[0], self.vertex_ptr)
        return self._topology

    @cached_property
    def reports(self) -> list[ValidationReport]:
        """One validation report per mesh (local indices)."""
        return validate(self._verts.detach(), self.topology, self.vertex_ptr, self.face_ptr)

    def drop_unreferenced(self) -> "Meshes":
        """A new batch without vertices that no face uses (faces re-indexed)."""
        keep = self.topology.is_referenced
        new_index = torch.cumsum(keep.long(), 0) - 1
        counts = torch.zeros(len(self), dtype=torch.long, device=self.device).index_add_(
            0, self.vertex_batch, keep.long())
        vptr = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
        return Meshes._from_packed(self._verts[keep], new_index[self._faces], vptr, self.face_ptr, None,
                                   self.allow)

    def reordered(self, min_verts: int = REORDER_MIN_VERTS) -> tuple["Meshes", Reordering]:
        """This batch with the vertices of each mesh of at least ``min_verts`` vertices in
        reverse Cuthill-McKee order and its faces sorted by their first vertex, so operators
        touch nearby memory (the (n x 3) cotangent product on a 1.31M-face icosphere runs ~2x
        faster); smaller meshes keep their order (returned as it is when all do).

        A mesh gets the order it gets alone. The order depends on the faces only and is cached
        on the topology with the reordered topology, so later calls (on :meth:`with_verts`
        batches too) only permute the vertices. Autograd flows through the permutation.

        Returns:
            the reordered batch (same meshes, offsets and face orientation) and the
            :class:`~torchsurf.structures.reorder.Reordering` that maps per-vertex and per-face
            results back to this batch's order.
        """
        n = self._verts.shape[0]
        if n == 0 or int(self.num_verts_per_mesh().max()) < min_verts:
            ar_v, ar_f = torch.arange(n, device=self.device), torch.arange(self._faces.shape[0], device=self.device)
            return self, Reordering(ar_v, ar_f, ar_v, ar_f)
        topo = self.topology
        key = ("locality", int(min_verts))
        if key not in topo.cache:
            order, faces = locality_order(topo, min_verts)
            topo.cache[key] = (order, Topology(faces, n, self.vertex_ptr))
        order, new_topo = topo.cache[key]
        return Meshes._from_packed(order.verts_from_input(self._verts), new_topo.faces, self.vertex_ptr,
                                   self.face_ptr, new_topo, self.allow), order

    # ---- conversion ----------------------------------------------------------------------
    def with_verts(self, verts: torch.Tensor) -> "Meshes":
        """Same topology (shared cache), new packed positions (sum V, 3); keeps autograd."""
        if verts.shape != self._verts.shape:
            raise InputError(f"new vertices must have shape {tuple(self._verts.shape)}, got {tuple(verts.shape)}")
        if verts.device != self.device:
            raise InputError(f"new vertices are on {verts.device} but the batch is on {self.device}; "
                             "move the batch with meshes.to(device)")
        return Meshes._from_packed(verts, self._faces, self.vertex_ptr, self.face_ptr, self.topology, self.allow)

    def to(self, device=None, dtype: torch.dtype | None = None) -> "Meshes":
        """Move / cast; topology is recomputed lazily on the new device."""
        dev = torch.device(device) if device is not None else self.device
        verts = self._verts.to(device=dev, dtype=dtype or self.dtype)
        topo = self._topology if dev == self.device else None
        return Meshes._from_packed(verts, self._faces.to(dev), self.vertex_ptr.to(dev), self.face_ptr.to(dev),
                                   topo, self.allow)

    def detach(self) -> "Meshes":
        return self.with_verts(self._verts.detach())


def check_meshes(meshes, where: str) -> "Meshes":
    """Return ``meshes`` if it is a :class:`Meshes`, else raise :class:`InputError` naming ``where``."""
    if not isinstance(meshes, Meshes):
        raise InputError(f"{where} takes a torchsurf Meshes batch, got {type(meshes).__name__}; "
                         f"wrap arrays as Meshes(verts, faces)")
    return meshes
