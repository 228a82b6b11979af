"""Segmentations that name their organs: 3D Slicer ``.seg.nrrd``, TotalSegmentator folders, DICOM SEG.

Each reader finds the organ asked for (a name or a number, :func:`thickwall.io.labels.choose_label`)
and returns its binary mask and affine (voxel indices to world millimetres, in the file's
frame), which :func:`thickwall.io.volumes.label_surface` meshes like any label volume:

* **3D Slicer** ``.seg.nrrd`` (pynrrd): the header's ``Segment<i>_Name``, ``_LabelValue`` and
  ``_Layer`` fields. Segments that overlap are stored in separate layers (a 4D array whose
  first axis is the layer, ``space directions`` ``none`` for it); a segment is the voxels of its
  layer equal to its label value. A number picks the segment of that label value.
* **TotalSegmentator** output folders: one NIfTI per class (``urinary_bladder.nii.gz``,
  ...), in the folder given or its ``segmentations/`` subfolder; the name is the file's.
* **DICOM SEG** (highdicom, an optional dependency: ``pip install thickwall[dicom]``):
  segment labels from the segment descriptions; a number is a segment number.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from .labels import check_voxel_budget, choose_label, parse_label
from .volumes import nrrd_geometry, read_nifti, read_nrrd_data

__all__ = ["is_seg_nrrd", "read_seg_nrrd", "read_totalsegmentator_folder", "read_dicom_seg",
           "segmentation_folder_files"]

log = logging.getLogger(__name__)

_SEGMENT_KEY = re.compile(r"^segment(\d+)_(name|labelvalue|layer)$", re.IGNORECASE)


def is_seg_nrrd(path) -> bool:
    """Whether an NRRD file's header names segments (as 3D Slicer writes them)."""
    import nrrd

    try:
        header = nrrd.read_header(str(path))
    except Exception:  # not readable: read_nrrd_data says why
        return False
    return any(_SEGMENT_KEY.match(str(key)) for key in header)


def _segments(header, n_layers: int) -> list[dict]:
    """``[{"name", "value", "layer"}, ...]`` from a Slicer header, in segment order.

    Without ``_Layer`` and ``_LabelValue`` fields (3D Slicer before 4.11 wrote one layer per
    segment, each a 0/1 mask) segment ``i`` is the voxels equal to 1 in layer ``i``.
    """
    found: dict[int, dict] = {}
    for key, value in header.items():
        match = _SEGMENT_KEY.match(str(key))
        if match:
            found.setdefault(int(match.group(1)), {})[match.group(2).lower()] = str(value).strip()
    one_per_layer = (n_layers == len(found) > 1
                     and not any("layer" in f or "labelvalue" in f for f in found.values()))
    segments = []
    for k, index in enumerate(sorted(found)):
        fields = found[index]
        try:
            value = int(fields.get("labelvalue", 1 if one_per_layer else index + 1))
            layer = int(fields.get("layer", k if one_per_layer else 0))
        except ValueError as err:
            raise InputError(f"segment {index} has a label value or layer that is not a number") from err
        segments.append({"name": fields.get("name", f"Segment_{index + 1}"), "value": value, "layer": layer})
    return segments


def read_seg_nrrd(path, label=None) -> tuple[np.ndarray, np.ndarray, str]:
    """The mask of one segment of a 3D Slicer ``.seg.nrrd``.

    Parameters
    ----------
    path : str or Path
    label : int, str or None
        A segment name, a label value, or ``None`` for the only non-empty segment.

    Returns
    -------
    mask : (nx, ny, nz) uint8 array
    affine : (4, 4) float array
        In the file's ``space`` (3D Slicer writes LPS).
    name : str
        The segment's name.
    """
    data, header = read_nrrd_data(path)
    spatial, affine = nrrd_geometry(path, data.shape, header)
    if data.ndim == 3:
        layers = data[None]
    elif data.ndim == 4:
        layers = np.moveaxis(data, int(np.flatnonzero(~spatial)[0]), 0)
    else:
        raise InputError(f"{path}: expected a 3D segmentation or a 4D one of layers, got shape {data.shape}")
    try:
        segments = _segments(header, len(layers))
    except InputError as err:
        raise InputError(f"{path}: {err}") from err
    if data.dtype.kind not in "iub":
        raise InputError(f"{path}: expected integer segment labels, got dtype {data.dtype}")
    segments = [s for s in segments if 0 <= s["layer"] < len(layers)]
    present = [k for k, s in enumerate(segments, 1) if s["value"] != 0 and np.any(layers[s["layer"]] == s["value"])]
    names = {k: s["name"] for k, s in enumerate(segments, 1)}
    label = parse_label(label)
    if isinstance(label, int):
        matches = [k for k in present if segments[k - 1]["value"] == label]
        if len(matches) > 1:
            raise InputError(f"{path}: {len(matches)} segments (in different layers) have label value {label}: "
                             f"{', '.join(names[k] for k in matches)}; choose one by name")
        if not matches:
            values = sorted({segments[k - 1]["value"] for k in present})
            raise InputError(f"{path}: no segment has label value {label}; label values present are "
                             f"{', '.join(map(str, values))} ({', '.join(names[k] for k in present)})")
        chosen = segments[matches[0] - 1]
    else:
        if not present:
            raise InputError(f"{path}: every segment is empty")
        chosen = segments[choose_label(label, names, present, str(path), "segment") - 1]
    mask = (layers[chosen["layer"]] == chosen["value"]).astype(np.uint8)
    log.info("%s: segment %r (layer %d, value %d)", path, chosen["name"], chosen["layer"], chosen["value"])
    return mask, affine, chosen["name"]


def segmentation_folder_files(path) -> dict[str, Path]:
    """Organ name -> NIfTI file of a TotalSegmentator output folder (or its ``segmentations/``)."""
    folder = Path(path)
    if (folder / "segmentations").is_dir():
        folder = folder / "segmentations"
    files = {}
    for file in sorted(folder.iterdir()):
        name = file.name
        if file.is_file() and name.lower().endswith((".nii.gz", ".nii")):
            files[name[:-7] if name.lower().endswith(".nii.gz") else name[:-4]] = file
    return files


def read_totalsegmentator_folder(path, label=None) -> tuple[np.ndarray, np.ndarray, str]:
    """The mask of one organ of a folder of one NIfTI mask per organ.

    Returns
    -------
    mask : (nx, ny, nz) uint8 array
    affine : (4, 4) float array
        RAS+ (``img.affine``).
    name : str
    """
    files = segmentation_folder_files(path)
    if not files:
        raise InputError(f"{path}: is a folder without NIfTI masks (.nii.gz, one per organ, as TotalSegmentator "
                         "writes them)")
    label = parse_label(label)
    names = dict(enumerate(files, 1))
    if isinstance(label, int):
        raise InputError(f"{path}: a folder of organ masks takes --label by name, not number; names are "
                         f"{', '.join(list(files)[:20])}{', ...' if len(files) > 20 else ''}")
    chosen = names[choose_label(label, names, list(names), str(path), "organ")]
    volume, affine = read_nifti(files[chosen])
    return (volume != 0).astype(np.uint8), affine, chosen


def read_dicom_seg(path, label=None) -> tuple[np.ndarray, np.ndarray, str]:
    """The mask of one segment of a DICOM Segmentation object, read with highdicom.

    Returns
    -------
    mask : (nslices, nrows, ncolumns) uint8 array
    affine : (4, 4) float array
        Volume indices to patient coordinates (LPS, mm), as highdicom gives it.
    name : str
        The segment label.
    """
    try:
        import highdicom as hd
        import pydicom
    except ImportError as err:
        raise InputError(f"{path}: reading DICOM SEG needs highdicom (pip install 'thickwall[dicom]')") from err
    try:
        head = pydicom.dcmread(str(path), stop_before_pixels=True)
        if getattr(head, "Modality", None) != "SEG":
            raise InputError(f"{path}: not a DICOM Segmentation (Modality {getattr(head, 'Modality', None)!r})")
        check_voxel_budget(path, (int(head.get("NumberOfFrames", 1)), int(head.Rows), int(head.Columns)), 1)
        seg = hd.seg.segread(str(path))
        numbers = list(seg.segment_numbers)
        names = {n: str(seg.get_segment_description(n).segment_label) for n in numbers}
        number = choose_label(parse_label(label), names, numbers, str(path), "segment")
        volume = seg.get_volume(segment_numbers=[number], combine_segments=True)
    except InputError:
        raise
    except Exception as err:  # InvalidDicomError, AttributeError, ValueError (not a regular volume)...
        raise InputError(f"{path}: not a readable DICOM SEG volume ({type(err).__name__}: {err})") from err
    array = np.asarray(volume.array)
    mask = array > 0.5 if array.dtype.kind == "f" else array != 0      # FRACTIONAL segments: over one half
    return mask.astype(np.uint8), np.asarray(volume.affine, dtype=np.float64), names[number]
