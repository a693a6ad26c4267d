"""Atomic output files: write to a temporary sibling, then rename over the target.

A crash or an exception mid-write never leaves a truncated output, and an existing file is only
replaced when the caller says so.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from .errors import InputError


def check_output_path(path: str | os.PathLike, overwrite: bool = False,
                      inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Resolve ``path`` and refuse to clobber an input or (unless ``overwrite``) an existing file."""
    out = Path(path).expanduser().resolve()
    for src in inputs:
        if Path(src).expanduser().resolve() == out:
            raise InputError(f"output path {out} is one of the inputs; choose another path")
    if out.exists() and not overwrite:
        raise InputError(f"output path {out} exists; pass overwrite=True to replace it")
    if out.is_dir():
        raise InputError(f"output path {out} is a directory")
    return out


def check_output_paths(paths: Iterable[str | os.PathLike], overwrite: bool = False,
                       inputs: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """:func:`check_output_path` for several outputs of one run, which must also differ."""
    paths, inputs = list(paths), list(inputs)
    if len({Path(p).expanduser().resolve() for p in paths}) != len(paths):
        raise InputError(f"output paths must differ, got {[str(p) for p in paths]}")
    return [check_output_path(p, overwrite, inputs) for p in paths]


def check_input_paths(paths: Mapping[str | os.PathLike, str]) -> None:
    """Raise :class:`InputError` ``"<path>: no such <what> file"`` for the first of ``paths``
    (path -> what it holds, e.g. ``"mesh"``) that is no file; a command checks this (with its
    outputs) before it imports any method code."""
    for path, what in paths.items():
        if not Path(path).expanduser().is_file():
            raise InputError(f"{path}: no such {what} file")


@contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = False,
                inputs: Iterable[str | os.PathLike] = ()) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it to ``path``.

    The temporary keeps the target's suffix so writers that pick a format by extension work.
    """
    out = check_output_path(path, overwrite, inputs)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: str | os.PathLike, data, overwrite: bool = False) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path, overwrite=overwrite) as tmp:
        tmp.write_text(json.dumps(data, indent=2))
    return Path(path)
