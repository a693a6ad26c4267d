"""The ``transfer`` command of the CLI: ``torchsurf transfer BASE REGION TEXTURE OUT``
(``--model {lap,ncc,mve} --config FILE --set KEY=VALUE --report JSON --render PNG --quiet
--overwrite``; the parser lives in :mod:`torchsurf.cli`).

* ``BASE``: the base mesh ``M_I`` (OBJ, PLY, STL, OFF).
* ``REGION``: the patch ``P``: a text file of 0-based vertex indices (whitespace or one per
  line), or a ``.npy`` file holding a bool vertex mask or integer vertex indices. ``P`` is the
  set of faces whose three corners are selected.
* ``TEXTURE``: a gray-scale image (heights ``amplitude * I`` in pixel spacings, ``I`` in
  ``[0, 1]``), a ``.npy`` height field (H, W) or geometry image (H, W, 3), or a height-field mesh.

Every output path is checked before any work and written atomically at the end, so an
interrupted run leaves nothing partial and an input is never overwritten.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import check_input_paths, check_output_paths, write_json
from ..config import parse_assignment

if TYPE_CHECKING:
    import torch

    from ..structures.meshes import Meshes
    from .transfer import TransferResult


def _outputs(args) -> list[Path]:
    inputs = {args.base: "base mesh", args.region: "region", args.texture: "texture"}
    paths = check_output_paths([args.out] + [p for p in (args.report, args.render) if p], args.overwrite,
                               list(inputs) + ([args.config] if args.config else []))
    check_input_paths(inputs)
    return paths


def read_region(path: str | Path, n_verts: int) -> torch.Tensor:
    """(V,) bool vertex mask from a text file of vertex indices or a ``.npy`` mask / index array."""
    import torch

    from ..structures.io import read_index_mask

    return torch.as_tensor(read_index_mask(path, n_verts, "vertex", "base"))


def run_command(args) -> None:
    """Execute a parsed ``transfer`` command line (bad input raises typed errors, which the CLI
    prints as one line with exit status 2).

    ``args``: ``base``, ``region``, ``texture``, ``out``, ``model`` (or ``None``), ``config`` (or
    ``None``), ``overrides`` (list of ``KEY=VALUE``), ``report``, ``render``, ``overwrite``, ``quiet``.
    """
    paths = _outputs(args)
    import torch  # method code only now: a call that fails the checks above never loads it

    from ..structures.meshes import Meshes
    from .params import load_transfer_params
    from .textures import load_texture
    from .transfer import run_transfer

    overrides = dict(parse_assignment(a) for a in args.overrides)
    if args.model:
        overrides["model"] = args.model
    params = load_transfer_params(args.config, overrides)
    base = Meshes.load(args.base)
    mask = read_region(args.region, base.verts_packed().shape[0])
    texture = load_texture(args.texture, params.amplitude)
    result = run_transfer(base, mask, texture, params, progress=not args.quiet)
    report = {"command": "transfer", "base": str(args.base), "region": str(args.region),
              "texture": str(args.texture), "output": str(args.out),
              "params": {"config": args.config, **overrides}, "threads": torch.get_num_threads(), **result.report()}
    result.mesh.save(paths[0], overwrite=args.overwrite)
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        render(base, result, args.render, args.overwrite)
    if not args.quiet:
        r = report
        print(f"transfer ({r['model']}, lambda {r['lam']:g}, mu {r['mu']:g}): {r['constraints']} constraints, "
              f"{r['iterations']} iterations, {r['seconds']['total']:.1f} s; wrote {args.out} "
              f"({r['output_vertices']} vertices)")


def render(base: Meshes, result: TransferResult, path: str | Path, overwrite: bool) -> None:
    """Base and result side by side, coloured by mean curvature, seen from the patch's normal."""
    from ..plot import render_mean_curvature, view_facing

    render_mean_curvature([base, result.mesh], path, ["base", f"GTT-{result.params.model.upper()}"],
                          view=view_facing(base, result.setup.region.vertices), overwrite=overwrite)
