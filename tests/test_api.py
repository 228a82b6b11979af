"""The Python API: thickwall.build and thickwall.fit, and what they share with the command line.

A 3000-point sphere phantom (radius 20 mm), 3 mm quads, a 2 mm wall in 2 layers, as in
test_cli.py, so that one build serves the whole file.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import subprocess
import sys
from io import StringIO

import meshio
import numpy as np
import pytest

import thickwall
from thickwall import api, phantoms
from thickwall.cli import main
from thickwall.errors import GeometryError, InputError, InvalidWallError, ThickwallError
from thickwall.pipeline import acceptance

RADIUS = 20.0
KW = dict(thickness=2.0, layers=2, spacing=3.0)
HEAVY = ("numpy", "scipy", "matplotlib", "numba", "plotly", "meshio")


@pytest.fixture(scope="module")
def cloud():
    return phantoms.sample_cloud(phantoms.sphere(), 3000, noise=0.1, outliers=0, seed=0).points


@pytest.fixture(scope="module")
def xyz(cloud, tmp_path_factory):
    path = tmp_path_factory.mktemp("api") / "sphere.xyz"
    np.savetxt(path, cloud)
    return path


@pytest.fixture(scope="module")
def built(xyz):
    return thickwall.build(str(xyz), **KW)


def _loaded_after(code: str) -> list[str]:
    script = f"import sys\n{code}\nprint('loaded:', *(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                            env={"PYTHONPATH": str(api.__file__).rsplit("/thickwall/", 1)[0]})
    return result.stdout.splitlines()[-1].split()[1:]


def test_import_and_help_load_no_heavy_module():
    assert _loaded_after("import thickwall") == []
    assert _loaded_after("import thickwall.cli as c\nc.main(['--help'])") == []
    assert _loaded_after("import thickwall\nthickwall.HexMesh") == ["numpy"]


def test_build_from_a_path(built):
    mesh = built.mesh
    assert mesh.n_layers == 2 and mesh.hexahedra.shape == (2 * len(built.fit.outer.quads), 8)
    report = built.report
    assert report["valid"] and report["problems"] == [] and built.problems == []
    assert report["wall"]["inverted_cells"] == 0 and report["thickness"]["nominal_mm"] == 2.0
    assert report["thickness_vs_target"]["share_within_10pct"] >= api.MIN_SHARE_ON_TARGET
    radii = np.linalg.norm(mesh.points[mesh.inner_nodes] - mesh.points.mean(axis=0), axis=1)
    assert abs(np.median(radii) - (RADIUS - 2.0)) < 0.3
    json.dumps(report)  # report.json's dict, as it is


def test_write_by_extension_and_to_meshio(built, tmp_path):
    for suffix in (".vtu", ".inp", ".msh", ".feb"):
        assert built.write(tmp_path / f"wall{suffix}").is_file()
    back = meshio.read(tmp_path / "wall.vtu")
    assert len(back.cells_dict["hexahedron"]) == len(built.mesh.hexahedra)
    converted = built.to_meshio()
    np.testing.assert_array_equal(converted.cells_dict["hexahedron"], built.mesh.hexahedra)
    np.testing.assert_array_equal(converted.cell_data["layer"][0], built.mesh.layer)
    with pytest.raises(InputError, match="unknown output format"):
        built.write(tmp_path / "wall.obj")


@pytest.fixture(scope="module")
def cli_built(xyz, tmp_path_factory):
    """``thickwall build`` of the same file and options (no report): its folder and its stderr.

    One run for the two tests that read it (the same wall; the log of a run that is not quiet).
    """
    out = tmp_path_factory.mktemp("cli") / "named"
    err = StringIO()
    with contextlib.redirect_stderr(err):        # the CLI's logging writes to sys.stderr as it is at the call
        code = main(["build", str(xyz), "-t", "2", "-l", "2", "--spacing", "3", "-o", str(out), "--no-report"])
    assert code == 0, err.getvalue()
    return out, err.getvalue()


def test_cli_gives_the_same_wall(built, cli_built):
    out, _ = cli_built
    report = json.loads((out / "report.json").read_text())
    assert report["thickness"] == built.report["thickness"]
    assert report["fit"]["fit_error"] == built.report["fit"]["fit_error"]
    np.testing.assert_array_equal(meshio.read(out / "wall.vtu").points, built.mesh.points)


def test_arrays_and_meshio_meshes_in(cloud, caplog):
    data, described = api._as_data(cloud, {})
    assert isinstance(data, thickwall.Cloud) and described == "array (3000, 3)"
    np.testing.assert_array_equal(data.points, cloud)
    quads = meshio.Mesh(np.eye(4, 3), [("quad", np.array([[0, 1, 2, 3]]))])
    assert api._as_data(quads, {})[0].triangles.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert isinstance(api._as_data(meshio.Mesh(cloud, []), {})[0], thickwall.Cloud)
    # A sphere of radius 20 mm as a meshio triangle mesh: 10K vertices (the sphere phantom's truth, 41K,
    # took 4 times as long to remesh, 9 s, for the same check)
    vertices, triangles = phantoms._icosphere(5)
    with caplog.at_level(logging.DEBUG, logger="thickwall"):       # -v: debug lines too, none twice
        fitted = thickwall.fit(meshio.Mesh(RADIUS * vertices, [("triangle", triangles)]), spacing=3.0)
    outer = fitted.outer.points
    assert np.abs(np.linalg.norm(outer - RADIUS * vertices.mean(axis=0), axis=1) - RADIUS).max() < 0.2
    # The remesh path fits nothing: its distance to the input is named for what it is, in one line each.
    error = fitted.report["fit_error"]
    assert (error["name"], error["definition"]) == ("remesh distance", api.REMESH_DISTANCE)
    assert f"remesh distance ({api.REMESH_DISTANCE}): RMS {error['rms']:.3f} mm" in caplog.text
    assert "fit error" not in caplog.text and api.FIT_ERROR not in caplog.text
    assert [m for m in caplog.messages if m.startswith("remeshed")] == \
        [f"remeshed {len(triangles)} triangles into {len(fitted.outer.quads)} quads of about 3 mm"]


def test_the_log_says_a_mapped_thickness_in_words(cloud, monkeypatch, caplog):
    @functools.wraps(api.build_wall)      # its signature: the options are routed by it
    def wall(*args, **kwargs):
        raise _Reached
    monkeypatch.setattr(api, "build_wall", wall)
    thickness_map = thickwall.io.ThicknessMap(cloud[::10], np.linspace(1.5, 2.5, len(cloud[::10])), "t.csv")
    with caplog.at_level(logging.INFO, logger="thickwall"), pytest.raises(_Reached):
        thickwall.build(cloud, None, 2, spacing=3.0, thickness_map=thickness_map)
    assert "offsetting by geometric: thickness from the map t.csv (1.5–2.5 mm), 2 layers" in caplog.messages


def test_fit_evaluates_and_samples(cloud):
    fitted = thickwall.fit(cloud, spacing=3.0)
    u = np.linspace(0.05, 0.95, 7)
    xyz = fitted.evaluate(u, u[::-1])
    assert xyz.shape == (7, 3)
    centre = fitted.outer.points.mean(axis=0)
    assert np.abs(np.linalg.norm(xyz - centre, axis=1) - RADIUS).max() < 0.3
    coarse, fine = fitted.sample(4.0), fitted.sample(2.0)
    assert 3 < len(fine.quads) / len(coarse.quads) < 5  # quads grow as 1 / spacing^2
    error = fitted.report["fit_error"]
    assert error["definition"] == api.FIT_ERROR
    assert error["rms"] == fitted.report["data_to_surface_inliers"]["rms"]
    with pytest.raises(InputError):
        fitted.sample(0.0)


def test_typed_errors(cloud, xyz):
    with pytest.raises(InputError, match="unknown option 'colour'"):
        thickwall.build(cloud, colour="red", **KW)
    with pytest.raises(InputError, match="label only applies to files"):
        thickwall.fit(cloud, label=1)
    with pytest.raises(GeometryError):
        thickwall.build(cloud, thickness=-1.0, layers=2)
    with pytest.raises(InputError):
        thickwall.build(np.zeros((10, 2)), **KW)
    with pytest.raises(InputError):
        thickwall.fit(str(xyz) + ".missing")
    assert issubclass(InvalidWallError, ThickwallError)


def test_options_reach_the_step_that_takes_them(cloud):
    spread = api._route({"topology": "sphere", "largest": True, "gap": 1.0},
                        thickwall.io.read, api.prepare, api.fit_stage, api.build_wall)
    assert spread == [{"largest": True}, {"topology": "sphere", "largest": True}, {}, {"gap": 1.0}]


@pytest.mark.parametrize("share, problems", [(0.95, 0), (0.5, 1)])
def test_thin_walls_are_problems(share, problems):
    report = {"inverted_cells": 0, "degenerate_cells": 0, "overlapping_cells": 0,
              "thickness_vs_target": {"share_within_10pct": share}}
    assert len(api.wall_problems(report)) == problems
    report.update(inverted_cells=3, overlapping_cells=2)
    found = api.wall_problems(report)
    assert found[0] == "3 inverted, 2 overlapping cells" and len(found) == problems + 1


def test_too_thin_wall_exits_3_unless_allowed(xyz, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(acceptance, "MIN_SHARE_ON_TARGET", 1.01)  # no wall reaches it: the refusal path
    out = tmp_path / "thin"
    # --path and --spacing given: no retry (none could reach the share either)
    argv = ["build", str(xyz), "-t", "2", "-l", "2", "--spacing", "3", "--path", "bspline", "-o", str(out), "-q"]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "too thin to be the wall asked for" in err and not out.exists()
    assert main(argv + ["--allow-invalid"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert not report["valid"] and "too thin" in report["problems"][0]
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'class="banner bad"' in page and "too thin to be the wall asked for" in page
    rms = report["fit"]["fit_error"]["rms"]
    assert f"<td>{rms:.4g} / " in page and api.FIT_ERROR in page  # the log's fit error, named alike


def test_logs_name_the_final_folder_and_the_fit_error(cli_built):
    out, err = cli_built
    assert f"to {out}/wall.vtu" in err and f"-> {out}" in err
    assert f"/.{out.name}." not in err  # the hidden temporary folder is never named
    report = json.loads((out / "report.json").read_text())
    rms = report["fit"]["fit_error"]["rms"]
    assert f"fit error ({api.FIT_ERROR}): RMS {rms:.3f} mm" in err


@pytest.mark.parametrize("cached", [False, True])
@pytest.mark.parametrize("kernel, says", [("mss", "the mass-spring kernels once"),
                                          ("closest", "the closest-point kernels once")])
def test_compile_notice_only_without_numba_cache(cached, kernel, says, monkeypatch, caplog):
    monkeypatch.setattr(api.os.path, "exists", lambda path: cached)
    with caplog.at_level(logging.INFO, logger="thickwall"):
        api.compile_notice(kernel)
    assert (f"compiling {says}" in caplog.text) is not cached


@pytest.mark.parametrize("thickness", [[1, 2, 3], "3", True, np.array([2.0])])
def test_a_thickness_that_is_not_a_number_is_an_input_error(cloud, thickness):
    with pytest.raises(InputError, match=r"^thickness must be a number \(a length in mm\), got "):
        thickwall.build(cloud, thickness, 2, spacing=3.0)
    with pytest.raises(InputError, match="--spacing must be a number"):
        thickwall.build(cloud, 2.0, 2, spacing="3")


class _Reached(Exception):
    """Raised where a test stops build before the fit."""


@pytest.fixture
def stopped_before_the_fit(monkeypatch):
    """What build passes to the fit and wall (its layers and options); the fit itself is not run."""
    seen = {}

    def fit_and_wall(source, thickness, layers, method, spacing, progress, options, again=None, check=None,
                     stages=None, built=None):
        seen.update(thickness=thickness, layers=layers, options=options)
        raise _Reached
    monkeypatch.setattr(api, "_fit_and_wall", fit_and_wall)
    return seen


def test_keywords_named_as_the_command_line(cloud, stopped_before_the_fit):
    """layer_fractions=, layer_names=, fibre_angles= and path= as --layer-fractions, --layer-names,
    --fibre-angles and --path."""
    with pytest.raises(_Reached):
        thickwall.build(cloud, 3, 3, layer_fractions=[0.2, 0.3, 0.5], layer_names="mucosa,submucosa,muscularis",
                        fibre_angles="0,90,0", path="bspline")
    seen = stopped_before_the_fit
    assert seen["layers"].names == ("mucosa", "submucosa", "muscularis") and seen["thickness"] == 3.0
    np.testing.assert_allclose(seen["layers"].fractions, [0.2, 0.3, 0.5])
    assert seen["options"]["route"] == "bspline" and "path" not in seen["options"]
    assert seen["options"]["fibre_angles"] == (0.0, 90.0, 0.0)
    for wrong, says in [(dict(fibre_angles=[0, 90]), "2 given for 3 layers"),
                        (dict(layer_fractions=[0.5, 0.5]), "2 layer fractions given for 3 layers"),
                        (dict(layer_fractions=["thin", "thick", "x"]), "layer_fractions must be a list of numbers"),
                        (dict(path="remesh", route="bspline"), "not both")]:
        with pytest.raises(InputError, match=says):      # refused before the fit
            thickwall.build(cloud, 3, 3, **wrong)
    with pytest.raises(InputError, match="with a layer count, not with a LayerSpec"):
        thickwall.build(cloud, 3, seen["layers"], layer_names="a,b,c")


def test_path_reaches_the_pipeline_and_unknown_keywords_list_builds_own(cloud):
    with pytest.raises(GeometryError, match="the remesh path needs a triangle surface"):
        thickwall.fit(cloud, path="remesh")
    with pytest.raises(InputError, match="unknown option 'colour'") as refused:
        thickwall.build(cloud, colour="red", **KW)
    listed = str(refused.value).split("the options are ", 1)[1].split(", ")
    assert {"allow_invalid", "layer_fractions", "layer_names", "fibre_angles", "path", "method", "label"} <= set(listed)
    assert "source" not in listed and "options" in listed      # options= (MSSOptions) is build_wall's


def test_write_report_makes_its_folder(built, tmp_path):
    page = built.write_report(tmp_path / "new" / "report")
    assert page == tmp_path / "new" / "report" / "report.html" and page.is_file()


@pytest.mark.parametrize("method, options, retries", [
    ("mss", {}, (True, True)), ("geometric", {}, (True, True)), ("normal", {}, (False, False)),
    ("bspline", {}, (False, False)), ("mss", {"path": "bspline"}, (False, True)), ("mss", {"spacing": 3.0}, (True, False))])
def test_only_the_mss_and_geometric_walls_are_built_again(cloud, monkeypatch, method, options, retries):
    """A retry on the remesh path or on finer quads cannot unfold a normal or B-spline offset,
    which folds wherever the organ is sharper than the wall: those are built once."""
    asked = []

    def retried_wall(first, attempt, opened=None, switch_path=True, refine=True, remesh=None):
        asked.append((switch_path, refine))
        # the gap kept open is a retry of the geometric wall only
        assert (opened is not None) == (method == "geometric")
        raise _Reached
    monkeypatch.setattr(api, "retried_wall", retried_wall)
    monkeypatch.setattr(api, "_fit_and_wall", lambda *args, **kwargs: (None, None, "points", None))
    with pytest.raises(_Reached):
        thickwall.build(cloud, 2.0, 2, method=method, **options)
    assert asked == [retries]

