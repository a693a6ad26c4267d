"""Osmosis on mesh geometry (thesis ch. 7): mesh cloning in Euclidean coordinates
(:func:`clone_mesh`, Algorithm 5; modules ``clone*``) and mesh inpainting on Normal-Controlled
Coordinates (:func:`inpaint_mesh`, Algorithm 6; modules ``inpaint*``)."""

from .clone import CloneResult, clone_mesh
from .clone_params import CloneParams, load_clone_params
from .inpaint import InpaintResult, inpaint_mesh
from .inpaint_params import InpaintParams, load_inpaint_params

__all__ = ["CloneParams", "CloneResult", "InpaintParams", "InpaintResult", "clone_mesh", "inpaint_mesh",
           "load_clone_params", "load_inpaint_params"]
