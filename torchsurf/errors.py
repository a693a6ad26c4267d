"""Typed errors of torchsurf.

Every error a user can trigger with bad input derives from :class:`TorchsurfError`, so callers
can catch one type; the subclasses also derive from the matching builtin (``ValueError``,
``RuntimeError``) so generic handlers keep working. Messages name the problem and where it is.
"""

from __future__ import annotations

from typing import Sequence


class TorchsurfError(Exception):
    """Base class of all torchsurf errors."""


class InputError(TorchsurfError, ValueError):
    """An argument has the wrong shape, dtype, range or kind."""


class MeshError(TorchsurfError, ValueError):
    """A mesh is invalid.

    Attributes:
        problem: short machine-readable name of the defect (e.g. ``"non_manifold_edges"``).
        indices: offending vertex / face / edge indices (may be empty).
        mesh_index: position of the mesh in its batch, or ``None``.
    """

    def __init__(self, problem: str, message: str, indices: Sequence[int] = (), mesh_index: int | None = None):
        self.problem = problem
        self.indices = list(indices)
        self.mesh_index = mesh_index
        where = f"mesh {mesh_index}: " if mesh_index is not None else ""
        super().__init__(f"{where}{message}")


class MeshFileError(TorchsurfError, ValueError):
    """A mesh file cannot be read or written (missing, unreadable, truncated, not a mesh)."""


class SolverError(TorchsurfError, RuntimeError):
    """A linear or iterative solver failed (not SPD, singular, did not converge)."""


class NonFiniteError(SolverError):
    """An iterate turned NaN or infinite.

    Attributes:
        iteration: the iteration at which the non-finite value appeared.
    """

    def __init__(self, iteration: int, message: str):
        self.iteration = iteration
        super().__init__(f"iteration {iteration}: {message}")


class StabilityError(TorchsurfError, ValueError):
    """An explicit scheme was asked for a step beyond its stability bound."""


def format_indices(indices: Sequence[int], limit: int = 10) -> str:
    """Comma list of the first ``limit`` indices, with a count of the rest."""
    idx = [int(i) for i in indices]
    head = ", ".join(str(i) for i in idx[:limit])
    return head + (f", ... (+{len(idx) - limit} more)" if len(idx) > limit else "")
