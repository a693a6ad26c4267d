"""torchsurf: batched PDE and variational processing of triangle meshes in PyTorch.

Layers, each importing only the ones above it in this list: ``errors``/``atomic``,
``structures`` (the :class:`Meshes` batch), ``linalg``, ``ops`` (operators), ``loop``
(the iterative driver), ``plot``; ``demo`` and ``cli`` sit on top.

Public names load on first use (:mod:`torchsurf.lazy`), so the CLI starts without torch.
"""

import os

# torch's CPU allocator asks for transparent huge pages (as numpy does for its arrays) only when
# this is set; fresh memory then costs ~5x less in page faults, which were a third of building,
# validating and assembling a million-face batch (docs/construction-speed.md). It takes effect
# if torch has not allocated a large block yet; THP_MEM_ALLOC_ENABLE=0 opts out.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

from .errors import InputError, MeshError, MeshFileError, NonFiniteError, SolverError, StabilityError, TorchsurfError
from .lazy import lazy_package

__version__ = "0.1.0"

__all__ = ["Meshes", "grid", "icosphere", "torus", "uv_sphere", "read_mesh", "write_mesh", "TorchsurfError",
           "InputError", "MeshError", "MeshFileError", "SolverError", "NonFiniteError", "StabilityError"]

lazy_package(__name__, {
    ".structures": ("Meshes", "grid", "icosphere", "torus", "uv_sphere", "read_mesh", "write_mesh"),
})
