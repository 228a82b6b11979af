"""Exceptions raised by thickwall.

Every error the library raises on purpose derives from :class:`ThickwallError`,
itself a ``ValueError``, so a caller can catch one type; the command line turns
them into a one-line message and exit code 2.
"""


class ThickwallError(ValueError):
    """Base class of every error thickwall raises on purpose."""


class InputError(ThickwallError):
    """An input file or array is missing, unreadable or not what was expected."""


class GeometryError(ThickwallError):
    """The geometry cannot give a valid result (too few points, degenerate, ...)."""


class FieldSizeError(GeometryError):
    """A field solved in the wall would need more grid nodes than the budget (its grid, set by
    the wall's target thickness, is too fine for the organ)."""


class FitError(ThickwallError):
    """The surface fit did not converge or gave an unusable surface."""


class InvalidWallError(ThickwallError):
    """The wall mesh has inverted, degenerate or overlapping cells."""
