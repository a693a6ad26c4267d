"""Flat-shaded triangle-mesh renders to PNG (orthographic projection, painter's algorithm).

The mesh is projected to the screen plane, its faces depth-sorted back to front and drawn as one
:class:`matplotlib.collections.PolyCollection` with Lambert shading, which stays fast for
``1e5`` faces (unlike ``mplot3d``). Good enough for README figures; not a ray tracer (no
shadows, intersecting faces are not split).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PolyCollection
from matplotlib.colors import Colormap, Normalize, to_rgb

from ..errors import InputError
from .convergence import _figure, _save

ArrayLike = Union[np.ndarray, "torch.Tensor", Sequence]  # noqa: F821 - torch is optional here


def _to_numpy(x, name: str) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensor, any device
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except Exception as exc:  # noqa: BLE001 - ragged lists and the like
        raise InputError(f"{name} cannot be converted to an array: {exc}") from exc


def _check_mesh(vertices, faces) -> Tuple[np.ndarray, np.ndarray]:
    v = _to_numpy(vertices, "vertices")
    f = _to_numpy(faces, "faces")
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise InputError(f"vertices must have shape (V, 3) with V >= 3, got {v.shape}")
    if v.dtype.kind not in "biuf":
        raise InputError(f"vertices must be real numbers, got dtype {v.dtype}")
    v = v.astype(np.float64)
    if not np.isfinite(v).all():
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        raise InputError(f"vertices contain NaN/inf (vertex {bad[0]}, {bad.size} in all)")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
        raise InputError(f"faces must have shape (F, 3) with F >= 1, got {f.shape}")
    if f.dtype.kind not in "iu":
        raise InputError(f"faces must be integers, got dtype {f.dtype}")
    f = f.astype(np.int64)
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= v.shape[0]:
        row = int(np.flatnonzero(((f < 0) | (f >= v.shape[0])).any(axis=1))[0])
        raise InputError(f"faces index vertices outside [0, {v.shape[0]}) (face {row}: {f[row].tolist()})")
    return v, f


def _face_values(values, n_vertices: int, faces: np.ndarray, values_on: str) -> np.ndarray:
    """``(F,)`` float values per face: per-vertex fields are averaged over the face's corners."""
    val = _to_numpy(values, "values")
    if val.dtype.kind not in "biuf":
        raise InputError(f"values must be real numbers, got dtype {val.dtype}")
    val = val.astype(np.float64)
    n_faces = faces.shape[0]
    if val.ndim != 1:
        raise InputError(f"values must be 1-D, per vertex ({n_vertices},) or per face ({n_faces},), "
                         f"got shape {val.shape}")
    if values_on == "auto":
        if val.shape[0] == n_vertices:
            values_on = "vertex"
        elif val.shape[0] == n_faces:
            values_on = "face"
        else:
            raise InputError(f"values have length {val.shape[0]}, matching neither V = {n_vertices} "
                             f"nor F = {n_faces}")
    if values_on == "vertex":
        if val.shape[0] != n_vertices:
            raise InputError(f"per-vertex values must have length V = {n_vertices}, got {val.shape[0]}")
        return val[faces].mean(axis=1)
    if values_on == "face":
        if val.shape[0] != n_faces:
            raise InputError(f"per-face values must have length F = {n_faces}, got {val.shape[0]}")
        return val
    raise InputError(f"values_on must be 'auto', 'vertex' or 'face', got {values_on!r}")


def _camera(view: Sequence[float]) -> np.ndarray:
    """Rows: screen right, screen up, toward the viewer (world z is up), matplotlib's elev/azim."""
    try:
        elev, azim = (float(a) for a in view)
    except (TypeError, ValueError) as exc:
        raise InputError(f"view must be (elev, azim) in degrees, got {view!r}") from exc
    if not (np.isfinite(elev) and np.isfinite(azim)):
        raise InputError(f"view must be finite, got {view!r}")
    e, a = np.radians(elev), np.radians(azim)
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    up = np.cross(toward, right)
    return np.stack([right, up, toward])


def _colormap(cmap) -> Colormap:
    if isinstance(cmap, Colormap):
        return cmap
    try:
        return colormaps[cmap]
    except KeyError as exc:
        raise InputError(f"unknown colormap {cmap!r}") from exc


def render_mesh(vertices: ArrayLike, faces: ArrayLike, path: Union[str, os.PathLike],
                values: Optional[ArrayLike] = None, *, cmap: Union[str, Colormap] = "viridis",
                view: Tuple[float, float] = (25.0, -60.0), light: Sequence[float] = (-0.4, 0.6, 1.0),
                size: Tuple[int, int] = (800, 800), dpi: int = 100, color="#c3ccd9",
                background="white", vmin: Optional[float] = None, vmax: Optional[float] = None,
                values_on: Literal["auto", "vertex", "face"] = "auto", colorbar: bool = True,
                colorbar_label: Optional[str] = None, title: Optional[str] = None,
                ambient: float = 0.25, cull_backfaces: bool = False, nan_color="0.55",
                overwrite: bool = False) -> Path:
    """Render a triangle mesh, flat shaded and optionally coloured by a field, to a PNG.

    Args:
        vertices: ``(V, 3)`` positions (numpy array, torch tensor on any device, or list).
        faces: ``(F, 3)`` integer vertex indices in ``[0, V)``.
        path: output ``.png``; written atomically, never over an existing file unless
            ``overwrite``.
        values: optional field, per vertex ``(V,)`` (averaged onto the faces) or per face
            ``(F,)``; NaN entries are drawn in ``nan_color``.
        cmap: matplotlib colormap (name or object) for ``values``.
        view: ``(elev, azim)`` in degrees, as in matplotlib's 3-D axes (world z is up).
        light: light direction in view coordinates (x right, y up, z toward the viewer), so
            the lighting follows the camera.
        size: ``(width, height)`` of the PNG in pixels.
        dpi: resolution used to map ``size`` to inches (scales fonts and lines).
        color: face colour when ``values`` is ``None``.
        background: figure background colour.
        vmin, vmax: colour range (default: finite min / max of the face values).
        values_on: ``"auto"`` (length ``V`` -> vertex, ``F`` -> face; vertex wins a tie),
            ``"vertex"`` or ``"face"``.
        colorbar: draw a colour bar when ``values`` is given.
        colorbar_label, title: optional texts.
        ambient: share of light every face gets regardless of its orientation, in ``[0, 1]``.
        cull_backfaces: skip faces whose front side (counter-clockwise winding) points away
            from the viewer; the default shades both sides (open surfaces look right).
        nan_color: colour of faces whose value is NaN.
        overwrite: replace an existing file.

    Returns:
        The resolved output path.

    Raises:
        InputError: wrong shapes or dtypes, non-finite vertices, faces out of range, values
            matching neither ``V`` nor ``F``, a bad option, or an existing output path.
    """
    v, f = _check_mesh(vertices, faces)
    face_val = None if values is None else _face_values(values, v.shape[0], f, values_on)
    cmap_obj = _colormap(cmap) if face_val is not None else None
    norm_c = None if face_val is None else _colour_range([face_val], vmin, vmax)
    fig = _figure(size, dpi)
    fig.patch.set_facecolor(background)
    show_bar = face_val is not None and colorbar
    top = 0.93 if title else 1.0
    _draw(fig, (0.0, 0.0, 0.84 if show_bar else 1.0, top), v, f, face_val, cmap_obj, norm_c, view=view,
          light=light, ambient=ambient, cull_backfaces=cull_backfaces, color=color, nan_color=nan_color,
          background=background)
    if show_bar:
        _colorbar(fig, (0.86, 0.15, 0.03, 0.7 * top), norm_c, cmap_obj, colorbar_label)
    if title:
        fig.suptitle(title, y=0.985)
    return _save(fig, path, overwrite, dpi)


def render_meshes(panels: Sequence[Tuple[ArrayLike, ArrayLike, Optional[ArrayLike]]], path: Union[str, os.PathLike],
                  *, titles: Optional[Sequence[str]] = None, cmap: Union[str, Colormap] = "viridis",
                  view: Tuple[float, float] = (25.0, -60.0), panel_size: Tuple[int, int] = (600, 600), dpi: int = 100,
                  vmin: Optional[float] = None, vmax: Optional[float] = None, colorbar_label: Optional[str] = None,
                  title: Optional[str] = None, overwrite: bool = False, **style) -> Path:
    """Several meshes side by side in one PNG (e.g. before / after), coloured on one shared range.

    Args:
        panels: ``(vertices (V, 3), faces (F, 3), values (V,) | (F,) | None)`` per panel.
        titles: one caption per panel.
        panel_size: pixels of each panel; the colour bar adds a strip on the right.
        style: ``light``, ``ambient``, ``cull_backfaces``, ``color``, ``nan_color``,
            ``background`` as in :func:`render_mesh`.
        Other arguments as in :func:`render_mesh`; ``vmin``/``vmax`` default to the range of all panels.
    """
    if not panels:
        raise InputError("render_meshes needs at least one panel")
    if titles is not None and len(titles) != len(panels):
        raise InputError(f"got {len(titles)} titles for {len(panels)} panels")
    unknown = sorted(set(style) - {"light", "ambient", "cull_backfaces", "color", "nan_color", "background"})
    if unknown:
        raise InputError(f"render_meshes got unknown style options {unknown}")
    meshes = []
    for vertices, faces, values in panels:
        v, f = _check_mesh(vertices, faces)
        meshes.append((v, f, None if values is None else _face_values(values, v.shape[0], f, "auto")))
    coloured = [fv for _, _, fv in meshes if fv is not None]
    cmap_obj = _colormap(cmap) if coloured else None
    norm_c = _colour_range(coloured, vmin, vmax) if coloured else None
    n = len(meshes)
    bar_w = 0.3 if coloured else 0.0  # of a panel width: the bar, its ticks and label
    width = n + bar_w
    fig = _figure((int(panel_size[0] * width), panel_size[1]), dpi)
    fig.patch.set_facecolor(style.get("background", "white"))
    top = 0.9 if (titles or title) else 1.0
    for i, (v, f, fv) in enumerate(meshes):
        ax = _draw(fig, (i / width, 0.0, 1 / width, top * (0.94 if titles else 1.0)), v, f, fv, cmap_obj, norm_c,
                   view=view, **style)
        if titles:
            ax.set_title(titles[i], fontsize=11)
    if coloured:
        _colorbar(fig, ((n + 0.02) / width, 0.15, 0.05 / width, 0.7 * top), norm_c, cmap_obj, colorbar_label)
    if title:
        fig.suptitle(title, y=0.985)
    return _save(fig, path, overwrite, dpi)


def _colour_range(face_values: Sequence[np.ndarray], vmin, vmax) -> Normalize:
    finite = np.concatenate([fv[np.isfinite(fv)] for fv in face_values])
    lo = float(vmin) if vmin is not None else (float(finite.min()) if finite.size else 0.0)
    hi = float(vmax) if vmax is not None else (float(finite.max()) if finite.size else 1.0)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise InputError(f"colour range vmin={lo}, vmax={hi} is invalid")
    if lo == hi:
        pad = 0.5 * max(abs(lo), 1.0)
        lo, hi = lo - pad, hi + pad
    return Normalize(lo, hi)


def _colorbar(fig, rect, norm_c: Normalize, cmap_obj: Colormap, label: Optional[str]) -> None:
    bar = fig.colorbar(ScalarMappable(norm=norm_c, cmap=cmap_obj), cax=fig.add_axes(rect))
    if label:
        bar.set_label(label)


def _draw(fig, rect, v: np.ndarray, f: np.ndarray, face_val: Optional[np.ndarray], cmap_obj, norm_c, *,
          view=(25.0, -60.0), light=(-0.4, 0.6, 1.0), ambient: float = 0.25, cull_backfaces: bool = False,
          color="#c3ccd9", nan_color="0.55", background="white"):
    """Draw one flat-shaded mesh into a new axes at ``rect`` of ``fig``; returns the axes."""
    cam = _camera(view)
    li = np.asarray(light, dtype=np.float64).reshape(-1)
    if li.shape != (3,) or not np.isfinite(li).all() or not np.linalg.norm(li) > 0:
        raise InputError(f"light must be a non-zero 3-vector, got {light!r}")
    li = li / np.linalg.norm(li)
    if not 0.0 <= float(ambient) <= 1.0:
        raise InputError(f"ambient must be in [0, 1], got {ambient!r}")

    # view coordinates: x right, y up, z toward the viewer (orthographic)
    p = (v - 0.5 * (v.min(axis=0) + v.max(axis=0))) @ cam.T
    tri = p[f]                                                  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    keep = n[:, 2] > 0 if cull_backfaces else np.ones(f.shape[0], dtype=bool)
    n = np.where(n[:, 2:3] < 0, -n, n)                          # light the side facing the viewer
    shade = ambient + (1.0 - ambient) * np.clip(n @ li, 0.0, 1.0)

    if face_val is None:
        rgb = np.broadcast_to(np.asarray(to_rgb(color)), (f.shape[0], 3))
    else:
        rgb = cmap_obj(norm_c(np.nan_to_num(face_val, nan=norm_c.vmin)))[:, :3]
        rgb = np.where(np.isfinite(face_val)[:, None], rgb, np.asarray(to_rgb(nan_color)))
    rgb = np.clip(rgb * shade[:, None], 0.0, 1.0)

    idx = np.flatnonzero(keep)
    order = idx[np.argsort(tri[idx, :, 2].mean(axis=1), kind="stable")]   # far to near
    polys = tri[order, :, :2]
    fc = np.concatenate([rgb[order], np.ones((order.size, 1))], axis=1)
    ax = fig.add_axes(rect)
    ax.set_facecolor(background)
    # edges in the face colour hide the hairline seams antialiasing leaves between polygons
    ax.add_collection(PolyCollection(polys, facecolors=fc, edgecolors=fc, linewidths=0.3, antialiaseds=True))
    xy = p[np.unique(f[idx])][:, :2] if idx.size else p[:, :2]
    lo_xy, hi_xy = xy.min(axis=0), xy.max(axis=0)
    pad = 0.04 * max(float((hi_xy - lo_xy).max()), 1e-12)
    ax.set_xlim(lo_xy[0] - pad, hi_xy[0] + pad)
    ax.set_ylim(lo_xy[1] - pad, hi_xy[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.axis("off")
    return ax
