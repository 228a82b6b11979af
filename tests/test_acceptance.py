"""The rules a built wall is judged by: refused, worth building again on finer quads, the better of two."""

from __future__ import annotations

from types import SimpleNamespace

from thickwall.pipeline.acceptance import rank, refine_reason, wall_problems


def wall_report(inverted=0, overlapping=0, worst=0.4, share=0.97):
    return {"inverted_cells": inverted, "degenerate_cells": 0, "overlapping_cells": overlapping,
            "valid": inverted == overlapping == 0, "scaled_jacobian": {"min": worst},
            "thickness_vs_target": {"share_within_10pct": share}}


def fitted(rms=0.1, p99=0.4):
    return {"data_to_surface_inliers": {"rms": rms, "p99": p99}}


def test_a_good_wall_has_no_problem_and_no_reason_to_refine():
    assert wall_problems(wall_report()) == [] and refine_reason(wall_report(), fitted()) == ""


def test_each_reason_to_refine_is_named():
    assert "4 overlapping cells" in refine_reason(wall_report(overlapping=4), fitted())
    assert "scaled Jacobian of 0.12" in refine_reason(wall_report(worst=0.12), fitted())
    assert "too thin" in refine_reason(wall_report(share=0.8), fitted())
    assert "0.31 mm RMS, 1.72 mm" in refine_reason(wall_report(), fitted(0.31, 1.72))
    assert "1.60 mm at the 99th" in refine_reason(wall_report(), fitted(0.2, 1.6))
    # A fit report without the remesh path's distances (the B-spline path) is no reason.
    assert refine_reason(wall_report(), {}) == ""


def test_walls_rank_validity_first_then_the_criteria_then_the_worst_cell():
    def ranked(report, stage=None):
        return rank(SimpleNamespace(report=stage or fitted()), SimpleNamespace(report=report))
    assert ranked(wall_report(worst=0.21)) > ranked(wall_report(overlapping=1, worst=0.5))
    assert ranked(wall_report(worst=0.21, share=0.95)) > ranked(wall_report(worst=0.6, share=0.85))
    assert ranked(wall_report(worst=0.21)) > ranked(wall_report(worst=0.19))
    assert ranked(wall_report(worst=0.25)) > ranked(wall_report(worst=0.4), fitted(0.35, 1.0))
    assert ranked(wall_report(worst=0.3)) > ranked(wall_report(worst=0.25))
