"""Fits and checks the collision envelope of urdf/iiwa14.urdf.

The envelope of each link is a union of smooth primitives (capsules, spheres) that encloses
every vertex of the link's meshes in PyBullet's `kuka_iiwa/model.urdf` (collision STL and
visual OBJ, with that model's mesh scale and origin) with a safety margin.

Two modes:

    .venv/bin/python tools/fit_iiwa_envelope.py          # check the shipped URDF, print gaps
    .venv/bin/python tools/fit_iiwa_envelope.py --fit    # fit anew, print <collision> XML

The check reads the primitives from urdf/iiwa14.urdf itself, so the figures it prints are those
of the geometry we ship. Per link it prints:

- `clearance`: the smallest distance from a mesh vertex to the envelope surface (the margin
  actually achieved; negative would mean a vertex sticks out);
- `max gap`: the largest distance from a point of the envelope surface to the convex hull of the
  mesh (how much larger the envelope is than the link, at worst; surface sampled every 6 mm,
  then every 1 mm where the maximum may be);
- `mean gap`: the same distance averaged over the 6 mm surface samples;
- the volume of the envelope (Monte Carlo) over the volume of the mesh hull.

Our link frames equal those of PyBullet's model (checked by tools/make_reference.py), so the
mesh vertices, placed by the model's collision origin and scale, are already in our link frames.
It exits non-zero if any vertex is closer to the envelope surface than `--min-clearance`.
"""

import argparse
import math
import struct
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet_data
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, cKDTree

REPO = Path(__file__).resolve().parent.parent
OUR_URDF = REPO / "urdf" / "iiwa14.urdf"
PB_DIR = Path(pybullet_data.getDataPath()) / "kuka_iiwa"
PB_URDF = PB_DIR / "model.urdf"
MARGIN = 0.005  # m, safety margin between mesh and envelope surface
GRID = 1e-4  # m (and rad), the resolution of the numbers written into the URDF
LINKS = [f"iiwa_link_{i}" for i in range(8)]


# ----------------------------------------------------------------------------------------------
# Geometry helpers


def rpy_matrix(rpy):
    """URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def read_stl(path):
    data = path.read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:512]:
        verts = [
            [float(t) for t in line.split()[1:4]]
            for line in data.decode().splitlines()
            if line.strip().startswith("vertex")
        ]
        return np.array(verts)
    (count,) = struct.unpack_from("<I", data, 80)
    # Each record: normal (3 f32), 3 vertices (9 f32), 2 bytes attribute: not f32-aligned.
    dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec = np.frombuffer(data, dtype=dt, count=count, offset=84)
    return rec["v"].reshape(-1, 3).astype(float)


def read_obj(path):
    verts = [
        [float(t) for t in line.split()[1:4]]
        for line in path.read_text().splitlines()
        if line.startswith("v ")
    ]
    return np.array(verts)


def pybullet_link_vertices():
    """Every mesh vertex of each link of PyBullet's model, in that link's frame."""
    root = ET.parse(PB_URDF).getroot()
    out = {}
    for link in root.findall("link"):
        name = link.get("name").replace("lbr_iiwa_", "iiwa_")
        pts = []
        for elem in link.findall("collision") + link.findall("visual"):
            mesh = elem.find("geometry/mesh")
            if mesh is None:
                continue
            origin = elem.find("origin")
            xyz = [0.0, 0.0, 0.0]
            rpy = [0.0, 0.0, 0.0]
            if origin is not None:
                xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
                rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
            path = PB_DIR / mesh.get("filename")
            v = read_stl(path) if path.suffix.lower() == ".stl" else read_obj(path)
            v = v * np.array(scale)
            pts.append(v @ rpy_matrix(rpy).T + np.array(xyz))
        out[name] = np.unique(np.concatenate(pts), axis=0)
    return out


def seg_dist(points, a, b):
    """Distance of each point to the segment ab."""
    ab = b - a
    denom = float(ab @ ab)
    if denom < 1e-18:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


class Capsule:
    """Segment a-b swept by a ball of `radius` (a sphere when a == b)."""

    def __init__(self, a, b, radius):
        self.a, self.b, self.radius = np.asarray(a, float), np.asarray(b, float), radius

    def signed_distance(self, points):
        return seg_dist(points, self.a, self.b) - self.radius

    def volume(self):
        length = np.linalg.norm(self.b - self.a)
        return math.pi * self.radius**2 * length + 4.0 / 3.0 * math.pi * self.radius**3

    def surface_samples(self, spacing=0.002):
        """Points on the surface, about `spacing` apart."""
        r = self.radius
        axis = self.b - self.a
        length = np.linalg.norm(axis)
        z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
        x = np.cross(z, [1.0, 0.0, 0.0])
        if np.linalg.norm(x) < 0.5:
            x = np.cross(z, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        n_sphere = max(200, int(4 * math.pi * r**2 / spacing**2))
        k = np.arange(n_sphere) + 0.5
        phi = np.arccos(1 - 2 * k / n_sphere)
        theta = math.pi * (1 + 5**0.5) * k
        dirs = np.stack(
            [np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)],
            axis=1,
        )
        local = dirs @ np.stack([x, y, z])
        up = local @ z >= 0
        pts = [self.b + r * local[up], self.a + r * local[~up]]
        if length > 1e-12:
            n_around = max(16, int(2 * math.pi * r / spacing))
            n_along = max(2, int(length / spacing) + 1)
            ang = np.linspace(0, 2 * math.pi, n_around, endpoint=False)
            ring = np.outer(np.cos(ang), x) + np.outer(np.sin(ang), y)
            for t in np.linspace(0.0, 1.0, n_along):
                pts.append(self.a + t * axis + r * ring)
        return np.concatenate(pts)


def point_triangle_distance(p, tri):
    """Distance from each point in p (m, 3) to the nearest of triangles tri (k, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    best = np.full(len(p), np.inf)
    for start in range(0, len(p), 256):
        q = p[start : start + 256, None, :]  # (m, 1, 3)
        ab, ac = b - a, c - a
        ap = q - a
        d1, d2 = (ap * ab).sum(-1), (ap * ac).sum(-1)
        bp = q - b
        d3, d4 = (bp * ab).sum(-1), (bp * ac).sum(-1)
        cp = q - c
        d5, d6 = (cp * ab).sum(-1), (cp * ac).sum(-1)
        va = d3 * d6 - d5 * d4
        vb = d5 * d2 - d1 * d6
        vc = d1 * d4 - d3 * d2
        # Barycentric closest point inside the face, then clamp through the Voronoi regions.
        denom = va + vb + vc
        denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)
        v = vb / denom
        w = vc / denom
        closest = a + v[..., None] * ab + w[..., None] * ac
        regions = [
            ((d1 <= 0) & (d2 <= 0), a + 0 * q),
            ((d3 >= 0) & (d4 <= d3), b + 0 * q),
            ((d6 >= 0) & (d5 <= d6), c + 0 * q),
        ]

        def edge(u, v0, v1, t):
            t = np.clip(t, 0, 1)
            return u, v0 + t[..., None] * (v1 - v0)

        with np.errstate(divide="ignore", invalid="ignore"):
            regions += [
                edge((vc <= 0) & (d1 >= 0) & (d3 <= 0), a, b, d1 / (d1 - d3)),
                edge((vb <= 0) & (d2 >= 0) & (d6 <= 0), a, c, d2 / (d2 - d6)),
                edge(
                    (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
                    b,
                    c,
                    (d4 - d3) / ((d4 - d3) + (d5 - d6)),
                ),
            ]
        # Apply in reverse priority so that vertex regions win over edges, edges over the face.
        for mask, pt in reversed(regions[3:]):
            closest = np.where(mask[..., None], pt, closest)
        for mask, pt in reversed(regions[:3]):
            closest = np.where(mask[..., None], pt, closest)
        dist = np.linalg.norm(q - closest, axis=-1).min(axis=1)
        best[start : start + 256] = dist
    return best


# ----------------------------------------------------------------------------------------------
# Fitting


def fit_capsule(points, init_axes):
    """Smallest-volume capsule enclosing `points` (no margin), from several starting axes."""
    centre = points.mean(axis=0)

    def radius(x):
        return seg_dist(points, x[:3], x[3:]).max()

    def volume(x):
        r = radius(x)
        return math.pi * r**2 * np.linalg.norm(x[3:] - x[:3]) + 4 / 3 * math.pi * r**3

    best = None
    for axis in init_axes:
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        s = (points - centre) @ axis
        for shrink in (0.5, 0.8):
            x0 = np.concatenate(
                [centre + shrink * s.min() * axis, centre + shrink * s.max() * axis]
            )
            res = minimize(
                volume,
                x0,
                method="Nelder-Mead",
                options={
                    "xatol": 1e-6,
                    "fatol": 1e-10,
                    "maxiter": 20000,
                    "maxfev": 20000,
                },
            )
            res = minimize(
                volume, res.x, method="Nelder-Mead", options={"maxiter": 20000}
            )
            if best is None or res.fun < best.fun:
                best = res
    return best.x[:3], best.x[3:], radius(best.x)


def fit_capsule_and_sphere(points, init_axes):
    """Capsule plus sphere enclosing `points`: a vertex may be covered by either.

    The unknowns are the capsule's segment and the sphere's centre and radius; the capsule's
    radius is then the one that covers every point the sphere leaves out. Started with small
    spheres at the points the single capsule covers worst.
    """
    a, b, r = fit_capsule(points, init_axes)
    worst = np.argsort(-seg_dist(points, a, b))[:: max(1, len(points) // 12)][:12]

    def split(x):
        rs = abs(x[9])
        out = np.linalg.norm(points - x[6:9], axis=1) > rs
        rc = seg_dist(points[out], x[:3], x[3:6]).max() if out.any() else 0.0
        return rc, rs

    def cost(x):
        rc, rs = split(x)
        vol_c = (
            math.pi * rc**2 * np.linalg.norm(x[3:6] - x[:3]) + 4 / 3 * math.pi * rc**3
        )
        return vol_c + 4 / 3 * math.pi * rs**3

    best = None
    for i in worst:
        for rs in (0.3 * r, 0.6 * r):
            c = points[i] + (points.mean(0) - points[i]) * rs / np.linalg.norm(
                points.mean(0) - points[i]
            )
            x0 = np.concatenate([a, b, c, [rs]])
            res = minimize(
                cost,
                x0,
                method="Nelder-Mead",
                options={"maxiter": 20000, "maxfev": 20000},
            )
            if best is None or res.fun < best.fun:
                best = res
    x = best.x
    rc, rs = split(x)
    return (x[:3], x[3:6], rc), (x[6:9], rs)


def snap_axis(d, tol_deg=3.0):
    """A unit axis within `tol_deg` of a coordinate axis becomes that axis (readable URDF)."""
    d = d / np.linalg.norm(d)
    for i in range(3):
        if abs(d[i]) > math.cos(math.radians(tol_deg)):
            e = np.zeros(3)
            e[i] = math.copysign(1.0, d[i])
            return e
    return d


def grid(v):
    return np.round(np.asarray(v, float) / GRID) * GRID


def ceil_grid(v):
    return math.ceil(v / GRID - 1e-9) * GRID


def urdf_capsule(points, a, b, others=(), radius=None):
    """Rounds a fitted capsule to URDF numbers; the radius is grown again to keep the margin.

    Returns (xyz, rpy, radius, length) and the capsule as the URDF will describe it. Points
    covered by `others` (already rounded primitives) need not be covered by this one.
    """
    d = snap_axis(b - a)
    centre = grid((a + b) / 2)
    half = max(float(np.dot(b - a, d)) / 2, 0.0)
    pitch = math.acos(max(-1.0, min(1.0, d[2])))
    yaw = math.atan2(d[1], d[0]) if abs(d[2]) < 1 - 1e-12 else 0.0
    rpy = grid([0.0, pitch, yaw])
    z = rpy_matrix(rpy)[:, 2]
    half = float(grid(half))
    a2, b2 = centre - half * z, centre + half * z
    need = np.ones(len(points), bool)
    for o in others:
        need &= o.signed_distance(points) > -MARGIN
    if radius is None:
        radius = ceil_grid(seg_dist(points[need], a2, b2).max() + MARGIN)
    return (centre, rpy, radius, 2 * half), Capsule(a2, b2, radius)


def urdf_sphere(points, c, others=()):
    centre = grid(c)
    need = np.ones(len(points), bool)
    for o in others:
        need &= o.signed_distance(points) > -MARGIN
    radius = ceil_grid(np.linalg.norm(points[need] - centre, axis=1).max() + MARGIN)
    return (centre, radius), Capsule(centre, centre, radius)


def num(x):
    s = f"{x:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def xyz_str(v):
    return " ".join(num(x) for x in v)


def do_fit(vertices, two_part):
    for name in LINKS:
        pts = vertices[name]
        hull = pts[ConvexHull(pts).vertices]
        _, evecs = np.linalg.eigh(np.cov((hull - hull.mean(0)).T))
        axes = [evecs[:, 2], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
        a, b, _ = fit_capsule(hull, axes)
        one, cap1 = urdf_capsule(hull, a, b)
        shapes = [("capsule", one, cap1)]
        if name in two_part:
            (ca, cb, _), (sc, rs) = fit_capsule_and_sphere(hull, axes)
            # Sphere first at its fitted radius, the capsule takes what it leaves, then the
            # sphere shrinks to what the capsule leaves.
            sph = Capsule(grid(sc), grid(sc), ceil_grid(rs + MARGIN))
            if (sph.signed_distance(hull) > -MARGIN).any():
                c_geo, cap = urdf_capsule(hull, ca, cb, others=[sph])
                if (cap.signed_distance(hull) > -MARGIN).any():
                    s_geo, sph = urdf_sphere(hull, sc, others=[cap])
                    if cap.volume() + sph.volume() < cap1.volume():
                        shapes = [("capsule", c_geo, cap), ("sphere", s_geo, sph)]
        print(f"<!-- {name} -->")
        for kind, geo, _ in shapes:
            if kind == "capsule":
                xyz, rpy, radius, length = geo
                print(
                    f'<collision>\n  <origin xyz="{xyz_str(xyz)}" rpy="{xyz_str(rpy)}"/>\n'
                    f'  <geometry><capsule radius="{num(radius)}" length="{num(length)}"/>'
                    "</geometry>\n</collision>"
                )
            else:
                xyz, radius = geo
                print(
                    f'<collision>\n  <origin xyz="{xyz_str(xyz)}" rpy="0 0 0"/>\n'
                    f'  <geometry><sphere radius="{num(radius)}"/></geometry>\n</collision>'
                )
        vol = sum(s.volume() for _, _, s in shapes)
        print(
            f"<!-- summed volume {vol * 1e3:.3f} L, hull {ConvexHull(pts).volume * 1e3:.3f} L -->"
        )


# ----------------------------------------------------------------------------------------------
# Checking the shipped URDF


def our_envelopes():
    root = ET.parse(OUR_URDF).getroot()
    out = {}
    for link in root.findall("link"):
        prims = []
        for col in link.findall("collision"):
            origin = col.find("origin")
            xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            geom = col.find("geometry")[0]
            r = float(geom.get("radius"))
            if geom.tag == "capsule":
                z = rpy_matrix(rpy)[:, 2]
                half = float(geom.get("length")) / 2
                prims.append(Capsule(xyz - half * z, xyz + half * z, r))
            elif geom.tag == "sphere":
                prims.append(Capsule(xyz, xyz, r))
            else:
                raise SystemExit(
                    f"{link.get('name')}: {geom.tag} is not a smooth primitive"
                )
        out[link.get("name")] = prims
    return out


def envelope_surface(prims, spacing):
    """Samples of the envelope's surface: each primitive's, less what lies inside another."""
    samples = []
    for i, prim in enumerate(prims):
        s = prim.surface_samples(spacing)
        others = [q for j, q in enumerate(prims) if j != i]
        if others:
            s = s[np.min([q.signed_distance(s) for q in others], axis=0) >= 0]
        samples.append(s)
    return np.concatenate(samples)


def surface_gap(prims, tri, coarse=0.006, fine=0.001):
    """Largest and mean distance from the envelope surface to the mesh hull (triangles `tri`).

    The distance is 1-Lipschitz along the surface, so a coarse pass (samples `coarse` apart)
    bounds it within `coarse` of every sample; the fine pass (`fine` apart) is computed only
    near the coarse samples that could hold the maximum.
    """
    pts = envelope_surface(prims, coarse)
    gap = point_triangle_distance(pts, tri)
    candidates = pts[gap >= gap.max() - 2 * coarse]
    dense = envelope_surface(prims, fine)
    near = cKDTree(candidates).query(dense, distance_upper_bound=coarse)[0] < np.inf
    fine_gap = point_triangle_distance(dense[near], tri)
    return max(gap.max(), fine_gap.max()), gap.mean()


def union_volume(prims, rng, n=400_000):
    lo = np.min([np.minimum(p.a, p.b) - p.radius for p in prims], axis=0)
    hi = np.max([np.maximum(p.a, p.b) + p.radius for p in prims], axis=0)
    x = rng.uniform(lo, hi, size=(n, 3))
    inside = np.zeros(n, bool)
    for p in prims:
        inside |= p.signed_distance(x) <= 0
    return inside.mean() * np.prod(hi - lo)


def check(vertices, min_clearance):
    envelopes = our_envelopes()
    rng = np.random.default_rng(7)
    ok = True
    rows = []
    for name in LINKS:
        pts = vertices[name]
        prims = envelopes.get(name, [])
        if not prims:
            print(f"{name}: no collision primitive")
            ok = False
            continue
        sd = np.min([p.signed_distance(pts) for p in prims], axis=0)
        clearance = -sd.max()
        hull = ConvexHull(pts)
        tri = hull.points[hull.simplices]
        gap_max, gap_mean = surface_gap(prims, tri)
        vol = union_volume(prims, rng)
        kinds = "+".join(
            "sphere" if np.allclose(p.a, p.b) else "capsule" for p in prims
        )
        rows.append((name, kinds, clearance, gap_max, gap_mean, vol, hull.volume))
        if clearance < min_clearance:
            ok = False
    print(
        "| link | envelope | clearance (mm) | max gap (mm) | mean gap (mm) | envelope (L) "
        "| mesh hull (L) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, kinds, c, gmax, gmean, vol, hv in rows:
        print(
            f"| {name} | {kinds} | {c * 1e3:.1f} | {gmax * 1e3:.1f} | {gmean * 1e3:.1f} "
            f"| {vol * 1e3:.2f} | {hv * 1e3:.2f} |"
        )
    return ok


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--fit", action="store_true", help="fit anew and print <collision> XML"
    )
    parser.add_argument(
        "--two-part",
        default="",
        help="comma-separated links to try as capsule + sphere (e.g. iiwa_link_0)",
    )
    parser.add_argument(
        "--min-clearance",
        type=float,
        default=MARGIN - 1e-4,
        help="fail if a vertex is closer than this to the envelope surface (m)",
    )
    args = parser.parse_args()
    vertices = pybullet_link_vertices()
    if args.fit:
        do_fit(vertices, set(filter(None, args.two_part.split(","))))
        return 0
    return 0 if check(vertices, args.min_clearance) else 1


if __name__ == "__main__":
    sys.exit(main())
