"""The restoration commands of the CLI (``denoise``, ``fill-holes``, ``complete``).

Every output path is checked before any work starts and written atomically at the end, so an
interrupted run (Ctrl-C) leaves nothing partial and an input is never overwritten.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import check_input_paths, check_output_paths, write_json
from ..config import parse_assignment
from ..errors import InputError

if TYPE_CHECKING:
    from ..structures.meshes import Meshes


def _outputs(args) -> list[Path]:
    inputs = {args.mesh: "mesh"}
    if args.command == "complete":
        inputs.update({args.patch: "patch mesh", **({args.region: "region"} if args.region else {})})
    if args.reference:
        inputs[args.reference] = "reference mesh"
    paths = check_output_paths([args.out] + [p for p in (args.report, args.render) if p], args.overwrite, list(inputs))
    check_input_paths(inputs)
    return paths


def _restore(args, mesh: Meshes, params):
    """Run the command's task; returns (input for the render, result, extra report fields)."""
    import torch

    from ..structures.io import read_index_mask
    from ..structures.meshes import Meshes
    from .pipeline import denoise
    from .tasks import complete, fill_holes

    kw = {"progress": not args.quiet}
    if args.command == "denoise":
        return mesh, denoise(mesh, params, **kw), {}
    if args.command == "fill-holes":
        out = fill_holes(mesh, params, loops=args.loops, keep_longest_open=args.keep_longest_open, **kw)
        info = {"filled_loops": len(out.filling.loops), "patch_vertices": int(out.filling.patch_vertices.sum())}
        return out.filling.meshes, out.result, info
    patch = Meshes.load(args.patch)
    region = None if args.region is None else torch.as_tensor(
        read_index_mask(args.region, mesh.faces_packed().shape[0], "face"))
    out = complete(mesh, patch, params, region_faces=region, loop=args.loop, strip=args.strip,
                   strip_rings=args.strip_rings, **kw)
    info = {"template_vertices": int(out.merge.template_vertices.sum()), "strip_vertices": int(out.merge.strip_vertices.sum())}
    return out.merge.meshes, out.result, info


def _warn(mesh: dict, command: str) -> None:
    """Say on stderr what the report says about a run that did not end well."""
    import sys

    if mesh["safeguard"]["kept_input"]:
        guard = mesh["safeguard"]
        print(f"{command}: warning: the result folded faces against the input's smoothed normals "
              f"({guard['folded_result']:.2%} against {guard['folded_input']:.2%}) or raised the energy; "
              "the input was kept (see the report's 'safeguard')", file=sys.stderr)
    elif not mesh["converged"]:
        other = "denoise-impulsive" if mesh["params"]["a"] > 1 else "denoise-gaussian"
        hint = (f", or the '{other}' preset if the noise is of that kind (estimated level "
                f"{mesh['noise_level']:.2f} mean edge lengths)" if command == "denoise" else "")
        print(f"{command}: warning: not converged after {mesh['iterations']} iterations (stop rule "
              f"'{mesh['params']['stop_rule']}': residual {mesh['residual'][-1]:.2e} > tol "
              f"{mesh['params']['tol']:g}); raise max_iter{hint}", file=sys.stderr)


def run_command(args) -> None:
    """Execute a parsed ``denoise`` / ``fill-holes`` / ``complete`` command line."""
    paths = _outputs(args)
    import torch  # method code only now: a call that fails the checks above never loads it

    from ..structures.meshes import Meshes
    from .params import load_params

    params = load_params(args.config, dict(parse_assignment(a) for a in args.overrides))
    mesh = Meshes.load(args.mesh)
    t0 = time.perf_counter()
    before, result, info = _restore(args, mesh, params)
    seconds = time.perf_counter() - t0
    report = {"command": args.command, "input": str(args.mesh), "output": str(args.out),
              "params": {"config": args.config, **dict(parse_assignment(a) for a in args.overrides)},
              "seconds": seconds, "threads": torch.get_num_threads(), **info, **result.report()}
    if args.reference:
        from .metrics import restoration_scores

        try:
            report["reference"] = restoration_scores(result.meshes, Meshes.load(args.reference))[0]
        except InputError as exc:
            raise InputError(f"{args.reference}: {exc}") from None
    result.meshes.save(paths[0], overwrite=args.overwrite)
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        from ..plot import render_mean_curvature

        render_mean_curvature([before, result.meshes], args.render, ["before", "after"], overwrite=args.overwrite)
    _warn(report["meshes"][0], args.command)
    if not args.quiet:
        m = report["meshes"][0]
        print(f"{args.command}: {m['iterations']} iterations ({report['stop_reason']}), {seconds:.1f} s, "
              f"energy {m['energy_initial']:.4g} -> {m['energy'][-1]:.4g}; wrote {args.out}")
