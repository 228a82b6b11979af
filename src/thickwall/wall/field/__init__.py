"""Fields solved in the wall, on a narrow band of a voxel grid: one room every method can use.

* :mod:`~thickwall.wall.field.grid`: the band's nodes, lookups and trilinear interpolation;
* :mod:`~thickwall.wall.field.distance`: the organ's exact signed distance on the band
  (its level sets are the inner surfaces of walls of every thickness);
* :mod:`~thickwall.wall.field.harmonic`: the harmonic field between the outer surface
  and a level set, and its streamlines (columns that cannot cross).
"""

from .distance import DistanceBand, ascent_values, distance_band, slope_limited
from .grid import BandGrid
from .harmonic import HarmonicField, harmonic_field, trace

__all__ = ["BandGrid", "DistanceBand", "distance_band", "ascent_values", "slope_limited", "HarmonicField", "harmonic_field", "trace"]
