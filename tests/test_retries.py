"""build's retries (thickwall.pipeline.acceptance.better_wall) on collapsed organs, end to end:
on finer quads, on the remesh path of a label volume's surface, on a surface reconstructed
through a point cloud."""

from __future__ import annotations

import numpy as np
import pytest

from thickwall.mesh import TriangleSurface
from thickwall.mesh.reconstruct import poisson_surface


def flattened_tube() -> TriangleSurface:
    """An open tube (radius 12 mm, 60 mm) whose section flattens to 18 x 1 mm on its middle:
    edges of curvature radius 0.06 mm, far sharper than 2 mm quads can follow."""
    z = np.linspace(0.0, 60.0, 61)
    flat = np.exp(-((z - 30.0) / 12.0) ** 2)
    a, b = 12.0 + 6.0 * flat, 12.0 - 11.0 * flat
    theta = 2 * np.pi * np.arange(96) / 96
    points = np.concatenate([np.stack([a[k] * np.cos(theta), b[k] * np.sin(theta), np.full(96, z[k])], 1)
                             for k in range(len(z))])
    i, j = np.meshgrid(np.arange(96), np.arange(len(z) - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    k = lambda ii, jj: jj * 96 + ii % 96
    triangles = np.concatenate([np.stack([k(i, j), k(i + 1, j), k(i + 1, j + 1)], 1),
                                np.stack([k(i, j), k(i + 1, j + 1), k(i, j + 1)], 1)])
    return TriangleSurface(points, triangles)


@pytest.mark.slow
def test_a_collapsed_section_is_built_again_on_finer_quads(caplog):
    """At 2 mm the flattened tube's wall overlaps itself; with no spacing given, build tries
    1 mm quads once, says so, and keeps that valid wall (min scaled Jacobian >= 0.2)."""
    import thickwall

    surface = flattened_tube()
    given = thickwall.build(surface, 3.0, 2, spacing=2.0, allow_invalid=True)
    assert not given.report["valid"] or given.report["wall"]["scaled_jacobian"]["min"] < 0.2
    assert given.report["spacing"] == {"mm": 2.0, "given": True}
    with caplog.at_level("WARNING"):
        auto = thickwall.build(surface, 3.0, 2)
    assert "building it again on quads of 1 mm" in caplog.text
    assert auto.report["spacing"]["mm"] == 1.0 and auto.report["spacing"]["refined_from_mm"] == 2.0
    assert auto.report["valid"] and auto.report["wall"]["scaled_jacobian"]["min"] >= 0.2
    assert set(np.unique(auto.wall.mesh.point_data["end"])) == {0, 1, 2}
    # report.json lists every wall built, in order, and which one was kept
    built = auto.report["walls_built"]
    assert built[0]["spacing_mm"] == 2.0 and (built[0]["problems"] or built[0]["min_scaled_jacobian"] < 0.2)
    kept = [w for w in built if w["kept"]]
    assert len(kept) == 1 and kept[0]["spacing_mm"] == 1.0 and kept[0]["method"] == "geometric"
    assert kept[0]["min_scaled_jacobian"] == auto.report["wall"]["scaled_jacobian"]["min"]
    assert kept[0]["cells"] == len(auto.wall.mesh.hexahedra) and not kept[0]["problems"]
    assert all(w["seconds"] > 0 for w in built) and len(built) >= 2


def flattened_capsule_volume(voxel=0.8):
    """A label volume (0.8 mm voxels) of a capsule 96 mm long, round of radius 12 mm at its
    ends and collapsed in the middle to a 32 x 4 mm section (edges of curvature radius
    0.5 mm, a voxel's width after smoothing): (volume, affine)."""
    x = np.arange(-20, 20, voxel) + voxel / 2
    z = np.arange(-8, 88, voxel) + voxel / 2
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    along = np.clip(Z, 12, 68)
    flat = np.exp(-((along - 40) / 12) ** 2)
    inside = (X / (12 + 4 * flat)) ** 2 + (Y / (12 - 10 * flat)) ** 2 + ((Z - along) / 12) ** 2 < 1
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = [x[0], x[0], z[0]]
    return inside.astype(np.uint8), affine


@pytest.mark.slow
def test_a_collapsed_organ_from_a_label_volume_is_remeshed_then_refined(tmp_path, caplog):
    """A label volume's surface takes the remesh path (its B-spline wall inverts at the
    collapsed section's edges: 2 inverted, 34 overlapping cells); at 2 mm its quads are as wide
    as the section is thin and the wall overlaps, so build walls it again on quads of 1 mm,
    valid (report.json ``path`` and ``spacing`` say so)."""
    import nibabel as nib
    import thickwall

    volume, affine = flattened_capsule_volume()
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "collapsed.nii.gz")
    with caplog.at_level("WARNING"):
        built = thickwall.build(tmp_path / "collapsed.nii.gz", 3.0, 2, method="mss")
    assert "building it again on quads of 1 mm" in caplog.text
    assert built.report["path"] == {"used": "remesh"}
    assert built.report["spacing"]["mm"] == 1.0 and built.report["spacing"]["refined_from_mm"] == 2.0
    assert built.report["valid"] and built.report["wall"]["scaled_jacobian"]["min"] >= 0.2
    assert built.report["thickness_vs_target"]["share_within_10pct"] >= 0.9


@pytest.mark.slow
def test_a_collapsed_organ_as_points_is_tried_on_a_reconstructed_surface(caplog, monkeypatch):
    """A cloud of the same capsule whose B-spline wall misses: build reconstructs a surface
    through the points (screened Poisson), walls it on the remesh path and keeps the better.

    Whether the B-spline wall of this capsule misses, and whether the wall on its Poisson
    surface is then valid, depend on the machine's libraries (issue 24: the first wall was
    valid in a fresh venv), so the premise is made explicit (the first, B-spline-path wall is
    reported with an inverted cell) and the test holds the mechanism: the reconstruction is
    tried, recorded, and the wall kept ranks highest of those built."""
    import thickwall
    from thickwall import api
    from thickwall.io.volumes import label_surface
    from thickwall.mesh.sampling import sample_surface
    from thickwall.pipeline.acceptance import rank

    real = api.build_wall
    built_walls = []

    def folded_on_the_spline(stage, *args, **kwargs):
        wall = real(stage, *args, **kwargs)
        if stage.path == "bspline":
            wall.report.update(inverted_cells=wall.report["inverted_cells"] + 1, valid=False)
        built_walls.append((stage, wall))
        return wall

    monkeypatch.setattr(api, "build_wall", folded_on_the_spline)
    points = sample_surface(label_surface(*flattened_capsule_volume()), 20_000, seed=0)
    points = points + np.random.default_rng(1).normal(0.0, 0.1, points.shape)
    with caplog.at_level("WARNING"):
        built = thickwall.build(points, 2.5, 2, spacing=2.0, method="mss", allow_invalid=True)
    assert "a surface reconstructed through the points" in caplog.text
    path = built.report["path"]
    assert path == {"used": "bspline", "tried": ["remesh"]} or \
        (path["used"] == "remesh" and path["surface"] == "screened Poisson" and "inverted" in path["because"])
    assert any(stage.path == "remesh" for stage, _ in built_walls)
    assert rank(built.fit.stage, built.wall) == max(rank(stage, wall) for stage, wall in built_walls)


def test_poisson_surface_of_a_sphere_cloud_is_closed_outward_and_on_the_sphere():
    """Noisy points on a sphere of radius 20 mm with their outward normals: one watertight,
    outward piece within 0.1 mm RMS of the sphere; the same points give the same surface."""
    from thickwall.mesh.topology import boundary_components
    from thickwall.phantoms import enclosed_volume

    rng = np.random.default_rng(3)
    normals = rng.normal(size=(3000, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    points = 20.0 * normals + rng.normal(0.0, 0.1, (3000, 1)) * normals
    surface = poisson_surface(points, normals, depth=6)
    assert boundary_components(surface.triangles, len(surface.points)) == []
    radius = np.linalg.norm(surface.points, axis=1)
    assert np.sqrt(np.mean((radius - 20.0) ** 2)) < 0.1
    assert enclosed_volume(surface) == pytest.approx(4 / 3 * np.pi * 20.0 ** 3, rel=0.02)
    again = poisson_surface(points, normals, depth=6)
    assert np.array_equal(again.points, surface.points) and np.array_equal(again.triangles, surface.triangles)


def _sphere_points(n: int, seed: int, below: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Noisy points on a sphere of radius 20 mm and their outward normals, those under ``z = below``."""
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    normals = normals[normals[:, 2] * 20.0 < below]
    return 20.0 * normals + rng.normal(0.0, 0.1, (len(normals), 1)) * normals, normals



def test_normals_follow_the_points_and_take_their_sheets_sign():
    """Points on a flattened tube (a section 2 mm across: the facing walls within the vote's
    reach but off its tangent plane), guided by the true outward normals with 10 % of them
    flipped and 10 % turned along the tube: all but a few in 10 000 oriented normals on the
    flat sides point outward (its edges, 0.07 mm round, are sharper than any neighbourhood of
    the points)."""
    from thickwall.mesh.cloud import oriented_normals

    rng = np.random.default_rng(7)
    theta, z = rng.uniform(0, 2 * np.pi, 30_000), rng.uniform(0, 80, 30_000)
    a, b = 15.0, 1.0                                   # semi-axes: the facing walls 2 mm apart
    points = np.stack([a * np.cos(theta), b * np.sin(theta), z], 1)
    outward = np.stack([b * np.cos(theta), a * np.sin(theta), np.zeros_like(z)], 1)
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    points += rng.normal(0.0, 0.05, (len(z), 1)) * outward
    guide = outward.copy()
    flipped, along = rng.choice(len(z), 3000, replace=False), rng.choice(len(z), 3000, replace=False)
    guide[flipped] *= -1
    guide[along] = [0.0, 0.0, 1.0] + 0.1 * guide[along]
    oriented = oriented_normals(points, guide, noise=0.05)
    assert np.allclose(np.linalg.norm(oriented, axis=1), 1.0)
    cos = np.einsum("ij,ij->i", oriented, outward)
    flat = np.abs(points[:, 0]) < 0.9 * a
    assert np.mean(cos[flat] > 0) > 0.9995 and np.median(cos) > 0.99 and np.mean(cos > 0) > 0.99

def test_a_block_of_inward_guides_is_outvoted_by_the_whole_sheet():
    """A cup (a sphere of 20 mm cut at z = 10 mm, 0.1 mm noise) whose guide normals point
    inward over a whole region, over a third of its points (as a closed spline lying on the
    cup twice gives them): every neighbourhood there agrees on the wrong sign, but the sheet
    as a whole does not, and nearly every oriented normal points outward."""
    from thickwall.mesh.cloud import oriented_normals

    points, outward = _sphere_points(12_000, 8, below=10.0)
    guide = outward.copy()
    block = points[:, 0] > 5.0
    assert 0.3 < block.mean() < 0.45
    guide[block] *= -1
    oriented = oriented_normals(points, guide, noise=0.1)
    cos = np.einsum("ij,ij->i", oriented, outward)
    assert np.mean(cos > 0) > 0.995 and np.mean(cos[block] > 0) > 0.99


def test_where_the_facing_walls_touch_the_signs_do_not_flip_across():
    """A flattened tube (walls 2 mm apart) whose walls touch over 6 mm of its length (0.06 mm
    apart, within the noise: the sheet's graph steps across there), guided by the true outward
    normals with 5 % of them flipped: a sign passed on along the tree alone flips the whole
    far wall; chosen with the guides, nearly every normal away from the touching stretch points
    outward."""
    from thickwall.mesh.cloud import oriented_normals

    rng = np.random.default_rng(3)
    theta, z = rng.uniform(0, 2 * np.pi, 30_000), rng.uniform(0, 80, 30_000)
    a, b = 15.0, np.where(np.abs(z - 40) < 3, 0.03, 1.0)
    points = np.stack([a * np.cos(theta), b * np.sin(theta), z], 1)
    outward = np.stack([b * np.cos(theta), a * np.sin(theta), np.zeros_like(z)], 1)
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    points += rng.normal(0.0, 0.05, (len(z), 1)) * outward
    guide = outward.copy()
    guide[rng.choice(len(z), 1500, replace=False)] *= -1
    cos = np.einsum("ij,ij->i", oriented_normals(points, guide, noise=0.05), outward)
    away = (np.abs(z - 40) > 6) & (np.abs(points[:, 0]) < 0.9 * a)
    assert np.mean(cos[away] > 0) > 0.999


def test_a_closed_cloud_keeps_its_whole_reconstruction():
    """On a sphere sampled all over no vertex is unsupported: the surface comes back itself."""
    from thickwall.mesh.reconstruct import trim_unsupported

    points, normals = _sphere_points(6000, 4)
    surface = poisson_surface(points, normals, depth=6)
    trimmed, record = trim_unsupported(surface, points)
    assert trimmed is surface
    assert record["regions"] == 0 and record["farthest_mm"] < record["radius_mm"]


def test_the_cap_over_a_cut_cloud_is_trimmed_open_at_the_cut():
    """A sphere cut at z = 10 mm (a cup, rim radius 17.3 mm): the reconstruction closes it with
    a cap up to several mm from every point (or one its box clips open); trimmed, one open rim
    is left just past the cut and every vertex left lies within the support radius of a point."""
    from scipy.spatial import cKDTree

    from thickwall.mesh.reconstruct import trim_unsupported
    from thickwall.mesh.topology import boundary_components

    points, normals = _sphere_points(8000, 5, below=10.0)
    surface = poisson_surface(points, normals, depth=6)
    trimmed, record = trim_unsupported(surface, points)
    assert record["regions"] == 1 and record["farthest_mm"] > 3 * record["radius_mm"]
    loops = boundary_components(trimmed.triangles, len(trimmed.points))
    assert len(loops) == 1
    rim = np.asarray(trimmed.points)[loops[0]]
    assert np.all(np.abs(rim[:, 2] - 10.0) < record["radius_mm"] + 1.0)
    assert np.all(cKDTree(points).query(trimmed.points)[0] <= record["radius_mm"])
    assert len(trimmed.triangles) == len(surface.triangles) - record["triangles"]


def test_a_trimmed_reconstruction_is_decimated_rim_and_all():
    """The cut cup's trimmed reconstruction (edges of the octree's cells) decimated to 2 mm:
    its rim's edges too are collapsed (the remesh would keep them; the quadric's boundary term
    leaves them about half the edge asked), it keeps its one rim, and every vertex stays on
    the reconstruction."""
    from thickwall.mesh.geometry import closest_points
    from thickwall.mesh.reconstruct import decimated, trim_unsupported
    from thickwall.mesh.topology import boundary_components, boundary_edges

    points, normals = _sphere_points(8000, 5, below=10.0)
    trimmed = trim_unsupported(poisson_surface(points, normals, depth=7), points)[0]

    def rim_edge(surface):
        rim = boundary_edges(np.asarray(surface.triangles))
        return float(np.median(np.linalg.norm(surface.points[rim[:, 0]] - surface.points[rim[:, 1]], axis=1)))

    coarse = decimated(trimmed, 2.0)
    assert len(coarse.triangles) < len(trimmed.triangles) / 4
    assert rim_edge(coarse) > 1.3 * rim_edge(trimmed) and rim_edge(coarse) > 0.4 * 2.0
    assert len(boundary_components(coarse.triangles, len(coarse.points))) == 1
    assert closest_points(coarse.points, trimmed.points, trimmed.triangles)[0].max() < 0.3
    assert decimated(coarse, 0.5) is coarse                      # already coarser than asked


def test_a_reconstructions_tiny_handle_is_closed_by_decimating_it_again(caplog):
    """A handle a triangle wide (a reconstruction's tunnel through a fold, which the remesh
    turned into a knot of folded quads and every wall on it into the same inverted cells) is
    closed by the decimation's second pass, free to change the topology: no handle, a closed
    manifold, the sphere's volume; a surface with none is decimated once, as before."""
    from meshes import icosphere, with_tiny_handle
    from thickwall.mesh.geometry import enclosed_volume
    from thickwall.mesh.reconstruct import decimated
    from thickwall.mesh.topology import boundary_edges, handles
    from thickwall.mesh.validate import surface_defects

    v, f = with_tiny_handle(5, 20.0)
    assert handles(f) == 1
    with caplog.at_level("INFO", logger="thickwall.mesh.reconstruct"):
        coarse = decimated(TriangleSurface(v, f), 2.0)
    assert "had 1 handle" in caplog.text and "0 left" in caplog.text
    assert handles(coarse.triangles) == 0 and surface_defects(coarse.triangles, len(coarse.points)).ok
    assert len(boundary_edges(np.asarray(coarse.triangles))) == 0
    assert enclosed_volume(coarse.points, coarse.triangles) == pytest.approx(4 / 3 * np.pi * 20.0 ** 3, rel=0.02)
    caplog.clear()
    with caplog.at_level("INFO", logger="thickwall.mesh.reconstruct"):
        plain = decimated(TriangleSurface(*icosphere(5, 20.0)), 2.0)
    assert "handle" not in caplog.text and handles(plain.triangles) == 0


def test_a_handle_the_second_decimation_cannot_close_is_kept_with_a_warning(caplog):
    """A handle as wide as the organ (a torus: no reconstruction's noise) survives the second
    pass; the first decimation is kept, with a warning that the wall may fold there."""
    from meshes import torus
    from thickwall.mesh.reconstruct import decimated
    from thickwall.mesh.topology import handles

    v, f = torus(96, 36, 10.0, 4.0)
    with caplog.at_level("INFO", logger="thickwall.mesh.reconstruct"):
        coarse = decimated(TriangleSurface(v, f), 1.5)
    assert len(coarse.triangles) < len(f) / 2
    assert handles(coarse.triangles) == 1
    assert "could not be closed" in caplog.text


def test_the_closed_splines_cap_over_a_cut_is_found_and_a_closed_cloud_has_none():
    """fit_stage records where a closed spline fitted to a cloud lies over no point: one region
    on the cut cup (the cut's cap, about the area of the missing cap over the sphere), none on
    the whole sphere's points."""
    from thickwall.mesh import Cloud
    from thickwall.pipeline import fit_stage, prepare

    cup = fit_stage(prepare(Cloud(_sphere_points(8000, 5, below=10.0)[0])), 2.0).report["unsupported"]
    missing = (20.0 - 10.0) / 40.0                 # the spherical cap above z = 10 over the whole sphere
    assert cup["regions"] == 1 and 0.3 * missing < cup["share"] < 1.2 * missing
    whole = fit_stage(prepare(Cloud(_sphere_points(8000, 5)[0])), 2.0).report["unsupported"]
    assert whole["regions"] == 0 and whole["share"] == 0.0


def test_a_smoothed_rim_is_remeshed_to_the_spacing_asked():
    """The cut cup's trimmed and decimated reconstruction: its zigzag rim, smoothed, lets the
    isotropic remesh collapse rim edges to about the triangles asked (it kept them unsmoothed),
    the rim moves by less than a decimated edge, and a closed surface comes back itself."""
    from thickwall.mesh.reconstruct import decimated, smoothed_rims, trim_unsupported
    from thickwall.mesh.topology import boundary_edges
    from thickwall.surface.remesh import isotropic_remesh

    points, normals = _sphere_points(8000, 5, below=10.0)
    coarse = decimated(trim_unsupported(poisson_surface(points, normals, depth=7), points)[0], 1.0)

    def rim_edges(surface):
        rim = boundary_edges(np.asarray(surface.triangles))
        return np.linalg.norm(surface.points[rim[:, 0]] - surface.points[rim[:, 1]], axis=1)

    smooth = smoothed_rims(coarse)
    moved = np.linalg.norm(smooth.points - coarse.points, axis=1)
    on_rim = np.unique(boundary_edges(np.asarray(coarse.triangles)))
    assert moved[on_rim].max() < 1.0 and np.all(moved[np.setdiff1d(np.arange(len(moved)), on_rim)] == 0)
    before, after = rim_edges(isotropic_remesh(coarse, 4.0)), rim_edges(isotropic_remesh(smooth, 4.0))
    assert np.median(after) > 0.7 * 4.0 and np.median(after) > 1.5 * np.median(before)
    from meshes import icosphere
    from thickwall.mesh import TriangleSurface
    sphere = TriangleSurface(*icosphere(2, 10.0))
    assert smoothed_rims(sphere) is sphere


def test_the_lip_past_a_trimmed_cut_is_eroded_back_to_the_points():
    """The cut cup's rim, trimmed at the support radius, is eroded back: no rim vertex is then
    farther than half the support radius from a point (the lip reached the radius itself), the
    rim runs within 1 mm of the cut plane, and the sphere below the cut keeps its triangles."""
    from scipy.spatial import cKDTree

    from thickwall.mesh.reconstruct import RIM_FACTOR, TRIM_FACTOR, trim_unsupported
    from thickwall.mesh.topology import boundary_components

    points, normals = _sphere_points(8000, 5, below=10.0)
    surface = poisson_surface(points, normals, depth=6)
    trimmed, record = trim_unsupported(surface, points)
    assert record["eroded"] > 0
    rim = np.asarray(trimmed.points)[boundary_components(trimmed.triangles, len(trimmed.points))[0]]
    reach = RIM_FACTOR / TRIM_FACTOR * record["radius_mm"]
    assert np.max(cKDTree(points).query(rim)[0]) < 0.5 * record["radius_mm"]
    assert np.all(rim[:, 2] < 10.0 + reach + 1.0) and np.median(rim[:, 2]) > 10.0 - 1.0
    below = np.asarray(surface.points)[:, 2] < 10.0 - 2.0
    kept = cKDTree(np.asarray(trimmed.points)).query(np.asarray(surface.points)[below])[0]
    assert np.all(kept < 1e-9)


def _cut_cup_points():
    from thickwall.phantoms import corpus, sample_cloud

    return np.asarray(sample_cloud(corpus.cup(), 20_000, noise=0.2, outliers=0.0, seed=3).points)


@pytest.mark.slow
def test_a_cloud_of_a_cut_organ_is_walled_open_where_its_points_stop(caplog):
    """A cup (one round end, cut at the other) as 20K noisy points: the closed B-spline squeezes
    the cut, the wall on the reconstructed surface is trimmed open there, valid, with an END
    set on its rim, on quads of the spacing asked."""
    import thickwall

    points = _cut_cup_points()
    with caplog.at_level("INFO"):
        built = thickwall.build(points, 3.0, 2, allow_invalid=True)
    assert built.report["path"]["surface"] == "screened Poisson, trimmed open where the points stop"
    assert "the surface is left open there" in caplog.text
    assert built.report["valid"], built.report["problems"]
    assert built.fit.stage.prepared.topology == "open"
    assert np.any(built.wall.mesh.point_data["end"] > 0)
    # decimated before the remesh, its rim no longer borders the wall with slivers: the first
    # wall, on 2 mm quads, is the one kept (with the octree's rim it took 1 mm quads)
    assert "decimated the reconstruction" in caplog.text
    assert built.fit.stage.spacing == 2.0


def test_a_spline_that_caps_a_cut_is_not_walled_first(caplog, monkeypatch):
    """Where the closed spline fitted to a cut cloud caps the cut, no wall is built on it: the
    remesh path comes first (rank puts a capped wall below any valid wall on target that caps
    nothing), the reconstruction along the spline's normals is skipped (the points stop), and
    report.json says why."""
    import thickwall
    from thickwall import api
    from thickwall.mesh import reconstruct
    from thickwall.pipeline import stages

    real, real_poisson, reconstructions, paths = api.build_wall, reconstruct.poisson_surface, [], []

    def counted(points, normals, *args, **kwargs):
        reconstructions.append(len(points))
        return real_poisson(points, normals, *args, **kwargs)

    def recorded(stage, *args, **kwargs):
        paths.append(stage.path)
        return real(stage, *args, **kwargs)

    monkeypatch.setattr(stages, "poisson_surface", counted)
    monkeypatch.setattr(api, "build_wall", recorded)
    with caplog.at_level("INFO"):
        built = thickwall.build(_cut_cup_points(), 3.0, 2)
    path = built.report["path"]
    assert path["used"] == "remesh" and path["switched_from"] == "bspline" and "caps" in path["because"]
    assert path["surface"] == "screened Poisson, trimmed open where the points stop"
    assert "bspline" not in paths and len(reconstructions) == 1
    assert "reconstructing with normals oriented from the points" in caplog.text
    assert built.report["valid"] and built.fit.stage.prepared.topology == "open"


def test_the_capped_spline_is_walled_last_where_the_remesh_path_has_no_valid_wall(caplog, monkeypatch):
    """Where every wall on the remesh path has a problem (made so here), the wall under the
    spline's cap is built last and kept when it ranks higher."""
    import dataclasses

    import thickwall
    from thickwall import api

    real = api.build_wall

    def invalid_when_remeshed(stage, *args, **kwargs):
        wall = real(stage, *args, **kwargs)
        if stage.path == "remesh":
            wall = dataclasses.replace(wall, report={**wall.report, "inverted_cells": 3, "valid": False})
        return wall

    monkeypatch.setattr(api, "build_wall", invalid_when_remeshed)
    with caplog.at_level("WARNING"):
        built = thickwall.build(_cut_cup_points(), 3.0, 2, method="mss", spacing=2.0, allow_invalid=True)
    assert "building it on the closed spline over the cut as well" in caplog.text
    assert built.report["path"] == {"used": "bspline", "tried": ["remesh"]}
    assert built.fit.stage.path == "bspline" and built.report["wall"]["inverted_cells"] == 0


def test_no_reconstruction_falls_back_to_the_capped_spline(caplog, monkeypatch):
    """Where the points cannot be reconstructed for the remesh path, the capped spline is walled."""
    import thickwall
    from thickwall import api
    from thickwall.errors import GeometryError

    tries = []

    def no_surface(stage):
        tries.append(stage)
        raise GeometryError("no surface through these points")

    monkeypatch.setattr(api, "on_remesh_path", no_surface)
    with caplog.at_level("WARNING"):
        built = thickwall.build(_cut_cup_points(), 3.0, 2, method="mss", spacing=2.0, allow_invalid=True)
    assert "no wall on the remesh path (no surface through these points); building it on the closed spline" \
        in caplog.text
    assert built.fit.stage.path == "bspline"
    assert len(tries) == 1          # the retries do not try the reconstruction again


def test_a_spline_that_takes_no_wall_gives_way_to_the_remesh_path(caplog, monkeypatch):
    """Where no wall can be built on the B-spline surface at all (here made to: its wall raises,
    as a spline squeezed flat over a cloud's cut ends does when its field's grid would be finer
    than any budget), build goes on to the reconstructed surface, and report.json says why."""
    import thickwall
    from thickwall import api
    from thickwall.errors import FieldSizeError

    real = api.build_wall

    def no_wall_on_the_spline(stage, *args, **kwargs):
        if stage.path == "bspline":
            raise FieldSizeError("the wall's distance field would need too many grid nodes")
        return real(stage, *args, **kwargs)

    monkeypatch.setattr(api, "build_wall", no_wall_on_the_spline)
    points, _ = _sphere_points(20_000, 6)
    with caplog.at_level("WARNING"):
        built = thickwall.build(points, 3.0, 2)
    assert "the B-spline surface takes no wall" in caplog.text
    path = built.report["path"]
    assert path["used"] == "remesh" and path["switched_from"] == "bspline" and path["surface"] == "screened Poisson"
    assert "too many grid nodes" in path["because"]
    assert built.report["valid"] and built.fit.stage.path == "remesh"


def test_no_wall_on_either_path_says_so_for_both(monkeypatch):
    """Where the reconstructed surface takes no wall either, the error names both surfaces."""
    import thickwall
    from thickwall import api
    from thickwall.errors import FieldSizeError

    def no_wall(stage, *args, **kwargs):
        raise FieldSizeError(f"no grid on the {stage.path} path")

    monkeypatch.setattr(api, "build_wall", no_wall)
    points, _ = _sphere_points(20_000, 6)
    with pytest.raises(FieldSizeError) as caught:
        thickwall.build(points, 3.0, 2)
    message = str(caught.value)
    assert "no grid on the bspline path" in message and "no grid on the remesh path" in message
    assert "screened Poisson surface of the remesh path" in message

@pytest.mark.slow
def test_a_collapsed_rectum_segmented_at_08_mm_is_valid(tmp_path):
    """The corpus's collapsed rectum (a 4 mm thick section on its middle) as a 0.8 mm label
    volume: the marching-cubes rims there are about 0.2 mm round, and the isotropic remesh
    leaves a triangle folded over one; the quads' own normals fold with it, so the quad
    optimisation judges corners about the input's normals and undoes the fold.  At 2 mm the
    wall is too coarse for the section and build walls it again at 1 mm: valid."""
    import nibabel as nib
    import thickwall
    from thickwall.phantoms import corpus

    volume, affine = corpus.label_volume(corpus.CORPUS["collapsed_rectum"]().truth, 0.8)
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "rectum.nii.gz")
    built = thickwall.build(tmp_path / "rectum.nii.gz", 3.0, 2, method="mss")
    assert built.report["path"]["used"] == "remesh"
    wall = built.report["wall"]
    assert (wall["inverted_cells"], wall["degenerate_cells"], wall["overlapping_cells"]) == (0, 0, 0)
    assert wall["scaled_jacobian"]["min"] >= 0.2
    assert built.report["thickness_vs_target"]["share_within_10pct"] >= 0.9


def test_a_collapsed_section_under_a_voxel_is_walled_by_the_geometric_offset(tmp_path, caplog):
    """The collapsed capsule as a label volume: its lumen (0.6 mm asked) is under a voxel of the
    geometric offset's grid, and the wall misses at 2 mm (and at 1 mm). build then builds it again
    with the gap kept open at two voxels, at the same spacing before any finer quads: the two
    sides of the slit stay apart in the field, the geometric wall is valid (before, the
    mass-spring wall was kept), and no wall on 1 mm quads is built for it."""
    import nibabel as nib
    import thickwall

    volume, affine = flattened_capsule_volume()
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "collapsed.nii.gz")
    with caplog.at_level("WARNING"):
        built = thickwall.build(tmp_path / "collapsed.nii.gz", 3.0, 2)
    assert "building it again with the lumen gap kept open" in caplog.text
    assert "quads of 1 mm" not in caplog.text and built.report["spacing"] == {"mm": 2.0, "given": False}
    wall = built.report["wall"]
    assert built.report["method"]["used"] == "geometric" and built.report["method"]["gap_kept_open"] == "two voxels"
    assert wall["offset"]["gap_mm"] == pytest.approx(2 * wall["offset"]["grid_mm"]) and wall["offset"]["gap_mm"] > 0.6
    assert (wall["inverted_cells"], wall["degenerate_cells"], wall["overlapping_cells"]) == (0, 0, 0)
    assert wall["scaled_jacobian"]["min"] >= 0.2
    assert built.report["thickness_vs_target"]["share_within_10pct"] >= 0.95


def _every_geometric_wall_folded(monkeypatch, calls=None):
    """Make every geometric wall miss: one column's inner end pushed out through the outer
    surface. ``calls``, a list, gets the ``gap`` of each geometric offset built."""
    import dataclasses

    from thickwall.pipeline import walls

    real = walls.offset_geometric

    def folded(*args, **kwargs):
        result = real(*args, **kwargs)
        if calls is not None:
            calls.append(kwargs.get("gap"))
        columns = result.columns.copy()
        k = columns.shape[1] // 2
        columns[1:, k] = columns[0, k] + (columns[0, k] - columns[-1, k]) * np.linspace(0.5, 1, columns.shape[0] - 1)[:, None]
        return dataclasses.replace(result, columns=columns, inner=result.inner.with_points(columns[-1], result.inner.normals))

    monkeypatch.setattr(walls, "offset_geometric", folded)


def test_a_geometric_wall_that_misses_gives_way_to_the_mass_spring_wall(tmp_path, caplog, monkeypatch):
    """Where the geometric wall misses at every retry (here made to: one column's inner end pushed
    out through the outer surface), build builds the mass-spring wall with the same retries and
    keeps it, valid, and report.json ``method`` says so. Its retries are built on the outer
    surfaces already remeshed (each spacing remeshed once in the build)."""
    import nibabel as nib
    import thickwall
    from thickwall import api

    _every_geometric_wall_folded(monkeypatch)
    remeshed = []
    real = api.fit_stage

    def counted(prepared, spacing, *args, **kwargs):
        remeshed.append(spacing)
        return real(prepared, spacing, *args, **kwargs)

    monkeypatch.setattr(api, "fit_stage", counted)
    volume, affine = flattened_capsule_volume()
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "collapsed.nii.gz")
    with caplog.at_level("INFO"):
        built = thickwall.build(tmp_path / "collapsed.nii.gz", 3.0, 2)
    assert "building the mass-spring (mss) wall instead" in caplog.text
    assert sorted(remeshed) == [1.0, 2.0] and "as built before" in caplog.text
    method = built.report["method"]
    assert method["used"] == "mss" and method["switched_from"] == "geometric" and method["because"]
    assert built.report["wall"]["method"] == "mss"
    assert built.report["valid"] and built.report["wall"]["scaled_jacobian"]["min"] >= 0.2


def test_the_gap_retry_is_skipped_where_the_gap_asked_is_already_two_voxels(tmp_path, caplog, monkeypatch):
    """Keeping the gap open at two voxels changes nothing where the gap asked is wider: that retry
    would build the same wall again (the shared real rectum at 1 mm spent 15 minutes on it), so
    build says so and goes on to the mass-spring wall."""
    import nibabel as nib
    import thickwall

    opened = []
    _every_geometric_wall_folded(monkeypatch, opened)
    volume, affine = flattened_capsule_volume()
    nib.save(nib.Nifti1Image(volume, affine), tmp_path / "collapsed.nii.gz")
    with caplog.at_level("WARNING"):
        built = thickwall.build(tmp_path / "collapsed.nii.gz", 3.0, 2, gap=2.5, allow_invalid=True)
    assert "it would be the same wall" in caplog.text
    assert len(opened) == 2          # the geometric walls at 2 and 1 mm only: none again with the gap "kept open"
    assert built.report["method"]["used"] == "mss"
