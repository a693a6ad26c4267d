"""Shared command-line set-up of the benchmark and reproduction scripts in this folder."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch


def parse_args(doc: str, quick: bool = True, **extra) -> argparse.Namespace:
    """Parse ``--threads`` (torch intra-op threads, default 1 like the single-threaded peers),
    ``--quick`` (a smoke run) and ``extra`` ``name=(type, default, help)`` options; set the
    threads and print the torch version."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    if quick:
        parser.add_argument("--quick", action="store_true", help="small sizes, few repeats (smoke run)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    for name, (kind, default, text) in extra.items():
        if kind is bool:  # a flag
            parser.add_argument(f"--{name.replace('_', '-')}", action="store_true", help=text)
        else:
            parser.add_argument(f"--{name}", type=kind, default=default, help=text)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)")
    return args


def data_dir() -> Path:
    """The shared data folder: ``$TORCHSURF_DATA``, default ``../shared/data`` beside the checkout."""
    return Path(os.environ.get("TORCHSURF_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def copy_bandwidth(n_bytes: int = 512 * 2**20, repeats: int = 5) -> float:
    """GB/s of a numpy array copy of ``n_bytes``, counting read + write: the median of
    ``repeats`` copies after one warm-up."""
    src = np.ones(n_bytes // 8)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times.append(time.perf_counter() - t0)
    return 2 * n_bytes / float(np.median(times)) / 1e9
