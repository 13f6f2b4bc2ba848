#!/usr/bin/env python3
"""Writes the small OBJ meshes of the shipped scenes into scenes/meshes/ (plain Python 3,
no dependencies; deterministic output).

Run from the repository root:

    python3 scripts/make_meshes.py

It writes
  scenes/meshes/light_guide.obj  an acrylic bar (light_guide.json): length 1 along +x from
                                 x = 0 (the end the LED feeds), height 0.05 (y in
                                 [0, 0.05]), depth 0.05 (z in [-0.025, 0.025]), with ten
                                 45-degree V-grooves cut into its bottom face; the grooves
                                 get deeper away from the LED (0.004 to 0.016) so that each
                                 extracts a similar share of the light still travelling
                                 down the bar. Light travelling along the bar hits a groove
                                 facet at about 45 degrees, beyond the critical angle of
                                 acrylic (42.2 degrees for IOR 1.49), and is totally
                                 reflected up, out through the top face. Closed and
                                 watertight (every edge shared by two triangles), wound
                                 counter-clockwise seen from outside, no vertex normals
                                 (flat facets).
  scenes/meshes/lampshade.obj    an open truncated cone, the bowl of room.json's torchiere
                                 (a spot light inside points up through it): radius 0.07
                                 at the bottom (y = 0), 0.22 at the top (y = 0.16), 48
                                 segments, with smooth vertex normals.
"""

import math
import os

OUT = os.path.join("scenes", "meshes")


def fmt(v):
    s = "%.6f" % v
    s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def write_obj(path, header, verts, faces, normals=None):
    with open(path, "w") as f:
        f.write("# %s\n# written by scripts/make_meshes.py\n" % header)
        for v in verts:
            f.write("v %s %s %s\n" % tuple(fmt(c) for c in v))
        if normals:
            for n in normals:
                f.write("vn %s %s %s\n" % tuple(fmt(c) for c in n))
        for tri in faces:
            if normals:
                f.write("f %s\n" % " ".join("%d//%d" % (i + 1, i + 1) for i in tri))
            else:
                f.write("f %d %d %d\n" % tuple(i + 1 for i in tri))


def light_guide():
    length, height, half_depth = 1.0, 0.05, 0.025
    n_grooves, first, pitch = 10, 0.1, 0.09
    # the profile in the x-y plane, counter-clockwise seen from +z: along the bottom
    # (with the notches) from x = 0 to x = length, then back along the top
    bottom = [(0.0, 0.0)]
    for k in range(n_grooves):
        depth = 0.004 + 0.012 * k / (n_grooves - 1)
        c = first + pitch * k
        bottom += [(c - depth, 0.0), (c, depth), (c + depth, 0.0)]
    bottom.append((length, 0.0))
    xs = [x for x, _ in bottom]
    # top vertices above every bottom vertex, so the caps' strips share their edges
    top = [(x, height) for x in reversed(xs)]
    profile = bottom + top
    n = len(profile)
    verts = [(x, y, half_depth) for x, y in profile] + [(x, y, -half_depth) for x, y in profile]
    front = lambda i: i
    back = lambda i: n + i
    faces = []
    nb = len(bottom)
    # the caps, as vertical strips between bottom vertex i and i + 1
    for i in range(nb - 1):
        a, b = i, i + 1
        at, bt = n - 1 - i, n - 2 - i  # the top vertices above a and b
        faces += [(front(a), front(b), front(bt)), (front(a), front(bt), front(at))]
        faces += [(back(a), back(bt), back(b)), (back(a), back(at), back(bt))]
    # the side walls: one quad per profile edge, outward
    for i in range(n):
        p, q = i, (i + 1) % n
        if profile[p] == profile[q]:
            continue
        faces += [(front(p), back(p), back(q)), (front(p), back(q), front(q))]
    check_closed(faces)
    write_obj(
        os.path.join(OUT, "light_guide.obj"),
        "acrylic light guide: 1 x 0.05 x 0.05 bar, ten V-grooves on the bottom face",
        verts,
        faces,
    )


def lampshade():
    segs, r0, r1, h = 48, 0.07, 0.22, 0.16
    verts, normals, faces = [], [], []
    slope = (r0 - r1) / h  # the outward normal tilts by atan(slope) (down when it widens)
    for k in range(segs):
        a = 2.0 * math.pi * k / segs
        c, s = math.cos(a), math.sin(a)
        nlen = math.sqrt(1.0 + slope * slope)
        for r, y in ((r0, 0.0), (r1, h)):
            verts.append((r * c, y, r * s))
            normals.append((c / nlen, slope / nlen, s / nlen))
    for k in range(segs):
        b0, t0 = 2 * k, 2 * k + 1
        b1, t1 = 2 * ((k + 1) % segs), 2 * ((k + 1) % segs) + 1
        # counter-clockwise seen from outside
        faces += [(b0, t0, t1), (b0, t1, b1)]
    write_obj(
        os.path.join(OUT, "lampshade.obj"),
        "open truncated cone lampshade: radius 0.07 (bottom) to 0.22 (top), height 0.16",
        verts,
        faces,
        normals,
    )


def check_closed(faces):
    """Every directed edge appears once and its reverse once (closed, consistently wound)."""
    edges = {}
    for a, b, c in faces:
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    for (a, b), k in edges.items():
        if k != 1 or edges.get((b, a)) != 1:
            raise SystemExit("light guide mesh is not closed at edge %d-%d" % (a, b))


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    light_guide()
    lampshade()
