#!/usr/bin/env python3
"""Renders the Mitsuba 3 scenes of scenes/mitsuba/ with Mitsuba 3 (variant scalar_rgb) and
with hashbeam's importer, K independent seeds each, and compares the images:

* image means per channel: |mean_hashbeam - mean_mitsuba| / se, the standard error
  combined from the spread of the K per-seed means of each renderer (must be < 4);
* 8x8 blocks: the fraction of blocks (and channels) whose difference exceeds 3 combined
  standard errors (estimated the same way, per block). With K seeds per renderer the
  statistic is Student-t with about 2K - 2 degrees of freedom: about 1 % of the blocks
  exceed 3 se by chance; the check fails above 6 %.

`export:NAME` entries (default: `export:cornell_fog`) compare an *exported* scene: hashbeam
renders scenes/NAME.json itself, Mitsuba the XML that `hashbeam export --format mitsuba`
writes from it (README.md, "Against Mitsuba 3").

Run it through scripts/mitsuba/compare.sh (which makes the virtual environment).
Mitsuba is never run by `cargo test`.
"""

import argparse
import os
import struct
import subprocess
import sys
import time

import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCENES = ["cbox.xml", "simple.xml", "fog.xml", "smoke.xml", "export:cornell_fog"]
# `--scenes sky.xml` (an envmap) is not in the default list: it shows a known difference
# of conventions (README.md, "Mitsuba 3 scenes": Mitsuba samples the image rows at
# v = i / (h - 1), hashbeam treats them as cells), which makes it fail.
MEAN_Z = 4.0
BLOCK_Z = 3.0
BLOCK_FRACTION = 0.06


def write_vol(path, n=16):
    """A smooth density blob on an n^3 cell-centred grid, zero at the grid's faces
    (the same field as tests/mitsuba_import.rs writes)."""
    c = (np.arange(n) + 0.5) / n
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    r2 = (x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.5) ** 2
    d = np.clip(1.0 - r2 / 0.2, 0.0, None) ** 2 * (1.0 + 0.5 * np.sin(9.0 * x))
    d[0, :, :] = d[-1, :, :] = d[:, 0, :] = d[:, -1, :] = d[:, :, 0] = d[:, :, -1] = 0.0
    head = b"VOL" + bytes([3]) + struct.pack("<5i", 1, n, n, n, 1)
    head += struct.pack("<6f", 0, 0, 0, 1, 1, 1)
    with open(path, "wb") as f:
        f.write(head + d.astype("<f4").tobytes())


def write_sky(path, w=64, h=32):
    """A lat-long sky for sky.xml, smooth and periodic in u (so that hashbeam's pixel
    lookup and Mitsuba's bilinear one integrate to nearly the same light): red follows
    the azimuth, blue the height, so a wrong orientation or rotation shows on the lit
    sphere and floor; a Gaussian sun (peak 4, 2 pixels wide)."""
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    uu, vv = np.meshgrid(u, v)
    sun = 4.0 * np.exp(-(((uu - 0.3) * w) ** 2 + ((vv - 0.25) * h) ** 2) / (2 * 2.0**2))
    img = np.stack(
        [0.6 + 0.4 * np.sin(2 * np.pi * uu) + sun,
         0.5 + 0.0 * uu + sun,
         0.3 + 0.5 * np.cos(0.5 * np.pi * vv) ** 2 + sun],
        axis=-1,
    )
    mi.Bitmap(img.astype(np.float32)).write(path)


def blocks(img, nb=8):
    h, w, _ = img.shape
    bh, bw = h // nb, w // nb
    return img[: bh * nb, : bw * nb].reshape(nb, bh, nb, bw, 3).mean(axis=(1, 3))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hashbeam", default=os.path.join(ROOT, "target/release/hashbeam"))
    ap.add_argument("--out", default=os.path.join(ROOT, "target/mitsuba-compare"))
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--fast", action="store_true", help="32x32, 32 spp, 6 seeds")
    ap.add_argument("--scenes", default=",".join(SCENES))
    a = ap.parse_args()
    if a.fast:
        a.res, a.spp, a.seeds = 32, 32, 6
    os.makedirs(a.out, exist_ok=True)
    vol = os.path.join(a.out, "smoke.vol")
    write_vol(vol)
    sky = os.path.join(a.out, "sky.exr")
    write_sky(sky)
    lines = [f"res {a.res}x{a.res}, {a.spp} spp, {a.seeds} seeds per renderer; "
             f"mitsuba {mi.__version__} scalar_rgb; uptime: "
             + subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()]
    ok = True
    for name in a.scenes.split(","):
        path = os.path.join(ROOT, "scenes", "mitsuba", name)
        params = {"res": str(a.res), "spp": str(a.spp)}
        json_scene = None
        if name.startswith("export:"):
            # hashbeam renders the JSON scene, Mitsuba the XML exported from it
            base = name[len("export:"):]
            json_scene = os.path.join(ROOT, "scenes", base + ".json")
            path = os.path.join(a.out, base + "_exported.xml")
            subprocess.run([a.hashbeam, "export", "--format", "mitsuba", json_scene, "-o", path],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            params = {"width": str(a.res), "height": str(a.res), "spp": str(a.spp)}
            name = base + "_exported.xml"
        if name == "smoke.xml":
            params["volfile"] = vol
        if name == "sky.xml":
            params["envfile"] = sky
        t0 = time.time()
        scene = mi.load_file(path, **params)
        mit = np.stack([np.array(mi.render(scene, seed=s, spp=a.spp))[:, :, :3]
                        for s in range(a.seeds)])
        t_mi = time.time() - t0
        t0 = time.time()
        hb = []
        for s in range(a.seeds):
            exr = os.path.join(a.out, f"{name[:-4]}_hb_{s}.exr")
            cmd = [a.hashbeam, "render", json_scene or path, "-o", exr, "--force",
                   "--seed", str(1000 + s)]
            if json_scene:
                cmd += ["--integrator", "path", "--spp", str(a.spp),
                        "--resolution", f"{a.res}x{a.res}"]
            else:
                for k, v in params.items():
                    cmd += ["-D", f"{k}={v}"]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            hb.append(np.array(mi.Bitmap(exr))[:, :, :3])
        hb = np.stack(hb)
        t_hb = time.time() - t0
        k = a.seeds
        # image means
        ma, mb = hb.mean(axis=(1, 2)), mit.mean(axis=(1, 2))
        diff = ma.mean(0) - mb.mean(0)
        se = np.sqrt(ma.var(0, ddof=1) / k + mb.var(0, ddof=1) / k)
        z = np.where(se > 0, diff / np.where(se > 0, se, 1), 0)
        # blocks
        ba = np.stack([blocks(i) for i in hb])
        bb = np.stack([blocks(i) for i in mit])
        bd = ba.mean(0) - bb.mean(0)
        bse = np.sqrt(ba.var(0, ddof=1) / k + bb.var(0, ddof=1) / k)
        flat = (bse == 0) & (np.abs(bd) < 1e-6)
        bz = np.abs(bd) / np.where(bse > 0, bse, 1e-30)
        bz[flat] = 0
        frac = float((bz > BLOCK_Z).mean())
        good = bool(np.all(np.abs(z) < MEAN_Z) and frac <= BLOCK_FRACTION)
        ok &= good
        lines.append(
            f"{name:11s} {'ok  ' if good else 'FAIL'} mean hashbeam "
            + " ".join(f"{v:.5f}" for v in ma.mean(0))
            + " mitsuba " + " ".join(f"{v:.5f}" for v in mb.mean(0))
            + " z " + " ".join(f"{v:+.2f}" for v in z)
            + f"; blocks > {BLOCK_Z:g} se: {100 * frac:.1f} % (worst {bz.max():.1f} se)"
            + f"; time hashbeam {t_hb:.1f} s, mitsuba {t_mi:.1f} s"
        )
        print(lines[-1], flush=True)
        np.save(os.path.join(a.out, f"{name[:-4]}_hashbeam.npy"), hb.mean(0))
        np.save(os.path.join(a.out, f"{name[:-4]}_mitsuba.npy"), mit.mean(0))
    lines.append("all scenes agree" if ok else "DISAGREEMENT")
    with open(os.path.join(a.out, "report.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print(lines[0])
    print(lines[-1])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
