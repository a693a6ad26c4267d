"""Osmosis on the authors' shared data (skipped when absent): the mask thickening reproduces
their thickened masks, and representative removal and compact-data runs with the parameters in
the output names reproduce their published 8-bit outputs (the full set runs in
``scripts/reproduce_osmosis.py``)."""

import re

import pytest
from conftest import DATA

from torchsurf.osmosis import (
    compact_representation,
    from_output_name,
    quantize,
    read_image,
    read_mask,
    remove_shadow,
    rgb_to_gray,
    ssim,
    thicken,
)

ROOT = DATA / "osmosis"
REMOVAL, CDR = ROOT / "dataset_removal", ROOT / "dataset_cdr"
pytestmark = [pytest.mark.data,
              pytest.mark.skipif(not (REMOVAL.is_dir() and CDR.is_dir()), reason=f"no osmosis data under {ROOT}")]


def levels(x):
    return (255 * quantize(x)).round()


def test_thickening_reproduces_published_masks():
    checked = 0
    for path in sorted(REMOVAL.glob("output/*/*_size_*.png")):
        case, n = path.parent.name, int(re.search(r"_size_(-?\d+)", path.name).group(1))
        band = ~read_mask(REMOVAL / "mask" / f"{case.split('_')[0]}.png")
        assert bool((thicken(band, n) == ~read_mask(path)).all()), path.name
        checked += 1
    assert checked >= 17


@pytest.mark.parametrize("output", ["44_0_edge-8_p1_gSI_tau1000_T10000_eps1e-07.png",
                                    "44_0_edge-8_p1_linSI_tau1000_T10000_eps1e-07.png"])
def test_shadow_removal_reproduces_published_output(output):
    params = from_output_name(output, offset=0.01)
    f = read_image(REMOVAL / "input" / "44_0.png")
    result = remove_shadow(f, ~read_mask(REMOVAL / "mask" / "44.png"), params, progress=False)
    published = read_image(REMOVAL / "output" / "44_0" / output)
    assert int((levels(result.image) != levels(published)).sum()) == 0
    truth = read_image(REMOVAL / "original" / "44_clean.png")
    gain, published_gain = (float(ssim(x, truth) - ssim(f, truth)) for x in (quantize(result.image), published))
    assert gain >= 0.9 * published_gain > 0


@pytest.mark.parametrize("kind", ["gSI_tau1_T20_eps0.0001", "linSI_tau10_T2000_eps0.0001"])
def test_compact_data_reproduces_published_output(kind):
    output = f"svalbard_edge1_p1_{kind}.png"
    params = from_output_name(output, offset=1.0).replace(thickening=0)  # the published mask is dilated
    v = rgb_to_gray(read_image(CDR / "input" / "svalbard.png"))
    result = compact_representation(v, ~read_mask(CDR / "output" / "svalbard" / "svalbard_edge1.png"), params,
                                    progress=False)
    published = read_image(CDR / "output" / "svalbard" / output)
    assert int((levels(result.image) != levels(published)).sum()) == 0
    assert abs(float(ssim(quantize(result.image), v)) - float(ssim(published, v))) < 1e-12
