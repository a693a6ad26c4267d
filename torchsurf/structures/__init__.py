"""Data structures: the packed :class:`Meshes` batch, its topology, validation and I/O, and
weighted :class:`Graphs` batches."""

from .graphs import Graphs, cat_graphs, edge_list_graph, grid_graph, knn_graph
from .io import read_mesh, write_mesh
from .meshes import Meshes
from .primitives import box, cylinder, grid, icosphere, prism, torus, uv_sphere
from .reorder import Reordering
from .topology import Topology
from .validation import ValidationReport

__all__ = [
           "Graphs",
           "Meshes",
           "Topology",
           "Reordering",
           "ValidationReport",
           "box",
           "cat_graphs",
           "cylinder",
           "edge_list_graph",
           "grid",
           "grid_graph",
           "icosphere",
           "knn_graph",
           "prism",
           "read_mesh",
           "torus",
           "uv_sphere",
           "write_mesh",
]
