"""The thread count of a command (``--threads N``, default 1 or ``$OMP_NUM_THREADS``).

torch's default is one thread per core. The methods here run thousands of small ops per
iteration, where OpenMP threads mostly wait on each other at barriers, and a busy core makes each
wait last a time slice: on a loaded 2-core machine ``torchsurf demo`` took 13.8 s at 2 threads
against 7.3 s at 1 (ADMM 7.9 s against 0.9 s), and 2 threads never beat 1 on meshes up to
328k faces (``docs/threads.md``). So a command uses one thread unless told otherwise, and a
folder run scales with processes (``torchsurf batch --workers``).
"""

from __future__ import annotations

import argparse
import os
import sys

#: Environment variables that the OpenMP, MKL and OpenBLAS runtimes read when they load.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def default_threads() -> int:
    """``$OMP_NUM_THREADS`` when it holds a positive integer, else 1."""
    value = os.environ.get("OMP_NUM_THREADS", "")
    return int(value) if value.isdigit() and int(value) > 0 else 1


def _count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return int(text)


def add_threads_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--threads N`` to ``parser``."""
    parser.add_argument("--threads", type=_count, default=default_threads(), metavar="N",
                        help="torch (OpenMP) threads of this process (default: $OMP_NUM_THREADS, else 1; more "
                        "did not help up to 328k faces and is far slower when other cores are busy)")


def set_threads(n: int) -> None:
    """Run this process's numerical libraries on ``n`` threads.

    Before torch is imported this only sets :data:`THREAD_VARIABLES` (read by OpenMP, MKL and
    OpenBLAS when they load, also in child processes); after, it also calls
    ``torch.set_num_threads``. The inter-op pool is left alone: eager CPU ops never use it.
    """
    for name in THREAD_VARIABLES:
        os.environ[name] = str(n)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)
