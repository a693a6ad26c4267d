"""Osmosis on images and graphs (thesis ch. 5-6): linear and non-linear models, explicit and
semi-implicit schemes, shadow / spot-light removal, compact data representation, MATLAB-compatible
SSIM, and linear osmosis on weighted graphs and meshes (:mod:`.graph`; non-local kernel graphs in
:mod:`.nonlocal_graph`).

Layers: :mod:`.images` (positive float64 batches, offset, I/O), :mod:`.flux` (the edge-flux
operator shared by grids and graphs), :mod:`.grid` (the image grid as edges, central
differences), :mod:`.drift`, :mod:`.masks` (thickening), :mod:`.linear` / :mod:`.nonlinear`
(models), :mod:`.schemes` (loop schemes), :mod:`.params`, :mod:`.evolve` (data in [0, 1] to a
result), the applications :mod:`.shadow` and :mod:`.compact`, :mod:`.ssim`, :mod:`.commands` (CLI);
on graphs: :mod:`.graph` (operator, EXP / IMP scheme, Dirichlet nodes, steady state),
:mod:`.nonlocal_graph` (kernel graphs), :mod:`.mesh_field` and :mod:`.mesh_field_commands`
(vertex-field editing, ``osmosis mesh-field``).
"""

from ..lazy import lazy_package

__all__ = [
    "PRESETS",
    "EdgeFlux",
    "ExplicitOsmosis",
    "GraphOsmosis",
    "GraphOsmosisResult",
    "GraphOsmosisScheme",
    "LinearOsmosis",
    "NonlinearOsmosis",
    "OsmosisParams",
    "OsmosisResult",
    "SemiImplicitOsmosis",
    "build_model",
    "canny_edges",
    "canonical_theta",
    "central_gradient",
    "check_images",
    "compact_representation",
    "diffusivity",
    "edge_drift_mask",
    "evolve",
    "evolve_graph",
    "from_output_name",
    "graph_steady_state",
    "graph_theta",
    "grid_edges",
    "kernel_constant",
    "load_params",
    "mesh_nonlocal_graph",
    "mse",
    "nonlocal_graph",
    "nonlocal_weights",
    "pixel_drift",
    "positive",
    "psnr",
    "quantize",
    "read_image",
    "read_mask",
    "remove_shadow",
    "remove_spotlight",
    "rgb_to_gray",
    "ssim",
    "ssim_map",
    "thicken",
    "write_image",
]

lazy_package(__name__, {
    ".compact": ("canny_edges", "compact_representation"),
    ".drift": ("canonical_theta", "edge_drift_mask", "pixel_drift"),
    ".evolve": ("OsmosisResult", "build_model", "evolve"),
    ".flux": ("EdgeFlux",),
    ".graph": (
        "GraphOsmosis", "GraphOsmosisResult", "GraphOsmosisScheme", "evolve_graph", "graph_steady_state",
        "graph_theta",
    ),
    ".grid": ("central_gradient", "grid_edges"),
    ".images": ("check_images", "positive", "quantize", "read_image", "read_mask", "rgb_to_gray", "write_image"),
    ".linear": ("LinearOsmosis",),
    ".masks": ("thicken",),
    ".nonlinear": ("NonlinearOsmosis", "diffusivity"),
    ".nonlocal_graph": ("kernel_constant", "mesh_nonlocal_graph", "nonlocal_graph", "nonlocal_weights"),
    ".params": ("PRESETS", "OsmosisParams", "from_output_name", "load_params"),
    ".schemes": ("ExplicitOsmosis", "SemiImplicitOsmosis"),
    ".shadow": ("remove_shadow", "remove_spotlight"),
    ".ssim": ("mse", "psnr", "ssim", "ssim_map"),
})
