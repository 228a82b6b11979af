"""Inner surfaces of the wall: one function per method, all on the outer surface's grid.

* :func:`~thickwall.wall.offset.normal.offset_normal`: the naive offset along normals;
* :func:`~thickwall.wall.offset.bspline.offset_bspline`: the paper's B-spline offset;
* :func:`~thickwall.wall.offset.mss.offset_mss`: the paper's mass-spring discrete offset.
"""

from .bspline import offset_bspline
from .mss import MSSOptions, MSSReport, offset_mss
from .normal import offset_normal

METHODS = ("mss", "bspline", "normal")

__all__ = ["offset_normal", "offset_bspline", "offset_mss", "MSSOptions", "MSSReport", "METHODS"]
