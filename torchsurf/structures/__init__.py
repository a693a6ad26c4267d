"""Data structures: the packed :class:`Meshes` batch, its topology, validation and I/O, and
weighted :class:`Graphs` batches."""

import os

# torch's CPU allocator asks for transparent huge pages (as numpy does for its arrays) only when
# this is set; fresh memory then costs ~5x less in page faults, which were a third of building,
# validating and assembling a million-face batch (docs/construction-speed.md). It takes effect
# if torch has not allocated yet; THP_MEM_ALLOC_ENABLE=0 opts out.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from .graphs import Graphs, cat_graphs, edge_list_graph, grid_graph, knn_graph
from .io import read_mesh, write_mesh
from .meshes import Meshes
from .primitives import box, grid, icosphere, torus, uv_sphere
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
           "edge_list_graph",
           "grid",
           "grid_graph",
           "icosphere",
           "knn_graph",
           "read_mesh",
           "torus",
           "uv_sphere",
           "write_mesh",
]
