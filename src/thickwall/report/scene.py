"""``report.html`` of a scene: one 3D view of every organ and obstacle, and each organ's summary.

The view (plotly, inlined: the page works offline) shows each organ's outer side in its own
colour (the legend toggles it) and each obstacle in grey, half transparent; below it the
verdict (every wall valid and apart, or what is wrong), a table of the organs (cells, worst
cell, share on target, thickness) and one of the pairs (least gap, nodes inside, contact and
its area), as ``scene.json`` holds them.
"""

from __future__ import annotations

import html
import logging
from datetime import datetime
from pathlib import Path

import numpy as np

from .. import __version__
from .html import _CSS, _table
from .view import FLOAT, MAX_FACES, _LIGHTING, _quad_triangles, _subsample

__all__ = ["write_scene_report", "ORGAN_COLOURS"]

log = logging.getLogger(__name__)

#: Organ colours, in the order of the scene's organs (repeated past the tenth).
ORGAN_COLOURS = ("#d95a4d", "#3b7dd8", "#e0a030", "#4fa65a", "#9b59b6", "#17a2b8", "#e67e22", "#8c564b",
                 "#e377c2", "#7f7f7f")


def _trace(points, triangles, name, colour, opacity, rng):
    import plotly.graph_objects as go
    keep = _subsample(len(triangles), 2 * MAX_FACES, rng)
    triangles = triangles[keep]
    used, local = np.unique(triangles, return_inverse=True)
    local = local.reshape(triangles.shape)
    xyz = np.asarray(points)[used].astype(FLOAT)
    return go.Mesh3d(x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], i=local[:, 0], j=local[:, 1], k=local[:, 2], name=name,
                     color=colour, opacity=opacity, showlegend=True, hoverinfo="name", lighting=_LIGHTING)


def scene_view_html(scene) -> str:
    """The scene's 3D view as an HTML fragment, plotly.js inlined."""
    import plotly.graph_objects as go
    rng = np.random.default_rng(0)
    traces = []
    for k, (name, build) in enumerate(scene.organs.items()):
        outer = build.fit.stage.outer
        traces.append(_trace(outer.points, _quad_triangles(outer.quads), name, ORGAN_COLOURS[k % 10], 1.0, rng))
    for name, surface in scene.obstacles.items():
        traces.append(_trace(surface.points, surface.triangles, f"{name} (obstacle)", "#b0b0b8", 0.35, rng))
    figure = go.Figure(traces)
    figure.update_layout(scene=dict(aspectmode="data", xaxis_title="x (mm)", yaxis_title="y (mm)",
                                    zaxis_title="z (mm)"), height=700, margin=dict(l=0, r=0, t=30, b=0),
                         legend=dict(title=dict(text="click to hide or show")))
    return figure.to_html(full_html=False, include_plotlyjs=True, div_id="thickwall-scene",
                          config={"displaylogo": False, "responsive": True})


def write_scene_report(directory, scene, title: str | None = None) -> Path:
    """Write ``report.html`` of ``scene`` (:class:`thickwall.scene.Scene`) into ``directory``; returns its path."""
    directory = Path(directory)
    report = scene.report
    problems = report.get("problems", {})
    if problems:
        items = "".join(f"<li>{html.escape(k)}: {html.escape('; '.join(v))}</li>" for k, v in problems.items())
        banner = f'<div class="banner bad"><strong>This scene is not the one asked for.</strong><ul>{items}</ul></div>'
    else:
        gaps = [p["gap_mm"] for p in report["pairs"].values() if not p["obstacle"]]
        least = f"; least gap between two walls {min(gaps):.2f} mm" if gaps else ""
        banner = (f'<div class="banner good">Every wall valid and apart: no wall node inside another organ or '
                  f'more than 1 mm inside an obstacle{html.escape(least)} (asked: {report["gap_mm"]:g} mm).</div>')
    from ..scene.build import wall_folders
    folders = wall_folders(report["pieces"]) if "pieces" in report else {}
    organs = []
    for name, build in scene.organs.items():
        wall, t = build.report["wall"], build.report["thickness"]
        organs.append([name, folders.get(name, name), wall["cells"], wall["inverted_cells"], wall["overlapping_cells"],
                       wall["scaled_jacobian"]["min"], 100 * build.report["thickness_vs_target"]["share_within_10pct"],
                       f"{t['mean']:.3g} ± {t['std']:.2g}", "; ".join(build.problems) or "valid"])
    pairs = [[pair, "obstacle" if p["obstacle"] else "organ", p["gap_mm"], p["nodes_inside"],
              "yes" if p["contact"] else "no",
              ", ".join(f"{k} {v:.0f}" for k, v in p.get("area_mm2", {}).items()) or "–"]
             for pair, p in report["pairs"].items()]
    moved = [[name, o["moved_vertices"], o["largest_move_mm"], ", ".join(o["moved_from"]) or "–"]
             for name, o in report["separation"]["organs"].items()]
    title = title or f"thickwall scene: {len(scene.organs)} organs, {len(scene.obstacles)} obstacles"
    when = datetime.now().strftime("%Y-%m-%d %H:%M")
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{_CSS}</style></head>\n<body><h1>{html.escape(title)}</h1>\n<p>The organs of one segmentation "
            f"walled together by thickwall {html.escape(__version__)} ({when}), their outer sides kept "
            f"{report['gap_mm']:g} mm apart and out of the obstacles. Lengths in millimetres.</p>\n{banner}\n"
            "<h2>3D view</h2><p>Each organ's outer side; obstacles grey. Drag to turn, scroll to zoom, click a "
            "name to hide it.</p>" + scene_view_html(scene)
            + "<h2>Organs</h2>" + _table("Each organ's wall (its own report.json in its folder)",
                                         ["organ", "folder", "cells", "inverted", "overlapping", "min scaled Jacobian",
                                          "within 10 % of target (%)", "thickness (mm)", "problems"], organs)
            + "<h2>Pairs</h2>" + _table(f"Walls within {report['contact_mm']:g} mm of each other or of an obstacle",
                                        ["pair", "with", "least gap (mm)", "nodes inside", "contact pair",
                                         "contact area (mm²)"], pairs)
            + "<h2>Separation</h2>" + _table("Outer-surface vertices moved back before walling",
                                             ["organ", "vertices moved", "largest move (mm)", "from"], moved)
            + "\n</body></html>\n")
    path = directory / "report.html"
    path.write_text(page, encoding="utf-8")
    log.info("scene report written to %s", path)
    return path
