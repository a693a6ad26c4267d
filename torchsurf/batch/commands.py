"""The ``torchsurf batch`` command: prints a summary and returns the exit status."""

from __future__ import annotations

import sys

from .runner import run_folder


def run_command(args) -> int:
    """Execute a parsed ``batch`` command line; 0 if every item succeeded, else 1."""
    run = run_folder(args.task, args.in_dir, args.out_dir, args.config, args.overrides,
                     max_batch=args.max_batch, device=args.device, mask_dir=args.mask_dir,
                     progress=not args.quiet, workers=args.workers)
    if run.rank == 0:
        ok = sum(r["status"] == "ok" for r in run.records)
        if not args.quiet or run.failed:
            for r in run.records:
                if r["status"] != "ok":
                    print(f"torchsurf batch: {r['item']}: {r['error']}", file=sys.stderr)
            print(f"{args.task}: {ok} done, {len(run.failed)} failed, {len(run.skipped)} skipped "
                  f"(finished earlier); report {run.report}")
    return run.exit_code
