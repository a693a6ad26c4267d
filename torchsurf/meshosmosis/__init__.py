"""Osmosis on mesh geometry (thesis ch. 7): mesh cloning in Euclidean coordinates
(:func:`clone_mesh`, Algorithm 5; modules ``clone*``)."""

from .clone import CloneResult, clone_mesh
from .clone_params import CloneParams, load_clone_params

__all__ = ["CloneParams", "CloneResult", "clone_mesh", "load_clone_params"]
