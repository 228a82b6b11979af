"""thickwall: thick-walled hexahedral meshes of hollow organs.

Pipeline (one module per stage): :mod:`~thickwall.io` (read) ->
:mod:`~thickwall.surface.parameterise` -> :mod:`~thickwall.surface.fit` (closed B-spline) ->
:mod:`~thickwall.surface.sample` (all-quad outer surface) -> :mod:`~thickwall.wall.offset`
(normal, B-spline or mass-spring inner surface) -> :mod:`~thickwall.wall.hexmesh` ->
:mod:`~thickwall.wall.quality` -> :mod:`~thickwall.export` (write).
"""

from .surface.bspline import BSplineSurface
from .errors import FitError, GeometryError, InputError, InvalidWallError, ThickwallError
from .mesh import Cloud, HexMesh, QuadSurface, TriangleSurface

__version__ = "0.1.0"

__all__ = ["BSplineSurface", "Cloud", "HexMesh", "QuadSurface", "TriangleSurface", "ThickwallError",
           "InputError", "GeometryError", "FitError", "InvalidWallError", "__version__"]
