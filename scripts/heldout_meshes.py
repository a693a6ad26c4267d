"""Noisy meshes made in code that no test or preset was chosen on: the held-out half of the
denoising study (``reproduce_fig2_7.py --leave-one-out``).

CAD-like parts (boxes, prisms with fan or ring caps, cylinders), smooth shapes (spheres, a torus)
and open height fields, with fine and coarse, regular, irregular and anisotropic (up to 25:1)
tessellations; noise levels 0.1-0.8 mean edge lengths, Gaussian or impulsive (half of the
vertices move), along the vertex normals or in random directions. Seeds are fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchsurf.restoration.noise import add_noise
from torchsurf.structures import Meshes, box, cylinder, grid, icosphere, prism, torus, uv_sphere


@dataclass(frozen=True)
class Case:
    """One held-out mesh: its clean and noisy versions and the noise family's preset."""

    name: str
    clean: Meshes
    noisy: Meshes
    impulsive: bool


def star(points: int, inner: float) -> torch.Tensor:
    """(2 points, 2) star polygon of outer radius 1, counter-clockwise."""
    t = torch.arange(2 * points, dtype=torch.float64) * (math.pi / points)
    r = torch.where(torch.arange(2 * points) % 2 == 0, 1.0, inner).double()
    return torch.stack([r * torch.cos(t), r * torch.sin(t)], 1)


def gear(teeth: int, depth: float) -> torch.Tensor:
    """(4 teeth, 2) gear outline: square teeth of radial ``depth`` on a unit circle."""
    t = torch.arange(4 * teeth, dtype=torch.float64) * (math.pi / (2 * teeth))
    r = torch.where((torch.arange(4 * teeth) // 2) % 2 == 0, 1.0, 1.0 - depth).double()
    return torch.stack([r * torch.cos(t), r * torch.sin(t)], 1)


def subdivided(polygon: torch.Tensor, k: int) -> torch.Tensor:
    """(k m, 2) the polygon with ``k - 1`` evenly spaced points inserted on every side."""
    t = torch.arange(k, dtype=torch.float64)[None, :, None] / k
    return (polygon[:, None] * (1 - t) + polygon.roll(-1, 0)[:, None] * t).reshape(-1, 2)


def ridge(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Two planes meeting at a crease along ``x = 0.5`` (about 120 degrees), plus a gentle wave."""
    return 0.3 * (0.5 - (x - 0.5).abs()) + 0.03 * torch.sin(2 * math.pi * y)


def bump(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return 0.25 * torch.exp(-((x - 0.5) ** 2 + (y - 0.5) ** 2) / 0.05)


#: name: (shape, noise level, direction, impulsive)
SPECS = {
    "box-fine": (lambda: box(24), 0.3, "normal", False),
    "box-coarse": (lambda: box(8), 0.5, "random", False),
    "slab-anisotropic": (lambda: box(16, (4.0, 1.0, 0.25)), 0.2, "normal", False),
    "icosphere": (lambda: icosphere(4), 0.3, "normal", False),
    "uv-sphere": (lambda: uv_sphere(40, 80), 0.4, "random", False),
    "cylinder-25to1": (lambda: cylinder(160, 2, 3, 1.0, 2.0), 0.2, "normal", False),
    "cylinder-impulsive": (lambda: cylinder(64, 20, 10, 1.0, 2.0), 0.6, "normal", True),
    "star-prism": (lambda: prism(subdivided(star(5, 0.45), 8), 0.6, 10, 12), 0.7, "normal", False),
    "gear-fan": (lambda: prism(gear(12, 0.15), 0.4, 3, 1), 0.4, "normal", False),
    "hex-prism": (lambda: prism(subdivided(star(3, 1.0), 4), 1.0, 6, 4), 0.8, "normal", False),
    "torus": (lambda: torus(64, 32), 0.5, "normal", False),
    "ridge-open": (lambda: grid(48, 48, height=ridge), 0.4, "random", False),
    "bump-irregular": (lambda: grid(40, 40, height=bump, jitter=0.35, seed=7), 0.3, "random", True),
    "icosphere-impulsive": (lambda: icosphere(3), 0.5, "normal", True),
    "box-light": (lambda: box(12), 0.1, "normal", False),
}


def heldout_cases(names=None) -> list[Case]:
    """The held-out meshes (all, or those named), each with its own fixed noise seed."""
    cases = []
    for seed, (name, (shape, level, direction, impulsive)) in enumerate(SPECS.items()):
        if names is not None and name not in names:
            continue
        clean = Meshes(*shape())
        g = torch.Generator().manual_seed(1000 + seed)
        noisy = add_noise(clean, level, direction, generator=g, fraction=0.5 if impulsive else 1.0)
        cases.append(Case(name, clean, clean.with_verts(noisy), impulsive))
    return cases
