"""Graph p-Laplacian eigenpairs under p-orthogonality and p-spectral segmentation (thesis ch. 4).

* :mod:`.plaplacian`: ``psi_p``, ``-Delta_p``, ``E_p``, ``R_p`` and their gradients;
* :mod:`.pgd`, :mod:`.admm`, :mod:`.prox`, :mod:`.subspace`: M-PGD and M-ADMM schemes;
* :mod:`.eigen`: the incremental computation of the first K eigenpairs;
* :mod:`.linear`: the ``p = 2`` eigenpairs of ``D - W`` by scipy (the starts of ``init: p2``);
* :mod:`.estimates`: ``lambda_OLS``, RMSR and pOrth;
* :mod:`.segmentation`: k-way segmentation from the eigenvector embedding.
"""

from ..lazy import lazy_package

__all__ = [
                         "PRESETS",
                         "EigenResult",
                         "Graphs",
                         "SpectralParams",
                         "cat_graphs",
                         "edge_list_graph",
                         "grid_graph",
                         "knn_graph",
                         "laplacian_eigenpairs",
                         "load_params",
                         "mesh_graph",
                         "ols_eigenvalue",
                         "p_eigenpairs",
                         "p_energy",
                         "p_laplacian",
                         "p_norm_p",
                         "p_normalize",
                         "p_orthogonality",
                         "p_rayleigh_gradient",
                         "p_rayleigh_quotient",
                         "psi",
                         "psi_inv",
                         "transformed_rayleigh_gradient",
                         "transformed_rayleigh_quotient",
]

lazy_package(__name__, {
    "..ops.graphs": ("mesh_graph",),
    "..structures.graphs": ("Graphs", "cat_graphs", "edge_list_graph", "grid_graph", "knn_graph"),
    ".eigen": ("EigenResult", "p_eigenpairs"),
    ".estimates": ("ols_eigenvalue", "p_normalize", "p_orthogonality"),
    ".linear": ("laplacian_eigenpairs",),
    ".params": ("PRESETS", "SpectralParams", "load_params"),
    ".plaplacian": (
        "p_energy", "p_laplacian", "p_norm_p", "p_rayleigh_gradient", "p_rayleigh_quotient", "psi", "psi_inv",
        "transformed_rayleigh_gradient", "transformed_rayleigh_quotient",
    ),
})
