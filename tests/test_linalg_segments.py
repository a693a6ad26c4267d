"""Segment sums over packed rows: the reference sums, and each item's sum bit for bit the one it
gets alone (what lets a batched scheme follow one call per item exactly)."""

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.linalg.segments import CHUNK, IN_PLACE_MIN, Segments

# small items (a single one is summed from a padded copy) and large ones (full chunks in place,
# one with a tail, one without)
LENGTHS = [700, 0, 3 * CHUNK, 33, 2 * CHUNK + 1, IN_PLACE_MIN // 2 + 5, IN_PLACE_MIN]


def parts(shape_of, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(*shape_of(n), dtype=torch.float64, generator=g) for n in LENGTHS]


@pytest.mark.parametrize("layout", ["rows", "column_major", "coordinate_major", "vector"])
def test_batched_sums_equal_the_sums_of_each_item_alone_bit_for_bit(layout):
    make = {"rows": (lambda n: (n, 3), 0), "column_major": (lambda n: (n, 3), 0),
            "coordinate_major": (lambda n: (3, n), 1), "vector": (lambda n: (n,), 0)}[layout]
    xs = parts(make[0])
    if layout == "column_major":
        xs = [x.t().contiguous().t() for x in xs]
    dim = make[1]
    batch = Segments(torch.tensor(LENGTHS)).sum(torch.cat(xs, dim), dim=dim)
    for i, (n, x) in enumerate(zip(LENGTHS, xs)):
        alone = Segments(torch.tensor([n])).sum(x, dim=dim)
        assert torch.equal(batch.select(dim, i), alone.select(dim, 0))
        assert torch.allclose(alone.select(dim, 0), x.sum(dim), rtol=1e-13, atol=1e-12)


def test_segments_of_a_sorted_item_map_and_expand():
    index = torch.tensor([0, 0, 2, 2, 2])
    s = Segments.of(index, 3)
    assert s.lengths.tolist() == [2, 0, 3]
    assert s.expand(torch.tensor([1.0, 2.0, 3.0])).tolist() == [1.0, 1.0, 3.0, 3.0, 3.0]
    assert s.expand(torch.tensor([[1.0, 2.0, 3.0]]), dim=1).tolist() == [[1.0, 1.0, 3.0, 3.0, 3.0]]
    with pytest.raises(InputError, match="not sorted"):
        Segments.of(torch.tensor([1, 0]), 2)
    with pytest.raises(InputError, match="rows"):
        s.sum(torch.ones(4))
