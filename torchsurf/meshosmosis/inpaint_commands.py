"""The ``inpaint`` command of the CLI: ``torchsurf inpaint MESH ROI OUT [--reference MESH]
[--config FILE] [--set KEY=VALUE] [--report JSON] [--render PNG] [--quiet] [--overwrite]``
(the parser lives in :mod:`torchsurf.cli`).

* ``MESH``: the damaged mesh ``M_1`` (OBJ, PLY, STL, OFF).
* ``ROI``: the damaged vertices with their rim: a text file of 0-based vertex ids (whitespace or
  one per line) or a ``.npy`` bool vertex mask / id array; or the word ``holes``: close every
  hole with a coarse patch and inpaint patch + rim.

Every output path is checked before any work and written atomically at the end, so an
interrupted run leaves nothing partial and an input is never overwritten.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import check_input_paths, check_output_paths, write_json
from ..config import parse_assignment

if TYPE_CHECKING:
    from .inpaint import InpaintResult


def _outputs(args) -> list[Path]:
    """The checked output paths (the ROI, possibly the word ``holes``, is read later)."""
    inputs = {args.mesh: "mesh", **({args.reference: "reference mesh"} if args.reference else {})}
    paths = check_output_paths([args.out] + [p for p in (args.report, args.render) if p], args.overwrite,
                               [*inputs, args.roi] + ([args.config] if args.config else []))
    check_input_paths(inputs)
    return paths


def run_command(args) -> None:
    """Execute a parsed ``inpaint`` command line (bad input raises typed errors, which the CLI
    prints as one line with exit status 2).

    ``args``: ``mesh``, ``roi``, ``out``, ``reference``, ``config``, ``overrides`` (list of
    ``KEY=VALUE``), ``report``, ``render``, ``overwrite``, ``quiet``.
    """
    paths = _outputs(args)
    import torch  # method code only now: a call that fails the checks above never loads it

    from ..structures.io import read_index_mask
    from ..structures.meshes import Meshes
    from .inpaint import HOLES, inpaint_mesh
    from .inpaint_params import load_inpaint_params

    overrides = dict(parse_assignment(a) for a in args.overrides)
    params = load_inpaint_params(args.config, overrides)
    mesh = Meshes.load(args.mesh)
    roi = args.roi if args.roi == HOLES else torch.as_tensor(
        read_index_mask(args.roi, mesh.verts_packed().shape[0], "vertex", "input"))
    reference = Meshes.load(args.reference) if args.reference else None
    result = inpaint_mesh(mesh, roi, params, reference=reference, progress=not args.quiet)
    report = {"command": "inpaint", "mesh": str(args.mesh), "roi": str(args.roi), "output": str(args.out),
              "params": {"config": args.config, **overrides},
              "threads": torch.get_num_threads(), **result.info}
    result.mesh.save(paths[0], overwrite=args.overwrite)
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        render(result, args.render, args.overwrite)
    if not args.quiet:
        i = result.info
        score = f", ROI Hausdorff {i['hausdorff_before']:.3g} -> {i['hausdorff_after']:.3g}" if reference else ""
        print(f"inpaint: {i['roi_vertices']} ROI vertices, {i['free']} solved, {i['iterations']} osmosis steps, "
              f"c = {', '.join(f'{x:.4f}' for x in i['c'])}{score}, {i['seconds']:.1f} s; wrote {args.out}")


def render(result: InpaintResult, path: str | Path, overwrite: bool) -> None:
    """``M`` and ``M*`` side by side, coloured by mean curvature, seen from the ROI's normal."""
    from ..plot import render_mean_curvature, view_facing

    render_mean_curvature([result.source, result.mesh], path, ["input M", "inpainted"],
                          view=view_facing(result.source, result.roi), overwrite=overwrite)
