"""The surface stage: a closed (or cut) B-spline fitted to the organ, sampled into quads.

``parameterise`` (starting (u, v) per point) -> ``fit`` (bidirectional energy, alternating
least squares and foot points; :mod:`.bspline`, :mod:`.basis`, :mod:`.project`,
:mod:`.normal_equations`) -> ``sample`` (all-quad outer surface, O-grid poles).
"""

from .bspline import BSplineSurface
from .fit import MIN_POINTS, FitResult, fit_surface
from .parameterise import Parameterisation, parameterise
from .sample import DEFAULT_SPACING, check_sample_count, dense_samples, sample_quads

__all__ = ["BSplineSurface", "FitResult", "fit_surface", "MIN_POINTS", "Parameterisation", "parameterise",
           "sample_quads", "dense_samples", "check_sample_count", "DEFAULT_SPACING"]
