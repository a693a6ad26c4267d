"""Geometric textures ``M_S``: a flat rest grid plus a displacement (spec §7 step 0).

A texture is an open disk mesh stored as ``rest`` (in the ``z = 0`` plane, faces
counter-clockwise seen from ``+z``) and a displacement ``d`` per vertex, with ``V_S = rest + d``.
A height field has ``d = (0, 0, h)``; a geometry image (vector displacement) any ``d``.

Image and height-field textures have one vertex per pixel centre,
``(x, y) = (col + 1/2, row + 1/2)`` in pixel units, and ``z = amplitude * I(row, col)``; each
pixel quad ``(r, c), (r, c+1), (r+1, c+1), (r+1, c)`` is cut along the same diagonal. The
texture is rescaled to the patch's boundary length during the transfer, so only the ratio of
the heights to the pixel spacing matters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..errors import InputError, MeshError
from ..structures.io import FORMATS
from ..structures.meshes import Meshes, check_meshes
from .param import signed_areas

#: image suffixes read with Pillow as gray-scale height fields
IMAGE_FORMATS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm")


@dataclass(frozen=True)
class Texture:
    """A disk texture ``M_S``.

    Attributes:
        rest: (n, 3) float64 flat rest positions (``z = 0``); the texture is parametrised on it.
        displacement: (n, 3) float64 displacement ``d``; ``verts = rest + displacement``.
        faces: (f, 3) long, counter-clockwise seen from ``+z`` on the rest grid.
        loop: (n_b,) long boundary loop ``b_S`` (texture on the left, i.e. counter-clockwise),
            starting at its smallest vertex index.
        grid_shape: ``(H, W)`` for image and height-field textures, else ``None``.
        mesh: the rest mesh the texture was validated on (or ``None``): :meth:`meshes` and scaled
            copies share its cached topology instead of rebuilding it.
    """

    rest: torch.Tensor
    displacement: torch.Tensor
    faces: torch.Tensor
    loop: torch.Tensor
    grid_shape: tuple[int, int] | None = None
    mesh: Meshes | None = field(default=None, compare=False, repr=False)

    @property
    def verts(self) -> torch.Tensor:
        """(n, 3) ``V_S = rest + displacement``."""
        return self.rest + self.displacement

    @property
    def n_verts(self) -> int:
        return self.rest.shape[0]

    @property
    def is_height_field(self) -> bool:
        """Whether the displacement is purely vertical (thesis (3.12); else (3.15))."""
        return bool((self.displacement[:, :2] == 0).all())

    def scaled(self, s: float) -> Texture:
        """The texture with rest grid and displacement multiplied by ``s`` (spec §5)."""
        return Texture(self.rest * s, self.displacement * s, self.faces, self.loop, self.grid_shape, self.mesh)

    def meshes(self, verts: torch.Tensor | None = None) -> Meshes:
        """``M_S`` as a :class:`Meshes` of ``verts`` (default :attr:`verts`; e.g. :attr:`rest`),
        not validated again, with the validated rest mesh's topology when there is one."""
        verts = self.verts if verts is None else verts
        return Meshes(verts, self.faces, validate=False) if self.mesh is None else self.mesh.with_verts(verts)


def grid_faces(height: int, width: int) -> torch.Tensor:
    """(2 (H-1)(W-1), 3) long faces of an ``H x W`` pixel-centre grid (vertex ``row * W + col``),
    counter-clockwise seen from ``+z``. Every quad is cut along its ``(r, c)-(r+1, c+1)`` diagonal
    except the two corner quads where that diagonal would leave a triangle with three boundary
    vertices (it turns degenerate when ``b_S`` lands on a straight stretch of ``b_P``)."""
    r, c = torch.meshgrid(torch.arange(height - 1), torch.arange(width - 1), indexing="ij")
    a = (r * width + c).reshape(-1)
    b, d = a + 1, a + width
    flip = (((r == 0) & (c == width - 2)) | ((r == height - 2) & (c == 0))).reshape(-1)
    flip &= height > 2 and width > 2
    first = torch.where(flip[:, None], torch.stack([a, b, d], 1), torch.stack([a, b, d + 1], 1))
    second = torch.where(flip[:, None], torch.stack([b, d + 1, d], 1), torch.stack([a, d + 1, d], 1))
    return torch.cat([first, second])


def _from_arrays(rest: torch.Tensor, displacement: torch.Tensor, faces: torch.Tensor,
                 grid_shape: tuple[int, int] | None, where: str) -> Texture:
    """Validate a texture (manifold, oriented disk, rest grid without folds) and find ``b_S``."""
    if not bool(torch.isfinite(displacement).all()):
        raise InputError(f"{where}: the texture has NaN or infinite heights/displacements")
    mesh = Meshes(rest, faces, validate=False)
    for problem in mesh.reports[0].errors:  # zero-area faces on the rest grid count as folds below
        if problem.name != "degenerate_faces":
            raise MeshError(problem.name, f"{where}: {problem.message}", problem.indices)
    topo = mesh.topology
    loops = topo.boundary_loops
    if not loops:
        raise MeshError("texture_without_boundary", f"{where}: the texture is a closed surface; it must be "
                        "an open disk (one boundary loop)")
    unused = torch.nonzero(~topo.is_referenced).reshape(-1)
    if unused.numel():
        raise MeshError("unreferenced_vertices", f"{where}: {unused.numel()} texture vertices belong to no face; "
                        "drop them (Meshes.drop_unreferenced)", unused.tolist())
    euler = rest.shape[0] - topo.n_edges + faces.shape[0]
    if len(loops) != 1 or topo.n_components != 1 or euler != 1:
        raise MeshError("texture_not_disk", f"{where}: the texture is not a disk: it has {topo.n_components} "
                        f"component(s), {len(loops)} boundary loop(s) and Euler characteristic {euler} (a disk "
                        "has 1, 1 and 1)")
    folded = torch.nonzero(signed_areas(rest[:, :2], faces) <= 0).reshape(-1)
    if folded.numel():
        raise MeshError("texture_folded", f"{where}: {folded.numel()} of {faces.shape[0]} faces are folded or "
                        "clockwise on the flat rest grid (seen from +z); a mesh texture must be a height field "
                        "z(x, y) with counter-clockwise faces", folded.tolist())
    return Texture(rest, displacement, faces, loops[0], grid_shape, mesh)


def height_field_texture(heights, amplitude: float = 1.0) -> Texture:
    """Texture of a height field ``(H, W)``: vertex ``row * W + col`` at
    ``(col + 1/2, row + 1/2, amplitude * heights[row, col])`` (pixel units)."""
    h = torch.as_tensor(np.asarray(heights), dtype=torch.float64)
    if h.ndim != 2 or min(h.shape) < 2:
        raise InputError(f"a height field must be a 2-D array of at least 2 x 2 samples, got shape {tuple(h.shape)}")
    return geometry_image_texture(torch.nn.functional.pad((amplitude * h)[..., None], (2, 0)))


def geometry_image_texture(displacement) -> Texture:
    """Texture of a geometry image ``(H, W, 3)``: displacement ``d[row, col]`` of the pixel-centre
    grid vertex ``row * W + col`` (``(0, 0, h)`` is a height field; thesis (3.15) otherwise)."""
    d = torch.as_tensor(np.asarray(displacement), dtype=torch.float64)
    if d.ndim != 3 or d.shape[2] != 3 or min(d.shape[:2]) < 2:
        raise InputError(f"a geometry image must have shape (H, W, 3) with H, W >= 2, got {tuple(d.shape)}")
    height, width = d.shape[:2]
    r, c = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                          indexing="ij")
    rest = torch.stack([c + 0.5, r + 0.5, torch.zeros_like(r)], -1).reshape(-1, 3)
    return _from_arrays(rest, d.reshape(-1, 3), grid_faces(height, width), (height, width), "geometry image")


def texture_from_mesh(mesh: Meshes) -> Texture:
    """Texture of a height-field mesh ``z(x, y)``: rest ``(x, y, 0)``, displacement ``(0, 0, z)``.

    Raises:
        MeshError: the mesh is not one disk (``texture_not_disk``, ``texture_without_boundary``)
            or its ``xy`` projection folds or runs clockwise (``texture_folded``).
    """
    check_meshes(mesh, "texture_from_mesh")
    if len(mesh) != 1:
        raise InputError(f"texture_from_mesh takes one mesh, got a batch of {len(mesh)}")
    v = mesh.verts_packed().detach().to("cpu", torch.float64)
    rest = torch.cat([v[:, :2], torch.zeros_like(v[:, 2:])], 1)
    disp = torch.cat([torch.zeros_like(v[:, :2]), v[:, 2:]], 1)
    return _from_arrays(rest, disp, mesh.faces_packed().cpu(), None, "texture mesh")


def image_heights(path: str | Path) -> np.ndarray:
    """(H, W) float64 gray levels of an image file: 8-bit (any colour mode, converted to gray)
    and 16-bit images scaled to ``[0, 1]``, 32-bit float images as stored."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            if img.mode == "F":
                return np.asarray(img, dtype=np.float64)
            if img.mode.startswith("I"):  # "I;16*" and "I" (how Pillow opens 16-bit PNG / TIFF)
                return np.asarray(img.convert("I"), dtype=np.float64) / 65535.0
            return np.asarray(img.convert("L"), dtype=np.float64) / 255.0
    except (OSError, UnidentifiedImageError) as exc:
        raise InputError(f"{path}: cannot read image ({exc})") from None


def load_texture(path: str | Path, amplitude: float = 1.0) -> Texture:
    """Texture from a file, chosen by suffix:

    * image (``.png``, ``.jpg``, ``.tif``, ...): gray-scale heights in ``[0, 1]`` times ``amplitude``;
    * ``.npy``: ``(H, W)`` heights times ``amplitude``, or an ``(H, W, 3)`` geometry image
      (displacements, times ``amplitude``);
    * mesh (``.obj``, ``.ply``, ``.stl``, ``.off``): a height-field mesh (:func:`texture_from_mesh`;
      ``amplitude`` is not applied).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        raise InputError(f"{p}: no such texture file")
    if suffix in FORMATS:
        return texture_from_mesh(Meshes.load(p))
    if suffix == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except ValueError as exc:
            raise InputError(f"{p}: cannot read array ({exc})") from None
        if a.dtype.kind not in "biuf":
            raise InputError(f"{p}: a texture array must be numeric, got dtype {a.dtype}")
        if a.ndim == 3:
            return geometry_image_texture(amplitude * a.astype(np.float64))
        return height_field_texture(a.astype(np.float64), amplitude)
    if suffix in IMAGE_FORMATS:
        return height_field_texture(image_heights(p), amplitude)
    raise InputError(f"{p}: unsupported texture format {p.suffix!r}; use an image {IMAGE_FORMATS}, a .npy "
                     f"height field or geometry image, or a mesh {FORMATS}")
