"""Organs by name or number in label volumes, and the memory a volume may claim.

A segmentation says which organ a label value is in one of three ways, and
:func:`choose_label` takes a ``--label`` given as a number or a name against any of them:

* the file names its segments itself (3D Slicer ``.seg.nrrd``, DICOM SEG): those names;
* one file per organ (a TotalSegmentator output folder): the file names;
* a multilabel NIfTI (TotalSegmentator's ``--ml`` output): the label table of its header
  extension (the CaretExtension XML, ``<Label Key="21">urinary_bladder</Label>``, that
  TotalSegmentator, MITK and Slicer write: :func:`label_table_names`) or, when the file has
  none, the published class map of TotalSegmentator v2's ``total`` task, kept in
  ``data/totalsegmentator_total.csv`` (from ``totalsegmentator/map_to_binary.py``,
  ``class_map["total"]``).

Names are matched without regard to case, spaces, hyphens or underscores
(``"Urinary bladder"`` is ``urinary_bladder``). An unknown name lists the names present.

:func:`check_voxel_budget` refuses, from the header alone, a volume whose voxels would not
fit in memory (a compressed file of a few kB may promise terabytes: a decompression bomb).
"""

from __future__ import annotations

import csv
import logging
import os
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["as_labels", "label_table_names", "parse_label", "choose_label", "totalsegmentator_classes",
           "normalise_name", "check_voxel_budget", "BYTES_PER_VOXEL"]

log = logging.getLogger(__name__)

#: Bytes of working memory per voxel of a label volume on its way to a surface: the mask,
#: its components (int32), the filled mask and the padded marching-cubes field (float32),
#: on top of the volume's own values.
BYTES_PER_VOXEL = 12


def parse_label(value) -> int | str | None:
    """``--label`` as given: ``None``, an ``int`` (``"3"``, ``3``) or a name (``"urinary_bladder"``).

    Raises
    ------
    InputError
        For an empty name or a number that is not a whole, non-negative one.
    """
    if value is None or isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if value is not None and int(value) < 0:
            raise InputError(f"--label must be a label value (0 or more) or an organ name, got {value}")
        return None if value is None else int(value)
    text = str(value).strip()
    if not text:
        raise InputError("--label must be a label value or an organ name, got an empty string")
    if re.fullmatch(r"[+-]?\d+", text):
        return parse_label(int(text))
    return text


def normalise_name(name: str) -> str:
    """Lower case, runs of spaces, hyphens and underscores as one underscore."""
    return re.sub(r"[\s_\-]+", "_", str(name).strip().lower())


@lru_cache(maxsize=1)
def totalsegmentator_classes() -> dict[int, str]:
    """TotalSegmentator v2 ``total`` task: label value -> class name (117 classes)."""
    path = Path(__file__).with_name("data") / "totalsegmentator_total.csv"
    with open(path, newline="", encoding="utf-8") as handle:
        rows = csv.DictReader(line for line in handle if not line.startswith("#"))
        return {int(row["label"]): row["name"] for row in rows}


_LABEL_ENTRY = re.compile(r"<Label\b[^>]*?\bKey=\"(-?\d+)\"[^>]*>\s*(?:<!\[CDATA\[(.*?)\]\]>|([^<]*))\s*</Label>",
                          re.DOTALL)


def label_table_names(text) -> dict[int, str]:
    """Label value -> name from a CaretExtension label table (bytes or str); ``{}`` when there is none."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    names = {}
    for key, cdata, plain in _LABEL_ENTRY.findall(str(text)):
        name = (cdata or plain).strip()
        if name and int(key) != 0:
            names[int(key)] = name
    return names


def _listing(names, limit: int = 20) -> str:
    names = list(names)
    text = ", ".join(names[:limit])
    return text + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def choose_label(label, names: dict[int, str], present, source: str, what: str = "label"):
    """The label value of ``label`` (a number or a name) among ``present`` ones.

    Parameters
    ----------
    label : int, str or None
        As :func:`parse_label` returns it. ``None``: the only present label.
    names : dict of int to str
        Names of the label values (may be empty: then only numbers are accepted).
    present : sequence of int
        The non-zero label values that occur.
    source : str
        The file, for messages.

    Returns
    -------
    int

    Raises
    ------
    InputError
        With the names (or values) present, when ``label`` is absent or ambiguous.
    """
    present = [int(v) for v in present]
    named = [names[v] for v in present if v in names]
    if label is None:
        if len(present) == 1:
            return present[0]
        choices = _listing(named) if len(named) == len(present) else _listing(str(v) for v in present)
        raise InputError(f"{source}: has several {what}s {choices}; choose one with --label")
    if isinstance(label, (int, np.integer)):
        if int(label) not in present:
            raise InputError(f"{source}: {what} {label} is absent; {what}s present are "
                             f"{_listing(str(v) for v in present)}")
        return int(label)
    wanted = normalise_name(label)
    matches = [v for v in present if v in names and normalise_name(names[v]) == wanted]
    if len(matches) == 1:
        log.info("%s: %s %r is label value %d", source, what, names[matches[0]], matches[0])
        return matches[0]
    if not named:
        raise InputError(f"{source}: the file names no {what}s, so {label!r} cannot be found; give the label "
                         f"value instead (present: {_listing(str(v) for v in present)})")
    if matches:
        raise InputError(f"{source}: {len(matches)} {what}s are named {label!r}; give the label value instead")
    absent = [n for v, n in names.items() if normalise_name(n) == wanted]
    why = "is empty in this file" if absent else "is not in this file"
    raise InputError(f"{source}: {what} {label!r} {why}; names present are {_listing(named)}")


def _available_memory() -> int:
    """Bytes of memory available now: MemAvailable on Linux (else the physical memory), capped
    by this process's address-space limit when one is set (a batch worker's memory cap)."""
    available = None
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            available = 1 << 34
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY and soft > 0:
            available = min(available, int(soft))
    except (ImportError, OSError, ValueError):
        pass
    return available


def check_voxel_budget(source, shape, itemsize: int, available: int | None = None) -> None:
    """Refuse a volume of ``shape`` whose voxels would not fit in memory, before reading it.

    Parameters
    ----------
    source : str or Path
        The file, for the message.
    shape : sequence of int
        The dimensions its header declares.
    itemsize : int
        Bytes per stored voxel.
    available : int, optional
        Bytes of memory to allow (default: what the system has available now).

    Raises
    ------
    InputError
        When ``prod(shape) * (itemsize + BYTES_PER_VOXEL)`` exceeds ``available``.
    """
    dims = [int(d) for d in shape]
    if any(d < 0 for d in dims):
        raise InputError(f"{source}: the header declares negative dimensions {dims}")
    voxels = int(np.prod(np.array(dims, dtype=object))) if dims else 0
    need = voxels * (int(itemsize) + BYTES_PER_VOXEL)
    limit = _available_memory() if available is None else int(available)
    if need > limit:
        raise InputError(f"{source}: the header declares {' x '.join(map(str, dims))} voxels "
                         f"({voxels:.3g}), which would need {need / 2**30:.3g} GiB of memory "
                         f"({limit / 2**30:.3g} GiB available); refused before reading it")


def as_labels(path, data) -> np.ndarray:
    """Check a 3D volume of integer labels (trailing singleton axes dropped)."""
    data = np.asarray(data)
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise InputError(f"{path}: expected a 3D label volume, got an array of shape {data.shape}")
    if data.dtype.kind == "b":
        return data.astype(np.uint8)
    if data.dtype.kind == "f":
        if not np.all(np.isfinite(data)) or not np.array_equal(data, np.round(data)):
            raise InputError(f"{path}: expected a label volume of whole numbers, found fractional "
                             "or NaN values (a probability map? threshold it first)")
        return data.astype(np.int32)
    if data.dtype.kind not in "iu":
        raise InputError(f"{path}: expected a numeric label volume, got dtype {data.dtype}")
    return data
