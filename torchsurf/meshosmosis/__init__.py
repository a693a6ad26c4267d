"""Osmosis on mesh geometry (thesis ch. 7): mesh cloning in Euclidean coordinates
(:func:`clone_mesh`, Algorithm 5; modules ``clone*``) and mesh inpainting on Normal-Controlled
Coordinates (:func:`inpaint_mesh`, Algorithm 6; modules ``inpaint*``)."""

from ..lazy import lazy_package

__all__ = ["CloneParams", "CloneResult", "InpaintParams", "InpaintResult", "clone_mesh", "inpaint_mesh",
           "load_clone_params", "load_inpaint_params"]

lazy_package(__name__, {
    ".clone": ("CloneResult", "clone_mesh"),
    ".clone_params": ("CloneParams", "load_clone_params"),
    ".inpaint": ("InpaintResult", "inpaint_mesh"),
    ".inpaint_params": ("InpaintParams", "load_inpaint_params"),
})
