"""The held-out denoising meshes and the leave-one-out rule of ``scripts/reproduce_fig2_7.py``."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def load_script(monkeypatch, name):
    monkeypatch.syspath_prepend(str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_heldout_meshes_are_many_varied_noisy_and_fixed(monkeypatch):
    heldout = load_script(monkeypatch, "heldout_meshes")
    cases = heldout.heldout_cases()
    assert len(cases) >= 10 and len({c.name for c in cases}) == len(cases)
    levels = [spec[1] for spec in heldout.SPECS.values()]
    assert min(levels) == pytest.approx(0.1) and max(levels) == pytest.approx(0.8)
    assert {spec[2] for spec in heldout.SPECS.values()} == {"normal", "random"}
    assert any(c.impulsive for c in cases) and not all(c.impulsive for c in cases)
    again = {c.name: c.noisy.verts_packed() for c in heldout.heldout_cases(["gear-fan", "torus"])}
    for c in cases:
        moved = (c.noisy.verts_packed() - c.clean.verts_packed()).norm(dim=1) > 0
        share = float(moved.double().mean())
        assert (0.3 < share < 0.7) if c.impulsive else share > 0.9  # half of the vertices move, or all
        if c.name in again:
            assert torch.equal(again[c.name], c.noisy.verts_packed())


def test_leave_one_out_rule_keeps_the_acceptance_lines_then_minimises_the_worst_ratio(monkeypatch):
    study = load_script(monkeypatch, "reproduce_fig2_7")
    monkeypatch.setattr(study, "CANDIDATES", [{}, {"a": 1}, {"b": 2}])

    def row(name, msae, bnf, noisy):  # (name, per candidate (MSAE, iterations, converged, kept), BNF, input)
        return name, [(m, 100, False, False) for m in msae], bnf, noisy

    rows = {r[0]: r for r in [row("pair", [1.0, 1.2, 0.9], 2.0, 10.0),  # candidate 1: 20 % above before
                              row("sphere", [0.8, 0.1, 0.5], 1.0, 5.0),
                              row("cad", [3.0, 2.0, 6.0], 2.5, 5.5)]}  # candidate 2: above the input
    assert study._choose(rows, ["sphere", "cad"], {"pair"}) == 1  # worst ratios 1.2, 0.8, 2.4
    assert study._choose(rows, list(rows), {"pair"}) == 0  # 1 breaks the pair's 10 %, 2 the input
