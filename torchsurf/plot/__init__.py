"""Plot helpers of torchsurf (matplotlib Agg canvases only: no window ever opens, pyplot's
global state is left alone). Every figure is written atomically to a PNG."""

from .convergence import plot_convergence
from .curvature import render_mean_curvature, view_facing
from .render import render_mesh, render_meshes

__all__ = ["plot_convergence", "render_mean_curvature", "render_mesh", "render_meshes", "view_facing"]
