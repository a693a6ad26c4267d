"""Threads: every command takes ``--threads`` (default 1 or ``$OMP_NUM_THREADS``), torch runs at
that count and the reports say it; ``batch --workers`` runs a folder in processes with the same
outputs as one process."""

import argparse
import filecmp
import json
import os
import subprocess
import sys

import torch
from conftest import run_cli

from torchsurf.batch import run_folder
from torchsurf.cli import build_parser
from torchsurf.restoration.noise import add_noise
from torchsurf.structures import Meshes
from torchsurf.structures.primitives import box, icosphere


def leaves(parser: argparse.ArgumentParser, path=()):
    """``(command words, parser)`` of every command that runs (no sub-commands of its own)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for action in subs:
        for name, sub in action.choices.items():
            yield from leaves(sub, (*path, name))


def test_every_command_takes_threads():
    commands = dict(leaves(build_parser()))
    assert len(commands) == 14 and ("osmosis", "mesh-field") in commands
    for words, parser in commands.items():
        option = next((a for a in parser._actions if "--threads" in a.option_strings), None)
        assert option is not None, words
        assert isinstance(option.default, int) and option.default >= 1


def python(code: str, **env) -> str:
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       env={**os.environ, **env})
    return p.stdout.strip()


def test_thread_count_before_and_after_torch_loads():
    code = ("from torchsurf.threads import default_threads, set_threads\n"
            "n = default_threads(); set_threads(1); import torch; a = torch.get_num_threads()\n"
            "set_threads(2); print(n, a, torch.get_num_threads())")
    assert python(code, OMP_NUM_THREADS="3") == "3 1 2"
    assert python(code, OMP_NUM_THREADS="") == "1 1 2"


def test_report_gives_the_thread_count(tmp_path):
    v, f = box(3)
    m = Meshes(v, f)
    m.with_verts(add_noise(m, 0.2, generator=torch.Generator().manual_seed(0))).save(tmp_path / "n.obj")
    for n in (1, 2):
        r = run_cli("denoise", tmp_path / "n.obj", tmp_path / f"o{n}.obj", "--set", "max_iter=3", "--threads", n,
                    "--report", tmp_path / f"r{n}.json", "--quiet")
        assert r.returncode == 0, r.stderr
        assert json.loads((tmp_path / f"r{n}.json").read_text())["threads"] == n
    assert filecmp.cmp(tmp_path / "o1.obj", tmp_path / "o2.obj", shallow=False)


def test_worker_processes_write_what_one_process_writes(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for i in range(5):
        v, f = box(2 + i % 2) if i % 2 else icosphere(1)
        m = Meshes(v, f)
        m.with_verts(add_noise(m, 0.2, generator=torch.Generator().manual_seed(i))).save(src / f"m{i}.obj")
    one = run_folder("denoise", src, tmp_path / "one", assignments=["max_iter=4"], progress=False)
    two = run_folder("denoise", src, tmp_path / "two", assignments=["max_iter=4"], progress=False, workers=2)
    assert one.exit_code == two.exit_code == 0
    assert [r["item"] for r in two.records] == [f"m{i}.obj" for i in range(5)]
    assert {r["threads"] for r in two.records} == {torch.get_num_threads()}
    assert max(r["batch_size"] for r in two.records) > 1  # items still share batched calls
    report = [json.loads(line) for line in (tmp_path / "two" / "report.jsonl").read_text().splitlines()]
    assert [r["item"] for r in report] == [r["item"] for r in two.records]
    assert all(filecmp.cmp(tmp_path / "one" / r["item"], tmp_path / "two" / r["item"], shallow=False) for r in report)
