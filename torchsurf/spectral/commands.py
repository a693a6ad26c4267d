"""The ``segment`` command of the CLI: ``torchsurf segment MESH OUT --k K --p P
[--method admm|pgd] [--config FILE] [--set KEY=VALUE] [--report JSON] [--render PNG] [--quiet]
[--overwrite]`` (the parser lives in :mod:`torchsurf.cli`).

Writes per-vertex labels to ``OUT.npy`` (int64, ``(V,)``) and the mesh with vertex colours by
label to ``OUT.ply`` (a ``.npy`` / ``.ply`` suffix on ``OUT`` is dropped). Every output path is
checked before any work and written atomically at the end.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import atomic_path, check_input_paths, check_output_paths, write_json
from ..config import parse_assignment

if TYPE_CHECKING:
    import numpy as np


def output_stem(out: str) -> Path:
    """``OUT`` without a ``.npy`` / ``.ply`` suffix."""
    p = Path(out)
    return p.with_suffix("") if p.suffix.lower() in (".npy", ".ply") else p


def label_colours(labels: np.ndarray) -> np.ndarray:
    """``(V, 4)`` uint8 RGBA of matplotlib's ``tab10`` cycle per label."""
    import numpy as np
    from matplotlib import colormaps

    return (np.asarray(colormaps["tab10"](labels % 10)) * 255).round().astype(np.uint8)


def write_segmentation(verts: np.ndarray, faces: np.ndarray, labels: np.ndarray, npy: Path, ply: Path,
                       overwrite: bool = False) -> None:
    """Write ``labels (V,)`` to ``npy`` and the mesh coloured by label to ``ply``, atomically."""
    import numpy as np
    import trimesh

    with atomic_path(npy, overwrite=overwrite) as tmp:
        np.save(tmp, labels)
    with atomic_path(ply, overwrite=overwrite) as tmp:
        trimesh.Trimesh(verts, faces, vertex_colors=label_colours(labels), process=False).export(str(tmp))


def run_command(args) -> None:
    """Execute a parsed ``segment`` command line (bad input raises typed errors, which the CLI
    prints as one line with exit status 2)."""
    stem = output_stem(args.out)
    npy, ply = stem.parent / (stem.name + ".npy"), stem.parent / (stem.name + ".ply")
    inputs = [args.mesh] + ([args.config] if args.config else [])
    check_output_paths([npy, ply] + [p for p in (args.report, args.render) if p], args.overwrite, inputs)
    check_input_paths({args.mesh: "mesh"})
    import numpy as np  # method code only now: a call that fails the checks above never loads it
    import torch

    from ..structures.meshes import Meshes
    from .params import load_params
    from .segmentation import segment

    overrides = dict(parse_assignment(a) for a in args.overrides)
    for key in ("k", "p", "method"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    params = load_params(args.config or "segment", overrides)
    mesh = Meshes.load(args.mesh)
    t0 = time.perf_counter()
    result = segment(mesh, params, progress=not args.quiet)
    seconds = time.perf_counter() - t0
    labels = result.labels.cpu().numpy()
    verts, faces = mesh.verts_packed().cpu().numpy(), mesh.faces_packed().cpu().numpy()
    write_segmentation(verts, faces, labels, npy, ply, args.overwrite)
    eig = result.eigen.report()[0]
    report = {"command": "segment", "input": str(args.mesh), "labels": str(npy), "mesh": str(ply),
              "params": {"config": args.config or "segment", **overrides}, "k": params.k, "p": params.p,
              "method": params.method, "weights": params.weights, "seconds": seconds,
              "threads": torch.get_num_threads(),
              "segment_sizes": np.bincount(labels, minlength=params.k).tolist(), **eig}
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        from ..plot import render_mesh

        face_labels = np.array([np.bincount(row, minlength=params.k).argmax() for row in labels[faces]])
        render_mesh(verts, faces, args.render, face_labels, cmap="tab10", vmin=-0.5, vmax=9.5, values_on="face",
                    colorbar=False, title=f"p = {params.p:g}, k = {params.k}", overwrite=args.overwrite)
    if not args.quiet:
        print(f"segment: {params.k} parts {report['segment_sizes']} (p = {params.p:g}, {params.method}), "
              f"{sum(eig['iterations'])} iterations, {seconds:.1f} s; wrote {npy} and {ply}")
