"""A headless HTML report of one wall: fit error, thickness, quality and a cut.

:func:`write_report` writes one ``report.html`` that opens with a verdict (a red banner
listing what is wrong with the wall, with the counts, or a green one), then an
interactive 3D view (:mod:`thickwall.report.view`: plotly, its script inlined, so it
works offline, unless ``plotly_js`` names a shared copy) and five PNGs for printing
(drawn by :mod:`thickwall.report.figures` on matplotlib's Agg canvas)::

    outer_fit_error.png      outer surface coloured by fit error (two views)
    inner_thickness.png      inner surface coloured by wall thickness (two views)
    thickness_histogram.png  thickness per method, d, 0.9 d and the +-5/10 % bands (over the local
                             target instead, for a wall on a thickness map; for a wall to a
                             segmented lumen, the measured thickness and its percentiles)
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

from .. import __version__
from ..errors import InputError
from .figures import save, cut_figure, histogram_figure, jacobian_figure, measured_histogram_figure, \
    surface_figure, colour_limits
from ..mesh import HexMesh, QuadSurface
from ..wall.quality import thickness_table

__all__ = ["write_report", "FIGURES"]

log = logging.getLogger(__name__)

#: The PNGs of a report, in the order they appear.
FIGURES = ("outer_fit_error.png", "inner_thickness.png", "thickness_histogram.png",
           "scaled_jacobian.png", "wall_cut.png")
#: The two 3D surface pictures: drawn only with ``surface_pictures=True`` (the interactive view
#: shows the same surfaces, and drawing them costs half the report's matplotlib time).
SURFACE_FIGURES = FIGURES[:2]
_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
h1{border-bottom:2px solid #456}h2{margin-top:1.6em;color:#345}img{max-width:100%;border:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #bbb;padding:.2em .6em;
text-align:right;vertical-align:top}th{background:#eef2f6}td.key{text-align:left;font-weight:600}
caption{text-align:left;font-weight:600;padding:.3em 0}
.banner{padding:.8em 1.2em;margin:1em 0;border-radius:4px;font-size:1.05em}
.banner.bad{background:#c62828;color:#fff}.banner.good{background:#e8f5e9;border:1px solid #2e7d32;color:#1b5e20}
.banner ul{margin:.3em 0 0 1.2em;padding:0}"""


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


def _thickness_tables(tables: dict, nominal: float, mapped: str | None = None) -> str:
    """Tables 1 and 2; ``mapped`` (the thickness map's words) when each node has its own target."""
    against = f"vs the local target ({mapped})" if mapped else f"nominal d = {nominal:g} mm"
    d = "target" if mapped else "d"
    one = _table(f"Table 1: wall thickness (mm), {against}",
                 ["method", "nodes", "min", "max", "mean", "std"],
                 [[m, t["nodes"], t["min"], t["max"], t["mean"], t["std"]] for m, t in tables.items()])
    two = _table("Table 2: share of inner nodes (%)" + (", each vs its local target" if mapped else ""),
                 ["method", f"share ≥ {d}", f"share ≥ 0.9 {d}", "share within ±5 %", "share within ±10 %"],
                 [[m] + [100 * t[k] for k in ("share_ge_d", "share_ge_0.9d", "share_within_5pct",
                                              "share_within_10pct")] for m, t in tables.items()])
    return one + two


def _measured_table(measured: dict) -> str:
    """Section 3's table for a wall to a segmented lumen: report.json's measured thickness."""
    keys = [k for k in ("min", "p5", "p50", "p95", "max", "mean", "std") if k in measured]
    return _table("The measured wall thickness (mm)", keys, [[measured[k] for k in keys]])


def _figure_html(name: str, caption: str) -> str:
    return f'<figure><a href="{name}"><img src="{name}" alt="{html.escape(caption)}"></a>' \
           f"<figcaption>{html.escape(caption)}</figcaption></figure>"


# ----------------------------------------------------------------------------- report

def _vector(values, length: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if len(array) != length or not np.all(np.isfinite(array)):
        raise InputError(f"{name} must hold {length} finite values, got {np.shape(values)}")
    return array


def _map_words(target: np.ndarray, source: str | None) -> str:
    """How the report names a thickness map: its source and the range of its targets."""
    where = f"the thickness map {source}" if source else "a thickness map"
    return f"{where}, targets {float(target.min()):.4g}–{float(target.max()):.4g} mm"


def write_report(directory, *, outer: QuadSurface, fit_error: np.ndarray | None, inner: QuadSurface,
                 thickness: np.ndarray, nominal: float, wall: HexMesh, scaled_jacobian: np.ndarray,
                 methods: dict[str, np.ndarray] | None = None, tables: dict | None = None,
                 title: str = "thickwall report", problems: list[str] | None = None,
                 fit_summary: dict | None = None, interactive: bool = True,
                 surface_pictures: bool = False, target: np.ndarray | None = None,
                 target_source: str | None = None, plotly_js: str | None = None,
                 measured: dict | None = None) -> Path:
    """Write ``report.html`` and its PNGs (:data:`FIGURES`, less :data:`SURFACE_FIGURES` by default) into ``directory``.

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
    problems : list of str, optional
        What is wrong with the wall (invalid cells, too thin), one phrase each with its
        counts: shown in a red banner at the top. None or empty: a green banner.
    fit_summary : dict, optional
        ``{"name": str, "definition": str, "rms": float, "max": float}``: the fit error as
        the fit measured it (the summary shows it, named; ``name`` defaults to "fit error",
        the remesh path's is "remesh distance"). Without it the summary gives the RMS of
        ``fit_error`` at the outer nodes, named as such.
    interactive : bool
        Embed the interactive 3D view (plotly.js, 4.8 MB inlined, and the view's data, under 1 MB
        for a 40K-point organ).
    surface_pictures : bool
        Also draw :data:`SURFACE_FIGURES`, the outer and inner surfaces as static PNGs.
    target : (n_inner,) float array, optional
        The thickness asked for at each inner node, for a wall that follows a thickness
        map: the summary, Tables 1-2 and the histogram then measure every node (of every
        method) against its own target instead of ``nominal``, which only scales the
        pictures. Without it, everything is measured against ``nominal``.
    target_source : str, optional
        Where the targets come from (the thickness map's file), named in the report.
    plotly_js : str, optional
        Load plotly.js from this address (a URL, or a path relative to ``report.html`` such as
        ``../plotly.min.js``, the copy a ``thickwall batch`` writes once at its root) instead of
        inlining it. None (the default): inlined, the page works offline on its own.
    measured : dict, optional
        For a wall built to a segmented lumen, whose ``thickness`` is measured rather than
        asked for: report.json's ``wall.measured_thickness`` (its ``definition``, percentiles,
        ``min_thickness_mm`` and ``min_thickness_nodes``). The summary, section 3's histogram
        and its table then show the measured thickness; ``nominal`` (its median) only scales
        the pictures.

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
    if target is not None:
        target = _vector(target, len(thickness), "target")
        if not np.all(target > 0):
            raise InputError("every target thickness must be a positive length in mm")
        wrong = [k for k, v in methods.items() if v.size != target.size]
        if wrong:
            raise InputError(f"methods[{wrong[0]!r}] must hold one thickness per target, {target.size} values")
    mapped = None if target is None else _map_words(target, target_source)
    per_method = {name: thickness_table(values, nominal if target is None else target)
                  for name, values in methods.items()}
    asked = np.full(len(thickness), nominal) if target is None else target

    limits = colour_limits(thickness, include=nominal)
    renderers = {
        "outer_fit_error.png": lambda: surface_figure(
            outer, fit_error, "coolwarm", colour_limits(fit_error if fit_error is not None else [0.0], True),
            "signed fit error (mm)",
            "Outer surface: fit error to the data" if fit_error is not None else "Outer surface (no fit error given)"),
        "inner_thickness.png": lambda: surface_figure(
            inner, thickness, "viridis", limits, "wall thickness (mm)", "Inner surface: wall thickness",
            nominal if target is None else None),
        "thickness_histogram.png": lambda: (
            measured_histogram_figure(thickness, measured.get("min_thickness_mm")) if measured is not None else
            histogram_figure(methods, nominal) if target is None else
            histogram_figure({k: v / target for k, v in methods.items()}, 1.0, relative=True)),
        "scaled_jacobian.png": lambda: jacobian_figure(scaled),
        "wall_cut.png": lambda: cut_figure(wall, nominal),
    }
    names = [name for name in FIGURES if surface_pictures or name not in SURFACE_FIGURES]
    renderers = {name: renderers[name] for name in names}
    temporary = Path(tempfile.mkdtemp(prefix=".report-", dir=directory))
    try:
        for name, render in renderers.items():
            t1 = time.perf_counter()
            save(render(), temporary / name)
            log.debug("rendered %s in %.2f s", name, time.perf_counter() - t1)
        view = ""
        if interactive:
            from .view import view_html
            t1 = time.perf_counter()
            view = view_html(outer, inner, wall, thickness, fit_error, scaled, nominal, plotly_js)
            log.debug("interactive view in %.2f s", time.perf_counter() - t1)
        page = _page(title, outer, wall, thickness, nominal, fit_error, scaled, per_method, tables,
                     problems or [], fit_summary, view, names, mapped, asked, measured)
        (temporary / "report.html").write_text(page, encoding="utf-8")
        for name in (*names, "report.html"):  # the page last: it never links a missing picture
            os.replace(temporary / name, directory / name)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    log.info("report.html written in %.2f s", time.perf_counter() - t0)
    return directory / "report.html"


def _banner(problems: list[str], scaled: np.ndarray, counts: dict, thickness: np.ndarray, asked: np.ndarray) -> str:
    """The verdict at the top: red with every problem, or green with the counts that make it valid
    (and, where a node is far thinner than asked, how thin and how much of the wall was capped)."""
    if problems:
        items = "".join(f"<li>{html.escape(p)}</li>" for p in problems)
        return f'<div class="banner bad"><strong>This wall is not the one asked for.</strong><ul>{items}</ul></div>'
    cells = ", ".join(f"{counts[k]} {k.split('_')[0]}" for k in ("inverted_cells", "degenerate_cells",
                                                                 "overlapping_cells") if k in counts)
    return (f'<div class="banner good">Valid wall: {html.escape(cells or f"{int(np.sum(scaled <= 0))} inverted")}'
            f" cells; min scaled Jacobian {float(scaled.min()):.3f}.{html.escape(_thin_note(thickness, asked, counts))}"
            "</div>")


#: A node under this share of the thickness asked for it is named in the verdict.
THIN = 0.9


def _thin_note(thickness: np.ndarray, asked: np.ndarray, counts: dict) -> str:
    """Where the thinnest node (against what was asked there) is under :data:`THIN` of it: how
    thin, and the capped share (a narrow lumen thins a valid wall on purpose); else ""."""
    ratio = thickness / asked
    thinnest = int(np.argmin(ratio))
    if ratio[thinnest] >= THIN:
        return ""
    note = (f" Its thinnest inner node is {thickness[thinnest]:.3g} mm thick where {asked[thinnest]:.3g} mm was "
            f"asked ({100 * ratio[thinnest]:.0f} %)")
    capped = counts.get("capped", {}).get("capped_share") if isinstance(counts.get("capped"), dict) else None
    if capped is not None:
        note += (f"; {100 * capped:.1f} % of the nodes are capped (their target more than 5 % below d, where the "
                 "lumen is narrower than two walls)")
    offset = counts.get("offset") if isinstance(counts.get("offset"), dict) else {}
    if offset.get("thinned_nodes"):
        note += (f"; the wall was thinned at {offset['thinned_nodes']} nodes (down to {offset['thinned_to_mm']:.3g} mm) "
                 "where its cells would fold (cell data 'thinned')")
    return note + "."


def _distances_html(fit, fit_summary: dict | None, fit_error: np.ndarray | None) -> str:
    """Section 1's table: the distances between the outer surface and the input that report.json holds."""
    fit = fit if isinstance(fit, dict) else {}
    remesh = fit.get("path") == "remesh"
    labels = ({"data_to_surface_inliers": "input vertices → outer quads",
               "surface_to_data": "outer nodes → input surface"} if remesh else
              {"data_to_surface_inliers": "inlier data points → fitted surface",
               "data_to_surface_all": "all data points (erroneous ones too) → fitted surface",
               "surface_to_data": "samples of the fitted surface → nearest data point"})
    rows = [[label, stats.get("n"), stats.get("rms"), stats.get("p95"), stats.get("max")]
            for key, label in labels.items() if isinstance(stats := fit.get(key), dict)]
    if not rows and fit_error is not None:
        size = np.abs(fit_error)
        rows = [["outer nodes → nearest data point (signed, as coloured)", len(size),
                 float(np.sqrt(np.mean(size ** 2))), float(np.percentile(size, 95)), float(size.max())]]
    if not rows:
        return ""
    what = "Nothing is fitted on the remesh path: the outer quads lie on the input surface." if remesh else \
        "The outer surface is the B-spline fitted to the data."
    if fit.get("erroneous_points") is not None and fit.get("points"):
        what += f" {fit['erroneous_points']} of {fit['points']} data points were weighted out as erroneous."
    if fit_summary is not None:
        what += f" The summary's {fit_summary.get('name', 'fit error')} is the first row: {fit_summary['definition']}."
    return (_table("Distances between the outer surface and the input (mm)",
                   ["from → to", "points", "RMS", "95th percentile", "max"], rows)
            + f"<p>{html.escape(what)}</p>")


def _target_html(thickness: np.ndarray, asked: np.ndarray, counts: dict) -> str:
    """Section 2's table: the thickness against its target after capping, and the capping (report.json's)."""
    versus = counts.get("thickness_vs_target") if isinstance(counts.get("thickness_vs_target"), dict) else {}
    spans = {"target": versus.get("target_mm"), "measured": versus.get("achieved_mm")}
    if not all(isinstance(s, dict) for s in spans.values()):
        spans = {"target": {f: float(getattr(np, f)(asked)) for f in ("min", "mean", "max")},
                 "measured": {f: float(getattr(np, f)(thickness)) for f in ("min", "mean", "max")}}
    ratio = np.abs(thickness / asked - 1)
    shares = {"share within 5 % of the target (%)": 100 * versus.get("share_within_5pct", np.mean(ratio <= 0.05)),
              "share within 10 % of the target (%)": 100 * versus.get("share_within_10pct", np.mean(ratio <= 0.1))}
    capped = counts.get("capped") if isinstance(counts.get("capped"), dict) else {}
    for key, name, scale in (("capped_share", "nodes capped below d (%)", 100), ("capped_nodes", "nodes capped", 1),
                             ("largest_shortfall_mm", "largest cap below d (mm)", 1),
                             ("narrowest_lumen_mm", "narrowest lumen (mm)", 1)):
        if capped.get(key) is not None:
            shares[name] = scale * capped[key]
    return (_table("Thickness at the inner nodes against the target after capping (mm)", ["", "min", "mean", "max"],
                   [[name, s["min"], s["mean"], s["max"]] for name, s in spans.items()]) + _html_value(shares))


def _page(title, outer, wall, thickness, nominal, fit_error, scaled, per_method, tables, problems, fit_summary,
          view, names, mapped=None, asked=None, measured=None) -> str:
    asked = np.full(len(thickness), nominal) if asked is None else asked
    what = {"wall thickness": f"follows {mapped}"} if mapped else {"nominal thickness d (mm)": nominal}
    if measured is not None:
        # A wall to a segmented lumen: nothing was asked for, the thickness is measured.
        asked = thickness
        what = {"wall thickness": "measured between the outer surface and the segmented lumen",
                "measured thickness 5th / 50th / 95th percentile (mm)":
                    " / ".join(f"{measured[k]:.3g}" for k in ("p5", "p50", "p95") if k in measured),
                "share of nodes under 1 mm (%)": 100 * measured.get("share_under_1mm", float("nan")),
                "nodes kept at the minimum thickness": (f"{measured.get('min_thickness_nodes')} (at "
                                                        f"{measured.get('min_thickness_mm'):g} mm)")}
    summary = {"outer nodes": len(outer.points), "quads per skin": len(outer.quads), "hexahedra": len(wall.hexahedra),
               "layers": wall.n_layers, **what,
               "thickness min / mean / max (mm)": " / ".join(f"{f(thickness):.4g}" for f in (np.min, np.mean, np.max)),
               "scaled Jacobian min": float(scaled.min()), "cells with scaled Jacobian ≤ 0": int(np.sum(scaled <= 0)),
               "cells with scaled Jacobian < 0.3": int(np.sum(scaled < 0.3)),
               "cells with scaled Jacobian ≥ 0.5 (Verdict's acceptable range)": f"{100 * np.mean(scaled >= 0.5):.1f} %"}
    counts = (tables or {}).get("wall", {}) if isinstance((tables or {}).get("wall"), dict) else {}
    for key in ("inverted_cells", "degenerate_cells", "overlapping_cells"):
        if key in counts:
            summary[f"{key.replace('_', ' ')}"] = counts[key]
    target = counts.get("thickness_vs_target", {})
    if "share_within_10pct" in target:
        summary["share of inner nodes within 10 % of their target thickness (%)"] = \
            100 * target["share_within_10pct"]
    if fit_summary is not None:
        name = fit_summary.get("name", "fit error")
        summary[f"{name} RMS / max (mm)"] = f"{fit_summary['rms']:.4g} / {fit_summary['max']:.4g}"
        summary[f"{name}: definition"] = fit_summary["definition"]
    elif fit_error is not None:
        rms, top = np.sqrt(np.mean(fit_error ** 2)), np.max(np.abs(fit_error))
        summary["fit error RMS / max (mm)"] = f"{rms:.4g} / {top:.4g}"
        summary["fit error: definition"] = "signed distance at the outer nodes, as coloured in the pictures (mm)"
    remesh = isinstance((tables or {}).get("fit"), dict) and tables["fit"].get("path") == "remesh"
    captions = ("Outer surface coloured by the signed distance (mm) of the input vertex nearest each node, along the "
                "node's normal, two opposite views." if remesh else
                "Outer surface coloured by the signed fit error (mm) of the data point nearest each node, "
                "two opposite views.",
                f"Inner surface coloured by wall thickness; the wall follows {mapped}." if mapped else
                "Inner surface (on the segmented lumen) coloured by the measured wall thickness; the red mark on the "
                f"colour bar is its median, {nominal:.3g} mm." if measured else
                f"Inner surface coloured by wall thickness; the red mark on the colour bar is d = {nominal:g} mm.",
                "Thickness at the inner nodes for each method relative to the local target (1 = on target), with "
                "0.9 and the ±5 % and ±10 % bands." if mapped else
                "The wall thickness measured at the nodes (" + str(measured.get("definition", "")) + "): its "
                "distribution, its 5th, 50th and 95th percentiles and the minimum it is kept at." if measured else
                "Thickness at the inner nodes for each method, with d, 0.9 d and the ±5 % and ±10 % bands.",
                "Scaled Jacobian of every hexahedron (log scale), with the 0.3 line.",
                "Cells cut by the plane through the wall's centroid spanned by its two main principal axes, by layer.")
    headings = ("1. Outer surface: " + ("remeshed" if remesh else "fit"), "2. Inner surface thickness",
                "3. Thickness distribution", "4. Element quality", "5. Cut through the wall")
    elsewhere = "<p>" + ("The picture is in the interactive 3D view above; t" if view else "T") + \
                "hickwall draws it as a PNG when asked (<code>write_report(..., surface_pictures=True)</code>).</p>"
    tops = (_distances_html((tables or {}).get("fit"), fit_summary, fit_error), _target_html(thickness, asked, counts))
    body = [f"<h2>{h}</h2>" + (tops[k] if k < len(tops) else "")
            + (_figure_html(name, c) if name in names else elsewhere)
            for k, (h, name, c) in enumerate(zip(headings, FIGURES, captions))]
    body.insert(3, _measured_table(measured) if measured is not None else
                _thickness_tables(per_method, nominal, mapped))
    if tables:
        scalars = {k: v for k, v in tables.items() if not isinstance(v, dict)}
        nested = "".join(f"<h3>{_format(k)}</h3>{_html_value(v)}" for k, v in tables.items() if isinstance(v, dict))
        body.append("<h2>6. Further values</h2>" + (_html_value(scalars) if scalars else "") + nested)
    when = datetime.now().strftime("%Y-%m-%d %H:%M")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{_CSS}</style></head>\n<body><h1>{html.escape(title)}</h1>\n<p>A thick-walled hexahedral mesh "
            f"built from the outer surface of a hollow organ by thickwall {html.escape(__version__)} ({when}): the "
            "fitted outer surface, the inner surface and its wall thickness, the element quality and a cut through "
            f"the wall. Lengths are in millimetres.</p>\n{_banner(problems, scaled, counts, thickness, asked)}\n"
            f"<h2>Summary</h2>{_html_value(summary)}\n"
            + ("<h2>Interactive 3D view</h2><p>Drag to turn, scroll to zoom; the buttons switch between the inner "
               "surface by thickness, the outer surface by fit error, and the wall cut open by the plane through its "
               "centroid across its longest axis, coloured by scaled Jacobian or by layer.</p>" + view if view else "")
            + "\n".join(body) + "\n</body></html>\n")
