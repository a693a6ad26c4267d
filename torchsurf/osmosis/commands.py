"""The osmosis commands of the CLI: ``osmosis remove-shadow``, ``osmosis remove-spotlight``,
``osmosis compact`` and ``osmosis mesh-field`` (:mod:`.mesh_field_commands`).

Every output path is checked before any work starts (never an input, never an existing file
without ``--overwrite``) and written atomically at the end.
"""

from __future__ import annotations

import time

from ..atomic import atomic_path, check_input_paths, check_output_paths, write_json
from ..config import parse_assignment
from ..errors import InputError

REMOVAL = ("remove-shadow", "remove-spotlight")


def resolve_params(action: str, config=None, overrides=None, model: str | None = None):
    """``(params, config, overrides)`` of an osmosis command: ``config`` (default: the preset of
    the action and model, e.g. ``"shadow"`` or ``"compact-linear"``) then ``overrides``."""
    from .params import load_params

    overrides = dict(overrides or {})
    if model:
        overrides["model"] = model
    preset = "shadow" if action in REMOVAL else "compact"
    model = overrides.get("model", "nonlinear")
    config = config or (preset if model == "nonlinear" else f"{preset}-linear")
    return load_params(config, overrides), config, overrides


def _params(args):
    overrides = dict(parse_assignment(a) for a in args.overrides)
    if args.scheme:
        overrides["scheme"] = args.scheme
    return resolve_params(args.action, args.config, overrides, args.model)


def _scores(x, ref) -> dict:
    from .ssim import mse, psnr, ssim

    return {"ssim": float(ssim(x, ref)[0]), "mse": float(mse(x, ref)[0]), "psnr": float(psnr(x, ref)[0])}


def run_command(args) -> None:
    """Execute a parsed ``osmosis`` command line (``args.action`` names the sub-command)."""
    if args.action == "mesh-field":
        from .mesh_field_commands import run_mesh_field

        return run_mesh_field(args)
    inputs = {p: "image" for p in (args.image, args.mask, args.reference) if p}
    paths = check_output_paths([args.out] + [p for p in (args.report, args.render) if p], args.overwrite, list(inputs))
    check_input_paths(inputs)
    import torch  # method code only now: a call that fails the checks above never loads it

    from .compact import compact_representation
    from .images import quantize, read_image, read_mask, rgb_to_gray, side_by_side, write_image
    from .masks import thicken
    from .shadow import remove_shadow

    params, config, overrides = _params(args)
    f = read_image(args.image)
    removal = args.action in REMOVAL
    mask = None if args.mask is None else ~read_mask(args.mask)  # black = band / edges in the data
    if mask is not None and mask.shape[-2:] != f.shape[-2:]:
        raise InputError(f"{args.mask}: mask is {tuple(mask.shape[-2:])} pixels but {args.image} is "
                         f"{tuple(f.shape[-2:])}")
    t0 = time.perf_counter()
    if removal:
        result = remove_shadow(f, mask, params, progress=not args.quiet)
    else:
        f = rgb_to_gray(f)
        result = compact_representation(f, mask, params, progress=not args.quiet)
    seconds = time.perf_counter() - t0
    out = quantize(result.image)
    report = {"command": f"osmosis {args.action}", "input": str(args.image), "mask": args.mask,
              "output": str(args.out), "config": config, "overrides": overrides, **result.report(),
              "seconds": seconds, "threads": torch.get_num_threads()}
    ref = f if not removal else None  # compact data is compared with the image it encodes
    if args.reference:
        ref = read_image(args.reference) if removal else rgb_to_gray(read_image(args.reference))
    if ref is not None:
        report["reference"] = {"result": _scores(out, ref), "input": _scores(f, ref)}
    with atomic_path(paths[0], overwrite=args.overwrite) as tmp:
        write_image(tmp, out)
    if args.report:
        write_json(args.report, report, overwrite=args.overwrite)
    if args.render:
        shown = [] if mask is None else [~thicken(mask, params.thickening)]  # the set actually used
        tiles = [f] + shown + [out]
        with atomic_path(args.render, overwrite=args.overwrite) as tmp:
            write_image(tmp, side_by_side(tiles))
    if not args.quiet:
        extra = f", SSIM {report['reference']['result']['ssim']:.4f}" if "reference" in report else ""
        print(f"osmosis {args.action}: {int(result.run.iterations[0])} steps ({result.run.stop_reason}), "
              f"{seconds:.1f} s{extra}; wrote {args.out}")
