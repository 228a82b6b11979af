"""Test meshes (spheres, boxes, grids) and brute-force references for the geometry tests."""

import numpy as np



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


def torus(n_around=32, n_tube=12, major=10.0, minor=4.0):
    """Closed torus around z, outward: one handle."""
    u, w = np.meshgrid(np.linspace(0, 2 * np.pi, n_around, endpoint=False),
                       np.linspace(0, 2 * np.pi, n_tube, endpoint=False), indexing="ij")
    r = major + minor * np.cos(w)
    v = np.c_[(r * np.cos(u)).ravel(), (r * np.sin(u)).ravel(), (minor * np.sin(w)).ravel()]
    i, j = np.meshgrid(np.arange(n_around), np.arange(n_tube), indexing="ij")
    p, q = (i * n_tube + j).ravel(), (i * n_tube + (j + 1) % n_tube).ravel()
    p2, q2 = (((i + 1) % n_around) * n_tube + j).ravel(), (((i + 1) % n_around) * n_tube + (j + 1) % n_tube).ravel()
    f = np.concatenate([np.c_[p, p2, q2], np.c_[p, q2, q]])
    centre = np.c_[major * np.cos(u.ravel()), major * np.sin(u.ravel()), np.zeros(u.size)]
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    if np.einsum("ij,ij->i", n, v[f].mean(axis=1) - centre[f[:, 0]]).mean() < 0:
        f = f[:, ::-1]
    return v, f


def with_tiny_handle(level=5, radius=20.0):
    """An icosphere with a handle a triangle wide: two of its triangles a ring apart taken out and
    their holes joined by a band of six triangles (a reconstruction's tunnel, sub-millimetre)."""
    v, f = icosphere(level, radius)
    f = np.asarray(f)
    centres = v[f].mean(axis=1)
    dist = np.linalg.norm(centres - centres[0], axis=1)
    ring = {int(w) for t in f if set(t) & set(f[0]) for w in t}       # triangle 0's vertices and neighbours
    apart = np.array([not (set(t) & ring) for t in f])
    b = int(np.flatnonzero(apart)[np.argmin(dist[apart])])
    keep = np.ones(len(f), bool)
    keep[[0, b]] = False
    A, B = f[0], f[b][::-1]
    band = [[A[i], A[(i + 1) % 3], B[(i + 1) % 3]] for i in range(3)] + \
           [[A[i], B[(i + 1) % 3], B[i]] for i in range(3)]
    return v, np.concatenate([f[keep], np.array(band)])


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


def moller_trumbore_rays(o, d, v, f, lmax, ignore=1e-6, exits_only=False, eps=1e-10):
    """First hit of each ray by the Moeller-Trumbore test of every ray against every triangle
    (the tolerances :func:`thickwall.mesh.intersect.ray_hits` documents), ``inf`` if none."""
    d = d / np.linalg.norm(d, axis=1)[:, None]
    a = v[f[:, 0]][None]
    e1, e2 = v[f[:, 1]][None] - a, v[f[:, 2]][None] - a
    s = o[:, None] - a
    p, qv = np.cross(d[:, None], e2), np.cross(s, e1)
    det = np.einsum("rtj,rtj->rt", np.broadcast_to(e1, p.shape), p)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("rtj,rtj->rt", s, p) / det
        w = np.einsum("rtj,rtj->rt", np.broadcast_to(d[:, None], qv.shape), qv) / det
        t = np.einsum("rtj,rtj->rt", np.broadcast_to(e2, qv.shape), qv) / det
    size = np.sqrt(np.sum(e1 * e1, axis=2) * np.sum(e2 * e2, axis=2))
    with np.errstate(invalid="ignore"):
        ok = (np.abs(det) > 1e-12 * size) & (u >= -eps) & (w >= -eps) & (u + w <= 1 + eps)
    if exits_only:
        ok &= det < 0
    ok &= (t > ignore) & (t <= np.broadcast_to(lmax, len(o))[:, None])
    return np.where(ok, t, np.inf).min(axis=1, initial=np.inf)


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
