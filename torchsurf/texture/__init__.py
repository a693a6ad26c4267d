"""Geometric texture transfer (thesis ch. 3, spec ``ch3-gtt.md``): Algorithm GTT.

:func:`transfer` places a disk texture ``M_S`` (an image, height field, geometry image or
height-field mesh) on a disk patch ``P`` of a base mesh ``M_I`` and returns
``M_T = (M_I \\ P) ∪ V*``, with ``V*`` decoded from the texture's Laplacian (``"lap"``),
normal-controlled (``"ncc"``) or mean-value (``"mve"``) descriptors under soft constraints.
The geometric steps (region, boundary refinement and bijection, disk maps, constraints,
assembly) are in the submodules and usable on their own.

Typed errors (:class:`~torchsurf.errors.MeshError` with ``problem``): ``region_not_disk``,
``texture_not_disk``, ``texture_without_boundary``, ``texture_folded``,
``boundary_count_mismatch`` (the texture boundary has fewer vertices than ``b_P``),
``parametrisation_folded``; bad arguments raise :class:`~torchsurf.errors.InputError`.
"""

from ..lazy import lazy_package

__all__ = [
    "MODELS", "MODEL_DEFAULTS", "Assembly", "ConstraintSet", "RefinedLoop", "Region", "Texture",
    "TransferParams", "TransferResult", "TransferSetup", "allocate", "assemble", "boundary_offset",
    "circle_angles", "extract_region", "fan_split", "geometry_image_texture", "height_field_texture",
    "image_heights", "load_texture", "load_transfer_params", "loop_edges", "prepare_transfer", "refine_loop",
    "run_transfer", "signed_areas", "texture_from_mesh", "texture_of", "transfer", "tutte_disk",
]

lazy_package(__name__, {
    ".assemble": ("Assembly", "assemble"),
    ".boundary": ("RefinedLoop", "allocate", "boundary_offset", "fan_split", "loop_edges", "refine_loop"),
    ".constraints": ("ConstraintSet",),
    ".param": ("circle_angles", "signed_areas", "tutte_disk"),
    ".params": ("MODEL_DEFAULTS", "MODELS", "TransferParams", "load_transfer_params"),
    ".region": ("Region", "extract_region"),
    ".setup": ("TransferSetup", "prepare_transfer", "texture_of"),
    ".textures": (
        "Texture", "geometry_image_texture", "height_field_texture", "image_heights", "load_texture",
        "texture_from_mesh",
    ),
    ".transfer": ("TransferResult", "run_transfer", "transfer"),
})
