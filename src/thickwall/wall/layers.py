"""Named layers of their own thickness: how the wall's thickness is split between layers.

A wall of ``L`` layers has ``L + 1`` node levels on the straight columns from each outer
node to its inner node. Level ``l`` sits at the cumulative fraction
``c_l = f_0 + ... + f_{l-1}`` of the column (``c_0 = 0`` outer, ``c_L = 1`` inner), so
layer ``l`` takes the share ``f_l`` of the local thickness wherever that thickness is
(a thickness map or a capped lumen scale every layer alike). Layer 0 is the outermost
(``HexMesh.layer``), so ``--layer-fractions 0.2,0.3,0.5 --layer-names
mucosa,submucosa,muscularis`` lists them from the outside in.

Names are written into every export format (Abaqus ``ELSET=``, Gmsh physical groups,
FEBio element sets, VTU field data), so only letters, digits and underscores are
allowed, starting with a letter, and no two may be equal (case-insensitively: Abaqus
upper-cases its set names).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import GeometryError, InputError

__all__ = ["LayerSpec", "layer_spec", "parse_list", "FRACTION_TOLERANCE", "MAX_LAYERS"]

#: Fractions must sum to one within this.
FRACTION_TOLERANCE = 1e-6
#: Most layers a wall may have.
MAX_LAYERS = 64
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}\Z")


def _check_count(count) -> int:
    """``count`` as an int; GeometryError unless an integer from 1 to ``MAX_LAYERS``."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 1 <= count <= MAX_LAYERS:
        raise GeometryError(f"layers must be an integer from 1 to {MAX_LAYERS}, got {count!r}")
    return int(count)


@dataclass(frozen=True)
class LayerSpec:
    """How many layers, the share of the thickness each takes, and their names.

    Attributes
    ----------
    count : int
        Number of layers, 1 to ``MAX_LAYERS``.
    fractions : (count,) float array
        Share of the local thickness per layer, outermost first; positive, summing to 1
        (stored normalised to exactly 1).
    names : tuple of str
        One name per layer, outermost first, or empty.
    """

    count: int
    fractions: np.ndarray
    names: tuple = ()

    def __post_init__(self):
        count = _check_count(self.count)
        object.__setattr__(self, "count", count)
        fractions = np.array(self.fractions, dtype=float).ravel()
        if len(fractions) != count:
            raise InputError(f"{len(fractions)} layer fractions given for {count} layers")
        if not np.all(np.isfinite(fractions)) or np.any(fractions <= 0):
            raise InputError("layer fractions must be positive numbers")
        total = float(fractions.sum())
        if abs(total - 1.0) > FRACTION_TOLERANCE:
            raise InputError(f"layer fractions must sum to 1, they sum to {total:.9g}")
        fractions = fractions / total
        fractions.setflags(write=False)
        object.__setattr__(self, "fractions", fractions)
        names = tuple(str(n) for n in self.names)
        if names:
            if len(names) != count:
                raise InputError(f"{len(names)} layer names given for {count} layers")
            bad = [n for n in names if not _NAME.match(n)]
            if bad:
                raise InputError(f"layer name {bad[0]!r} is not allowed: use letters, digits and underscores, "
                                 "starting with a letter (at most 64 characters)")
            folded = [n.upper() for n in names]
            twice = sorted({n for n in names if folded.count(n.upper()) > 1})
            if twice:
                raise InputError(f"layer names must differ (case-insensitively): {', '.join(twice)}")
        object.__setattr__(self, "names", names)

    @classmethod
    def uniform(cls, count: int, names=()) -> "LayerSpec":
        """``count`` layers of equal share."""
        count = _check_count(count)
        return cls(count, np.full(count, 1.0 / count), tuple(names))

    @property
    def levels(self) -> np.ndarray:
        """(count + 1,) cumulative fractions of the node levels: 0 (outer) ... 1 (inner)."""
        levels = np.concatenate([[0.0], np.cumsum(self.fractions)])
        levels[-1] = 1.0
        return levels


def parse_list(text: str | None, what: str, convert=float) -> tuple:
    """Comma-separated values of a command-line option (``None`` or empty: no values)."""
    if text is None or not str(text).strip():
        return ()
    items = [item.strip() for item in str(text).split(",")]
    if any(not item for item in items):
        raise InputError(f"{what}: empty entry in {text!r}")
    try:
        return tuple(convert(item) for item in items)
    except ValueError:
        raise InputError(f"{what}: cannot read {text!r} as a comma-separated list of numbers") from None


def layer_spec(layers: int, fractions=None, names=()) -> LayerSpec:
    """The checked layer split: equal shares unless ``fractions`` are given.

    Raises
    ------
    GeometryError
        A layer count that is not an integer from 1 to ``MAX_LAYERS``.
    InputError
        Fractions or names not one per layer, fractions not positive or not summing to 1,
        names not unique or not safe for every export format.
    """
    if fractions is None or len(fractions) == 0:
        return LayerSpec.uniform(layers, names)
    return LayerSpec(layers, fractions, tuple(names))
