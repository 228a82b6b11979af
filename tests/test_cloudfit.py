"""The B-spline path on the hard-shape corpus: a net too coarse for the shape is refined.

Ring folds of curvature radius 2 mm (``haustral_tube``) under the data-driven control
spacing leave residuals whose patch means stand far above the noise; the fit then
refines its net, and lands closer to the truth than the first net does.
"""

import numpy as np
import pytest

from thickwall.mesh.geometry import closest_points
from thickwall.phantoms import sample_cloud
from thickwall.phantoms.corpus import haustral_tube
from thickwall.surface.fit import STRUCTURED_RESIDUALS, fit_surface, structured_residuals
from thickwall.surface.sample import sample_quads

N_POINTS = 20_000


def _truth_rms(result, phantom):
    samples = sample_quads(result.surface, 1.0).points
    distances = closest_points(samples, phantom.truth.points, phantom.truth.triangles)[0]
    return float(np.sqrt(np.mean(distances**2)))


@pytest.fixture(scope="module")
def folds():
    phantom = haustral_tube()
    points = sample_cloud(phantom, N_POINTS, noise=0.3, outliers=0.01, seed=1).points
    return phantom, points, fit_surface(points)


def test_folds_refine_the_net(folds):
    phantom, points, result = folds
    steps = result.report["refinements"]
    assert steps, "the 2 mm folds should leave structured residuals on the first net"
    assert steps[0]["chi2"] > STRUCTURED_RESIDUALS
    first = np.prod(steps[0]["control_net"])
    assert np.prod(result.report["control_net"]) > first
    assert np.prod(result.report["control_net"]) * 8 <= N_POINTS
    # The refined fit is closer to the truth than a fit on the first net alone.
    coarse = fit_surface(points, control_spacing=steps[0]["control_spacing_mm"])
    assert coarse.report["refinements"] == []
    assert _truth_rms(result, phantom) < 0.8 * _truth_rms(coarse, phantom)
    assert result.report["patch_chi2"] < steps[0]["chi2"]


def test_noise_alone_is_not_structured():
    rng = np.random.default_rng(0)
    n_u, n_v = 20, 23
    uv = rng.random((20_000, 2))
    residuals = rng.normal(0.0, 0.3, len(uv))
    assert structured_residuals(uv, residuals, np.ones(len(uv)), n_u, n_v) == pytest.approx(1.0, abs=0.15)
    # A bump of 0.3 mm over a tenth of the parameter domain is structure.
    bump = residuals + 0.3 * (uv[:, 1] < 0.1)
    assert structured_residuals(uv, bump, np.ones(len(uv)), n_u, n_v) > 2 * STRUCTURED_RESIDUALS
