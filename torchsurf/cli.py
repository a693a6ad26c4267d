"""``torchsurf`` command line: mesh info, the demo, restoration, texture transfer, segmentation,
osmosis, mesh cloning and inpainting, folder runs.

Commands: ``info`` (mesh report), ``demo`` (the built-in default job), the restoration commands
``denoise``, ``fill-holes`` and ``complete``, ``transfer`` (geometric texture transfer),
``segment`` (p-spectral segmentation), the ``osmosis`` group (image osmosis, mesh vertex fields), ``clone`` (mesh
cloning by osmosis), ``inpaint`` (mesh inpainting by osmosis on normal-controlled coordinates)
and ``batch`` (a task over a folder, optionally under torchrun).
Bad input exits with status 2 and a single line on stderr, never a traceback. Every command
takes ``--threads N`` (:mod:`torchsurf.threads`) and loads its method code (torch and up) only
after its arguments, inputs and outputs are checked, so ``--help`` and those errors are instant.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from .atomic import check_input_paths
from .errors import InputError, TorchsurfError
from .threads import add_threads_option, set_threads


def _info(args) -> int:
    check_input_paths({args.mesh: "mesh"})
    from .structures import Meshes
    from .structures.summary import mesh_summary
    from .structures.validation import ERRORS

    unknown = sorted(set(args.allow) - set(ERRORS))
    if unknown:
        raise InputError(f"--allow names unknown defects {unknown}; choose from {list(ERRORS)}")
    mesh = Meshes.load(args.mesh, triangulate=args.triangulate, validate=False)
    s = mesh_summary(mesh)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        print(f"{args.mesh}")
        for key in ("vertices", "faces", "edges", "components", "boundary_loops", "euler_characteristic",
                    "genus", "closed", "manifold", "oriented", "mean_edge_length"):
            print(f"  {key:22s} {s[key]}")
        for name, p in s["problems"].items():
            print(f"  {'problem' if name != 'unreferenced_vertices' else 'warning'}: {p['message']}")
    errors = [p["message"] for name, p in s["problems"].items()
              if name != "unreferenced_vertices" and name not in args.allow]
    if errors:
        print(f"torchsurf: {args.mesh}: invalid mesh: {errors[0]}", file=sys.stderr)
        return 2
    return 0


def _demo(args) -> int:
    from .demo import run_demo

    run_demo(args.out, config=args.config, overwrite=args.overwrite, quiet=args.quiet)
    return 0


def _commands_of(package: str, module: str = "commands"):
    """Handler running ``torchsurf.<package>.<module>.run_command`` (imported on use, so ``--help``
    stays fast); its return value, if any, is the exit status."""
    def handler(args) -> int:
        return importlib.import_module(f".{package}.{module}", __package__).run_command(args) or 0

    return handler


def _leaf(sub, name: str, **kw) -> argparse.ArgumentParser:
    """A command's parser, with the options every command shares (``--threads``)."""
    p = sub.add_parser(name, **kw)
    add_threads_option(p)
    return p


def _add_run_options(p, config_help: str, set_example: str, report_help: str, render_help: str,
                     config_default: str | None = None) -> None:
    """The options every method command shares: --config, --set, --report, --render,
    --overwrite, --quiet."""
    p.add_argument("--config", metavar="FILE", default=config_default, help=config_help)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help=f"override one parameter, e.g. --set {set_example} (repeatable)")
    p.add_argument("--report", metavar="JSON", help=report_help)
    p.add_argument("--render", metavar="PNG", help=render_help)
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs (never an input)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_segment(sub) -> None:
    seg = _leaf(sub, "segment", help="p-spectral segmentation of a mesh into k parts (thesis ch. 4)")
    seg.add_argument("mesh", help="input mesh (OBJ, PLY, STL, OFF)")
    seg.add_argument("out", help="output stem: writes OUT.npy (labels) and OUT.ply (coloured mesh)")
    seg.add_argument("--k", type=int, help="number of segments (default: the config's)")
    seg.add_argument("--p", type=float, help="p-Laplacian exponent in (1, 2] (default: the config's)")
    seg.add_argument("--method", choices=("admm", "pgd"), help="eigensolver (default: the config's)")
    _add_run_options(seg, "preset name or YAML file (default: segment; configs/segment.yaml)", "weights=cotan",
                     "write eigenvalues, RMSR, pOrth, iterations and time",
                     "write a picture of the mesh coloured by segment")
    seg.set_defaults(func=_commands_of("spectral"))


def _add_inpaint(sub) -> None:
    p = _leaf(sub, "inpaint", help="repair a damaged region or fill holes by osmosis on normal-controlled "
              "coordinates (thesis ch. 7, Algorithm 6)")
    p.add_argument("mesh", help="damaged mesh (OBJ, PLY, STL, OFF)")
    p.add_argument("roi", help="damaged vertices with their rim: text file of 0-based vertex ids, or .npy bool "
                   "vertex mask; or 'holes' (close every hole with a coarse patch and inpaint it)")
    p.add_argument("out", help="output mesh path")
    p.add_argument("--reference", metavar="MESH", help="undamaged mesh (the output's connectivity): adds the ROI "
                   "Hausdorff distance before and after to the report")
    _add_run_options(p, "YAML parameters (default: built-in, = configs/inpaint.yaml)", "submesh_rings=3",
                     "write iterations, residual, mass bias c, counts, time (and Hausdorff)",
                     "write an input / result render coloured by mean curvature")
    p.set_defaults(func=_commands_of("meshosmosis", "inpaint_commands"))


def _add_osmosis(sub) -> None:
    group = sub.add_parser("osmosis", help="osmosis on images (thesis ch. 5-6): shadow removal, compact data; "
                           "and on mesh vertex fields")
    actions = group.add_subparsers(dest="action", required=True)
    for name, text in (("remove-shadow", "remove a shadow given its boundary band mask"),
                       ("remove-spotlight", "remove a spot light given its boundary band mask"),
                       ("compact", "reconstruct an image from its drift on an edge set")):
        p = _leaf(actions, name, help=text)
        p.add_argument("image", help="input image (PNG, JPEG)")
        if name == "compact":
            p.add_argument("out", help="output PNG")
            p.add_argument("--mask", help="edge mask image, black = edges (default: Canny edges)")
        else:
            p.add_argument("mask", help="band mask image, black = band around the shadow border")
            p.add_argument("out", help="output PNG")
        p.add_argument("--model", choices=("linear", "nonlinear"), help="default: the config's (nonlinear)")
        p.add_argument("--scheme", choices=("explicit", "semi-implicit"), help="default: the config's")
        p.add_argument("--reference", metavar="IMAGE", help="ground truth: adds SSIM, MSE, PSNR to the report")
        _add_run_options(p, "preset name or YAML file (default: osmosis preset of the command and model; see "
                         "configs/osmosis-*.yaml)", "thickening=4",
                         "write parameters, steps, residuals, time and scores", "write input | mask | result side by side")
        p.set_defaults(func=_commands_of("osmosis"))
    p = _leaf(actions, "mesh-field", help="edit a vertex field of a mesh by graph osmosis (thesis 5.6): "
              "remove a shadow-like region, or rebuild the field from its drift")
    p.add_argument("mesh", help="mesh file (OBJ, PLY, OFF, STL); its geometry is not changed")
    p.add_argument("field", help=".npy array (V,) or (V, C), or a mesh file with vertex colours")
    p.add_argument("out", help="output .npy (the edited field) or .ply (the mesh with the field as colours)")
    p.add_argument("--shadow", metavar="ROI", help="shadowed vertices: text file of 0-based indices or a .npy "
                   "bool mask (default: none; the field is rebuilt from its drift)")
    p.add_argument("--band", type=int, help="rings of the drift-free band around the shadow border (default 1)")
    p.add_argument("--init", choices=("field", "constant"), help="initial data (default: the field)")
    p.add_argument("--weights", choices=("uniform", "cotan", "scale_umbrella", "kernel", "nonlocal"),
                   help="mesh graph weights (default uniform; nonlocal: the Gaussian kernel graph of 5.3)")
    _add_run_options(p, "preset name or YAML file (default: mesh-field; configs/osmosis-mesh-field.yaml)", "tau=1e4",
                     "write parameters, steps, residuals, masses and time",
                     "write the input and edited fields (grey) side by side")
    p.set_defaults(func=_commands_of("osmosis"))


def _add_restoration(sub, name: str, help_text: str, preset: str, inputs: tuple[str, ...]):
    p = _leaf(sub, name, help=help_text)
    for arg in inputs:
        p.add_argument(arg, help="input mesh (OBJ, PLY, STL, OFF)" if arg == "mesh" else "aligned template patch")
    p.add_argument("out", help="output mesh path")
    p.add_argument("--reference", metavar="MESH", help="ground-truth mesh (same connectivity as the output): "
                   "adds MSAE, mean angle, E_V and Hausdorff to the report")
    _add_run_options(p, f"preset name or YAML file (default: {preset}; see configs/)", "lam=0.5",
                     "write energies, residuals, iterations and time as JSON",
                     "write a before/after render coloured by mean curvature", config_default=preset)
    p.set_defaults(func=_commands_of("restoration"), command=name)
    return p


def _add_clone(sub) -> None:
    p = _leaf(sub, "clone", help="clone a disk patch into a region of a mesh by osmosis (thesis ch. 7, Alg. 5)")
    p.add_argument("target", help="target mesh M1 (OBJ, PLY, STL, OFF)")
    p.add_argument("roi", help="ROI: text file of 0-based vertex indices, or .npy bool vertex mask")
    p.add_argument("patch", help="the patch P as a disk mesh file (OBJ, PLY, STL, OFF)")
    p.add_argument("out", help="output mesh path")
    _add_run_options(p, "YAML parameters (default: built-in, = configs/clone.yaml)", "boundary=neumann",
                     "write seam gap, c, iterations, residual, counts and times",
                     "write a target / result render coloured by mean curvature")
    p.set_defaults(func=_commands_of("meshosmosis"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchsurf", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info = _leaf(sub, "info", help="print counts, topology and the validation report of a mesh file")
    info.add_argument("mesh", help="OBJ, PLY, STL or OFF file")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--triangulate", action="store_true", help="fan-triangulate polygon faces")
    info.add_argument("--allow", nargs="*", default=[], metavar="PROBLEM",
                      help="defects that do not make the exit status non-zero")
    info.set_defaults(func=_info)
    demo = _leaf(sub, "demo", help="denoise a noisy CAD-like box made in code (metrics, renders)")
    demo.add_argument("--out", default="out", help="output folder (default: ./out)")
    demo.add_argument("--config", default=None, help="YAML file overriding the defaults (see configs/demo.yaml)")
    demo.add_argument("--overwrite", action="store_true", help="replace earlier demo outputs")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_demo)
    _add_restoration(sub, "denoise", "feature-aware denoising (thesis ch. 2, ADMM)", "denoise-gaussian", ("mesh",))
    holes = _add_restoration(sub, "fill-holes", "close boundary loops with faired patches, then restore",
                             "fill-holes", ("mesh",))
    holes.add_argument("--loops", type=int, nargs="+", metavar="K", help="boundary loops to fill (default: all)")
    holes.add_argument("--keep-longest-open", action="store_true", help="leave the longest loop (outer border) open")
    comp = _add_restoration(sub, "complete", "replace a region (or fill a hole) with an aligned template patch",
                            "complete", ("mesh", "patch"))
    comp.add_argument("--region", metavar="TXT", help="file of face indices to replace (default: the mesh has a hole)")
    comp.add_argument("--loop", type=int, help="with no --region: the boundary loop of the hole (default: the only one)")
    comp.add_argument("--strip", choices=("adaptive", "smooth", "sharp"), default="adaptive",
                      help="sharp-edge mask on the seam strip (default: adaptive)")
    comp.add_argument("--strip-rings", type=int, default=2, help="strip width in face rings (default 2)")
    gtt = _leaf(sub, "transfer", help="geometric texture transfer onto a disk patch of a mesh (thesis ch. 3)")
    gtt.add_argument("base", help="base mesh M_I (OBJ, PLY, STL, OFF)")
    gtt.add_argument("region", help="patch P: text file of 0-based vertex indices, or .npy bool vertex mask")
    gtt.add_argument("texture", help="gray-scale image, .npy height field (H, W) or geometry image (H, W, 3), "
                     "or a height-field mesh")
    gtt.add_argument("out", help="output mesh path")
    gtt.add_argument("--model", choices=("lap", "ncc", "mve"), help="descriptor model (default: the config's, else ncc)")
    _add_run_options(gtt, "YAML parameters (default: built-in, = configs/transfer.yaml)", "rate=50",
                     "write lambda, mu, counts, energies, iterations and times",
                     "write a base / result render coloured by mean curvature")
    gtt.set_defaults(func=_commands_of("texture"))
    _add_segment(sub)
    _add_osmosis(sub)
    _add_clone(sub)
    _add_inpaint(sub)
    _add_batch(sub)
    return parser


def _add_batch(sub) -> None:
    from .batch.tasks import TASKS

    p = _leaf(sub, "batch", help="run a task over every file of a folder (batched, resumable; "
              "under torchrun split across ranks)")
    p.add_argument("task", choices=sorted(TASKS), help="the single-item command to run on each file")
    p.add_argument("in_dir", help="folder of inputs")
    p.add_argument("out_dir", help="folder of outputs (one per input, same name) and report.jsonl")
    p.add_argument("--config", help="preset name or YAML file (default: the task's preset)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override one parameter (repeatable)")
    p.add_argument("--mask-dir", metavar="DIR", help="osmosis tasks: masks named like the inputs (black = band "
                   "or edges); required for remove-shadow / remove-spotlight")
    p.add_argument("--max-batch", type=int, default=16, help="items per call at most (default 16)")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="processes that run the items, each at "
                   "--threads threads (default 1: this process; scale a folder with workers, not threads)")
    p.add_argument("--device", default="cpu", help="cpu or cuda (under torchrun: each rank's LOCAL_RANK GPU)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_commands_of("batch"))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    set_threads(args.threads)
    try:
        return args.func(args)
    except TorchsurfError as exc:
        print(f"torchsurf: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("torchsurf: interrupted", file=sys.stderr)
        return 130
