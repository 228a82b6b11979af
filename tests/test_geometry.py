"""Tests of thickwall.geometry (closest points, signed distances, normals) against brute force and analytic results."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thickwall.mesh import geometry as g
from thickwall.mesh import intersect
from thickwall.errors import GeometryError, InputError

from meshes import (
    icosphere, orient_outward, grid, box, bumpy_sphere, merge, brute_distance, winding_numbers,
    random_rotation,
)

RNG = np.random.default_rng(12345)


# ------------------------------------------------------------------ closest points


def special_queries(v, f, rng, scale):
    e = v[f[:, 0]] * 0.3 + v[f[:, 1]] * 0.7
    picks = rng.integers(0, len(f), 60)
    verts = v[rng.integers(0, len(v), 60)]
    return np.concatenate([
        rng.normal(size=(100, 3)) * scale,                       # around
        verts, verts + rng.normal(size=verts.shape) * 1e-7,      # on and near vertices
        e[picks], e[picks] + rng.normal(size=(60, 3)) * 1e-4,    # on and near edges
        v[f].mean(axis=1)[picks] + rng.normal(size=(60, 3)) * 1e-3,
        rng.normal(size=(20, 3)) * 100 * scale,                  # far away
    ])


@pytest.mark.parametrize("mesh", [icosphere(2), box(2), grid(7), bumpy_sphere(2)],
                         ids=["sphere", "box", "grid", "bumpy"])
def test_closest_points_matches_brute_force(mesh):
    v, f = mesh
    q = special_queries(v, f, RNG, 1.5)
    d, x, tri = g.closest_points(q, v, f)
    np.testing.assert_allclose(d, brute_distance(q, v, f), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q - x, axis=1), d, atol=1e-12)
    # the returned point lies on the returned triangle
    np.testing.assert_allclose([brute_distance(x[i:i + 1], v, f[tri[i]:tri[i] + 1])[0] for i in range(0, len(q), 7)],
                               0, atol=1e-9)


def test_closest_points_uneven_triangles():
    """A few huge triangles among small ones (several radius classes)."""
    v, f = merge(grid(15), (np.array([[-50, -50, 3], [60, -40, 3], [0, 70, 3.5]]), np.array([[0, 1, 2]])))
    q = special_queries(v, f, RNG, 5.0)
    np.testing.assert_allclose(g.closest_points(q, v, f)[0], brute_distance(q, v, f), atol=1e-9)


def test_closest_points_degenerate_triangles():
    """Collinear and collapsed triangles are handled as segments and points."""
    v, f = grid(6)
    extra = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.5, 0.5, 2.0]])
    v2, f2 = np.concatenate([v, extra]), np.concatenate([f, len(v) + np.array([[0, 2, 1], [3, 3, 3]])])
    q = np.concatenate([RNG.normal(size=(300, 3)) * 2, extra + 1e-3, [[1.5, 0.3, 1.2], [0.5, 0.5, 2.5]]])
    seg = np.linalg.norm(q - np.c_[np.clip(q[:, 0], 0, 2), np.zeros(len(q)), np.ones(len(q))], axis=1)
    expected = np.minimum.reduce([brute_distance(q, v, f), seg, np.linalg.norm(q - extra[3], axis=1)])
    d, x, tri = g.closest_points(q, v2, f2)
    np.testing.assert_allclose(d, expected, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q - x, axis=1), d, atol=1e-12)


def test_distance_to_fine_sphere():
    v, f = icosphere(5, radius=10.0)
    sag = 10.0 - np.linalg.norm(v[f].mean(axis=1), axis=1).min()  # deepest face below the sphere
    dirs = RNG.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    r = RNG.uniform(1.0, 30.0, len(dirs))
    d, x, _ = g.closest_points(dirs * r[:, None], v, f)
    assert np.all(np.abs(d - np.abs(r - 10.0)) <= sag + 1e-9)
    assert np.all(np.abs(np.linalg.norm(x, axis=1) - 10.0) <= sag + 1e-9)
    np.testing.assert_allclose(g.closest_points(np.zeros((1, 3)), v, f)[0], 10.0 - sag, rtol=1e-3)


def test_queries_a_wall_deep_are_exact_and_a_finder_answers_alike_each_time():
    # A fine bumpy sphere (5120 triangles of edge 0.6 mm, radius 4.4 to 10) and queries 1 to 8 mm
    # from its centre, mostly several triangles deep as the geometric offset's inner nodes are:
    # the k-nearest rounds cannot decide these, which go straight to the ball search (and its
    # radius classes' trees).
    v, f = bumpy_sphere(4)
    v = v * (10.0 / np.linalg.norm(v, axis=1).max())
    dirs = RNG.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    q = dirs * RNG.uniform(1.0, 8.0, len(dirs))[:, None]
    expected = brute_distance(q, v, f)
    np.testing.assert_allclose(g.closest_points(q, v, f)[0], expected, rtol=0, atol=1e-9)
    find = g.closest_point_finder(v, f, weights=True)
    first = find(q)
    again = find(q[::-1])
    np.testing.assert_allclose(first[0], expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(again[0][::-1], first[0], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ signed distances


def box_sdf(p):
    e = np.abs(p) - 1.0
    return np.linalg.norm(np.maximum(e, 0), axis=1) + np.minimum(e.max(axis=1), 0)


@pytest.mark.parametrize("n", [1, 3])
def test_signed_distance_box(n):
    v, f = box(n)
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T.astype(float)
    edge_mid = np.concatenate([np.insert(np.array([[s, t] for s in (-1, 1) for t in (-1, 1)], float), k, 0.3, axis=1)
                               for k in range(3)])
    q = [RNG.uniform(-2, 2, size=(500, 3))]
    for delta in (1e-7, 1e-4, 0.05):
        for base in (corners, edge_mid):
            q += [base * (1 + delta), base * (1 - delta),                     # along the bisector
                  base + delta * RNG.normal(size=base.shape),                 # all around
                  base + delta * np.sign(base) * [1, 2, 3]]                   # skewed, outside
    q = np.concatenate(q)
    q = q[np.abs(box_sdf(q)) > 1e-12]
    sd = g.signed_distances(q, v, f)
    np.testing.assert_allclose(sd, box_sdf(q), atol=1e-12)
    assert np.all(np.sign(sd) == np.sign(box_sdf(q)))


def test_signed_distance_needle_tip_and_knife_edges():
    """A thin pyramid: near its tip a single face normal gives the wrong sign, the vertex
    pseudo-normal does not; its base has a sharp (20 degree) corner."""
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [np.cos(0.35), np.sin(0.35), 0.0]]) * 0.2
    v = np.concatenate([base - base.mean(axis=0), [[0.0, 0.0, 1.0]]])
    v, f = orient_outward(v, np.array([[0, 1, 2], [0, 1, 3], [1, 2, 3], [2, 0, 3]]), v.mean(axis=0))
    phi = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.c_[np.cos(phi), np.sin(phi), np.full_like(phi, 0.3)]
    q = np.concatenate([v[3] + 1e-3 * ring, v[3] + 1e-7 * ring,              # tip region, outside
                        v[3:] - [0, 0, 1e-3],                                 # just inside the tip
                        v[0] + 1e-4 * ring * [1, 1, -1], v[:1] + [0, 0, 1e-4],   # knife corner
                        v[:1] + 1e-3 * (v.mean(axis=0) - v[0])])              # inside it
    sd = g.signed_distances(q, v, f)
    np.testing.assert_allclose(np.abs(sd), brute_distance(q, v, f), atol=1e-12)
    inside = winding_numbers(q, v, f) > 0.5
    assert np.array_equal(sd < 0, inside) and inside.sum() == 2


def test_signed_distance_nonconvex_matches_winding_number():
    v, f = bumpy_sphere(3)
    q = np.concatenate([RNG.uniform(-1.6, 1.6, size=(1500, 3)), special_queries(v, f, RNG, 1.0)])
    sd = g.signed_distances(q, v, f)
    keep = np.abs(sd) > 1e-6
    inside = winding_numbers(q[keep], v, f) > 0.5
    assert np.array_equal(sd[keep] < 0, inside)
    np.testing.assert_allclose(np.abs(sd), g.closest_points(q, v, f)[0], atol=0)


def test_normals_and_areas():
    v, f = icosphere(4, 2.0)
    n = g.triangle_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", n, v[f].mean(axis=1)) > 0)
    assert abs(g.triangle_areas(v, f).sum() - 4 * np.pi * 4) < 0.01 * 4 * np.pi * 4
    vn = g.vertex_normals(v, f)
    assert np.all(np.einsum("ij,ij->i", vn, v / 2.0) > 0.999)
    vb, fb = box(2)
    np.testing.assert_allclose(g.triangle_areas(vb, fb).sum(), 24.0)
    corner = np.flatnonzero(np.all(np.abs(vb) == 1, axis=1))
    np.testing.assert_allclose(g.vertex_normals(vb, fb)[corner], np.sign(vb[corner]) / 3**0.5, atol=1e-12)
    # degenerate triangle: zero normal, zero area
    vd = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    assert np.all(g.triangle_normals(vd, [[0, 1, 2]]) == 0) and g.triangle_areas(vd, [[0, 1, 2]])[0] == 0


def test_input_errors():
    v, f = icosphere(1)
    with pytest.raises(InputError):
        g.closest_points(np.zeros((3, 2)), v, f)
    with pytest.raises(InputError):
        g.closest_points(np.zeros((3, 3)), v, f + len(v))
    with pytest.raises(InputError):
        g.closest_points(np.full((1, 3), np.nan), v, f)
    with pytest.raises(InputError):
        intersect.ray_hits(np.zeros((2, 3)), np.zeros((2, 3)), v, f, 1.0)
    with pytest.raises(InputError):
        g.triangle_normals(v, f.astype(float))
    with pytest.raises(GeometryError):
        g.closest_points(np.zeros((1, 3)), v, np.empty((0, 3), int))
    assert g.closest_points(np.empty((0, 3)), v, f)[0].shape == (0,)
    assert intersect.self_intersections(v, np.empty((0, 3), int)).shape == (0, 2)


# --------------------------------------------------------------------- properties

MESH = bumpy_sphere(2)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shift=st.floats(-1e3, 1e3), spread=st.floats(0.01, 10.0))
def test_closest_points_rigid_motion_invariant(seed, shift, spread):
    rng = np.random.default_rng(seed)
    v, f = MESH
    q = rng.normal(size=(50, 3)) * spread
    rot, move = random_rotation(rng), shift * rng.normal(size=3)
    d, x, _ = g.closest_points(q, v, f)
    d2, x2, _ = g.closest_points(q @ rot.T + move, v @ rot.T + move, f)
    np.testing.assert_allclose(d2, d, atol=1e-9 * (1 + abs(shift)))
    np.testing.assert_allclose(x2, x @ rot.T + move, atol=1e-7 * (1 + abs(shift)))
    # never farther than the nearest vertex
    assert np.all(d <= np.linalg.norm(q[:, None] - v[None], axis=2).min(axis=1) + 1e-12)


# ------------------------------------------------------------- the compiled kernel


def _segment_distance(p, a, b):
    e = b - a
    s = np.clip(np.dot(p - a, e) / np.dot(e, e), 0, 1) if np.dot(e, e) > 0 else 0.0
    return np.linalg.norm(p - a - s * e)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["general", "needle", "collinear", "point", "edge"]),
       scale=st.floats(1e-3, 1e3))
def test_kernel_closest_on_triangle_matches_brute_force(seed, kind, scale):
    """Weights form a point of the triangle (>= 0, sum 1) at the brute-force distance,
    for sound triangles and for the degenerate ones (segments, points) the kernel takes
    by its edges."""
    from thickwall.mesh.kernels import closest_on_triangle

    rng = np.random.default_rng(seed)
    a, b, c = rng.normal(size=(3, 3)) * scale
    if kind == "needle":
        c = a + (b - a) * 0.5 + rng.normal(size=3) * scale * 1e-7
    elif kind == "collinear":
        c = a + (b - a) * rng.uniform(-1, 2)
    elif kind == "point":
        b = c = a.copy()
    elif kind == "edge":
        c = b.copy()
    tri = np.array([a, b, c])
    for p in np.concatenate([rng.normal(size=(20, 3)) * scale, tri + rng.normal(size=(3, 3)) * scale * 1e-6]):
        w = np.array(closest_on_triangle(p, a, b, c))
        assert np.all(w >= -1e-12) and abs(w.sum() - 1) < 1e-9
        d = np.linalg.norm(w @ tri - p)
        edges = min(_segment_distance(p, tri[i], tri[j]) for i, j in ((0, 1), (1, 2), (2, 0)))
        assert d <= edges + 1e-12 * scale                     # never worse than the triangle's edges
        if kind == "general":
            assert abs(d - brute_distance(p[None], tri, np.array([[0, 1, 2]]))[0]) <= 1e-9 * scale
        else:                                                 # within the sliver's height of them
            height = np.linalg.norm(np.cross(b - a, c - a)) / max(np.linalg.norm(tri - np.roll(tri, 1, 0), axis=1).max(), 1e-300)
            assert d >= edges - height - 1e-9 * scale


def test_kernel_keeps_the_first_of_equally_near_triangles_and_prunes_exactly():
    """best_triangles replaces a query's best only when strictly nearer; pruning by the
    bounding disk gives the same answer as testing every pair."""
    from thickwall.mesh.kernels import best_triangles

    v, f = bumpy_sphere(2)
    q = RNG.normal(size=(80, 3)) * 1.5
    cent, rad, normals = g._prepare_closest(v, f)[:3]
    rows, cand = np.repeat(np.arange(len(q)), len(f)), np.tile(np.arange(len(f)), len(q))
    out = []
    for prune in (False, True):
        dist, tri, w = np.full(len(q), np.inf), np.zeros(len(q), np.int64), np.zeros((len(q), 3))
        best_triangles(q, v, f, rows, cand, cent, rad, normals, prune, dist, tri, w)
        out.append((dist, tri))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    np.testing.assert_allclose(out[0][0], brute_distance(q, v, f), atol=1e-9)
    # two copies of one triangle: the first listed is kept
    v2, f2 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2], [0, 1, 2]])
    cent, rad, normals = g._prepare_closest(v2, f2)[:3]
    dist, tri, w = np.full(1, np.inf), np.zeros(1, np.int64), np.zeros((1, 3))
    best_triangles(np.array([[0.2, 0.2, 1.0]]), v2, f2, np.array([0, 0]), np.array([1, 0]), cent, rad, normals,
                   False, dist, tri, w)
    assert tri[0] == 1 and abs(dist[0] - 1.0) < 1e-12


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), level=st.integers(0, 2), k=st.integers(1, 5), spread=st.floats(0.0, 3.0))
def test_star_best_is_best_triangles_over_the_expanded_stars(seed, level, k, spread):
    """star_best against best_triangles given the pairs its loops stand for (each query's k
    nearest vertices' triangles, in order, pruned): the same distance, triangle and weights
    to the last bit, ties kept by the first tested as there."""
    from thickwall.mesh.kernels import best_triangles, star_best

    rng = np.random.default_rng(seed)
    v, f = bumpy_sphere(level)
    q = rng.normal(size=(50, 3)) * spread
    owner = np.argsort(f.ravel(), kind="stable") // 3
    start = np.searchsorted(np.sort(f.ravel()), np.arange(len(v) + 1))
    near = rng.integers(0, len(v), size=(len(q), k))
    idx = rng.permutation(len(q))[:40]
    cent, rad, normals = g._prepare_closest(v, f)[:3]
    got = np.full(len(q), np.inf), np.zeros(len(q), np.int64), np.zeros((len(q), 3))
    star_best(q, v, f, idx, near[idx], start, owner, cent, rad, normals, *got)
    rows = [r for r in idx for u in near[r] for _ in range(start[u + 1] - start[u])]
    cand = [c for r in idx for u in near[r] for c in owner[start[u]:start[u + 1]]]
    want = np.full(len(q), np.inf), np.zeros(len(q), np.int64), np.zeros((len(q), 3))
    best_triangles(q, v, f, np.array(rows, np.int64), np.array(cand, np.int64), cent, rad, normals, True, *want)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("m", [1, 5, 8, 9, 12, 13, 47, 48, 49, 200])
def test_closest_points_whatever_the_triangle_count(m):
    """Meshes of one leaf of the hierarchy (8 triangles), just over it, and deeper."""
    rng = np.random.default_rng(m)
    v = rng.normal(size=(3 * m, 3))
    f = np.arange(3 * m).reshape(m, 3)
    q = rng.normal(size=(60, 3)) * 2
    np.testing.assert_allclose(g.closest_points(q, v, f)[0], brute_distance(q, v, f), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 300), spread=st.floats(0.01, 100.0),
       far=st.floats(0.0, 50.0))
def test_the_hierarchy_finds_what_every_pair_finds(seed, m, spread, far):
    """The hierarchy's descent against a test of every (query, triangle) pair: triangle soups
    of any size, some triangles collapsed to segments or points, queries on, near and far
    from them: the same distance to the last bit, and the triangle it names is that near."""
    from thickwall.mesh.kernels import best_triangles

    rng = np.random.default_rng(seed)
    v = rng.normal(size=(3 * m, 3)) * spread
    f = np.arange(3 * m).reshape(m, 3)
    collapsed = rng.random(m) < 0.1
    v[f[collapsed, 1]] = v[f[collapsed, 0]]
    q = np.concatenate([v[rng.integers(0, len(v), 10)], rng.normal(size=(40, 3)) * spread * (1 + far)])
    d, x, tri = g.closest_points(q, v, f)
    cent, rad, normals = g._prepare_closest(v, f)[:3]
    rows, cand = np.repeat(np.arange(len(q)), m), np.tile(np.arange(m), len(q))
    dist, best, w = np.full(len(q), np.inf), np.zeros(len(q), np.int64), np.zeros((len(q), 3))
    best_triangles(q, v, f, rows, cand, cent, rad, normals, False, dist, best, w)
    np.testing.assert_allclose(d, dist, rtol=1e-12, atol=0)
    own, named, w = np.full(len(q), np.inf), np.zeros(len(q), np.int64), np.zeros((len(q), 3))
    best_triangles(q, v, f, np.arange(len(q)), tri, cent, rad, normals, False, own, named, w)
    np.testing.assert_array_equal(own, dist)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 400), k=st.integers(0, 300),
       big=st.floats(0.0, 0.2))
def test_sphere_pairs_are_every_overlapping_pair(seed, n, k, big):
    """The hierarchy's sphere pairs against every pair: spheres of mixed sizes (a share
    ``big`` of them ten times larger), within one set (i < j) and between two (k = 0: an
    empty second set), some of them coincident."""
    rng = np.random.default_rng(seed)
    ca, ra = rng.uniform(0, 10, (n, 3)), rng.uniform(0.01, 0.6, n) * np.where(rng.random(n) < big, 10, 1)
    ca[rng.random(n) < 0.05] = ca[0]
    cb, rb = rng.uniform(0, 10, (k, 3)), rng.uniform(0.01, 0.6, k)

    def brute(c1, r1, c2, r2, same):
        d = np.linalg.norm(c1[:, None] - c2[None], axis=2)
        hit = d <= r1[:, None] + r2[None]
        if same:
            hit &= np.triu(np.ones_like(hit), 1).astype(bool)
        return {tuple(x) for x in np.argwhere(hit)}

    assert {tuple(x) for x in g._overlap_pairs(ca, ra)} == brute(ca, ra, ca, ra, True)
    assert {tuple(x) for x in g._overlap_pairs(ca, ra, cb, rb)} == brute(ca, ra, cb, rb, False)


def test_a_surfaces_hierarchy_is_built_once_and_only_for_arrays_that_cannot_change(monkeypatch):
    """Rays and closest points on a TriangleSurface's (read-only, owned) arrays share one
    hierarchy; writeable arrays, or a read-only view of writeable ones, get a fresh one each
    time, so an edit between two calls is always seen."""
    from thickwall.mesh import TriangleSurface

    built = []
    real = g.build_bvh

    def counting(v, t):
        built.append(len(t))
        return real(v, t)

    monkeypatch.setattr(g, "build_bvh", counting)
    v, f = icosphere(2)
    surface = TriangleSurface(v, f)
    o, d = np.zeros((5, 3)), RNG.normal(size=(5, 3))
    first = intersect.ray_hits(o, d, surface.points, surface.triangles, 2.0)
    g.closest_points(o, surface.points, surface.triangles)
    g.closest_point_finder(surface.points, surface.triangles)(o)
    np.testing.assert_array_equal(intersect.ray_hits(o, d, surface.points, surface.triangles, 2.0), first)
    assert built == [len(f)]
    writeable = v.copy()
    np.testing.assert_allclose(intersect.ray_hits(o, d, writeable, f, 2.0), first, rtol=1e-12)
    writeable *= 2.0                                    # edited in place: seen by the next call
    np.testing.assert_allclose(intersect.ray_hits(o, d, writeable, f, 3.0), 2 * first, rtol=1e-12)
    view = writeable.view()
    view.setflags(write=False)
    g.closest_points(o, view, f)
    assert len(built) == 4
    # a surface's structure goes with its arrays
    import gc
    assert any(entry[1]() is surface.points for entry in g._structures)
    kept = len(g._structures)
    del surface
    gc.collect()
    assert len(g._structures) < kept and all(entry[1]() is not None for entry in g._structures)
