"""Extruded polygons: closed genus-0 surfaces with the polygon's area times height as volume."""

import math

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.ops.geometry import face_normals
from torchsurf.structures import Meshes, cylinder, prism
from torchsurf.structures.summary import mesh_summary


def signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float((a * torch.cross(b, c, dim=1)).sum() / 6)


def star(points=5, inner=0.45):
    t = torch.arange(2 * points, dtype=torch.float64) * (math.pi / points)
    r = torch.where(torch.arange(2 * points) % 2 == 0, 1.0, inner).double()
    return torch.stack([r * torch.cos(t), r * torch.sin(t)], 1)


@pytest.mark.parametrize("layers,rings", [(1, 1), (3, 4)])
def test_star_prism_is_closed_with_exact_volume(layers, rings):
    poly = star()
    v, f = prism(poly, 0.7, layers, rings)
    s = mesh_summary(Meshes(v, f))
    assert s["closed"] and s["genus"] == 0
    m = poly.shape[0]
    assert f.shape[0] == 2 * m * (layers + 2 * rings - 1)
    area = 0.5 * float((poly[:, 0] * poly.roll(-1, 0)[:, 1] - poly[:, 1] * poly.roll(-1, 0)[:, 0]).sum())
    assert signed_volume(v, f) == pytest.approx(area * 0.7, rel=1e-12)  # > 0: outward orientation


def test_cylinder_caps_face_outward_and_walls_are_radial():
    v, f = cylinder(48, 6, 3, radius=2.0, height=3.0)
    n = face_normals(v, f)
    c = v[f].mean(1)
    top, bottom = c[:, 2] > 3.0 - 1e-12, c[:, 2] < 1e-12
    assert torch.allclose(n[top], torch.tensor([0.0, 0.0, 1.0], dtype=v.dtype).expand_as(n[top]))
    assert torch.allclose(n[bottom], torch.tensor([0.0, 0.0, -1.0], dtype=v.dtype).expand_as(n[bottom]))
    wall = ~(top | bottom)
    assert bool((n[wall, 2].abs() < 1e-12).all()) and bool(((n[wall, :2] * c[wall, :2]).sum(1) > 0).all())
    assert signed_volume(v, f) == pytest.approx(0.5 * 48 * math.sin(2 * math.pi / 48) * 4.0 * 3.0, rel=1e-12)


def test_prism_rejects_clockwise_or_not_star_shaped():
    with pytest.raises(InputError, match="star-shaped"):
        prism(star().flip(0))
    with pytest.raises(InputError, match="shape"):
        prism(torch.zeros(2, 2))
    with pytest.raises(InputError, match="layers"):
        prism(star(), layers=0)
