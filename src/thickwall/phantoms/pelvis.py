"""A pelvic phantom scene: a bladder pressed on a rectum, a uterus on both, hip bones and a sacrum.

:func:`pelvis_masks` voxelises analytic solids into one mask per organ on one grid, as a
segmentation gives them: disjoint, and touching where the solids overlap (each voxel goes
to the first organ of :data:`PRIORITY` that holds it, so the bladder flattens the rectum
and the uterus where they press on each other). :func:`write_pelvis_folder` writes them as
a TotalSegmentator-like folder, one NIfTI mask per organ.

Solids (mm, image axes x left-right, y back-front, z foot-head):

* ``urinary_bladder``: an ellipsoid, centre (0, 12, 0), semi-axes 36, 28, 30;
* ``rectum``: a tube along z of radius 14 centred on (0, -27), from a rounded end at
  z = -40 up through the image's top (so the image cuts it);
* ``uterus``: an ellipsoid, centre (0, -6, 34), semi-axes 28, 12, 18, on the other two;
* ``hip_left`` / ``hip_right``: boxes 20 x 80 x 100 mm at x = +-48 (obstacles), 2 mm from
  the bladder's side;
* ``sacrum``: a box 60 x 10 x 100 mm behind the rectum (y in [-56, -46], an obstacle), 5 mm
  from it.

The image spans x in [-75, 75], y in [-60, 60], z in [-50, 70] mm.

``seed`` gives another pelvis of the same kind (:func:`pelvis_layout`): each organ 15 % larger
or smaller per axis, the bladder and uterus moved by up to 4 mm, the rectum bent sideways
by up to 6 mm along its length, the neighbours placed so that they still press on each other
(the rectum 2-4 mm into the bladder's back, the uterus 3-5 mm into both) and the bones still
2 mm and 5 mm off, the whole scene turned by up to 8 degrees about the head-foot axis and
warped smoothly by up to 3 mm. A benchmark can then be run on pelvises never looked at while
developing (``benchmarks/scene.py``'s held-out case).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["PRIORITY", "ORGANS", "OBSTACLES", "pelvis_layout", "pelvis_masks", "write_pelvis_folder"]

#: Organs first, in the order that decides a voxel two solids hold.
PRIORITY = ("urinary_bladder", "rectum", "uterus", "hip_left", "hip_right", "sacrum")
ORGANS = PRIORITY[:3]
OBSTACLES = PRIORITY[3:]
_LOW, _HIGH = np.array([-75.0, -60.0, -50.0]), np.array([75.0, 60.0, 70.0])


#: The canonical layout (mm): the solids of the module docstring.
_CANONICAL = {"bladder": (0.0, 12.0, 0.0, 36.0, 28.0, 30.0), "rectum": (0.0, -27.0, 14.0, -26.0, 0.0, 0.0),
              "uterus": (0.0, -6.0, 34.0, 28.0, 12.0, 18.0), "hip_x": 48.0, "sacrum_y": -51.0,
              "turn": 0.0, "warp": (0.0, 0.0, 0.0, 0.0)}


def pelvis_layout(seed: int | None = None) -> dict:
    """The solids' parameters: the canonical pelvis for ``seed=None``, else a random one of its kind.

    Keys: ``bladder`` and ``uterus`` (centre x, y, z, semi-axes a, b, c), ``rectum`` (centre
    x, y, radius, z of its rounded end's centre, sideways bend amplitude, its phase), ``hip_x``
    (the hip boxes' centre distance from x = 0), ``sacrum_y``, ``turn`` (radians about z) and
    ``warp`` (amplitude mm, three phases).
    """
    if seed is None:
        return dict(_CANONICAL)
    rng = np.random.default_rng(seed)
    size = lambda: rng.uniform(0.85, 1.15)
    shift = lambda: rng.uniform(-4.0, 4.0)
    a, b, c = 36.0 * size(), 28.0 * size(), 30.0 * size()
    bladder = (shift(), 12.0 + shift(), shift(), a, b, c)
    radius = 14.0 * size()
    # the rectum 2-4 mm into the bladder's back, behind its centre
    rectum_y = bladder[1] - b - radius + rng.uniform(2.0, 4.0)
    rectum = (bladder[0] + shift(), rectum_y, radius, -26.0 + shift(), rng.uniform(0.0, 6.0),
              rng.uniform(0.0, 2 * np.pi))
    ua, ub, uc = 28.0 * size(), 12.0 * size(), 18.0 * size()
    # the uterus above, between them, 3-5 mm into the bladder's top where it lies on it
    ux, uy = bladder[0] + shift(), bladder[1] - 0.6 * b + shift()
    top = bladder[2] + c * np.sqrt(max(1.0 - ((ux - bladder[0]) / a) ** 2 - ((uy - bladder[1]) / b) ** 2, 0.0))
    uterus = (ux, uy, top + uc - rng.uniform(3.0, 5.0), ua, ub, uc)
    return {"bladder": bladder, "rectum": rectum, "uterus": uterus,
            "hip_x": abs(bladder[0]) + a + 2.0 + 10.0, "sacrum_y": rectum_y - radius - 5.0 - 5.0,
            "turn": np.radians(rng.uniform(-8.0, 8.0)),
            "warp": (rng.uniform(1.0, 3.0), *rng.uniform(0.0, 2 * np.pi, 3))}


def _inside(name: str, x, y, z, layout: dict | None = None):
    layout = _CANONICAL if layout is None else layout
    if name in ("urinary_bladder", "uterus"):
        cx, cy, cz, a, b, c = layout["bladder" if name == "urinary_bladder" else "uterus"]
        return ((x - cx) / a) ** 2 + ((y - cy) / b) ** 2 + ((z - cz) / c) ** 2 <= 1
    if name == "rectum":
        cx, cy, radius, end, bend, phase = layout["rectum"]
        cx = cx + bend * np.sin(2 * np.pi * z / 120.0 + phase)
        r2 = (x - cx) ** 2 + (y - cy) ** 2
        return (r2 <= radius ** 2) & (z >= end) | (r2 + (z - end) ** 2 <= radius ** 2)
    if name == "sacrum":
        return (np.abs(x) <= 30) & (np.abs(y - layout["sacrum_y"]) <= 5) & (np.abs(z - 5) <= 50)
    side = 1.0 if name == "hip_left" else -1.0
    return (np.abs(x - side * layout["hip_x"]) <= 10) & (np.abs(y) <= 40) & (np.abs(z - 5) <= 50)


def pelvis_masks(voxel: float = 3.0, seed: int | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One boolean mask per solid of :data:`PRIORITY` on a grid of ``voxel`` mm, and its affine.

    ``seed``: another pelvis of the kind (:func:`pelvis_layout`); None, the canonical one.

    Returns
    -------
    masks : dict of str to (nx, ny, nz) bool array
        Disjoint.
    affine : (4, 4) float array
        Voxel indices to mm (voxel centres).
    """
    if not (np.isfinite(voxel) and 0.5 <= voxel <= 5.0):
        raise InputError(f"the pelvis phantom's voxel must be 0.5 to 5 mm, got {voxel}")
    shape = np.floor((_HIGH - _LOW) / voxel).astype(int) + 1
    axes = [_LOW[d] + voxel * np.arange(shape[d]) for d in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    layout = pelvis_layout(seed)
    if seed is not None:
        # turned about z, then warped smoothly (the solids are drawn in these coordinates)
        turn = layout["turn"]
        x, y = np.cos(turn) * x + np.sin(turn) * y, -np.sin(turn) * x + np.cos(turn) * y
        amplitude, p1, p2, p3 = layout["warp"]
        x, y, z = (x + amplitude * np.sin(2 * np.pi * y / 100.0 + p1), y + amplitude * np.sin(2 * np.pi * z / 110.0 + p2),
                   z + amplitude * np.sin(2 * np.pi * x / 120.0 + p3))
    taken = np.zeros(tuple(shape), bool)
    masks = {}
    for name in PRIORITY:
        mask = _inside(name, x, y, z, layout) & ~taken
        masks[name] = mask
        taken |= mask
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = _LOW
    return masks, affine


def write_pelvis_folder(folder, voxel: float = 3.0, seed: int | None = None) -> Path:
    """The phantom as a folder of NIfTI masks (``<organ>.nii.gz``, 0/1), as TotalSegmentator writes them."""
    import nibabel
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    masks, affine = pelvis_masks(voxel, seed)
    for name, mask in masks.items():
        nibabel.save(nibabel.Nifti1Image(mask.astype(np.uint8), affine), folder / f"{name}.nii.gz")
    return folder
