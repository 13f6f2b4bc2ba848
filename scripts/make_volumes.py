#!/usr/bin/python3
"""Writes hashbeam's test volumes into volumes/ with real OpenVDB (Debian's python3-openvdb).

Run from the repository root, with Debian's python (pyopenvdb is a Debian package, not a
pip one):

    bash scripts/install-deps.sh --volumes
    /usr/bin/python3 scripts/make_volumes.py              # every volume
    /usr/bin/python3 scripts/make_volumes.py --emission   # only fire.vdb, emission_cube.vdb

It writes
  volumes/smoke.vdb    grid "density" (float): a noise-displaced sphere of
                       smoke in index space [-28, 27]^3 with a dense core of 8 active
                       internal-node tiles (8^3 voxels each); voxel size 0.04, translated;
                       grid "density_half": the same saved with half-float compression.
  volumes/ramp.vdb     grid "density" (float, full precision): the affine field
                       alpha + beta . x (x in world units) on 24^3 voxels, voxel size 0.1,
                       translated: trilinear interpolation reproduces it exactly, so the
                       optical depth along any ray inside it has a closed form;
                       grid "tiles" (float): a level-5 tile (128^3 voxels), a level-4 tile
                       (8^3 voxels) and a few single voxels;
                       grid "velocity" (vec3s): a wrong-type grid for the error tests;
                       grid "density_half" (float saved as half): the ramp again, saved
                       with half-float compression (which vdb-rs 0.6 alone misparses).
  volumes/plume.vdb    grid "density" (float): a rising smoke plume (scenes/smoke.json), 48 x 96
                       x 48 voxels of 3 cm: a column widening and drifting as it rises,
                       its edge and interior broken up by fractal value noise (an integer
                       hash on a lattice, smoothly interpolated), thinning with height;
                       index-to-world puts the column's foot at the origin.
  volumes/fire.vdb     a small fire (scenes/fire.json), 40 x 64 x 40 voxels of 2.5 cm, three
                       float grids on the same transform: "density" (soot and smoke, rising
                       and thickening above the flame), "temperature" (kelvin: about 3000 K
                       in the flame's core falling to 1000 K at its tips, 0 in the cold smoke
                       above) and "flame" (the flame's heat normalised to [0, 1]).
  volumes/emission_cube.vdb  constant grids on 24^3 voxels of 0.05 (index [0, 23]^3):
                       "density" 1, "temperature" 6500 K, "flame" 0.5: inside the active box
                       every field is exactly constant, so a grid medium on it must render
                       like the homogeneous medium with the same coefficients
                       (tests/emission.rs).
  volumes/expected.json what OpenVDB itself reads back from those files: transforms, active
                       voxel counts, bounding boxes, value ranges, tiles and sample voxels,
                       so the Rust tests compare vdb-rs against OpenVDB, not against
                       themselves.
The voxel data are deterministic (no random numbers; OpenVDB itself writes a fresh file
UUID each run) and small (about 0.8 MB in all).
"""

import json
import math
import os
import sys

import numpy as np
import pyopenvdb as vdb

OUT = "volumes"


def smoke_grid():
    """A sphere of radius ~20 voxels, its surface displaced by smooth angular noise, with
    density falling off over 6 voxels inside the surface and modulated by 3D noise."""
    lo, n = -28, 56
    idx = np.arange(lo, lo + n, dtype=np.float64)
    x, y, z = np.meshgrid(idx, idx, idx, indexing="ij")
    r = np.sqrt(x * x + y * y + z * z) + 1e-9
    ux, uy, uz = x / r, y / r, z / r
    # smooth "noise": a sum of a few incommensurate sinusoids (deterministic everywhere)
    ang = (
        0.5 * np.sin(3.1 * ux + 1.7 * uy + 0.3)
        + 0.3 * np.sin(5.3 * uy - 2.9 * uz + 1.1)
        + 0.2 * np.sin(7.7 * uz + 4.1 * ux - 0.7)
    )
    radius = 20.0 * (1.0 + 0.18 * ang)
    shell = np.clip((radius - r) / 6.0, 0.0, 1.0)
    detail = 0.65 + 0.35 * np.sin(0.37 * x + 0.21 * y) * np.cos(0.29 * z - 0.17 * x)
    dens = (shell * detail).astype(np.float32)
    g = vdb.FloatGrid()
    g.name = "density"
    g.copyFromArray(dens, ijk=(lo, lo, lo), tolerance=0.0)
    # a dense core of active tiles: 16^3 voxels aligned to leaf boundaries -> 8 tiles
    g.fill((-8, -8, -8), (7, 7, 7), 1.25, True)
    t = vdb.createLinearTransform(voxelSize=0.04)
    t.translate((0.3, 1.2, -0.5))
    g.transform = t
    g.gridClass = vdb.GridClass.FOG_VOLUME
    return g


def hash_lattice(ix, iy, iz, salt):
    """A deterministic pseudo-random value in [-1, 1] per integer lattice point (an
    integer hash, no random number generator)."""
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791) ^ (salt * 2654435761)
    h = h & 0xFFFFFFFF
    h = (h ^ (h >> 13)) * 1274126177 & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 32767.5 - 1.0


def value_noise(x, y, z, salt):
    """Smooth value noise: the lattice values interpolated with a smoothstep weight."""
    x0, y0, z0 = np.floor(x), np.floor(y), np.floor(z)
    fx, fy, fz = x - x0, y - y0, z - z0
    wx, wy, wz = (fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy), fz * fz * (3 - 2 * fz))
    x0, y0, z0 = x0.astype(np.int64), y0.astype(np.int64), z0.astype(np.int64)
    out = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (wx if dx else 1 - wx) * (wy if dy else 1 - wy) * (wz if dz else 1 - wz)
                out = out + w * hash_lattice(x0 + dx, y0 + dy, z0 + dz, salt)
    return out


def fbm(x, y, z, octaves, salt):
    """Fractal sum of value noise, roughly in [-1, 1]."""
    total, amp, norm = 0.0, 1.0, 0.0
    for o in range(octaves):
        f = 2.0 ** o
        total = total + amp * value_noise(x * f, y * f, z * f, salt + 17 * o)
        norm += amp
        amp *= 0.5
    return total / norm


PLUME_N = (48, 96, 48)
PLUME_VOXEL = 0.03


def plume_grid():
    """A rising smoke plume: a column that starts narrow at the bottom of index space,
    widens and drifts sideways as it rises, with its edge and interior broken up by
    fractal value noise and its density thinning with height. 48 x 96 x 48 voxels of
    3 cm (1.44 x 2.88 x 1.44 m), origin at the column's foot."""
    nx, ny, nz = PLUME_N
    i, j, k = np.meshgrid(
        np.arange(nx, dtype=np.float64),
        np.arange(ny, dtype=np.float64),
        np.arange(nz, dtype=np.float64),
        indexing="ij",
    )
    t = j / (ny - 1)  # 0 at the foot, 1 at the top
    cx = nx / 2 + 7.0 * t * t + 2.0 * np.sin(5.0 * t)
    cz = nz / 2 - 3.0 * np.sin(3.5 * t)
    radius = 2.5 + 19.0 * t ** 0.75
    # turbulence advected upwards: stretched vertically at the bottom, billowy above
    warp = fbm(i / 9.0, j / 12.0, k / 9.0, 3, 11)
    d = np.sqrt((i - cx - 3.0 * warp) ** 2 + (k - cz + 2.0 * warp) ** 2) / radius
    edge = fbm(i / 7.0, j / 7.0 - 0.3 * t, k / 7.0, 4, 5)
    shape = np.clip((1.0 - d + 0.55 * edge) / 0.45, 0.0, 1.0)
    puffs = np.clip(0.55 + 0.9 * fbm(i / 5.0, j / 5.0, k / 5.0, 3, 23), 0.0, 1.0)
    fade = np.clip(t / 0.05, 0.0, 1.0) * (1.0 - t) ** 1.3 * (1.0 + 1.5 * np.exp(-t / 0.12))
    dens = shape ** 1.6 * puffs * fade
    dens[dens < 2e-3] = 0.0
    g = vdb.FloatGrid()
    g.name = "density"
    g.copyFromArray(dens.astype(np.float32), ijk=(0, 0, 0), tolerance=0.0)
    t = vdb.createLinearTransform(voxelSize=PLUME_VOXEL)
    t.translate((-nx / 2 * PLUME_VOXEL, 0.0, -nz / 2 * PLUME_VOXEL))
    g.transform = t
    g.gridClass = vdb.GridClass.FOG_VOLUME
    return g


RAMP_ALPHA = 0.2
RAMP_BETA = (0.8, 0.1, -0.05)
RAMP_VOXEL = 0.1
RAMP_TRANSLATION = (-1.0, -1.15, -1.15)
RAMP_N = 24


def ramp_grid():
    """alpha + beta . x_world sampled at the voxel centres (index i -> world i*h + t)."""
    idx = np.arange(RAMP_N, dtype=np.float64)
    i, j, k = np.meshgrid(idx, idx, idx, indexing="ij")
    wx = i * RAMP_VOXEL + RAMP_TRANSLATION[0]
    wy = j * RAMP_VOXEL + RAMP_TRANSLATION[1]
    wz = k * RAMP_VOXEL + RAMP_TRANSLATION[2]
    f = RAMP_ALPHA + RAMP_BETA[0] * (wx + 1.0) + RAMP_BETA[1] * (wy + 1.15) + RAMP_BETA[2] * (wz + 1.15)
    g = vdb.FloatGrid()
    g.name = "density"
    g.copyFromArray(f.astype(np.float32), ijk=(0, 0, 0), tolerance=0.0)
    t = vdb.createLinearTransform(voxelSize=RAMP_VOXEL)
    t.translate(RAMP_TRANSLATION)
    g.transform = t
    g.gridClass = vdb.GridClass.FOG_VOLUME
    return g


FIRE_N = (40, 64, 40)
FIRE_VOXEL = 0.025


def fire_grids():
    """A flame: a hot core narrowing upwards with flickering tongues (fractal value noise),
    soot in the flame and smoke rising above it. Returns (density, temperature, flame)."""
    nx, ny, nz = FIRE_N
    i, j, k = np.meshgrid(
        np.arange(nx, dtype=np.float64),
        np.arange(ny, dtype=np.float64),
        np.arange(nz, dtype=np.float64),
        indexing="ij",
    )
    t = j / (ny - 1)  # 0 at the base, 1 at the top
    warp = fbm(i / 6.0, j / 9.0, k / 6.0, 3, 31)
    cx = nx / 2 + 2.5 * warp
    cz = nz / 2 - 2.0 * warp
    r = np.sqrt((i - cx) ** 2 + (k - cz) ** 2)
    # flame: a cone of radius 11 voxels at the base to 0 at 70 % height, ragged tongues
    tongues = fbm(i / 4.0, j / 5.0 - 0.5 * t, k / 4.0, 4, 37)
    flame_r = 11.0 * np.clip(1.0 - t / 0.7, 0.0, 1.0) ** 0.8 * (1.0 + 0.45 * tongues)
    heat = np.clip(1.0 - r / np.maximum(flame_r, 1e-6), 0.0, 1.0) ** 0.7
    heat *= np.clip(t / 0.03, 0.0, 1.0)
    heat[flame_r < 0.5] = 0.0
    temperature = np.where(heat > 0.02, 1000.0 + 2000.0 * heat, 0.0)
    # soot in the flame, smoke above it (widening, puffy)
    smoke_r = 4.0 + 14.0 * t
    puffs = np.clip(0.5 + 0.9 * fbm(i / 5.0, j / 5.0, k / 5.0, 3, 41), 0.0, 1.0)
    smoke = np.clip(1.0 - r / smoke_r + 0.4 * tongues, 0.0, 1.0) * puffs * np.clip((t - 0.35) / 0.3, 0.0, 1.0)
    smoke *= (1.0 - t) ** 0.8
    density = 0.6 * np.clip(heat / 0.15, 0.0, 1.0) + 0.8 * smoke
    density[density < 2e-3] = 0.0
    temperature[density == 0.0] = 0.0
    heat[density == 0.0] = 0.0
    out = []
    for name, arr in (("density", density), ("temperature", temperature), ("flame", heat)):
        g = vdb.FloatGrid()
        g.name = name
        g.copyFromArray(arr.astype(np.float32), ijk=(0, 0, 0), tolerance=0.0)
        tr = vdb.createLinearTransform(voxelSize=FIRE_VOXEL)
        tr.translate((-nx / 2 * FIRE_VOXEL, 0.0, -nz / 2 * FIRE_VOXEL))
        g.transform = tr
        g.gridClass = vdb.GridClass.FOG_VOLUME
        out.append(g)
    return out


CUBE_N = 24
CUBE_VOXEL = 0.05
CUBE_VALUES = (("density", 1.0), ("temperature", 6500.0), ("flame", 0.5))


def cube_grids():
    """Constant grids on [0, CUBE_N - 1]^3 (OpenVDB stores them as tiles)."""
    out = []
    for name, value in CUBE_VALUES:
        g = vdb.FloatGrid()
        g.name = name
        g.fill((0, 0, 0), (CUBE_N - 1,) * 3, value, True)
        g.transform = vdb.createLinearTransform(voxelSize=CUBE_VOXEL)
        g.gridClass = vdb.GridClass.FOG_VOLUME
        out.append(g)
    return out


def tiles_grid():
    g = vdb.FloatGrid()
    g.name = "tiles"
    g.fill((0, 0, 0), (127, 127, 127), 0.5, True)  # one level-5 tile (128^3)
    g.fill((-16, 0, 0), (-9, 7, 7), 2.0, True)  # one level-4 tile (8^3)
    acc = g.getAccessor()
    acc.setValueOn((-3, 5, 9), 3.5)
    acc.setValueOn((-2, 5, 9), 1.5)
    acc.setValueOn((130, 2, 2), 0.75)
    t = vdb.createLinearTransform(voxelSize=0.01)
    g.transform = t
    return g


def velocity_grid():
    g = vdb.Vec3SGrid()
    g.name = "velocity"
    g.fill((0, 0, 0), (3, 3, 3), (1.0, 0.0, 0.0), True)
    g.transform = vdb.createLinearTransform(voxelSize=RAMP_VOXEL)
    return g


def describe(grid, samples):
    """What OpenVDB reads back: transform, counts, bbox, range, tiles, sample voxels."""
    t = grid.transform
    o = t.indexToWorld((0, 0, 0))
    vs = t.voxelSize()
    info = {
        "type": grid.valueTypeName,
        "voxel_size": list(vs),
        "index_to_world_origin": list(o),
        "active_voxels": int(grid.activeVoxelCount()),
        "leaf_count": int(grid.leafCount()),
        "background": grid.background if grid.valueTypeName == "float" else None,
    }
    if grid.valueTypeName != "float":
        return info
    bmin, bmax = grid.evalActiveVoxelBoundingBox()
    vmin, vmax = grid.evalMinMax()
    info.update(
        {
            "bbox_min": list(bmin),
            "bbox_max": list(bmax),
            "min": vmin,
            "max": vmax,
        }
    )
    tiles = []
    for it in grid.iterOnValues():
        if it.count > 1:
            tiles.append({"min": list(it.min), "max": list(it.max), "value": it.value, "depth": it.depth})
    info["tiles"] = tiles
    acc = grid.getConstAccessor()
    info["samples"] = [
        {"ijk": list(c), "value": acc.getValue(c), "active": acc.isValueOn(c)} for c in samples
    ]
    return info


def sample_coords(lo, hi, count, salt):
    """Deterministic spread of integer coordinates in [lo, hi]^3 (a Weyl sequence)."""
    out = []
    span = hi - lo + 1
    a = (0.7548776662466927, 0.5698402909980532, 0.4265019972167577)
    for s in range(count):
        c = tuple(lo + int(math.floor(((s + salt) * a[d]) % 1.0 * span)) for d in range(3))
        out.append(c)
    return out


def write_emission(expected):
    """fire.vdb and emission_cube.vdb, and their entries in `expected`."""
    vdb.write(os.path.join(OUT, "fire.vdb"), grids=fire_grids())
    vdb.write(os.path.join(OUT, "emission_cube.vdb"), grids=cube_grids())
    expected["fire.vdb"] = {}
    for g in vdb.readAll(os.path.join(OUT, "fire.vdb"))[0]:
        samples = sample_coords(0, max(FIRE_N) - 1, 100, 5) + [(20, 5, 20), (20, 30, 20)]
        expected["fire.vdb"][g.name] = describe(g, samples)
    expected["emission_cube.vdb"] = {}
    for g in vdb.readAll(os.path.join(OUT, "emission_cube.vdb"))[0]:
        samples = [(0, 0, 0), (23, 23, 23), (24, 0, 0), (11, 12, 13)]
        expected["emission_cube.vdb"][g.name] = describe(g, samples)


def main():
    if not os.path.isdir(OUT):
        sys.exit(f"run from the repository root (no {OUT}/ here)")
    if sys.argv[1:] == ["--emission"]:
        # only the emissive volumes (the others keep their bytes: OpenVDB writes a fresh
        # UUID per run)
        path = os.path.join(OUT, "expected.json")
        with open(path) as f:
            expected = json.load(f)
        write_emission(expected)
        with open(path, "w") as f:
            json.dump(expected, f, indent=1, sort_keys=True)
            f.write("\n")
        for name in ("fire.vdb", "emission_cube.vdb", "expected.json"):
            print(name, os.path.getsize(os.path.join(OUT, name)), "bytes")
        return
    smoke = smoke_grid()
    smoke_half = smoke_grid()
    smoke_half.name = "density_half"
    smoke_half.saveFloatAsHalf = True
    vdb.write(os.path.join(OUT, "smoke.vdb"), grids=[smoke, smoke_half])
    ramp, tiles, vel = ramp_grid(), tiles_grid(), velocity_grid()
    half = ramp_grid()
    half.name = "density_half"
    half.saveFloatAsHalf = True
    vdb.write(os.path.join(OUT, "ramp.vdb"), grids=[ramp, tiles, vel, half])
    vdb.write(os.path.join(OUT, "plume.vdb"), grids=[plume_grid()])

    # read back with OpenVDB and record what it sees
    expected = {"smoke.vdb": {}, "ramp.vdb": {}, "plume.vdb": {}}
    for g in vdb.readAll(os.path.join(OUT, "smoke.vdb"))[0]:
        extra = [(0, 0, 0), (-8, -8, -8), (7, 7, 7), (-9, 0, 0), (8, 3, -2), (27, 27, 27)]
        expected["smoke.vdb"][g.name] = describe(g, sample_coords(-30, 29, 300, 1) + extra)
    for g in vdb.readAll(os.path.join(OUT, "ramp.vdb"))[0]:
        if g.name == "tiles":
            samples = [(0, 0, 0), (127, 127, 127), (64, 3, 100), (128, 0, 0), (-16, 0, 0),
                       (-9, 7, 7), (-17, 0, 0), (-3, 5, 9), (-2, 5, 9), (-4, 5, 9), (130, 2, 2)]
        else:
            samples = sample_coords(0, RAMP_N - 1, 100, 7)
        expected["ramp.vdb"][g.name] = describe(g, samples)
    for g in vdb.readAll(os.path.join(OUT, "plume.vdb"))[0]:
        n = PLUME_N
        samples = sample_coords(0, max(n) - 1, 300, 3) + [(24, 10, 24), (24, 40, 24), (30, 70, 26)]
        expected["plume.vdb"][g.name] = describe(g, samples)
    write_emission(expected)
    expected["ramp.vdb"]["density"]["field"] = {
        "alpha": RAMP_ALPHA,
        "beta": list(RAMP_BETA),
        "origin": [-1.0, -1.15, -1.15],
        "formula": "alpha + beta . (x - origin), x in world units",
    }
    expected["generator"] = {
        "script": "scripts/make_volumes.py",
        "openvdb": ".".join(str(v) for v in vdb.LIBRARY_VERSION),
        "file_format": vdb.FILE_FORMAT_VERSION,
    }
    with open(os.path.join(OUT, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1, sort_keys=True)
        f.write("\n")
    for name in ("smoke.vdb", "ramp.vdb", "plume.vdb", "fire.vdb", "emission_cube.vdb", "expected.json"):
        print(name, os.path.getsize(os.path.join(OUT, name)), "bytes")


if __name__ == "__main__":
    main()
