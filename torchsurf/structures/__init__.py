"""Mesh data structures: the packed :class:`Meshes` batch, its topology, validation and I/O."""

from .io import read_mesh, write_mesh
from .meshes import Meshes
from .primitives import box, grid, icosphere, torus, uv_sphere
from .topology import Topology
from .validation import ValidationReport

__all__ = ["Meshes", "Topology", "ValidationReport", "read_mesh", "write_mesh", "box", "grid", "icosphere",
           "torus", "uv_sphere"]
