"""The ``p = 2`` eigenpairs of every graph of a union by a sparse eigensolver: the linear problem
that ``init: p2`` and ``init: continuation`` start from (not in the thesis, whose starts are
random).

At ``p = 2`` the incremental problem is the eigenproblem of ``D - W``, which a Lanczos solver
gives to rounding; the thesis's schemes converge slowly there wherever eigenvalues lie close
(the square grid's f3 / f4, 0.1115 / 0.1143), and a start that mixes two eigenvectors then
takes thousands of iterations at ``p < 2`` to separate them.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
import torch
from torch import Tensor

from ..errors import InputError
from ..linalg import to_scipy
from ..structures.graphs import Graphs

#: graphs up to this many vertices are solved densely (LAPACK), larger ones by shift-invert Lanczos
DENSE_LIMIT = 1500


def laplacian_eigenpairs(graphs: Graphs, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest eigenpairs of each graph's combinatorial Laplacian ``D - W``.

    Convention: ``(D - W) f = lambda f`` with ``f^T (D - W) f = sum_e w_e (f_i - f_j)^2`` (each
    edge once, the ``p = 2`` case of ``R_p``), ``||f||_2 = 1`` per graph and column, ascending
    ``lambda``; column 0 is the constant of a connected graph. Within a repeated eigenvalue
    any orthonormal basis of its eigenspace may be returned. Computed on the CPU in float64
    (scipy: LAPACK ``eigh`` up to :data:`DENSE_LIMIT` vertices, else ARPACK in shift-invert
    mode about a small negative shift), one graph at a time: a set-up step, not a hot path.

    Args:
        graphs: B graphs, each with at least ``k`` vertices.
        k: number of eigenpairs per graph.

    Returns:
        ``(B, k)`` eigenvalues and ``(N, k)`` packed eigenvectors, in the graphs' dtype and device.

    Raises:
        InputError: ``k < 1`` or a graph with fewer than ``k`` vertices.
    """
    counts = graphs.num_verts_per_graph
    if k < 1 or bool((counts < k).any()):
        raise InputError(f"k = {k} eigenpairs need at least {max(k, 1)} vertices per graph (and k >= 1); "
                         f"counts {counts.tolist()}")
    L = to_scipy(graphs.laplacian().cpu().to(torch.float64)).tocsc()
    ptr = graphs.vertex_ptr.tolist()
    values, vectors = [], []
    for lo, hi in zip(ptr[:-1], ptr[1:]):
        A = L[lo:hi, lo:hi]
        if hi - lo <= DENSE_LIMIT or k >= hi - lo - 1:
            lam, vec = scipy.linalg.eigh(A.toarray(), subset_by_index=(0, k - 1))
        else:
            shift = 1e-6 * float(A.diagonal().mean())  # below the spectrum: A + shift I is definite
            v0 = np.random.default_rng(0).standard_normal(hi - lo)  # reproducible, not an eigenvector
            lam, vec = scipy.sparse.linalg.eigsh(A, k=k, sigma=-shift, which="LM", v0=v0)
            order = np.argsort(lam)
            lam, vec = lam[order], vec[:, order]
        values.append(lam)
        vectors.append(vec)
    like = {"dtype": graphs.dtype, "device": graphs.device}
    return torch.as_tensor(np.stack(values)).to(**like), torch.as_tensor(np.concatenate(vectors)).to(**like)
