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

from .compact import canny_edges, compact_representation
from .drift import canonical_theta, edge_drift_mask, pixel_drift
from .evolve import OsmosisResult, build_model, evolve
from .flux import EdgeFlux
from .graph import (
    GraphOsmosis,
    GraphOsmosisResult,
    GraphOsmosisScheme,
    evolve_graph,
    graph_steady_state,
    graph_theta,
)
from .grid import central_gradient, grid_edges
from .images import (
    check_images,
    positive,
    quantize,
    read_image,
    read_mask,
    rgb_to_gray,
    write_image,
)
from .linear import LinearOsmosis
from .masks import thicken
from .nonlinear import NonlinearOsmosis, diffusivity
from .nonlocal_graph import (
    kernel_constant,
    mesh_nonlocal_graph,
    nonlocal_graph,
    nonlocal_weights,
)
from .params import PRESETS, OsmosisParams, from_output_name, load_params
from .schemes import ExplicitOsmosis, SemiImplicitOsmosis
from .shadow import remove_shadow, remove_spotlight
from .ssim import mse, psnr, ssim, ssim_map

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
