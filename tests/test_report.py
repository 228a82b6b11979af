"""Tests of thickwall.report: the headless HTML report and its five pictures."""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest
from plotly.offline import get_plotlyjs
from matplotlib.image import imread
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from thickwall.report import figures, html as report
from thickwall.mesh import geometry
from thickwall import phantoms
from thickwall.errors import InputError
from thickwall.surface.fit import fit_surface
from thickwall.wall.hexmesh import build_hexmesh
from thickwall.wall.offset.normal import offset_normal
from thickwall.wall.quality import scaled_jacobians, thickness_table
from thickwall.report.figures import colour_limits, hex_plane_sections, polygon_areas
from thickwall.report.html import FIGURES, SURFACE_FIGURES, write_report
from thickwall.report.view import MAX_FACES, VIEWS, cut_plane, view_figure
from thickwall.surface.sample import sample_quads

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NOMINAL = 3.0
UNIT_CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                      [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)


@pytest.fixture(scope="module")
def wall():
    """A 3 mm, 3-layer wall on a fitted sphere of radius 20 mm (800 quads)."""
    phantom = phantoms.sphere()
    cloud = phantoms.sample_cloud(phantom, 5000, noise=0.1, outliers=0, seed=0)
    fit = fit_surface(cloud.points)
    outer = sample_quads(fit.surface, 3.0)
    inner = offset_normal(outer, np.full(len(outer.points), NOMINAL))
    mesh = build_hexmesh(outer, inner, 3)
    sj = scaled_jacobians(mesh.points, mesh.hexahedra)
    thickness = geometry.closest_points(inner.points, outer.points, outer.triangles())[0]
    fit_error = geometry.signed_distances(outer.points, phantom.truth.points, phantom.truth.triangles)
    rng = np.random.default_rng(0)
    methods = {"normal": thickness, "bspline": thickness + rng.normal(0.0, 0.1, len(thickness)),
               "mss": NOMINAL + rng.normal(0.0, 0.03, len(thickness))}
    return dict(outer=outer, fit_error=fit_error, inner=inner, thickness=thickness, nominal=NOMINAL, wall=mesh,
                scaled_jacobian=sj, methods=methods, fit_report=fit.report)


def _check_png(path):
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert np.ptp(image[..., :3]) > 0.1  # not a blank picture
    return image


# ----------------------------------------------------------------------------- the report

def test_report_writes_five_pngs_and_html(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k != "fit_report"}
    tables = {"fit": wall["fit_report"], "quality": {"inverted_cells": 0, "scaled_jacobian": {"min": 0.7}},
              "note": "a < b & c"}
    page = write_report(tmp_path, **kwargs, tables=tables, title="Sphere <wall> & co", surface_pictures=True)
    assert page == tmp_path / "report.html" and page.is_file()
    for name in FIGURES:
        _check_png(tmp_path / name)
    text = page.read_text(encoding="utf-8")
    for name in FIGURES:
        assert f'src="{name}"' in text
    assert "Sphere &lt;wall&gt; &amp; co" in text and "<wall>" not in text
    assert "a &lt; b &amp; c" in text
    assert "share ≥ d" in text and "share within ±10 %" in text
    assert "d = 3 mm" in text
    for method in ("normal", "bspline", "mss"):
        assert f'<td class="key">{method}</td>' in text
    assert "control_spacing_mm" in text and "inverted_cells" in text and text.count("<table") >= 6
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*FIGURES, "report.html"])


def test_report_tables_match_thickness_table(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "methods")}
    write_report(tmp_path, **kwargs)
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    t = wall["thickness"]
    assert f"<td>{t.min():.4g}</td>" in text and f"<td>{t.mean():.4g}</td>" in text
    share = 100 * np.mean(np.abs(t / NOMINAL - 1) <= 0.05)
    assert f"<td>{share:.4g}</td>" in text
    assert '<td class="key">wall</td>' in text  # the default method name


def test_a_report_on_a_thickness_map_measures_against_the_local_target(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "methods")}
    t = wall["thickness"]
    target = np.where(wall["inner"].points[:, 2] > 0, 1.0, 1.1) * t   # every node within 10 % of its own
    text = write_report(tmp_path, **{**kwargs, "nominal": float(target.max())}, target=target,
                        target_source="map.csv", interactive=False).read_text(encoding="utf-8")
    assert "follows the thickness map map.csv, targets " \
           f"{target.min():.4g}–{target.max():.4g} mm" in text
    assert "vs the local target" in text and "share ≥ target" in text
    assert "nominal thickness d" not in text and f"d = {target.max():g} mm" not in text
    share = thickness_table(t, target)
    assert share["share_within_10pct"] == 1.0 and share["share_within_5pct"] < 1.0
    assert f"<td>{100 * share['share_within_5pct']:.4g}</td><td>100</td></tr>" in text
    with pytest.raises(InputError, match="target"):
        write_report(tmp_path, **kwargs, target=target[:-1])


def test_report_without_fit_error_and_overwrites(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "fit_error")}
    (tmp_path / "report.html").write_text("old")
    (tmp_path / "keep.txt").write_text("mine")
    write_report(tmp_path, fit_error=None, **kwargs)
    assert "old" != (tmp_path / "report.html").read_text()
    assert (tmp_path / "keep.txt").read_text() == "mine"
    for name in FIGURES:
        if name in SURFACE_FIGURES:  # by default the surfaces are drawn in the interactive view only
            assert not (tmp_path / name).exists()
        else:
            _check_png(tmp_path / name)
    assert "fit error RMS" not in (tmp_path / "report.html").read_text(encoding="utf-8")


def test_failed_report_leaves_nothing(wall, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(report, "jacobian_figure", broken)
    kwargs = {k: v for k, v in wall.items() if k != "fit_report"}
    with pytest.raises(RuntimeError, match="boom"):
        write_report(tmp_path, **kwargs, surface_pictures=True)
    assert list(tmp_path.iterdir()) == []


def test_report_checks_its_inputs(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k != "fit_report"}
    with pytest.raises(InputError):
        write_report(tmp_path / "missing", **kwargs)
    with pytest.raises(InputError):
        write_report(tmp_path, **{**kwargs, "thickness": wall["thickness"][:-1]})
    with pytest.raises(InputError):
        write_report(tmp_path, **{**kwargs, "scaled_jacobian": wall["scaled_jacobian"][:5]})
    with pytest.raises(InputError):
        write_report(tmp_path, **{**kwargs, "nominal": -1.0})
    assert list(tmp_path.iterdir()) == []


def test_banner_tells_invalid_and_valid_walls_apart(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k != "fit_report"}
    counts = {"inverted_cells": 4, "degenerate_cells": 0, "overlapping_cells": 7,
              "thickness_vs_target": {"share_within_10pct": 0.42}}
    problems = ["4 inverted, 7 overlapping cells", "only 42.0 % of the inner nodes within 10 % of their target"]
    page = write_report(tmp_path, **kwargs, tables={"wall": counts}, problems=problems, interactive=False)
    text = page.read_text(encoding="utf-8")
    banner = text[text.index('<div class="banner bad">'):]
    assert banner.index(problems[0]) < banner.index(problems[1]) < banner.index("</div>")
    assert '<td class="key">overlapping cells</td><td>7</td>' in text and "<td>42</td>" in text
    assert "thickwall-view" not in text
    fit = {"definition": "distance of each inlier data point to the surface", "rms": 0.3, "max": 1.25}
    text = write_report(tmp_path, **kwargs, tables={"wall": {**counts, "inverted_cells": 0, "overlapping_cells": 0}},
                        fit_summary=fit, interactive=False).read_text(encoding="utf-8")
    assert 'class="banner good"' in text and "banner bad" not in text
    assert "<td>0.3 / 1.25</td>" in text and fit["definition"] in text


def _section(text: str, number: int) -> str:
    return text[text.index(f"<h2>{number}. "):text.index(f"<h2>{number + 1}. ")]


def test_a_valid_banner_names_a_node_far_thinner_than_asked_and_the_capped_share(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "thickness")}
    counts = {"inverted_cells": 0, "degenerate_cells": 0, "overlapping_cells": 0, "capped": {"capped_share": 0.123}}
    thin = np.full(len(wall["thickness"]), NOMINAL)
    thin[5] = 0.99
    text = write_report(tmp_path, **kwargs, thickness=thin, tables={"wall": counts},
                        interactive=False).read_text(encoding="utf-8")
    banner = text[text.index('<div class="banner good">'):].split("</div>")[0]
    assert "Its thinnest inner node is 0.99 mm thick where 3 mm was asked (33 %); 12.3 % of the nodes are capped" \
        in banner, banner
    thin[5] = 0.95 * NOMINAL     # close to what was asked: the verdict stays short
    text = write_report(tmp_path, **kwargs, thickness=thin, tables={"wall": counts},
                        interactive=False).read_text(encoding="utf-8")
    assert "thinnest" not in text[text.index('<div class="banner good">'):].split("</div>")[0]
    thin[5] = 0.8 * NOMINAL      # a geometric wall thinned where it would fold says where and how much
    counts["offset"] = {"thinned_nodes": 42, "thinned_to_mm": 2.4}
    text = write_report(tmp_path, **kwargs, thickness=thin, tables={"wall": counts},
                        interactive=False).read_text(encoding="utf-8")
    banner = text[text.index('<div class="banner good">'):].split("</div>")[0]
    assert "the wall was thinned at 42 nodes (down to 2.4 mm) where its cells would fold" in banner, banner


def test_sections_1_and_2_tabulate_the_distances_and_the_thickness_against_its_target(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k != "fit_report"}
    fit = wall["fit_report"]
    versus = {"share_within_5pct": 0.875, "share_within_10pct": 0.96,
              "target_mm": {"min": 1.25, "max": 3.0, "mean": 2.9},
              "achieved_mm": {"min": 1.2, "max": 3.1, "mean": 2.95}}
    capped = {"capped_share": 0.0625, "capped_nodes": 50, "largest_shortfall_mm": 1.75, "narrowest_lumen_mm": 4.5}
    tables = {"fit": fit, "wall": {"thickness_vs_target": versus, "capped": capped}}
    text = write_report(tmp_path, **kwargs, tables=tables, interactive=False).read_text(encoding="utf-8")
    one, two = _section(text, 1), _section(text, 2)
    inliers = fit["data_to_surface_inliers"]
    assert (f'<td class="key">inlier data points → fitted surface</td><td>{inliers["n"]}</td>'
            f'<td>{inliers["rms"]:.4g}</td><td>{inliers["p95"]:.4g}</td><td>{inliers["max"]:.4g}</td>') in one
    assert "surface_pictures=True" in one    # the picture itself is only drawn when asked
    assert '<td class="key">target</td><td>1.25</td><td>2.9</td><td>3</td>' in two
    assert '<td class="key">measured</td><td>1.2</td><td>2.95</td><td>3.1</td>' in two
    for row in ("share within 5 % of the target (%)</td><td>87.5", "share within 10 % of the target (%)</td><td>96",
                "nodes capped below d (%)</td><td>6.25", "nodes capped</td><td>50", "narrowest lumen (mm)</td><td>4.5"):
        assert row in two, row
    remeshed = {"path": "remesh", "data_to_surface_inliers": {"rms": 0.1, "p95": 0.2, "p99": 0.3, "max": 0.5, "n": 99},
                "surface_to_data": {"rms": 0.0, "p95": 0.0, "max": 0.0, "n": 10}}
    named = {"name": "remesh distance", "definition": "input vertices to the quads (mm)", "rms": 0.1, "max": 0.5}
    text = write_report(tmp_path, **kwargs, tables={"fit": remeshed}, fit_summary=named,
                        interactive=False).read_text(encoding="utf-8")
    one = _section(text, 1)
    assert one.startswith("<h2>1. Outer surface: remeshed</h2>") and "Nothing is fitted on the remesh path" in one
    assert '<td class="key">input vertices → outer quads</td><td>99</td><td>0.1</td>' in one
    assert "remesh distance RMS / max (mm)" in text and "fit error" not in text.split("<h2>2. ")[0]


def test_interactive_view_has_every_view_and_inlines_plotly(wall, tmp_path):
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "methods")}
    text = write_report(tmp_path, **kwargs).read_text(encoding="utf-8")
    assert 'id="thickwall-view"' in text and "Plotly.newPlot" in text and 'src="http' not in text
    assert len(text) > 3e6  # plotly.js itself is inside
    figure = view_figure(wall["outer"], wall["inner"], wall["wall"], wall["thickness"], wall["fit_error"],
                         wall["scaled_jacobian"], NOMINAL)
    buttons = figure.layout.updatemenus[0].buttons
    assert [b.label for b in buttons] == list(VIEWS)
    shown = [[t.name for t, on in zip(figure.data, b.args[0]["visible"]) if on] for b in buttons]
    assert shown[0] == ["inner surface"] and shown[1] == ["outer surface"]
    for cut in shown[2:]:
        assert cut == ["outer skin", "inner skin", "cut through the hexahedra"]
    layers = [t for t in figure.data if t.name == "cut through the hexahedra"][1]
    assert set(np.unique(layers.intensity)) == {0.0, 1.0, 2.0}  # every layer is cut
    jacobian = [t for t in figure.data if t.name == "cut through the hexahedra"][0]
    assert set(np.unique(jacobian.intensity)) <= set(np.asarray(wall["scaled_jacobian"], dtype=np.float32))


def _view_traces(text: str) -> list[dict]:
    """The traces of the page's ``Plotly.newPlot(id, traces, layout, config)`` call, as JSON."""
    call = text[text.index("Plotly.newPlot("):]
    return json.JSONDecoder().raw_decode(call[call.index("["):])[0]


def test_the_views_data_are_base64_typed_arrays(wall, tmp_path):
    """Coordinates and colours as float32, indices as integers, each ``{"dtype", "bdata"}`` (base64) in the
    figure's JSON: no list of decimals in the page, and the decoded arrays are the figure's."""
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "methods")}
    text = write_report(tmp_path, **kwargs).read_text(encoding="utf-8")
    traces = _view_traces(text)
    figure = view_figure(wall["outer"], wall["inner"], wall["wall"], wall["thickness"], wall["fit_error"],
                         wall["scaled_jacobian"], NOMINAL)
    assert len(traces) == len(figure.data) == 8
    for trace, made in zip(traces, figure.data):
        for key in ("x", "y", "z", "i", "j", "k") + (("intensity",) if "intensity" in trace else ()):
            spec = trace[key]
            assert isinstance(spec, dict) and set(spec) == {"dtype", "bdata"}, (trace["name"], key, str(spec)[:80])
            kind = "f4" if key in ("x", "y", "z", "intensity") else ("i1", "i2", "i4", "u1", "u2", "u4")
            assert spec["dtype"] in kind, (trace["name"], key, spec["dtype"])
            decoded = np.frombuffer(base64.b64decode(spec["bdata"]), dtype=np.dtype(spec["dtype"]))
            np.testing.assert_array_equal(decoded, np.asarray(getattr(made, key)))
        if made.colorscale is not None:   # the page's scales are the ones plotly's validation expands names to
            assert [c for _, c in trace["colorscale"]] == [c for _, c in made.colorscale]
            np.testing.assert_allclose([f for f, _ in trace["colorscale"]], [f for f, _ in made.colorscale])
    assert not re.search(r"\[(\s*-?\d+\.\d*(e-?\d+)?\s*,){20}", text.split("Plotly.newPlot(", 1)[1])


def test_the_cut_is_drawn_without_its_padding(wall):
    """A section of m corners is m - 2 triangles (not the 10 of a polygon padded to 12) covering its area."""
    figure = view_figure(wall["outer"], wall["inner"], wall["wall"], wall["thickness"], wall["fit_error"],
                         wall["scaled_jacobian"], NOMINAL)
    cut = next(t for t in figure.data if t.name == "cut through the hexahedra")
    mesh = wall["wall"]
    origin, normal = cut_plane(mesh.points)
    polygons, cells = hex_plane_sections(mesh.points, mesh.hexahedra, origin, normal)
    corners = 1 + np.sum(np.any(polygons[:, 1:] != polygons[:, :-1], axis=2), axis=1)
    assert 3 <= corners.min() and corners.max() <= 6
    xyz = np.stack([cut.x, cut.y, cut.z], axis=1).astype(float)
    triangles = np.stack([cut.i, cut.j, cut.k], axis=1)
    assert len(triangles) == np.sum(corners - 2) < 5 * len(cells) and len(xyz) == corners.sum()
    a, b, c = (xyz[triangles[:, n]] for n in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert areas.min() > 0 and areas.sum() == pytest.approx(polygon_areas(polygons).sum(), rel=1e-5)
    owners = np.repeat(np.arange(len(cells)), corners - 2)
    np.testing.assert_array_equal(cut.intensity, np.asarray(wall["scaled_jacobian"], np.float32)[cells][owners])


def test_a_report_can_load_a_shared_plotly_js(wall, tmp_path):
    """``plotly_js``: a ``<script src>`` to it instead of the 4.8 MB inlined, the view's data as before, and a
    line in place of the view where the file does not load."""
    kwargs = {k: v for k, v in wall.items() if k not in ("fit_report", "methods")}
    inlined = write_report(tmp_path, **kwargs).read_text(encoding="utf-8")
    assert re.findall(r"<script[^>]*\bsrc=", inlined) == [] and get_plotlyjs() in inlined
    text = write_report(tmp_path, **kwargs, plotly_js="../plotly.min.js").read_text(encoding="utf-8")
    assert re.findall(r"<script[^>]*\bsrc=[^>]*>", text) == ['<script charset="utf-8" src="../plotly.min.js">']
    assert get_plotlyjs()[:2000] not in text and len(text) < len(inlined) - 4e6
    assert _view_traces(text) == _view_traces(inlined)
    assert text.index('src="../plotly.min.js"') < text.index("Plotly.newPlot(") < text.index("if(!window.Plotly)")
    assert "The 3D view needs plotly.js from ../plotly.min.js" in text


def test_interactive_view_subsamples_big_surfaces(wall, monkeypatch):
    from thickwall.report import view
    monkeypatch.setattr(view, "MAX_FACES", 100)
    figure = view.view_figure(wall["outer"], wall["inner"], wall["wall"], wall["thickness"], None,
                              wall["scaled_jacobian"], NOMINAL)
    inner = next(t for t in figure.data if t.name == "inner surface")
    assert len(inner.i) == 2 * 100 < 2 * len(wall["inner"].quads)
    assert MAX_FACES > 100


# ----------------------------------------------------------------------------- colours

def test_colour_limits():
    values = np.array([-0.2, 0.05, 0.5])
    assert colour_limits(values) == (-0.2, 0.5)
    assert colour_limits(values, symmetric=True) == (-0.5, 0.5)
    assert colour_limits(values, include=2.0) == (-0.2, 2.0)
    low, high = colour_limits(np.full(4, 3.0))
    assert low < 3.0 < high and high - low < 0.01


def test_surface_colours_use_the_data_range(wall):
    inner, thickness = wall["inner"], wall["thickness"]
    limits = colour_limits(thickness, include=NOMINAL)
    assert limits == (thickness.min(), max(thickness.max(), NOMINAL))
    figure = figures.surface_figure(inner, thickness, "viridis", limits, "wall thickness (mm)", "t", NOMINAL)
    collections = [c for ax in figure.axes for c in ax.collections if isinstance(c, Poly3DCollection)]
    assert len(collections) == 2
    face_means = thickness[inner.quads].mean(axis=1)
    for c in collections:
        assert (c.norm.vmin, c.norm.vmax) == limits and c.get_cmap().name == "viridis"
        values = np.asarray(c.get_array())
        assert len(values) < len(inner.quads)  # back faces of the closed sphere are culled
        assert np.all(np.isin(values, face_means))
    fit_error = wall["fit_error"]
    figure = figures.surface_figure(wall["outer"], fit_error, "coolwarm", colour_limits(fit_error, True), "e", "e")
    c = next(c for ax in figure.axes for c in ax.collections if isinstance(c, Poly3DCollection))
    top = np.max(np.abs(fit_error))
    assert (c.norm.vmin, c.norm.vmax) == (-top, top)


# ----------------------------------------------------------------------------- plane cuts

def test_unit_cube_cut_at_half_height_is_unit_square():
    polygons, cells = hex_plane_sections(UNIT_CUBE, [np.arange(8)], (0, 0, 0.5), (0, 0, 1), np.eye(3)[:2])
    assert cells.tolist() == [0] and polygons.shape == (1, 12, 2)
    assert polygon_areas(polygons)[0] == pytest.approx(1.0)
    corners = np.unique(np.round(polygons[0], 12), axis=0)
    np.testing.assert_allclose(corners, [[0, 0], [0, 1], [1, 0], [1, 1]], atol=1e-12)


@pytest.mark.parametrize("origin, normal, area", [
    ((0.5, 0.5, 0.5), (1, 1, 1), 3 * math.sqrt(3) / 4),  # regular hexagon of side sqrt(2) / 2
    ((0.5, 0.5, 0.5), (1, 0, 1), math.sqrt(2)),  # 1 x sqrt(2) rectangle along a face diagonal
    ((0.2, 0.0, 0.0), (1, 1, 1), 0.02 * math.sqrt(3)),  # corner triangle x + y + z = 0.2
    ((0.3, 0.7, 0.5), (0.3, -0.2, 1.0), math.sqrt(1.13)),  # a tilted parallelogram: |n| / n_z
])
def test_oblique_cuts_of_the_unit_cube(origin, normal, area):
    polygons, cells = hex_plane_sections(UNIT_CUBE, [np.arange(8)], origin, normal)
    assert len(cells) == 1
    assert polygon_areas(polygons)[0] == pytest.approx(area, rel=1e-12)


def test_planes_missing_or_touching_the_cube():
    polygons, cells = hex_plane_sections(UNIT_CUBE, [np.arange(8)], (0, 0, 2), (0, 0, 1))
    assert len(cells) == 0 and polygons.shape == (0, 12, 2)
    with pytest.raises(InputError):
        hex_plane_sections(UNIT_CUBE, [np.arange(8)], (0, 0, 0), (0, 0, 0))


def test_cut_through_a_stack_of_cubes_keeps_cells_and_area():
    shifted = np.concatenate([UNIT_CUBE + (k, 0, 0) for k in range(4)])
    hexahedra = np.arange(32).reshape(4, 8)
    polygons, cells = hex_plane_sections(shifted, hexahedra, (0, 0.5, 0), (0, 1, 0))
    assert cells.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(polygon_areas(polygons), 1.0)


def test_cut_of_the_sphere_wall_is_an_annulus(wall):
    mesh = wall["wall"]
    centre = mesh.points.mean(axis=0)
    polygons, cells = hex_plane_sections(mesh.points, mesh.hexahedra, centre, (0.3, 0.5, 0.8))
    radius = np.linalg.norm(wall["outer"].points - centre, axis=1).mean()
    annulus = math.pi * (radius ** 2 - (radius - NOMINAL) ** 2)
    assert polygon_areas(polygons).sum() == pytest.approx(annulus, rel=0.03)
    assert set(mesh.layer[cells].tolist()) == {0, 1, 2}


def test_large_surfaces_are_subsampled(wall, monkeypatch):
    monkeypatch.setattr(figures, "MAX_QUADS", 100)
    outer, fit_error = wall["outer"], wall["fit_error"]
    figure = figures.surface_figure(outer, fit_error, "coolwarm", colour_limits(fit_error, True), "e", "e")
    sizes = [len(c.get_array()) for ax in figure.axes for c in ax.collections if isinstance(c, Poly3DCollection)]
    assert sizes == [100, 100]
