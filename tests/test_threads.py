"""Kernels cut into slices on threads give the bits of one call (thickwall.mesh.threads)."""

import numpy as np
import pytest

from thickwall.mesh import geometry, threads
from thickwall.wall import quality


def test_slices_cover_the_range_in_order_and_are_no_shorter_than_asked():
    for n in (0, 1, 5, 63, 64, 127, 128, 1000, 1001):
        for minimum in (1, 7, 64):
            for count in (1, 2, 3, 8):
                parts = threads.slices(n, minimum, count)
                assert len(parts) <= count
                assert parts[0].start == 0 and parts[-1].stop == n
                assert all(a.stop == b.start for a, b in zip(parts[:-1], parts[1:]))
                if len(parts) > 1:
                    assert min(s.stop - s.start for s in parts) >= minimum


def test_the_thread_count_follows_the_variables_a_batch_sets(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    cores = threads.thread_count()
    assert cores >= 1
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert threads.thread_count() == 1
    monkeypatch.setenv("NUMBA_NUM_THREADS", "x")       # not a count: the next variable decides
    assert threads.thread_count() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", str(10 * cores))
    assert threads.thread_count() == cores             # never more than the usable cores


def test_a_slice_that_fails_raises_after_every_slice_has_run():
    ran = []

    def work(s):
        ran.append(s.start)
        if s.start == 0:
            raise ValueError("first slice")
        return s.start

    with pytest.raises(ValueError, match="first slice"):
        threads.run_sliced(work, 40, 10, threads=4)
    assert sorted(ran) == [0, 10, 20, 30]
    assert threads.run_sliced(lambda s: s.stop - s.start, 40, 10, threads=4) == [10, 10, 10, 10]


@pytest.fixture
def many_slices(monkeypatch):
    """Every kernel call cut into as many slices as there are items allow, on four threads."""
    monkeypatch.setattr(threads, "thread_count", lambda: 4)
    monkeypatch.setattr(geometry, "CLOSEST_SLICE", 1)
    monkeypatch.setattr(geometry, "PAIRS_SLICE", 1)
    monkeypatch.setattr(quality, "SJ_SLICE", 1)


def _one_call(monkeypatch):
    monkeypatch.setattr(threads, "thread_count", lambda: 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_sliced_kernels_give_the_bits_of_one_call(seed, monkeypatch, many_slices):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(400, 3))
    t = rng.integers(0, 400, (700, 3))
    q = rng.normal(size=(333, 3)) * 1.5
    points = rng.normal(size=(500, 3))
    hexes = rng.integers(0, 500, (257, 8))
    weights = rng.random((257, 8)) * (rng.random((257, 8)) < 0.4)
    owner = rng.integers(0, 30, 257)
    shifts = rng.normal(size=(5, 30, 3)) * 0.05
    centres, radii = rng.uniform(0, 5, (301, 3)), rng.uniform(0.05, 0.5, 301)
    others, other_radii = rng.uniform(0, 5, (77, 3)), rng.uniform(0.05, 0.5, 77)

    def everything():
        return (*geometry._closest(q, v, t), quality.scaled_jacobians(points, hexes),
                quality.trial_jacobians(points, hexes, weights, owner, shifts),
                geometry._overlap_pairs(centres, radii), geometry._overlap_pairs(centres, radii, others, other_radii))

    sliced = everything()
    _one_call(monkeypatch)
    whole = everything()
    for a, b in zip(sliced, whole):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_a_forked_process_gets_threads_of_its_own():
    """The pool's threads do not survive a fork: a child that reused it would wait forever."""
    import multiprocessing

    assert threads.run_sliced(lambda s: s.start, 20, 5, threads=2) == [0, 10]     # the parent's pool exists
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as pool:
        result = pool.apply_async(threads.run_sliced, (_starts, 20, 5, 2))
        assert result.get(timeout=60) == [0, 10]


def _starts(s):
    return s.start
