"""Start-up cost of the CLI: ``--help``, a sub-command's ``--help`` and calls that stop at their
input or output checks, against ``python -c "import torch"`` (issue 21 item 6: within 1.5x).

Each command runs ``--repeats`` times, the commands interleaved, in fresh interpreters; the table
gives the minimum wall and CPU seconds (user + system of the child) and their ratios to
``import torch`` measured in the same run; ``--old REV`` adds the same calls on the package as of
git revision ``REV`` (``python -m torchsurf`` on a ``git archive`` of it), e.g. the eager imports
before this change.

    python scripts/bench_startup.py [--repeats 7] [--old 6a1b2c3]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 1.5


def timed(cmd: list[str], cwd: Path) -> tuple[float, float, int]:
    """(wall s, CPU s, exit status) of one run of ``cmd`` in ``cwd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False).returncode
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), rc


def cli_calls(cli: list[str], d: Path) -> dict[str, tuple[list[str], int]]:
    """name -> (command line, expected exit status) of the CLI calls timed, on files in ``d``."""
    mesh, image, out = d / "m.obj", d / "i.png", d / "out.obj"
    for p in (mesh, image, out, d / "o.png", d / "seg.npy", d / "noisy.obj"):
        p.write_text("exists")
    return {
        "--help": ([*cli, "--help"], 0),
        "denoise --help": ([*cli, "denoise", "--help"], 0),
        "denoise: output exists": ([*cli, "denoise", str(mesh), str(out)], 2),
        "denoise: missing input": ([*cli, "denoise", str(d / "nope.obj"), str(d / "x.obj")], 2),
        "segment: output exists": ([*cli, "segment", str(mesh), str(d / "seg")], 2),
        "osmosis remove-shadow: output exists": ([*cli, "osmosis", "remove-shadow", str(image), str(image),
                                                  str(d / "o.png")], 2),
        "demo: output exists": ([*cli, "demo", "--out", str(d)], 2),
    }


def old_cli(rev: str, d: Path) -> list[str]:
    """``python -m torchsurf`` on the package of git revision ``rev``, unpacked under ``d`` (run in ``d``,
    whose ``torchsurf`` comes first on ``sys.path``)."""
    root = Path(__file__).resolve().parents[1]
    archive = subprocess.run(["git", "-C", str(root), "archive", rev, "torchsurf"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(d)], input=archive.stdout, check=True)
    return [sys.executable, "-m", "torchsurf"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs of each command (default 7)")
    parser.add_argument("--old", metavar="REV", help="also time the package of this git revision")
    args = parser.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = shutil.which("torchsurf")
        new, old = Path(tmp) / "new", Path(tmp) / "old"
        new.mkdir()
        cmds = {'python -c "import torch"': ([sys.executable, "-c", "import torch"], 0, new)}
        cli = [exe] if exe else [sys.executable, "-m", "torchsurf"]
        cmds.update({f"torchsurf {k}": (*v, new) for k, v in cli_calls(cli, new).items()})
        if args.old:
            old.mkdir()
            cli = old_cli(args.old, old)
            cmds.update({f"{args.old} {k}": (*v, old) for k, v in cli_calls(cli, old).items()})
        runs: dict[str, list[tuple[float, float]]] = {name: [] for name in cmds}
        for _ in range(args.repeats):
            for name, (cmd, expected, cwd) in cmds.items():
                wall, cpu, rc = timed(cmd, cwd)
                if rc != expected:
                    raise SystemExit(f"{name}: exit status {rc}, expected {expected}: {' '.join(cmd)}")
                runs[name].append((wall, cpu))
    best = {name: (min(w for w, _ in r), min(c for _, c in r)) for name, r in runs.items()}
    wall0, cpu0 = next(iter(best.values()))
    print(f"{'command':48s} {'wall s':>7s} {'CPU s':>7s} {'wall x':>7s} {'CPU x':>7s}  (min of {args.repeats}; "
          f"target <= {TARGET}x import torch)")
    for name, (wall, cpu) in best.items():
        ok = "" if not name.startswith("torchsurf") else (
            "  ok" if max(wall / wall0, cpu / cpu0) <= TARGET else "  SLOW")
        print(f"{name:48s} {wall:7.3f} {cpu:7.3f} {wall / wall0:7.2f} {cpu / cpu0:7.2f}{ok}")


if __name__ == "__main__":
    main()
