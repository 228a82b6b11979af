"""The whole job as a chain of pure steps, each result kept.

``read -> prepare -> fit -> sample -> offset -> hexmesh -> quality``; writing files is
the command line's business (:mod:`thickwall.cli`), so everything here can be run,
inspected and tested in memory.

Two paths lead to the outer surface (``PATHS``):

* ``bspline`` (the paper's): a closed or cut tensor-product B-spline fitted to the
  points, sampled into a structured quad grid. Point clouds take it: it smooths their
  noise, fills their gaps and is exact on them (0.04 mm RMS on the phantoms).
* ``remesh``: a triangle surface is already the organ; it is remeshed into unstructured
  quads on it (:mod:`thickwall.surface.remesh`), with any number of cut ends left open.
  Triangle surfaces take it by default: no single tensor grid follows cups, tubes whose
  radius changes eightfold, or segments that wind more than a full turn.
"""

from .prepare import PATHS, MIN_SURFACE_SAMPLES, MAX_SIZE, Prepared, check_points, prepare
from .stages import REFERENCE_MIN_SPACING, reference_spacing, FitStage, fit_stage
from .walls import MAX_FLATNESS, Wall, check_wall_options, direction_field, surface_projection, build_wall

__all__ = ["PATHS", "MIN_SURFACE_SAMPLES", "MAX_SIZE", "Prepared", "check_points", "prepare", "REFERENCE_MIN_SPACING", "reference_spacing", "FitStage", "fit_stage", "MAX_FLATNESS", "Wall", "check_wall_options", "direction_field", "surface_projection", "build_wall"]
