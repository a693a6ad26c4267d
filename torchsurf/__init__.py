"""torchsurf: batched PDE and variational processing of triangle meshes in PyTorch.

Layers, each importing only the ones above it in this list: ``errors``/``atomic``,
``structures`` (the :class:`Meshes` batch), ``linalg``, ``ops`` (operators), ``loop``
(the iterative driver), ``plot``; ``demo`` and ``cli`` sit on top.
"""

from .errors import InputError, MeshError, MeshFileError, NonFiniteError, SolverError, StabilityError, TorchsurfError
from .structures import Meshes, grid, icosphere, read_mesh, torus, uv_sphere, write_mesh

__version__ = "0.1.0"

__all__ = ["Meshes", "grid", "icosphere", "torus", "uv_sphere", "read_mesh", "write_mesh", "TorchsurfError",
           "InputError", "MeshError", "MeshFileError", "SolverError", "NonFiniteError", "StabilityError"]
