"""The report's interactive 3D view: plotly figures embedded in report.html, offline.

:func:`view_html` returns one ``<div>`` with plotly.js inlined (the page needs no network)
or, given ``plotly_js``, loaded by a ``<script src>`` from that address (the case reports of a
``thickwall batch`` share one ``DIR/plotly.min.js``), holding four views a user switches
between with buttons, and can turn and zoom:

* **thickness**: the inner (lumen) surface coloured by the measured wall thickness;
* **fit error**: the outer surface coloured by the signed fit error;
* **scaled Jacobian**: the wall cut open by the plane through its centroid across its
  longest axis; the outer and inner skins on one side of the plane and the cut faces
  of the hexahedra, each face coloured by its cell's scaled Jacobian;
* **layers**: the same cut, the cut faces coloured by layer.

The cut faces are :func:`thickwall.report.figures.hex_plane_sections` polygons lifted
back into 3D and fanned into triangles (their padding dropped: a section of k corners
is k - 2 triangles). Surfaces with more than :data:`MAX_FACES` quads are subsampled
(seeded; the subsample shows as scattered holes, never as a different shape).

The wall's data are typed arrays: coordinates and colour values float32 (:data:`FLOAT`),
triangle indices in the smallest unsigned integer type that holds them, written into the
figure's JSON as base64 ``{"dtype": "f4", "bdata": "..."}`` that plotly.js decodes into
``Float32Array`` and kin: 5.3 characters a value (float64 takes 10.7, a list of decimals 8 or
more). The view of a 40K-point rectum is then about 0.7 MB, beside plotly.js's 4.8 MB. The page
is written from the figure's spec (:func:`view_spec`: plain dicts, the colour scales expanded,
plotly's default template) without building plotly's figure objects, whose validation was the
view's largest cost; :func:`view_figure` gives those objects to the API.
"""

from __future__ import annotations

import base64
import functools
import html
import json

import numpy as np

from ..mesh import HexMesh, QuadSurface
from .figures import colour_limits, hex_plane_sections

__all__ = ["view_html", "view_figure", "view_spec", "cut_plane", "MAX_FACES", "FLOAT", "VIEWS"]

#: Most quads drawn per surface; more are subsampled at random (seeded).
MAX_FACES = 15_000
#: The type of the coordinates (mm) and colour values in the page: 4 bytes, 7 significant
#: digits (a micrometre across half a metre).
FLOAT = np.float32
VIEWS = ("thickness", "fit error", "scaled Jacobian", "layers")
_LIGHTING = dict(ambient=0.6, diffuse=0.6, specular=0.05, facenormalsepsilon=0, vertexnormalsepsilon=0)
_LAYER_SCALE = ["#3b4cc0", "#5ab3e6", "#f2bf4d", "#d95a4d", "#73bf73", "#a673cc"]


def cut_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin, unit normal) of the plane through the centroid spanned by the two main principal
    axes (the cut of ``wall_cut.png``): it opens the organ along its whole length."""
    centre = points.mean(axis=0)
    axes = np.linalg.svd(points - centre, full_matrices=False)[2]
    return centre, axes[2]


def _quad_triangles(quads: np.ndarray) -> np.ndarray:
    """(2k, 3) triangles of (k, 4) quads, quad q giving triangles 2q and 2q + 1."""
    return np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)


def _subsample(count: int, limit: int, rng) -> np.ndarray:
    return np.arange(count) if count <= limit else np.sort(rng.choice(count, limit, replace=False))


def _mesh(points, quads, name, *, node_values=None, face_values=None, colorscale="Viridis", limits=None,
          colour=None, label="", opacity=1.0, bar_x=1.0):
    """One plotly mesh3d trace (a plain dict) of quads (two triangles each), coloured per node, per quad or plainly."""
    used, local = np.unique(quads, return_inverse=True)
    triangles = _quad_triangles(local.reshape(quads.shape))
    xyz = points[used].astype(FLOAT)
    trace = dict(type="mesh3d", x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], i=triangles[:, 0], j=triangles[:, 1],
                 k=triangles[:, 2], name=name, opacity=opacity, showlegend=False, hoverinfo="name", lighting=_LIGHTING, visible=False)
    if node_values is not None or face_values is not None:
        values = node_values[used] if node_values is not None else np.repeat(face_values, 2)
        trace.update(intensity=values.astype(FLOAT), intensitymode="vertex" if node_values is not None else "cell",
                     colorscale=_colorscale(colorscale), cmin=limits[0], cmax=limits[1], showscale=bool(label),
                     colorbar=dict(title=dict(text=label), x=bar_x, len=0.75))
    else:
        trace.update(color=colour or "#c8c8cc")
    return trace


def _cut_polygons(wall: HexMesh, origin, normal, values, name, colorscale, limits, label):
    """A mesh3d trace (a plain dict) of the cells' sections by the plane, fanned into triangles, one value per section."""
    first = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
    first /= np.linalg.norm(first)
    axes = np.stack([first, np.cross(normal, first)])
    polygons, cells = hex_plane_sections(wall.points, wall.hexahedra[:, :8], origin, normal, axes)
    if not len(cells):
        return None
    kept, triangles, owner = _fans(polygons)
    xyz = (origin + polygons[kept] @ axes).astype(FLOAT)
    return dict(type="mesh3d", x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], i=triangles[:, 0], j=triangles[:, 1],
                k=triangles[:, 2], intensity=np.asarray(values, dtype=FLOAT)[cells][owner], intensitymode="cell",
                colorscale=_colorscale(colorscale), cmin=limits[0], cmax=limits[1], name=name, lighting=_LIGHTING,
                showlegend=False, hoverinfo="name", visible=False,
                colorbar=dict(title=dict(text=label), x=1.0, len=0.75), showscale=True)


def _fans(polygons: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polygons padded by repeating their last corner (``(k, p, d)``) as fans of triangles, padding dropped.

    Returns which corners are kept (``(k, p)`` bool: ``polygons[kept]`` are the fans' vertices), the
    triangles (``(t, 3)`` indices into ``polygons[kept]``: a polygon of ``m`` distinct corners gives
    ``m - 2``) and the polygon of each triangle (``(t,)``).
    """
    k, p = polygons.shape[:2]
    kept = np.ones((k, p), bool)
    kept[:, 1:] = np.any(polygons[:, 1:] != polygons[:, :-1], axis=2)  # a copy of the corner before it: padding
    counts = kept.sum(axis=1)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])   # index of each polygon's first kept corner
    fans = np.maximum(counts - 2, 0)
    owner = np.repeat(np.arange(k), fans)
    step = np.arange(len(owner)) - np.repeat(np.cumsum(fans) - fans, fans) + 1   # 1 .. m - 2 in each polygon
    start = first[owner]
    triangles = np.stack([start, start + step, start + step + 1], axis=1)
    return kept, triangles, owner


def _layer_scale(n_layers: int) -> list:
    """A stepped colour scale: one flat colour per layer on [-0.5, n - 0.5]."""
    scale = []
    for k in range(n_layers):
        colour = _LAYER_SCALE[k % len(_LAYER_SCALE)]
        scale += [[k / n_layers, colour], [(k + 1) / n_layers, colour]]
    return scale


def _colorscale(scale):
    """A named plotly colour scale (``"Turbo_r"``) as its list of ``[fraction, colour]``; a list as it is.

    plotly.js knows a few names and no reversed ones: plotly's figure objects expand them when
    they validate a trace, and the page's spec is written without that validation."""
    if isinstance(scale, str):
        from plotly.colors import get_colorscale

        return [[float(f), c] for f, c in get_colorscale(scale)]
    return scale


def view_figure(outer: QuadSurface, inner: QuadSurface, wall: HexMesh, thickness: np.ndarray,
                fit_error: np.ndarray | None, scaled_jacobian: np.ndarray, nominal: float):
    """The plotly figure (a ``plotly.graph_objects.Figure``) of the four :data:`VIEWS` (the first one
    shown), with its switch buttons: :func:`view_spec` validated by plotly."""
    import plotly.graph_objects as go

    return go.Figure(view_spec(outer, inner, wall, thickness, fit_error, scaled_jacobian, nominal))


def view_spec(outer: QuadSurface, inner: QuadSurface, wall: HexMesh, thickness: np.ndarray,
              fit_error: np.ndarray | None, scaled_jacobian: np.ndarray, nominal: float) -> dict:
    """The view as plotly's figure spec: ``{"data": [traces], "layout": {...}}``, plain dicts and arrays.

    :func:`view_html` writes it as it is (plotly's validation of 8-16 mesh traces' figure objects
    took 0.34 s of a rectum's 2.7 s report); :func:`view_figure` makes it a figure object.
    """
    rng = np.random.default_rng(0)
    quads = outer.quads
    shown = _subsample(len(quads), MAX_FACES, rng)
    views: dict[str, list] = {name: [] for name in VIEWS}
    views["thickness"].append(_mesh(inner.points, quads[shown], "inner surface", node_values=thickness,
                                    limits=colour_limits(thickness, include=nominal),
                                    label="thickness (mm)"))
    if fit_error is not None:
        views["fit error"].append(_mesh(outer.points, quads[shown], "outer surface", node_values=fit_error,
                                        colorscale="RdBu_r", limits=colour_limits(fit_error, True),
                                        label="fit error (mm)"))
    else:
        views["fit error"].append(_mesh(outer.points, quads[shown], "outer surface"))

    origin, normal = cut_plane(wall.points)
    side = (outer.points - origin) @ normal
    half = shown[np.all(side[quads[shown]] < 0, axis=1)]  # the half behind the cut, seen from the front
    n_layers = max(wall.n_layers, 1)
    # The cells of the outermost and innermost layers, one per quad, in the quads' order.
    outer_cells = np.flatnonzero(wall.layer == 0)[half]
    inner_cells = np.flatnonzero(wall.layer == n_layers - 1)[half]
    scaled = np.asarray(scaled_jacobian, dtype=float)
    sj_limits = (min(0.0, float(scaled.min())), 1.0)
    layer_limits = (-0.5, n_layers - 0.5)
    for view, values, scale, limits, label in (
            ("scaled Jacobian", scaled, "Turbo_r", sj_limits, "scaled Jacobian"),
            ("layers", wall.layer, _layer_scale(n_layers), layer_limits, "layer (0 = outer)")):
        if view == "scaled Jacobian":
            views[view] += [_mesh(outer.points, quads[half], "outer skin", face_values=scaled[outer_cells],
                                  colorscale=scale, limits=limits),
                            _mesh(inner.points, quads[half], "inner skin", face_values=scaled[inner_cells],
                                  colorscale=scale, limits=limits)]
        else:
            views[view] += [_mesh(outer.points, quads[half], "outer skin", opacity=0.35),
                            _mesh(inner.points, quads[half], "inner skin", colour="#e0a899")]
        cut = _cut_polygons(wall, origin, normal, values, "cut through the hexahedra", scale, limits, label)
        if cut is not None:
            views[view].append(cut)

    traces, owner = [], []
    for name, members in views.items():
        traces += members
        owner += [name] * len(members)
    for trace, name in zip(traces, owner):
        trace["visible"] = name == VIEWS[0]
    buttons = [dict(label=name, method="update", args=[{"visible": [o == name for o in owner]},
                                                      {"title.text": f"3D view: {name}"}]) for name in VIEWS]
    layout = dict(
        title=dict(text=f"3D view: {VIEWS[0]}"), height=680, margin=dict(l=0, r=0, t=40, b=0),
        scene=dict(aspectmode="data", xaxis=dict(title=dict(text="x (mm)")), yaxis=dict(title=dict(text="y (mm)")),
                   zaxis=dict(title=dict(text="z (mm)")), camera=dict(eye=dict(zip("xyz", (2.6 * normal).tolist())))),
        updatemenus=[dict(type="buttons", direction="right", buttons=buttons, x=0.0, y=1.0, xanchor="left",
                          yanchor="top", showactive=True)])
    return dict(data=traces, layout=layout)


def _typed(value):
    """An array as plotly.js's typed-array spec ``{"dtype", "bdata"}`` (base64 of its bytes): float32 as
    :data:`FLOAT`, integers in the smallest unsigned type that holds them; other values as they are."""
    if not isinstance(value, np.ndarray):
        return value
    if value.dtype.kind in "iu":
        top = int(value.max(initial=0))
        value = value.astype(np.uint8 if top < 2 ** 8 else np.uint16 if top < 2 ** 16 else np.uint32)
    else:
        value = value.astype(FLOAT)
    value = np.ascontiguousarray(value)
    return {"dtype": value.dtype.str[1:], "bdata": base64.b64encode(value.tobytes()).decode("ascii")}


@functools.lru_cache(maxsize=1)
def _template() -> dict:
    """plotly's default template as JSON (what a figure object's page carries: the same look)."""
    import plotly.io

    from plotly.io.json import to_json_plotly

    return json.loads(to_json_plotly(plotly.io.templates[plotly.io.templates.default].to_plotly_json()))


def view_html(outer: QuadSurface, inner: QuadSurface, wall: HexMesh, thickness: np.ndarray,
              fit_error: np.ndarray | None, scaled_jacobian: np.ndarray, nominal: float,
              plotly_js: str | None = None) -> str:
    """The interactive view as an HTML fragment.

    Parameters
    ----------
    outer, inner, wall, thickness, fit_error, scaled_jacobian, nominal
        As for :func:`view_figure`.
    plotly_js : str, optional
        Where the page loads plotly.js from (a URL, or a path relative to the page such as
        ``../plotly.min.js``); the fragment then holds a ``<script src>`` and, where the file
        is missing, says so in place of the view. None (the default): plotly.js is inlined
        (about 4.8 MB) and the page works offline on its own.

    Returns
    -------
    str
    """
    import plotly.io

    spec = view_spec(outer, inner, wall, thickness, fit_error, scaled_jacobian, nominal)
    spec["data"] = [{key: _typed(value) for key, value in trace.items()} for trace in spec["data"]]
    spec["layout"]["template"] = _template()
    div = plotly.io.to_html(spec, validate=False, full_html=False, include_plotlyjs=plotly_js is None,
                            div_id="thickwall-view", config={"displaylogo": False, "responsive": True})
    if plotly_js is None:
        return div
    source = html.escape(plotly_js)
    # Without the file, plotly's own script fails on a missing Plotly: say why where the view would be.
    missing = json.dumps(f"The 3D view needs plotly.js from {plotly_js}, and it did not load (a thickwall batch "
                         "writes it once at its root: open the report inside the batch's folder).")
    missing = missing.replace("</", "<\\/")   # no end of the script inside its string
    return (f'<script charset="utf-8" src="{source}"></script>{div}<script>if(!window.Plotly){{'
            f'document.getElementById("thickwall-view").textContent={missing};}}</script>')
