"""``torchsurf osmosis mesh-field MESH FIELD OUT``: vertex-field files and the command.

FIELD is a ``.npy`` array ``(V,)`` or ``(V, C)``, or a mesh file whose vertex colours are the field
(RGB in ``[0, 1]``). OUT is ``.npy`` (the edited array) or ``.ply`` (MESH with the field as
vertex colours, clipped to ``[0, 1]``; one channel is written as grey).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import atomic_path, check_input_paths, check_output_paths, write_json
from ..config import parse_assignment
from ..errors import InputError

if TYPE_CHECKING:
    import numpy as np

FIELD_OUTPUTS = (".npy", ".ply")


def read_vertex_field(path: str | Path, n: int) -> np.ndarray:
    """``(n, C)`` float64 field from a ``.npy`` array or the vertex colours of a mesh file."""
    import numpy as np

    from ..structures.io import load_trimesh

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such field file")
    if p.suffix.lower() == ".npy":
        try:
            f = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"{p}: cannot read the field ({exc})") from None
        if f.dtype.kind not in "fiu":
            raise InputError(f"{p}: the field must be numeric, got {f.dtype}")
        f = f.astype(np.float64)
    else:
        mesh = load_trimesh(p)
        if getattr(mesh.visual, "kind", None) != "vertex":
            raise InputError(f"{p}: the mesh has no vertex colours to use as the field")
        f = np.asarray(mesh.visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
    f = f[:, None] if f.ndim == 1 else f
    if f.ndim != 2 or f.shape[0] != n:
        raise InputError(f"{p}: the field must have one row per mesh vertex ({n}), got shape {f.shape}")
    if not np.isfinite(f).all():
        raise InputError(f"{p}: the field has non-finite values")
    return f


def write_vertex_field(path: Path, field: np.ndarray, verts: np.ndarray, faces: np.ndarray) -> None:
    """Write ``field (V, C)`` as ``.npy`` or as the vertex colours of a ``.ply`` mesh."""
    import numpy as np

    if path.suffix.lower() == ".npy":
        with open(path, "wb") as fh:
            np.save(fh, field)
        return
    if field.shape[1] not in (1, 3):
        raise InputError(f"{path}: a .ply output holds 1 or 3 channels, the field has {field.shape[1]}; use .npy")
    import trimesh

    rgb = np.repeat(field, 3, 1) if field.shape[1] == 1 else field
    colours = np.concatenate([np.round(np.clip(rgb, 0, 1) * 255), np.full((len(rgb), 1), 255)], 1).astype(np.uint8)
    trimesh.Trimesh(verts, faces, vertex_colors=colours, process=False).export(str(path), file_type="ply")


def run_mesh_field(args) -> None:
    """Execute a parsed ``osmosis mesh-field`` command line."""
    out = Path(args.out)
    if out.suffix.lower() not in FIELD_OUTPUTS:
        raise InputError(f"{out}: the output must end in one of {FIELD_OUTPUTS}")
    inputs = {args.mesh: "mesh", args.field: "field", **({args.shadow: "shadow"} if args.shadow else {})}
    paths = check_output_paths([out] + [p for p in (args.report, args.render) if p], args.overwrite, list(inputs))
    check_input_paths(inputs)
    import numpy as np  # method code only now: a call that fails the checks above never loads it
    import torch

    from ..structures.io import read_index_mask
    from ..structures.meshes import Meshes
    from .mesh_field import edit_mesh_field, load_mesh_field_params

    overrides = dict(parse_assignment(a) for a in args.overrides)
    for name in ("band", "init", "weights"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    params = load_mesh_field_params(args.config, overrides)
    mesh = Meshes.load(args.mesh)
    n = mesh.verts_packed().shape[0]
    f = read_vertex_field(args.field, n)
    shadow = None if args.shadow is None else torch.from_numpy(read_index_mask(args.shadow, n, "vertex", args.mesh))
    t0 = time.perf_counter()
    result = edit_mesh_field(mesh, torch.from_numpy(f), shadow, params, progress=not args.quiet)
    seconds = time.perf_counter() - t0
    edited = result.field.cpu().numpy()
    verts, faces = mesh.verts_packed().cpu().numpy(), mesh.faces_packed().cpu().numpy()
    with atomic_path(paths[0], overwrite=args.overwrite) as tmp:
        write_vertex_field(tmp, edited, verts, faces)
    if args.report:
        report = {"command": "osmosis mesh-field", "mesh": str(args.mesh), "field": str(args.field),
                  "shadow": args.shadow, "output": str(out), **result.report(), "seconds": seconds,
                  "threads": torch.get_num_threads()}
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        from ..plot import render_meshes

        def grey(x):
            return x[:, 0] if x.shape[1] != 3 else x @ np.array([0.299, 0.587, 0.114])

        with atomic_path(args.render, overwrite=args.overwrite) as tmp:
            render_meshes([(verts, faces, grey(f)), (verts, faces, grey(edited))], tmp, titles=["input", "edited"],
                          cmap="gray", overwrite=True)
    if not args.quiet:
        it = result.evolution.iterations.tolist()
        print(f"osmosis mesh-field: {it[0]} steps ({result.evolution.run.stop_reason}), {seconds:.1f} s; wrote {out}")
