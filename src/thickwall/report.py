"""A headless HTML report of one wall: fit error, thickness, quality and a cut.

:func:`write_report` renders five PNGs with matplotlib's Agg canvas (no pyplot, no
window, no global state) and one self-contained ``report.html`` linking them::

    outer_fit_error.png      outer surface coloured by fit error (two views)
    inner_thickness.png      inner surface coloured by wall thickness (two views)
    thickness_histogram.png  thickness per method, d, 0.9 d and the +-5/10 % bands
    scaled_jacobian.png      scaled Jacobian histogram, the 0.3 line, inverted cells
    wall_cut.png             a planar cut through the wall showing its layers

Every file is rendered into a temporary folder inside the target and then moved into
place with :func:`os.replace`, the HTML last, so a failed report leaves no file behind.
"""

from __future__ import annotations

import html
import logging
import os
import shutil
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.colors import BoundaryNorm, ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from . import __version__
from .errors import InputError
from .mesh import HexMesh, QuadSurface
from .quality import thickness_table

__all__ = ["write_report", "hex_plane_sections", "polygon_areas", "colour_limits", "FIGURES", "MAX_QUADS"]

log = logging.getLogger(__name__)

#: The PNGs of a report, in the order they appear.
FIGURES = ("outer_fit_error.png", "inner_thickness.png", "thickness_histogram.png",
           "scaled_jacobian.png", "wall_cut.png")
#: Most quads drawn per 3D view; more are subsampled at random (seeded).
MAX_QUADS = 20_000
DPI = 100
_VIEWS = ((20.0, -60.0), (20.0, 120.0))  # (elevation, azimuth), opposite sides
_LAYER_COLOURS = ((0.23, 0.30, 0.75), (0.35, 0.70, 0.90), (0.95, 0.75, 0.30), (0.85, 0.35, 0.30),
                  (0.45, 0.75, 0.45), (0.65, 0.45, 0.80))
# The 12 edges of a VTK hexahedron.
_HEX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                       [0, 4], [1, 5], [2, 6], [3, 7]])


# ----------------------------------------------------------------------------- geometry

def hex_plane_sections(points: np.ndarray, hexahedra: np.ndarray, origin, normal,
                       axes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Polygons where a plane cuts hexahedra (vectorised over cells).

    The polygon of a cell joins the points where its 12 edges cross the plane, sorted
    by angle about their mean: exact for convex cells. A corner on the plane counts as
    above it, so a cell touching the plane from below is not cut.

    Parameters
    ----------
    points : (n, 3) float array
    hexahedra : (m, 8) int array, VTK order
    origin : (3,) float array
        A point of the plane.
    normal : (3,) float array
        Its normal (any length).
    axes : (2, 3) float array, optional
        Orthonormal in-plane axes for the 2D coordinates; chosen when omitted.

    Returns
    -------
    polygons : (k, 12, 2) float array
        In-plane coordinates relative to ``origin``; each polygon is padded to 12
        vertices by repeating its last one (harmless for filling and areas).
    cells : (k,) int array
        The hexahedron each polygon comes from.
    """
    points, origin, normal = (np.asarray(x, dtype=float) for x in (points, origin, normal))
    hexahedra = np.asarray(hexahedra, dtype=np.int64).reshape(-1, 8)
    length = np.linalg.norm(normal)
    if not length > 0:
        raise InputError("the plane normal must not vanish")
    normal = normal / length
    if axes is None:
        first = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
        first /= np.linalg.norm(first)
        axes = np.stack([first, np.cross(normal, first)])
    axes = np.asarray(axes, dtype=float)
    corner = ((points - origin) @ normal)[hexahedra]
    above = corner >= 0
    cells = np.flatnonzero(above.any(axis=1) & ~above.all(axis=1))
    corner, cut = corner[cells], hexahedra[cells]
    a, b = _HEX_EDGES[:, 0], _HEX_EDGES[:, 1]
    sa, sb = corner[:, a], corner[:, b]
    crosses = (sa >= 0) != (sb >= 0)
    t = np.where(crosses, sa / np.where(crosses, sa - sb, 1.0), 0.0)
    pa, pb = points[cut[:, a]], points[cut[:, b]]
    uv = (pa + t[..., None] * (pb - pa) - origin) @ axes.T  # (k, 12, 2)
    count = crosses.sum(axis=1)
    centre = (uv * crosses[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    angle = np.arctan2(uv[..., 1] - centre[:, None, 1], uv[..., 0] - centre[:, None, 0])
    order = np.argsort(np.where(crosses, angle, np.inf), axis=1)
    pad = np.minimum(np.arange(12)[None, :], count[:, None] - 1)
    return np.take_along_axis(uv, np.take_along_axis(order, pad, axis=1)[..., None], axis=1), cells


def polygon_areas(polygons: np.ndarray) -> np.ndarray:
    """Areas of (k, p, 2) polygons by the shoelace formula: (k,) float array."""
    x, y = polygons[..., 0], polygons[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))


def colour_limits(values: np.ndarray, symmetric: bool = False, include: float | None = None) -> tuple[float, float]:
    """Colour-map limits: the data range, symmetric about 0 if asked, widened to ``include``.

    A range of (nearly) zero width is widened a little so the colour map stays defined.
    """
    values = np.asarray(values, dtype=float)
    if symmetric:
        top = max(float(np.max(np.abs(values), initial=0.0)), abs(float(include or 0.0)))
        return (-top, top) if top > 0 else (-1e-3, 1e-3)
    low, high = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if include is not None:
        low, high = min(low, float(include)), max(high, float(include))
    if high - low <= 1e-9 * max(1.0, abs(high)):
        pad = max(1e-3, 1e-3 * abs(high))
        low, high = low - pad, high + pad
    return low, high


def _is_closed(quads: np.ndarray) -> bool:
    """True if every edge is shared by exactly two quads."""
    edges = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    keys = edges[:, 0] * (int(quads.max(initial=0)) + 1) + edges[:, 1]
    return bool(len(keys)) and bool(np.all(np.unique(keys, return_counts=True)[1] == 2))


# ----------------------------------------------------------------------------- figures

def _new_figure(width: float, height: float, **kwargs) -> Figure:
    figure = Figure(figsize=(width, height), dpi=DPI, **kwargs)
    FigureCanvasAgg(figure)
    return figure


def _surface_figure(surface: QuadSurface, values: np.ndarray | None, cmap: str, limits, label: str,
                    title: str, marker: float | None = None) -> Figure:
    """Two orthographic 3D views of a quad surface, faces coloured by node values."""
    figure = _new_figure(11.0, 5.0)
    figure.suptitle(title)
    points, quads = surface.points, surface.quads
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    half = 0.5 * float(np.max(np.ptp(points, axis=0))) or 1.0
    face_normals = np.cross(points[quads[:, 2]] - points[quads[:, 0]], points[quads[:, 3]] - points[quads[:, 1]])
    closed = _is_closed(quads)
    face_values = None if values is None else np.asarray(values, dtype=float)[quads].mean(axis=1)
    norm = Normalize(*limits)
    rng = np.random.default_rng(0)
    for k, (elev, azim) in enumerate(_VIEWS):
        ax = figure.add_axes((0.01 + 0.43 * k, 0.02, 0.44, 0.86), projection="3d", proj_type="ortho")
        ax.view_init(elev=elev, azim=azim)
        # Back faces of a closed surface are hidden: skip them (half the work, no sorting artefacts).
        e, a = np.radians(elev), np.radians(azim)
        eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])  # towards the viewer
        keep = np.flatnonzero(face_normals @ eye > 0) if closed else np.arange(len(quads))
        if len(keep) > MAX_QUADS:
            keep = np.sort(rng.choice(keep, MAX_QUADS, replace=False))
        collection = Poly3DCollection(points[quads[keep]], linewidths=0.15, edgecolors=(0.1, 0.1, 0.1, 0.35),
                                      cmap=cmap, norm=norm, facecolors=(0.75, 0.75, 0.78))
        if face_values is not None:
            collection.set_array(face_values[keep])
        ax.add_collection3d(collection)
        ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
               zlim=(centre[2] - half, centre[2] + half), xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
        ax.set_box_aspect((1, 1, 1))
        ax.tick_params(labelsize=7)
        ax.set_title(f"view elevation {elev:g}°, azimuth {azim:g}°", fontsize=9)
    if face_values is not None:
        cax = figure.add_axes((0.90, 0.14, 0.018, 0.64))
        bar = figure.colorbar(collection, cax=cax, label=label)
        if marker is not None:
            cax.axhline(marker, color="red", linewidth=2.5)
            cax.text(-0.25, marker, f"d = {marker:g}", transform=cax.get_yaxis_transform(), color="red",
                     ha="right", va="center", fontsize=9, fontweight="bold")
        bar.ax.tick_params(labelsize=8)
    return figure


def _histogram_figure(methods: dict, nominal: float) -> Figure:
    """The paper's Figure 2b: thickness distribution per method, d, 0.9 d and the bands."""
    figure = _new_figure(9.0, 4.8, layout="constrained")
    ax = figure.add_subplot()
    data = [np.asarray(v, dtype=float) for v in methods.values()]
    low = min(min(float(v.min()) for v in data), 0.85 * nominal)
    high = max(max(float(v.max()) for v in data), 1.15 * nominal)
    bins = np.linspace(low, high, 81)
    low, high = low - 0.02 * (high - low), high + 0.02 * (high - low)
    ax.axvspan(0.9 * nominal, 1.1 * nominal, color="tab:green", alpha=0.12, label="d ± 10 %")
    ax.axvspan(0.95 * nominal, 1.05 * nominal, color="tab:green", alpha=0.22, label="d ± 5 %")
    for k, (name, values) in enumerate(zip(methods, data)):
        ax.hist(values, bins=bins, weights=np.full(len(values), 100.0 / len(values)), histtype="step",
                linewidth=1.8, color=f"C{k}", label=f"{name} (mean {values.mean():.4g} mm)")
    ax.axvline(nominal, color="black", linewidth=1.5, label=f"d = {nominal:g} mm")
    ax.axvline(0.9 * nominal, color="black", linestyle="--", linewidth=1.2, label=f"0.9 d = {0.9 * nominal:g} mm")
    ax.set(xlabel="wall thickness at inner node (mm)", ylabel="share of inner nodes (%)",
           title="Wall thickness distribution", xlim=(low, high))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return figure


def _jacobian_figure(scaled: np.ndarray) -> Figure:
    figure = _new_figure(9.0, 4.5, layout="constrained")
    ax = figure.add_subplot()
    ax.hist(np.clip(scaled, -1, 1), bins=np.linspace(-1, 1, 101), color="tab:blue", alpha=0.8,
            label=f"{len(scaled)} cells, min {scaled.min():.3f}, mean {scaled.mean():.3f}")
    ax.axvline(0.3, color="tab:orange", linestyle="--", linewidth=1.5,
               label=f"0.3: {int(np.sum(scaled < 0.3))} cells below")
    ax.axvline(0.0, color="tab:red", linewidth=1.5, label=f"≤ 0 (inverted): {int(np.sum(scaled <= 0))} cells")
    ax.set_yscale("log")
    ax.set(xlabel="scaled Jacobian (min over 8 corners)", ylabel="cells", xlim=(-1, 1),
           title="Element quality")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9, loc="upper left")
    return figure


def _cut_figure(wall: HexMesh, nominal: float) -> Figure:
    """The paper's Figure 6b: the wall cut by its centroid plane of the two main axes."""
    centroid = wall.points.mean(axis=0)
    axes = np.linalg.svd(wall.points - centroid, full_matrices=False)[2]
    polygons, cells = hex_plane_sections(wall.points, wall.hexahedra, centroid, axes[2], axes[:2])
    n_layers = max(wall.n_layers, 1)
    colours = ListedColormap([_LAYER_COLOURS[k % len(_LAYER_COLOURS)] for k in range(n_layers)])
    norm = BoundaryNorm(np.arange(n_layers + 1) - 0.5, n_layers)
    figure = _new_figure(12.0, 6.0)
    whole = figure.add_axes((0.06, 0.16, 0.52, 0.76))
    zoom = figure.add_axes((0.64, 0.16, 0.34, 0.76))
    for ax in (whole, zoom):
        ax.add_collection(PolyCollection(polygons, array=wall.layer[cells], cmap=colours, norm=norm,
                                         edgecolors=(0, 0, 0, 0.6), linewidths=0.3 if ax is whole else 0.6))
        ax.set_aspect("equal")
        ax.set(xlabel="principal axis 1 (mm)", ylabel="principal axis 2 (mm)")
        ax.grid(alpha=0.25)
    if len(polygons):
        flat = polygons.reshape(-1, 2)
        pad = 0.03 * float(np.max(np.ptp(flat, axis=0)))
        # Zoom on the mid-wall cell farthest along the first axis.
        middle = np.flatnonzero(wall.layer[cells] == n_layers // 2)
        middle = middle if len(middle) else np.arange(len(cells))
        far = polygons[middle].mean(axis=1)[np.argmax(polygons[middle, :, 0].max(axis=1))]
        half = 2.5 * nominal
        zoom.set(xlim=(far[0] - half, far[0] + half), ylim=(far[1] - half, far[1] + half))
        whole.add_patch(Rectangle(far - half, 2 * half, 2 * half, fill=False, edgecolor="black", linewidth=1.2))
        low, high = np.minimum(flat.min(axis=0), far - half) - pad, np.maximum(flat.max(axis=0), far + half) + pad
        whole.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]))
    names = [f"layer {k}" + (" (outer)" if k == 0 else " (inner)" if k == n_layers - 1 else "")
             for k in range(n_layers)]
    figure.legend([Patch(color=colours.colors[k]) for k in range(n_layers)], names, fontsize=9,
                  loc="lower center", ncols=min(n_layers, 8))
    whole.set_title(f"{len(cells)} cut cells; plane through the centroid, normal "
                    f"({axes[2][0]:.2f}, {axes[2][1]:.2f}, {axes[2][2]:.2f})", fontsize=10)
    zoom.set_title("zoom on the box", fontsize=10)
    return figure


# ----------------------------------------------------------------------------- HTML

_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
h1{border-bottom:2px solid #456}h2{margin-top:1.6em;color:#345}img{max-width:100%;border:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #bbb;padding:.2em .6em;
text-align:right;vertical-align:top}th{background:#eef2f6}td.key{text-align:left;font-weight:600}
caption{text-align:left;font-weight:600;padding:.3em 0}"""


def _format(value) -> str:
    """One scalar as escaped text: floats with 4 significant digits."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None:
        return "&mdash;"
    if isinstance(value, float):
        return html.escape(f"{value:.1f}" if 1e3 <= abs(value) < 1e9 else f"{value:.4g}")
    return html.escape(str(value))


def _html_value(value) -> str:
    """Any JSON-like value as HTML: dicts become (nested) key/value tables."""
    if isinstance(value, np.ndarray):
        if value.size > 20:
            return html.escape(f"array {value.shape}, {value.min():.4g} .. {value.max():.4g}")
        value = value.tolist()
    if isinstance(value, dict):
        rows = "".join(f'<tr><td class="key">{_format(k)}</td><td>{_html_value(v)}</td></tr>'
                       for k, v in value.items())
        return f"<table>{rows}</table>"
    if isinstance(value, (list, tuple)):
        if any(isinstance(v, (dict, list, tuple, np.ndarray)) for v in value):
            return "<br>".join(_html_value(v) for v in value)
        return ", ".join(_format(v) for v in value)
    return _format(value)


def _table(caption: str, header: list, rows: list) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f'<td class="key">{_format(r[0])}</td>' if i == 0 else f"<td>{_format(c)}</td>"
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><caption>{html.escape(caption)}</caption><tr>{head}</tr>{body}</table>"


def _thickness_tables(tables: dict, nominal: float) -> str:
    one = _table(f"Table 1: wall thickness (mm), nominal d = {nominal:g} mm",
                 ["method", "nodes", "min", "max", "mean", "std"],
                 [[m, t["nodes"], t["min"], t["max"], t["mean"], t["std"]] for m, t in tables.items()])
    two = _table("Table 2: share of inner nodes (%)",
                 ["method", "share ≥ d", "share ≥ 0.9 d", "share within ±5 %", "share within ±10 %"],
                 [[m] + [100 * t[k] for k in ("share_ge_d", "share_ge_0.9d", "share_within_5pct",
                                              "share_within_10pct")] for m, t in tables.items()])
    return one + two


def _figure_html(name: str, caption: str) -> str:
    return f'<figure><a href="{name}"><img src="{name}" alt="{html.escape(caption)}"></a>' \
           f"<figcaption>{html.escape(caption)}</figcaption></figure>"


# ----------------------------------------------------------------------------- report

def _vector(values, length: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if len(array) != length or not np.all(np.isfinite(array)):
        raise InputError(f"{name} must hold {length} finite values, got {np.shape(values)}")
    return array


def write_report(directory, *, outer: QuadSurface, fit_error: np.ndarray | None, inner: QuadSurface,
                 thickness: np.ndarray, nominal: float, wall: HexMesh, scaled_jacobian: np.ndarray,
                 methods: dict[str, np.ndarray] | None = None, tables: dict | None = None,
                 title: str = "thickwall report") -> Path:
    """Write ``report.html`` and its five PNGs (:data:`FIGURES`) into ``directory``.

    Parameters
    ----------
    directory : str or Path
        An existing folder; files of an earlier report there are replaced.
    outer : QuadSurface
        The sampled outer surface.
    fit_error : (n_outer,) float array or None
        Signed distance of each outer node to the data (mm).
    inner : QuadSurface
        The inner (lumen) surface.
    thickness : (n_inner,) float array
        Wall thickness at each inner node (mm).
    nominal : float
        The wall thickness ``d`` asked for (mm).
    wall : HexMesh
    scaled_jacobian : (cells,) float array
    methods : dict of str to 1D float arrays, optional
        Thickness per inner node of each offset method, compared in the histogram
        and Tables 1-2; ``{"wall": thickness}`` when omitted.
    tables : dict, optional
        JSON-like extra values (fit errors, quality counts, ...); nested dicts
        are shown as nested tables.
    title : str

    Returns
    -------
    Path
        The written ``report.html``.

    Raises
    ------
    InputError
        If ``directory`` is not a folder or an array does not fit its mesh.
    """
    t0 = time.perf_counter()
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"report folder {directory} does not exist")
    if not (np.isfinite(nominal) and nominal > 0):
        raise InputError(f"nominal thickness must be a positive length in mm, got {nominal!r}")
    nominal = float(nominal)
    fit_error = None if fit_error is None else _vector(fit_error, len(outer.points), "fit_error")
    thickness = _vector(thickness, len(inner.points), "thickness")
    scaled = _vector(scaled_jacobian, len(wall.hexahedra), "scaled_jacobian")
    methods = {"wall": thickness} if not methods else \
        {str(k): _vector(v, np.size(v), f"methods[{k!r}]") for k, v in methods.items()}
    if any(v.size == 0 for v in methods.values()):
        raise InputError("every method needs at least one thickness value")
    per_method = {name: thickness_table(values, nominal) for name, values in methods.items()}

    limits = colour_limits(thickness, include=nominal)
    renderers = {
        "outer_fit_error.png": lambda: _surface_figure(
            outer, fit_error, "coolwarm", colour_limits(fit_error if fit_error is not None else [0.0], True),
            "signed fit error (mm)",
            "Outer surface: fit error to the data" if fit_error is not None else "Outer surface (no fit error given)"),
        "inner_thickness.png": lambda: _surface_figure(
            inner, thickness, "viridis", limits, "wall thickness (mm)", "Inner surface: wall thickness", nominal),
        "thickness_histogram.png": lambda: _histogram_figure(methods, nominal),
        "scaled_jacobian.png": lambda: _jacobian_figure(scaled),
        "wall_cut.png": lambda: _cut_figure(wall, nominal),
    }
    temporary = Path(tempfile.mkdtemp(prefix=".report-", dir=directory))
    try:
        for name, render in renderers.items():
            t1 = time.perf_counter()
            render().savefig(temporary / name, dpi=DPI)
            log.debug("rendered %s in %.2f s", name, time.perf_counter() - t1)
        page = _page(title, outer, wall, thickness, nominal, fit_error, scaled, per_method, tables)
        (temporary / "report.html").write_text(page, encoding="utf-8")
        for name in (*FIGURES, "report.html"):  # the page last: it never links a missing picture
            os.replace(temporary / name, directory / name)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    log.info("report written to %s in %.2f s", directory, time.perf_counter() - t0)
    return directory / "report.html"


def _page(title, outer, wall, thickness, nominal, fit_error, scaled, per_method, tables) -> str:
    summary = {"outer nodes": len(outer.points), "quads per skin": len(outer.quads), "hexahedra": len(wall.hexahedra),
               "layers": wall.n_layers, "nominal thickness d (mm)": nominal,
               "thickness min / mean / max (mm)": " / ".join(f"{f(thickness):.4g}" for f in (np.min, np.mean, np.max)),
               "scaled Jacobian min": float(scaled.min()), "cells with scaled Jacobian ≤ 0": int(np.sum(scaled <= 0)),
               "cells with scaled Jacobian < 0.3": int(np.sum(scaled < 0.3))}
    if fit_error is not None:
        rms, top = np.sqrt(np.mean(fit_error ** 2)), np.max(np.abs(fit_error))
        summary["fit error RMS / max |e| (mm)"] = f"{rms:.4g} / {top:.4g}"
    captions = ("Outer surface coloured by the signed fit error to the data (mm), two opposite views.",
                f"Inner surface coloured by wall thickness; the red mark on the colour bar is d = {nominal:g} mm.",
                "Thickness at the inner nodes for each method, with d, 0.9 d and the ±5 % and ±10 % bands.",
                "Scaled Jacobian of every hexahedron (log scale), with the 0.3 line.",
                "Cells cut by the plane through the wall's centroid spanned by its two main principal axes, by layer.")
    headings = ("1. Outer surface fit", "2. Inner surface thickness", "3. Thickness distribution",
                "4. Element quality", "5. Cut through the wall")
    body = [f"<h2>{h}</h2>{_figure_html(name, c)}" for h, name, c in zip(headings, FIGURES, captions)]
    body.insert(3, _thickness_tables(per_method, nominal))
    if tables:
        scalars = {k: v for k, v in tables.items() if not isinstance(v, dict)}
        nested = "".join(f"<h3>{_format(k)}</h3>{_html_value(v)}" for k, v in tables.items() if isinstance(v, dict))
        body.append("<h2>6. Further values</h2>" + (_html_value(scalars) if scalars else "") + nested)
    when = datetime.now().strftime("%Y-%m-%d %H:%M")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{_CSS}</style></head>\n<body><h1>{html.escape(title)}</h1>\n<p>A thick-walled hexahedral mesh "
            f"built from the outer surface of a hollow organ by thickwall {html.escape(__version__)} ({when}): the "
            "fitted outer surface, the inner surface and its wall thickness, the element quality and a cut through "
            f"the wall. Lengths are in millimetres.</p>\n<h2>Summary</h2>{_html_value(summary)}\n"
            + "\n".join(body) + "\n</body></html>\n")
