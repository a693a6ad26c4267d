"""``torchsurf demo`` at the default thread count against one thread and torch's own default (one
per core), with ``--busy K`` other cores kept busy by spinning processes (issue 21 item 7: the
default within 1.2x of one thread on a machine whose other cores are busy).

Runs are interleaved, each in a fresh process; the table gives the minimum and median wall and
CPU seconds (user + system of the child), the ADMM seconds and MSAE of ``metrics.json``, and
each count's ratios to one thread.

    python scripts/bench_threads.py [--repeats 3] [--busy 1] [--threads 1,2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 1.2
SPIN = "while True: pass"


def demo(threads: int | None, out: Path) -> dict:
    """One ``torchsurf demo`` run (``threads=None``: no ``--threads``, the default)."""
    cmd = [sys.executable, "-m", "torchsurf", "demo", "--out", str(out), "--quiet", "--overwrite"]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd + ([] if threads is None else ["--threads", str(threads)]), check=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    m = json.loads((out / "metrics.json").read_text())
    return {"wall": wall, "cpu": after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime,
            "admm": m["torchsurf_admm"]["seconds"], "msae": m["torchsurf_admm"]["msae_rad2"], "threads": m["threads"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each thread count (default 3)")
    parser.add_argument("--busy", type=int, default=1, help="spinning processes beside the runs (default 1)")
    parser.add_argument("--threads", default=f"1,{os.cpu_count()}",
                        help="explicit counts to compare with the default (default: 1 and the CPU count)")
    args = parser.parse_args()
    counts = [None] + [int(t) for t in args.threads.split(",")]
    burners = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(args.busy)]
    try:
        time.sleep(1.0)
        print(f"{os.cpu_count()} CPUs, {args.busy} busy, load average {os.getloadavg()[0]:.2f}")
        runs: dict = {c: [] for c in counts}
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(args.repeats):
                for c in counts:
                    runs[c].append(demo(c, Path(tmp)))
    finally:
        for b in burners:
            b.kill()
            b.wait()
    one = min(r["wall"] for r in runs[1]) if 1 in runs else None
    one_cpu = min(r["cpu"] for r in runs[1]) if 1 in runs else None
    print(f"{'--threads':>14s} {'wall min':>9s} {'median':>7s} {'CPU min':>8s} {'ADMM s':>7s} {'MSAE':>8s} "
          f"{'wall x':>7s} {'CPU x':>6s}  (x: against --threads 1; target default <= {TARGET}x)")
    for c, rs in runs.items():
        wall, cpu = min(r["wall"] for r in rs), min(r["cpu"] for r in rs)
        name = f"default ({rs[0]['threads']})" if c is None else str(c)
        ratio = f"{wall / one:7.2f} {cpu / one_cpu:6.2f}" if one else ""
        print(f"{name:>14s} {wall:9.2f} {statistics.median(r['wall'] for r in rs):7.2f} {cpu:8.2f} "
              f"{min(r['admm'] for r in rs):7.2f} {rs[0]['msae']:8.5f} {ratio}")


if __name__ == "__main__":
    main()
