"""Starting parameters: the graph of the cloud, its erroneous nodes, and what the fit makes of them."""

from __future__ import annotations

import numpy as np
import pytest

from thickwall import phantoms
from thickwall.mesh import Cloud
from thickwall.surface.parameterise import _off_surface, graph_nodes, parameterise
from thickwall.pipeline import fit_stage, prepare
from thickwall.mesh.validate import surface_defects


def _clouds(name, n, noise, outliers):
    """The cloud and which of its points are the erroneous ones."""
    phantom = getattr(phantoms, name)()
    clean = phantoms.sample_cloud(phantom, n, noise=noise, outliers=0.0, seed=0).points
    cloud = phantoms.sample_cloud(phantom, n, noise=noise, outliers=outliers, seed=0).points
    return np.asarray(cloud), np.any(np.asarray(cloud) != np.asarray(clean), axis=1)


@pytest.mark.parametrize("name", ["rectum", "bladder"])
def test_erroneous_nodes_are_found(name):
    points, erroneous = _clouds(name, 20_000, 0.3, 0.01)
    nodes, owner, counts = graph_nodes(points)
    only_erroneous = np.bincount(owner, ~erroneous, len(nodes)) == 0
    flagged = _off_surface(nodes, counts) | (counts < 0.2 * np.median(counts))
    assert only_erroneous.sum() > 50
    assert np.mean(flagged[only_erroneous]) > 0.95
    assert np.mean(_off_surface(nodes, counts)[~only_erroneous]) < 0.03      # few surface nodes lost


def test_sharp_rim_is_not_erroneous():
    """The noise-free thin ellipsoid's rim (radius of curvature 0.8 mm at its tips) stays in the graph.

    Judged off the plane of their neighbours by the median offset alone, 15 % of the nodes, nearly
    all on the rim, were dropped and the geodesic level sets ran across the rim.
    """
    points, _ = _clouds("thin_ellipsoid", 40_000, 0.0, 0.0)
    nodes, _, counts = graph_nodes(points)
    off = _off_surface(nodes, counts)
    assert np.mean(off) < 0.05
    v = parameterise(points).uv[:, 1]
    # v runs from one tip of the long axis to the other: level sets are sections across x
    x = points[:, 0] * np.sign(np.corrcoef(v, points[:, 0])[0, 1])
    assert abs(np.corrcoef(v, x)[0, 1]) > 0.97


@pytest.mark.parametrize("n_points", [8_000, 40_000])
def test_thin_ellipsoid_fit_does_not_fold(n_points):
    points, _ = _clouds("thin_ellipsoid", n_points, 0.0, 0.0)
    stage = fit_stage(prepare(Cloud(points)))
    outer = stage.outer
    assert len(surface_defects(outer.triangles(), len(outer.points)).misoriented_edges) == 0
    axes = np.array([15.0, 10.0, 3.5])
    true_normals = outer.points / axes**2
    true_normals /= np.linalg.norm(true_normals, axis=1)[:, None]
    assert np.einsum("ij,ij->i", true_normals, outer.normals).min() > 0.9
    assert stage.fit.report["data_to_surface_inliers"]["max"] < 0.1
