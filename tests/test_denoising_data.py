"""Thesis Fig. 2.7 on the shared GuidedDenoising pairs: with one preset per noise family, the
ADMM's MSAE beats both C++ references measured in shared/bench/denoising-peers.md (bilateral
normal filtering, Zheng 2011; guided normal filtering, Zhang 2015) and is 5x below the input's."""

import re

import pytest
from conftest import DATA

from torchsurf.restoration import denoise, msae
from torchsurf.structures import Meshes

PAIRS = sorted(p for p in (DATA / "denoising").glob("*") if (p / "Noisy.obj").is_file()) \
    if (DATA / "denoising").is_dir() else []
PEERS = DATA.parent / "bench" / "denoising-peers.md"


def peer_msae() -> dict:
    """``{mesh: {"noisy": .., "BNF": .., "GNF": ..}}`` MSAE (rad²) parsed from the peers table."""
    if not PEERS.is_file():
        pytest.skip(f"no peer table at {PEERS}")
    rows = {}
    for line in PEERS.read_text().splitlines():
        m = re.match(r"\| (\S+) \(\d+ / \d+\) \|(.*)\|$", line)
        if m:
            cells = [c.strip() for c in m.group(2).split("|")]
            rows[m.group(1)] = {k: float(c.split("/")[0]) / 100 for k, c in zip(("noisy", "BNF", "GNF"), cells)}
    return rows


def preset(name: str) -> str:
    return "denoise-impulsive" if "Impulsive" in name else "denoise-gaussian"


@pytest.mark.data
@pytest.mark.parametrize("pair", PAIRS or [pytest.param(None, marks=pytest.mark.skip(reason="no denoising pairs"))],
                         ids=lambda p: p.name if p else "none")
def test_beats_both_cpp_references(pair):
    peers = peer_msae()
    if pair.name not in peers:
        pytest.skip(f"{pair.name} not in the peer table")
    noisy = Meshes.load(pair / "Noisy.obj")
    gt = Meshes.load(pair / "Original.obj").verts_packed()
    out = denoise(noisy, preset(pair.name)).meshes.verts_packed()
    ours = float(msae(out, gt, noisy)[0])
    ref = peers[pair.name]
    assert float(msae(noisy.verts_packed(), gt, noisy)[0]) == pytest.approx(ref["noisy"], rel=1e-3)
    assert ours < ref["BNF"] and ours < ref["GNF"], (ours, ref)
    assert ours < ref["noisy"] / 5
