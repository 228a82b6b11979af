"""The surface stage: the organ's all-quad outer surface, by one of two paths.

B-spline path (point clouds): ``parameterise`` (starting (u, v) per point) -> ``fit``
(bidirectional energy, alternating least squares and foot points; :mod:`.bspline`,
:mod:`.basis`, :mod:`.project`, :mod:`.normal_equations`) -> ``sample`` (all-quad outer
surface, O-grid poles).

Remesh path (triangle surfaces): ``remesh`` (isotropic remeshing, :mod:`.quadsplit` into
quads, relaxation and :mod:`.quadsmooth`'s corner optimisation on the input) ->
:mod:`.quadsample` (dense samples of, and projections onto, the unstructured quads).
"""

from .bspline import BSplineSurface
from .fit import MIN_POINTS, FitResult, fit_surface
from .parameterise import Parameterisation, parameterise
from .quadsample import project_onto_quads, quad_samples
from .remesh import Remeshed, remesh_quads
from .sample import DEFAULT_SPACING, check_sample_count, dense_samples, sample_quads

__all__ = ["BSplineSurface", "FitResult", "fit_surface", "MIN_POINTS", "Parameterisation", "parameterise",
           "sample_quads", "dense_samples", "check_sample_count", "DEFAULT_SPACING", "Remeshed", "remesh_quads",
           "quad_samples", "project_onto_quads"]
