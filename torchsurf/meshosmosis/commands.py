"""The ``clone`` command of the CLI: ``torchsurf clone TARGET ROI PATCH OUT`` (``--config FILE
--set KEY=VALUE --report JSON --render PNG --quiet --overwrite``; the parser lives in
:mod:`torchsurf.cli`).

* ``TARGET``: the target mesh ``M1`` (OBJ, PLY, STL, OFF).
* ``ROI``: its region of interest: a text file of 0-based vertex indices (whitespace or one per
  line), or a ``.npy`` bool vertex mask or index array; the ROI is the set of faces whose three
  corners are selected, and must be a disk away from any open border.
* ``PATCH``: a mesh file that *is* the patch ``P`` (a disk mesh: cut it out of its source first).

Every output path is checked before any work and written atomically at the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import check_input_paths, check_output_paths, write_json
from ..config import parse_assignment

if TYPE_CHECKING:
    import torch

    from ..structures.meshes import Meshes
    from .clone import CloneResult


def run_command(args) -> None:
    """Execute a parsed ``clone`` command line (bad input raises typed errors, which the CLI
    prints as one line with exit status 2).

    ``args``: ``target``, ``roi``, ``patch``, ``out``, ``config``, ``overrides`` (list of
    ``KEY=VALUE``), ``report``, ``render``, ``overwrite``, ``quiet``.
    """
    inputs = {args.target: "target mesh", args.roi: "ROI", args.patch: "patch mesh"}
    paths = check_output_paths([args.out] + [p for p in (args.report, args.render) if p], args.overwrite,
                               list(inputs) + ([args.config] if args.config else []))
    check_input_paths(inputs)
    import torch  # method code only now: a call that fails the checks above never loads it

    from ..structures.io import read_index_mask
    from ..structures.meshes import Meshes
    from .clone import run_clone
    from .clone_params import load_clone_params

    overrides = dict(parse_assignment(a) for a in args.overrides)
    params = load_clone_params(args.config, overrides)
    target = Meshes.load(args.target)
    roi = torch.as_tensor(read_index_mask(args.roi, target.verts_packed().shape[0], "vertex", "target"))
    patch = Meshes.load(args.patch)
    result = run_clone(target, roi, patch, None, params, progress=not args.quiet)
    report = {"command": "clone", "target": str(args.target), "roi": str(args.roi), "patch": str(args.patch),
              "output": str(args.out), "params": {"config": args.config, **overrides},
              "threads": torch.get_num_threads(), **result.report()}
    result.mesh.save(paths[0], overwrite=args.overwrite)
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        render(target, roi, result, args.render, args.overwrite)
    if not args.quiet:
        r = report
        print(f"clone ({r['boundary']}): {r['counts']['mixed_vertices']} nodes, {r['iterations']} steps, c {r['c']:.4g}, "
              f"seam gap {r['seam_gap_rel']:.3g} edge lengths, {r['seconds']['total']:.1f} s; wrote {args.out}")


def render(target: Meshes, roi: torch.Tensor, result: CloneResult, path: str | Path, overwrite: bool) -> None:
    """Target and result side by side, coloured by mean curvature, seen along the ROI's normal."""
    from ..plot import render_mean_curvature, view_facing

    render_mean_curvature([target, result.mesh], path, ["target", "clone"], view=view_facing(target, roi.to(target.device)),
                          overwrite=overwrite)
