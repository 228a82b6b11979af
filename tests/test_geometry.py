"""Tests of thickwall.geometry against brute force and analytic results."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thickwall import geometry as g
from thickwall.errors import GeometryError, InputError

# ----------------------------------------------------------------------------- meshes


def icosphere(level, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """Icosahedron subdivided ``level`` times and projected on a sphere, outward CCW."""
    p = (1 + 5**0.5) / 2
    v = np.array([(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p),
                  (0, -1, -p), (0, 1, -p), (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)], float)
    f = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
                  (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
                  (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)])
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(level):
        e = np.sort(f[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
        edges, inv = np.unique(e, axis=0, return_inverse=True)
        mid = (len(v) + inv.reshape(-1, 3)).T
        a, b, c = f.T
        f = np.concatenate([np.c_[a, mid[0], mid[2]], np.c_[b, mid[1], mid[0]],
                            np.c_[c, mid[2], mid[1]], np.c_[mid[0], mid[1], mid[2]]])
        m = v[edges].mean(axis=1)
        v = np.concatenate([v, m / np.linalg.norm(m, axis=1)[:, None]])
    return orient_outward(v * radius + np.asarray(centre), f, centre)


def orient_outward(v, f, centre):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", n, v[f].mean(axis=1) - centre) < 0
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    return v, f


def grid(n, size=1.0):
    """Flat n x n vertex grid in z = 0, CCW seen from +z."""
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n), indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    f = np.concatenate([np.c_[a, a + n, a + n + 1], np.c_[a, a + n + 1, a + 1]])
    return v, f


def box(n=1):
    """Surface of the cube [-1, 1]^3, each face an n x n grid of split squares, outward."""
    gv, gf = grid(n + 1, 2.0)
    gv = gv - [1, 1, 0]
    vs, fs = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            w = np.zeros((len(gv), 3))
            w[:, axis] = sign
            w[:, (axis + 1) % 3], w[:, (axis + 2) % 3] = gv[:, 0], gv[:, 1]
            fs.append(gf + sum(len(x) for x in vs))
            vs.append(w)
    v, inv = np.unique(np.round(np.concatenate(vs), 12), axis=0, return_inverse=True)
    return orient_outward(v, inv.reshape(-1)[np.concatenate(fs)], np.zeros(3))


def cylinder(n_around=24, n_height=5, radius=1.0, height=2.0):
    """Open tube around z, outward."""
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(0, height, n_height)
    v = np.c_[np.tile(radius * np.cos(a), n_height), np.tile(radius * np.sin(a), n_height), np.repeat(z, n_around)]
    i, j = np.meshgrid(np.arange(n_height - 1), np.arange(n_around), indexing="ij")
    p, q = (i * n_around + j).ravel(), (i * n_around + (j + 1) % n_around).ravel()
    f = np.concatenate([np.c_[p, q, q + n_around], np.c_[p, q + n_around, p + n_around]])
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(np.einsum("ij,ij->i", n[:, :2], v[f].mean(axis=1)[:, :2]) > 0)
    return v, f


def bumpy_sphere(level=3):
    """A non-convex, star-shaped closed surface."""
    v, f = icosphere(level)
    r = 1 + 0.35 * np.sin(3 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.2 * v[:, 2] ** 2
    return v * r[:, None], f


def merge(*meshes):
    vs, fs, n = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs)


# ----------------------------------------------------------------------- references


def brute_distance(q, v, f):
    """Distance to the mesh by plane projection (inside test) or the three edge segments."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    out = np.empty(len(q))
    for i, p in enumerate(q):
        s = np.einsum("ij,ij->i", p - a, n) / nn
        x = p - s[:, None] * n
        inside = np.ones(len(f), bool)
        for u, w in ((b, c), (c, a), (a, b)):
            inside &= np.einsum("ij,ij->i", np.cross(u - x, w - x), n) >= 0
        d = np.where(inside, np.abs(s) * np.sqrt(nn), np.inf)
        for u, w in ((a, b), (b, c), (c, a)):
            e = w - u
            t = np.clip(np.einsum("ij,ij->i", p - u, e) / np.einsum("ij,ij->i", e, e), 0, 1)
            d = np.minimum(d, np.linalg.norm(p - u - t[:, None] * e, axis=1))
        out[i] = d.min()
    return out


def brute_rays(o, d, v, f, lmax, ignore=1e-6):
    """First hit by plane intersection and barycentric inside test, all rays x all triangles."""
    d = d / np.linalg.norm(d, axis=1)[:, None]
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("tj,rtj->rt", n, a[None] - o[:, None]) / (d @ n.T)
        x = o[:, None] + t[..., None] * d[:, None]
        inside = np.ones(t.shape, bool)
        for u, w in ((b, c), (c, a), (a, b)):
            inside &= np.einsum("rtj,tj->rt", np.cross(u - x, w - x), n) >= 0
    t = np.where(inside & (t > ignore) & (t <= np.broadcast_to(lmax, len(o))[:, None]), t, np.inf)
    return t.min(axis=1)


def winding_numbers(q, v, f):
    """Generalised winding number (Van Oosterom-Strackee solid angles): ~1 inside, ~0 outside."""
    a, b, c = (v[f[:, k]][None] - q[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("qtj,qtj->qt", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("qtj,qtj->qt", a, b) * lc + np.einsum("qtj,qtj->qt", b, c) * la \
        + np.einsum("qtj,qtj->qt", c, a) * lb
    return 2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi)


def tri_tri_reference(p, q, tol=1e-12):
    """Scalar Moeller interval test of two triangles (3, 3); True if they cross (not coplanar)."""
    def plane_interval(x, y):
        n = np.cross(y[1] - y[0], y[2] - y[0])
        s = (x - y[0]) @ n
        if np.all(s > tol) or np.all(s < -tol):
            return None
        pts = []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            if abs(s[i]) <= tol:
                pts.append(x[i])
            if s[i] * s[j] < 0:
                pts.append(x[i] + s[i] / (s[i] - s[j]) * (x[j] - x[i]))
        return pts
    i1, i2 = plane_interval(p, q), plane_interval(q, p)
    if not i1 or not i2:
        return False
    line = np.cross(np.cross(p[1] - p[0], p[2] - p[0]), np.cross(q[1] - q[0], q[2] - q[0]))
    a, b = [pt @ line for pt in i1], [pt @ line for pt in i2]
    return min(max(a), max(b)) - max(min(a), min(b)) > tol * np.linalg.norm(line)


def brute_pairs(va, fa, vb, fb, exclude_shared=False):
    """All intersecting pairs by bounding-box prefilter and :func:`tri_tri_reference`."""
    lo_a, hi_a = va[fa].min(axis=1), va[fa].max(axis=1)
    lo_b, hi_b = vb[fb].min(axis=1), vb[fb].max(axis=1)
    overlap = np.all((lo_a[:, None] <= hi_b[None]) & (lo_b[None] <= hi_a[:, None]), axis=2)
    out = set()
    for i, j in zip(*np.nonzero(overlap)):
        if exclude_shared and (i >= j or set(fa[i]) & set(fb[j])):
            continue
        if tri_tri_reference(va[fa[i]], vb[fb[j]]):
            out.add((int(i), int(j)))
    return out


def as_set(pairs):
    return {tuple(map(int, p)) for p in pairs}


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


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


# ------------------------------------------------------------------------- rays


def test_ray_hits_matches_brute_force():
    v, f = merge(bumpy_sphere(2), icosphere(2, 0.4, (0.3, 0.2, 1.8)))
    o = RNG.uniform(-2, 2.5, size=(400, 3))
    d = RNG.normal(size=(400, 3))
    lmax = RNG.uniform(0.05, 3.0, 400)
    np.testing.assert_allclose(g.ray_hits(o, d, v, f, lmax), brute_rays(o, d, v, f, lmax), rtol=1e-12)
    o = v[RNG.integers(0, len(v), 200)]             # rays starting on the surface, any direction
    d = RNG.normal(size=(200, 3))
    np.testing.assert_allclose(g.ray_hits(o, d, v, f, 1.0), brute_rays(o, d, v, f, 1.0), rtol=1e-12)


def test_ray_hits_analytic():
    v, f = box(3)
    d = RNG.normal(size=(500, 3))
    hit = g.ray_hits(np.zeros((500, 3)), d, v, f, 10.0)
    np.testing.assert_allclose(hit, np.linalg.norm(d, axis=1) / np.abs(d).max(axis=1), rtol=1e-12)
    assert np.all(np.isinf(g.ray_hits(np.zeros((500, 3)), d, v, f, 0.99)))       # too short
    aim = np.concatenate([v, v[f].mean(axis=1), (v[f[:, 0]] + v[f[:, 1]]) / 2])  # at vertices and edges
    hit = g.ray_hits(np.zeros((len(aim), 3)), aim, v, f, 10.0)
    np.testing.assert_allclose(hit, np.linalg.norm(aim, axis=1), rtol=1e-12)
    vs, fs = icosphere(4, radius=5.0)
    sag = 5.0 - np.linalg.norm(vs[fs].mean(axis=1), axis=1).min()
    hit = g.ray_hits(np.zeros((500, 3)), d, vs, fs, 20.0)
    assert np.all((hit <= 5.0 + 1e-12) & (hit >= 5.0 - sag - 1e-12))
    # from the surface inwards: the start triangle is ignored, the far side is hit at ~ diameter
    o = vs[:50]
    hit = g.ray_hits(o, -o, vs, fs, 20.0)
    assert np.all(np.abs(hit - 10.0) <= 2 * sag + 1e-9)
    assert np.all(np.isinf(g.ray_hits(o, o, vs, fs, 20.0)))                      # outwards: nothing
    assert np.all(np.isinf(g.ray_hits(o + 20.0, o, vs, fs, 20.0)))               # away, outside


def test_ray_hits_exits_only():
    """Only the triangles a ray leaves through: from a hair outside the sphere, inwards, the far side."""
    vs, fs = icosphere(4, radius=5.0)
    centres = vs[fs].mean(axis=1)
    outward = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    o = 5.0 * outward[:100] + 1e-3 * outward[:100]                 # just outside the chord of each face
    near = g.ray_hits(o, -outward[:100], vs, fs, 20.0)
    far = g.ray_hits(o, -outward[:100], vs, fs, 20.0, exits_only=True)
    assert np.all(near < 0.1) and np.all(np.abs(far - 10.0) < 0.1)
    d = RNG.normal(size=(300, 3))                                    # from inside, every hit is an exit
    np.testing.assert_array_equal(g.ray_hits(np.zeros((300, 3)), d, vs, fs, 20.0, exits_only=True),
                                  g.ray_hits(np.zeros((300, 3)), d, vs, fs, 20.0))
    assert np.all(np.isinf(g.ray_hits(o + 20.0 * outward[:100], -outward[:100], vs, fs, 10.0, exits_only=True)))


# ----------------------------------------------------------------- intersections


def test_no_self_intersections_on_sphere_and_box():
    assert g.self_intersections(*icosphere(3)).shape == (0, 2)
    assert g.self_intersections(*box(3)).shape == (0, 2)
    assert g.self_intersections(*bumpy_sphere(3)).shape == (0, 2)


def test_self_intersections_two_overlapping_spheres():
    a = icosphere(2, 1.0)
    b = icosphere(2, 0.9, (1.1, 0.13, 0.07))
    v, f = merge(a, b)
    pairs = g.self_intersections(v, f)
    assert len(pairs) > 0 and pairs.dtype.kind == "i"
    assert np.all(pairs[:, 0] < pairs[:, 1])
    n = len(a[1])
    assert np.all((pairs[:, 0] < n) & (pairs[:, 1] >= n))         # always one of each sphere
    assert as_set(pairs) == brute_pairs(v, f, v, f, exclude_shared=True)
    cross = g.surfaces_intersect(*a, *b)
    assert as_set(cross) == {(i, j - n) for i, j in as_set(pairs)}


def test_self_intersections_vertex_pushed_through():
    v, f = icosphere(3)
    top = int(np.argmax(v[:, 2]))
    v = v.copy()
    v[top] = [0.01, 0.02, -1.3]                     # through the south pole region
    pairs = g.self_intersections(v, f)
    assert len(pairs) > 0
    assert as_set(pairs) == brute_pairs(v, f, v, f, exclude_shared=True)
    incident = np.any(f == top, axis=1)
    assert np.all(incident[pairs[:, 0]] | incident[pairs[:, 1]])


def test_surfaces_intersect():
    a, b = icosphere(3, 1.0), icosphere(3, 1.05)
    assert g.surfaces_intersect(*a, *b).shape == (0, 2)
    c = icosphere(2, 0.8, (0.9, -0.2, 0.3))
    pairs = g.surfaces_intersect(*a, *c)
    assert len(pairs) > 0
    assert as_set(pairs) == brute_pairs(*a, *c)
    # touching (a shared face, coplanar) is not an intersection
    v, f = grid(5)
    assert g.surfaces_intersect(v, f, v + [0, 0, 1e-13], f).shape == (0, 2)
    flat = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    for tip, crosses in ((0.0, False), (1e-12, False), (-1e-7, True)):   # a vertex onto the face
        upright = np.array([[0.25, 0.25, tip], [0.3, 0.1, 1.0], [0.1, 0.4, 1.0]])
        assert len(g.surfaces_intersect(*flat, upright, [[0, 1, 2]])) == crosses
    through_edge = np.array([[0.625, 0.625, -1.0], [0.375, 0.375, 1.0], [1.0, 1.0, 0.5]])  # edges cross
    assert len(g.surfaces_intersect(*flat, through_edge, [[0, 1, 2]])) == 0
    assert len(g.surfaces_intersect(*flat, through_edge - [0.01, 0.01, 0], [[0, 1, 2]])) == 1
    edge_on = np.array([[-0.5, 0.3, 0.0], [1.5, 0.3, 0.0], [0.5, 0.3, 1.0]])  # an edge in the face's plane
    assert len(g.surfaces_intersect(*flat, edge_on, [[0, 1, 2]])) == 0


# ------------------------------------------------------------------- topology


def test_boundary_loops():
    v, f = cylinder(24, 5)
    loops = g.boundary_loops(f)
    assert len(loops) == 2 and [len(x) for x in loops] == [24, 24]
    edges = {tuple(e) for e in f[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)}
    z = []
    for loop in loops:
        assert loop[0] == loop.min()
        for a, b in zip(loop, np.roll(loop, -1)):
            assert (a, b) in edges and (b, a) not in edges   # consecutive, boundary, oriented
        z.append(np.ptp(v[loop, 2]))
    assert max(z) == 0
    assert {v[loops[0][0], 2], v[loops[1][0], 2]} == {0.0, 2.0}
    assert g.boundary_loops(icosphere(2)[1]) == []
    loops = g.boundary_loops(grid(6)[1])
    assert len(loops) == 1 and len(loops[0]) == 20
    # two holes of different size, punched in a sphere
    v, f = icosphere(3)
    hole = np.any(f == 0, axis=1) | np.all(np.isin(f, np.flatnonzero(v[:, 2] < -0.9)), axis=1)
    loops = g.boundary_loops(f[~hole])
    assert len(loops) == 2 and len(loops[0]) > len(loops[1]) == 5


def test_boundary_loops_non_manifold():
    f = np.array([[0, 1, 2], [0, 3, 4]])        # bow-tie: vertex 0 has two outgoing boundary edges
    with pytest.raises(GeometryError):
        g.boundary_loops(f)


def test_is_closed_manifold():
    assert g.is_closed_manifold(icosphere(2)[1])
    assert g.is_closed_manifold(box(2)[1])
    assert not g.is_closed_manifold(cylinder()[1])
    f = icosphere(2)[1].copy()
    f[3] = f[3, ::-1]
    assert not g.is_closed_manifold(f)
    assert not g.is_closed_manifold(np.concatenate([icosphere(1)[1], icosphere(1)[1][:1]]))
    assert not g.is_closed_manifold(np.empty((0, 3), int))


def test_connected_components():
    v, f = merge(icosphere(1), box(1))
    labels = g.connected_components(f, len(v) + 1)
    assert labels.shape == (len(v) + 1,)
    assert len(np.unique(labels)) == 3
    assert len(np.unique(labels[:42])) == 1 and labels[0] != labels[42] and labels[-1] not in labels[:-1]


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
        g.ray_hits(np.zeros((2, 3)), np.zeros((2, 3)), v, f, 1.0)
    with pytest.raises(InputError):
        g.triangle_normals(v, f.astype(float))
    with pytest.raises(GeometryError):
        g.closest_points(np.zeros((1, 3)), v, np.empty((0, 3), int))
    assert g.closest_points(np.empty((0, 3)), v, f)[0].shape == (0,)
    assert g.self_intersections(v, np.empty((0, 3), int)).shape == (0, 2)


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
