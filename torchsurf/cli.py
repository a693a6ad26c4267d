"""``torchsurf`` command line: ``info`` (mesh report) and ``demo`` (the built-in default job).

Bad input exits with status 2 and a single line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from .errors import InputError, TorchsurfError


def _info(args) -> int:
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchsurf", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="print counts, topology and the validation report of a mesh file")
    info.add_argument("mesh", help="OBJ, PLY, STL or OFF file")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--triangulate", action="store_true", help="fan-triangulate polygon faces")
    info.add_argument("--allow", nargs="*", default=[], metavar="PROBLEM",
                      help="defects that do not make the exit status non-zero")
    info.set_defaults(func=_info)
    demo = sub.add_parser("demo", help="operators, curvature and implicit smoothing on built-in meshes")
    demo.add_argument("--out", default="torchsurf-demo", help="output folder (default: torchsurf-demo)")
    demo.add_argument("--config", default=None, help="TOML file overriding the defaults (see configs/demo.toml)")
    demo.add_argument("--overwrite", action="store_true", help="replace earlier demo outputs")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except TorchsurfError as exc:
        print(f"torchsurf: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("torchsurf: interrupted", file=sys.stderr)
        return 130
