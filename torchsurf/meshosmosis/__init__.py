"""Osmosis on mesh geometry (thesis ch. 7): mesh inpainting on Normal-Controlled Coordinates."""

from .inpaint import InpaintResult, inpaint_mesh
from .inpaint_params import InpaintParams, load_inpaint_params

__all__ = ["InpaintParams", "InpaintResult", "inpaint_mesh", "load_inpaint_params"]
