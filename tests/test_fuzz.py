"""Fuzzing the command line: corrupted inputs and random options give a clean refusal or a valid wall.

Each example takes a small valid input (the sphere phantom's 3000-point cloud, or a
1280-triangle sphere surface), corrupts it (scaled, thinned, duplicated, shuffled, NaN
or infinite coordinates, flipped or duplicated or missing triangles; then truncated or
with garbage in the file), writes it in one of the formats thickwall reads and runs
``thickwall build`` with random options. Whatever comes in, the outcome must be one of

* exit 2, one ``thickwall: error:`` line (the last; in quiet mode the only line but for
  warnings), no traceback, and no output directory or temporary left over;
* exit 3 (an invalid wall), the same way with ``thickwall: invalid wall:``;
* exit 0, the output directory with every file asked for, and a report of a valid wall
  with no inverted cell (and, for the intact sphere, no capped node and the thickness
  within 10 % of the wall's at 90 % of the nodes or more).

The examples are derandomised, so the suite is repeatable (25 of each kind, about 25 s);
``THICKWALL_FUZZ_EXAMPLES=300`` explores further, with random examples.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import meshio
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from thickwall import phantoms
from thickwall.cli import main

EXAMPLES = int(os.environ.get("THICKWALL_FUZZ_EXAMPLES", "25"))
EXPLORE = "THICKWALL_FUZZ_EXAMPLES" in os.environ

CLOUD_FORMATS = ("xyz", "csv", "npy")
SURFACE_FORMATS = ("obj", "stl", "ply")
CLOUD_DAMAGE = ("none", "scale", "thin", "duplicate", "shuffle", "nan", "inf")
SURFACE_DAMAGE = ("none", "scale", "holes", "duplicate", "shuffle", "nan", "flip")
FILE_DAMAGE = ("none", "none", "truncate", "garbage", "junk")


@pytest.fixture(scope="module")
def sources():
    cloud = phantoms.sample_cloud(phantoms.sphere(), 3000, 0.3, 0.01, seed=0).points
    v, f = phantoms._icosphere(3)
    return cloud, (20.0 * v, f)


def damage_points(points, how, rng, factor):
    p = points.copy()
    if how == "scale":
        return p * factor
    if how == "thin":
        return p[rng.random(len(p)) < rng.choice([0.01, 0.1, 0.5])]
    if how == "duplicate":
        return np.concatenate([p, p[: rng.integers(1, len(p))]])
    if how == "shuffle":
        return p[rng.permutation(len(p))]
    if how in ("nan", "inf"):
        p[rng.integers(len(p)), rng.integers(3)] = np.nan if how == "nan" else -np.inf
    return p


def damage_surface(vertices, triangles, how, rng, factor):
    v, f = vertices.copy(), triangles.copy()
    if how == "scale":
        v = v * factor
    elif how == "holes":
        f = f[rng.random(len(f)) >= rng.choice([0.001, 0.01, 0.3])]
    elif how == "duplicate":
        f = np.concatenate([f, f[rng.integers(len(f), size=rng.integers(1, 5))]])
    elif how == "shuffle":
        order = rng.permutation(len(v))
        v, f = v[order], np.argsort(order)[f]
    elif how == "nan":
        v[rng.integers(len(v)), rng.integers(3)] = np.nan
    elif how == "flip":
        some = rng.integers(len(f), size=rng.integers(1, 4))
        f[some] = f[some][:, ::-1]
    return v, f


def write_input(path: Path, fmt: str, data) -> None:
    if fmt == "npy":
        np.save(path, data)
    elif fmt in ("xyz", "csv"):
        np.savetxt(path, data, fmt="%.6f", delimiter="," if fmt == "csv" else " ")
    elif fmt == "obj":
        v, f = data
        lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
        path.write_text("\n".join(lines) + "\n")
    else:
        meshio.write_points_cells(path, data[0], [("triangle", data[1])], binary=(fmt == "stl"))


def damage_file(path: Path, how: str, rng) -> None:
    raw = path.read_bytes()
    if how == "truncate":
        raw = raw[: int(len(raw) * rng.random())]
    elif how == "garbage":
        lines = raw.split(b"\n")
        lines.insert(int(rng.integers(len(lines))), rng.choice([b"hello world", b"1 2", b"nan nan nan", b"1e999 0 0"]))
        raw = b"\n".join(lines)
    elif how == "junk":
        at = int(rng.integers(len(raw)))
        raw = raw[:at] + rng.bytes(int(rng.integers(1, 64))) + raw[at:]
    path.write_bytes(raw)


def check_outcome(code, err, out: Path, quiet: bool, exports: list[str], intact: bool = False) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err
    assert code in (0, 2, 3), (code, err)
    leftovers = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    assert not leftovers, leftovers
    if code == 0:
        report = json.loads((out / "report.json").read_text())
        assert report["wall"]["valid"] is True and report["wall"]["inverted_cells"] == 0, report["wall"]
        for fmt in exports:
            assert (out / f"wall.{fmt}").stat().st_size > 0, fmt
        if intact:   # the sphere of radius 20 mm, walls of 3 mm at most: nowhere narrow, every method right
            assert report["wall"]["capped"]["capped_share"] == 0, report["wall"]["capped"]
            assert report["thickness"]["share_within_10pct"] >= 0.9, report["thickness"]
        assert not [line for line in lines if line.startswith("thickwall: error")], lines
        return
    prefix = "thickwall: error:" if code == 2 else "thickwall: invalid wall:"
    assert [line for line in lines if line.startswith(prefix)] == [lines[-1]], lines
    assert not out.exists()
    if quiet:   # nothing but warnings before the error
        assert all(line.startswith("thickwall: ") for line in lines), lines


VALID = {"thickness": ["2", "3", "1.5"], "layers": ["1", "2", "3"], "spacing": ["3", "4"],
         "export": ["vtu", "inp", "msh", "feb", "vtu,inp,msh,feb", "VTU, .msh"], "method": ["mss", "normal", "bspline"]}
INVALID = {"thickness": ["0", "-1", "nan", "inf", "abc", "", "1e-4", "25", "1e9"], "layers": ["0", "65", "x", "-1"],
           "spacing": ["0", "-2", "nan", "0.05", "1e6", "inf"], "export": ["stl", ",", "vtu,xyz"],
           "method": ["laplace"]}


@st.composite
def options(draw, valid_only: bool):
    """Valid options, or (unless ``valid_only``) more often than not one of them invalid."""
    opts = {name: draw(st.sampled_from(VALID[name])) for name in VALID}
    bad = None if valid_only else draw(st.sampled_from([None, None, None, *VALID]))
    if bad:
        opts[bad] = draw(st.sampled_from(INVALID[bad]))
    return opts


def run_build(path: Path, opts: dict, quiet: bool, no_report: bool, capsys, intact: bool = False) -> None:
    out = path.parent / "result"
    argv = ["build", str(path), "-o", str(out), "-t", opts["thickness"], "-l", opts["layers"], "--spacing",
            opts["spacing"], "--export", opts["export"], "--method", opts["method"]]
    argv += ["-q"] * quiet + ["--no-report"] * no_report
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    exports = [f.strip().lower().lstrip(".") for f in opts["export"].split(",") if f.strip()]
    check_outcome(code, err, out, quiet, exports, intact)


FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=not EXPLORE, print_blob=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@FUZZ
@given(surface=st.booleans(), fmt=st.integers(0, 2), damage=st.integers(0, 6),
       factor=st.sampled_from([1e-3, 0.2, 2.0, 1e3]), file_damage=st.sampled_from(FILE_DAMAGE),
       seed=st.integers(0, 2**16), opts=options(valid_only=True), quiet=st.booleans())
def test_corrupted_input(sources, capsys, surface, fmt, damage, factor, file_damage, seed, opts, quiet):
    """Valid options, a damaged input file."""
    rng = np.random.default_rng(seed)
    cloud, (vertices, triangles) = sources
    with tempfile.TemporaryDirectory() as tmp:
        if surface:
            kind = SURFACE_FORMATS[fmt]
            data = damage_surface(vertices, triangles, SURFACE_DAMAGE[damage], rng, factor)
        else:
            kind = CLOUD_FORMATS[fmt]
            data = damage_points(cloud, CLOUD_DAMAGE[damage], rng, factor)
        path = Path(tmp) / f"input.{kind}"
        write_input(path, kind, data)
        damage_file(path, file_damage, rng)
        run_build(path, opts, quiet, True, capsys)


@FUZZ
@given(surface=st.booleans(), opts=options(valid_only=False), quiet=st.booleans(),
       no_report=st.sampled_from([True, True, False]))
def test_random_options(sources, capsys, surface, opts, quiet, no_report):
    """A valid input, random (often invalid) options."""
    cloud, surface_data = sources
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("input.obj" if surface else "input.xyz")
        write_input(path, "obj" if surface else "xyz", surface_data if surface else cloud)
        run_build(path, opts, quiet, no_report, capsys, intact=True)
