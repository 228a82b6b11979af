"""The wall stage: thickness plan, inner surface, hexahedra in layers, and their quality.

``thickness.plan_thickness`` (target per outer node, capped where the lumen is narrow)
-> ``offset`` (normal, B-spline or mass-spring inner surface) -> ``hexmesh.build_hexmesh``
(layers, VTK node order) -> ``quality.wall_quality`` (Jacobians, intersections,
thickness tables).
"""

from .hexmesh import MAX_LAYERS, build_hexmesh, end_labels
from .offset import METHODS, MSSOptions, MSSReport, offset_bspline, offset_mss, offset_normal
from .quality import wall_quality
from .thickness import ThicknessPlan, plan_thickness

__all__ = ["plan_thickness", "ThicknessPlan", "offset_normal", "offset_bspline", "offset_mss", "MSSOptions",
           "MSSReport", "METHODS", "build_hexmesh", "end_labels", "MAX_LAYERS", "wall_quality"]
