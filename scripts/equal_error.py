#!/usr/bin/env python3
"""Equal-error comparison of hashbeam against Mitsuba 3 (issue 14): the CPU time each
renderer needs to reach a relative RMSE of 0.05 on the same scene.

    python3 scripts/equal_error.py                  # cornell_fog, smoke, room, 64 px wide
    python3 scripts/equal_error.py --quick          # 32 px wide, smaller reference
    python3 scripts/equal_error.py --scenes cornell_fog --res 128 --ref-spp 16384

For each scene it
1. writes the scene as hashbeam renders it (`hashbeam export --format mitsuba`); spots
   with a smooth falloff (smoke, room) cannot be exported exactly (Mitsuba's spot ramps
   linearly in angle, hashbeam's follows a smoothstep in cosine), so both renderers get
   the scene with hard-edged spots (falloff_start = cone_angle), written to --out;
2. renders the reference: a weighted mean of hashbeam's path tracer and Mitsuba's
   volpath at --ref-spp samples each (two independent seeds each). Both are unbiased
   estimates of the same image, so any fixed weights give an unbiased reference; with
   --ref-weights inverse-variance (the default) each renderer's weight is inversely
   proportional to its whole-image variance (the mean over pixels of the spread of its
   two seeds), which gives the least noisy reference; --ref-weights equal takes both at
   1/2 (favouring neither: a systematic difference counts against both alike). The
   reference's own noise (the weighted spread of its four parts) is subtracted from
   every squared error, and the two renderers' references are compared (their relative
   difference beyond noise is printed: it is the floor no contender can go below);
3. runs each contender at doubling budgets (Mitsuba's by 4: its `ldsampler` renders
   4^k samples per pixel) until it reaches the target (or --max-cpu):
   Mitsuba `volpath` (scalar_rgb, rendered by a child Python: the CPU time of importing
   mitsuba there is measured once and subtracted), hashbeam `path`, hashbeam
   `photon` at the scene's photon settings before the automatic balance (`render.photons`
   / `render.pass_spp` where the scene sets them, else the counts the shipped scene set
   before it left them to the balance -- cornell_fog and smoke 200 000 x 1, room
   150 000 x 2 -- else 200 000 and 1: the defaults a user got until then, given as
   explicit flags), hashbeam `photon` at 100 000 photons x 4 camera samples per pass
   (the tuned setting of issue 14), and hashbeam `photon` with the automatic balance
   (README "Photon and camera balance": the scene's own defaults, no count flags, when
   the scene sets neither count, as the shipped scenes do; else `--photons auto
   --pass-spp auto`); each with --threads 2;
4. measures the child process's CPU seconds (user + sys, os.wait4: scene loading
   included) and the relative RMSE, sqrt(mean((image - ref)^2)) / mean(ref) over all
   pixels and channels, on the whole image and on a named region (cornell_fog: the
   caustic cone below the glass ball; smoke: the plume; room: the sunlit patch and its
   beam), and interpolates (log-log, RMSE ~ t^-1/2 between the bracketing runs) the
   CPU time at the target; a target not reached is extrapolated from the last run with
   t^-1/2 and marked `~`, `>` when the error stopped falling (bias).

With --reuse-ref the reference parts of an earlier run in --out are read instead of
rendered when they were made from the same prepared scene (its JSON less the photon-only
render settings, which the references do not read, and its XML byte for byte), resolution, --ref-spp, seeds and threads (recorded beside them in
NAME_ref.json); otherwise they are rendered and recorded.

The Mitsuba virtual environment is made as scripts/mitsuba/compare.sh makes it
(target/mitsuba-venv, or $MITSUBA_VENV; Mitsuba 3.9.1 from pip). Prints progress and
the table (markdown); writes it to --out/table.md.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
MITSUBA_VERSION = "3.9.1"

# The shipped scenes' photons and camera samples per pass before they left both to the
# automatic balance (issue 14): the "before the balance" contender.
BEFORE_BALANCE = {"cornell_fog": (200000, 1), "smoke": (200000, 1), "room": (150000, 2)}

# Regions in image fractions (x0, y0, x1, y1; y from the top), chosen on the reference.
REGIONS = {
    "cornell_fog": ("caustic cone", None),  # projected from the scene (below)
    "smoke": ("plume", (0.35, 0.2, 0.65, 0.85)),
    "room": ("sunlit patch and beam", (0.0, 0.35, 0.45, 1.0)),
}


def venv_python():
    venv = os.environ.get("MITSUBA_VENV", os.path.join(ROOT, "target", "mitsuba-venv"))
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        print(f"creating the Mitsuba venv in {venv}", flush=True)
        subprocess.run([sys.executable, "-m", "venv", venv], check=True)
    ok = subprocess.run([py, "-c", "import mitsuba, numpy"], capture_output=True).returncode == 0
    if not ok:
        print(f"installing mitsuba=={MITSUBA_VERSION} numpy", flush=True)
        subprocess.run([os.path.join(venv, "bin", "pip"), "install", "--quiet",
                        f"mitsuba=={MITSUBA_VERSION}", "numpy"], check=True)
    return venv, py


def reexec_in_venv():
    """Runs this script under the venv's Python (which has numpy and mitsuba)."""
    venv, py = venv_python()
    if os.path.realpath(sys.prefix) != os.path.realpath(venv):
        os.execv(py, [py, os.path.abspath(__file__)] + sys.argv[1:])
    return venv


def run_cpu(cmd, mitsuba=False):
    """Runs cmd; returns the CPU seconds (user + sys) of the child and its wall time
    (for a Mitsuba worker, less the CPU time of Python importing mitsuba)."""
    t0 = time.time()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    err = p.stderr.read().decode(errors="replace")
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}):\n{err[-2000:]}")
    cpu = ru.ru_utime + ru.ru_stime
    return (max(cpu - MI_IMPORT_CPU, 0.0) if mitsuba else cpu), time.time() - t0


def absolutise(desc, base):
    """Rewrites the relative file paths of a scene description against `base`."""
    for key in ("media", "shapes", "lights"):
        for e in desc.get(key, []):
            f = e.get("file")
            if isinstance(f, str) and not os.path.isabs(f):
                e["file"] = os.path.normpath(os.path.join(base, f))


def prepare(name, out, res):
    """The scene as both renderers get it (hard-edged spots), as JSON and XML."""
    src = os.path.join(ROOT, "scenes", f"{name}.json")
    with open(src) as f:
        desc = json.load(f)
    absolutise(desc, os.path.dirname(src))
    changed = []
    for i, l in enumerate(desc.get("lights", [])):
        if l.get("type") == "spot" and "falloff_start" in l:
            if l["falloff_start"] != l.get("cone_angle", 30):
                changed.append(f"lights[{i}]")
            l["falloff_start"] = l.get("cone_angle", 30)
    desc["camera"]["resolution"] = [res, res * desc["camera"]["resolution"][1]
                                    // desc["camera"]["resolution"][0]]
    js = os.path.join(out, f"{name}.json")
    with open(js, "w") as f:
        json.dump(desc, f, indent=1)
    xml = os.path.join(out, f"{name}.xml")
    r = subprocess.run([HASHBEAM, "export", "--format", "mitsuba", js, "-o", xml],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return js, xml, desc, changed


# render settings the path-traced and Mitsuba references do not read
PHOTON_ONLY = ("passes", "photons", "pass_spp", "k", "r_max", "final_gather",
               "single_scatter", "boundary_correction", "integrator")


def scene_hash(desc):
    """The prepared scene without its photon-only render settings."""
    import hashlib
    d = json.loads(json.dumps(desc))
    for k in PHOTON_ONLY:
        d.get("render", {}).pop(k, None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def file_hash(path):
    import hashlib
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def read_exr(path):
    import mitsuba as mi
    import numpy as np
    return np.array(mi.Bitmap(path), dtype=np.float64)[:, :, :3]


class Contender:
    def __init__(self, label, make):
        self.label, self.make = label, make


def hb_cmd(js, exr, seed, threads, extra):
    return [HASHBEAM, "render", js, "-o", exr, "--force", "--threads", str(threads),
            "--seed", str(seed)] + extra


# Mitsuba renders in a child Python (the `mitsuba` command hung on this machine); the
# CPU time of importing mitsuba in it (MI_IMPORT_CPU, measured once) is subtracted.
MI_WORKER = """
import sys, drjit as dr, mitsuba as mi
mi.set_variant("scalar_rgb")
xml, exr, seed, threads, spp = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
if spp != "0":
    dr.set_thread_count(threads)
    scene = mi.load_file(xml, spp=spp, seed=str(seed))
    mi.Bitmap(mi.render(scene, seed=seed)).write(exr)
"""
MI_IMPORT_CPU = 0.0


def mi_cmd(venv, xml, exr, seed, threads, spp):
    return [os.path.join(venv, "bin", "python"), "-c", MI_WORKER, xml, exr, str(seed),
            str(threads), str(spp)]


def region_mask(name, desc, shape):
    import numpy as np
    h, w = shape[:2]
    label, box = REGIONS.get(name, ("whole image", (0, 0, 1, 1)))
    if box is None:
        box = caustic_box(desc)
    x0, y0, x1, y1 = box
    m = np.zeros((h, w), dtype=bool)
    m[int(y0 * h): max(int(y0 * h) + 1, int(math.ceil(y1 * h))),
      int(x0 * w): max(int(x0 * w) + 1, int(math.ceil(x1 * w)))] = True
    return label, box, m


def caustic_box(desc):
    """cornell_fog: the image box of the light focused below the glass ball (the cone
    from the ball's lower half to its focus and the floor), projected by the camera."""
    import numpy as np
    cam = desc["camera"]
    ball = next(s for s in desc["shapes"] if s.get("type") == "sphere")
    c, r = np.array(ball["center"], float), float(ball["radius"])
    eye, at = np.array(cam["position"], float), np.array(cam["look_at"], float)
    fwd = (at - eye) / np.linalg.norm(at - eye)
    right = np.cross(fwd, [0, 1, 0]); right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    t = math.tan(math.radians(cam.get("fov", 40)) / 2)
    w, h = cam["resolution"]
    pts = []
    for y in np.linspace(0.0, c[1], 6):
        rr = r * 0.6 * (1 - y / c[1]) + 0.1 * r
        for dx, dz in ((-rr, 0), (rr, 0), (0, -rr), (0, rr)):
            pts.append(c + np.array([dx, y - c[1], dz]))
    xs, ys = [], []
    for p in pts:
        d = p - eye
        z = d @ fwd
        xs.append(0.5 + 0.5 * (d @ right) / (z * t * w / h))
        ys.append(0.5 - 0.5 * (d @ up) / (z * t))
    return (max(0, min(xs)), max(0, min(ys)), min(1, max(xs)), min(1, max(ys)))


def rel_rmse(img, ref, var_ref, mask=None):
    import numpy as np
    if mask is not None:
        img, ref, var_ref = img[mask], ref[mask], var_ref[mask]
    mse = float(np.mean((img - ref) ** 2) - np.mean(var_ref))
    return math.sqrt(max(mse, 0.0)) / float(np.mean(ref))


def time_to(points, target):
    """CPU time at which the error reaches `target`: log-log interpolation between the
    bracketing runs; (value, mark) with mark '' / '~' (extrapolated) / '>' (stalled)."""
    pts = sorted(points)
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if e0 > target >= e1 and e1 > 0:
            a = math.log(e1 / e0) / math.log(t1 / t0)
            return t0 * math.exp(math.log(target / e0) / a), ""
    if pts and pts[0][1] <= target:
        return pts[0][0] * (pts[0][1] / target) ** 2, "~"
    t, e = pts[-1]
    if len(pts) >= 2 and pts[-1][1] > 0.8 * pts[-2][1]:
        return t, ">"
    return t * (e / target) ** 2, "~"


def fmt(v):
    t, mark = v
    if mark == ">":
        return f"> {t:.0f} (stalls)"
    return f"{mark}{t:.1f}" if t < 100 else f"{mark}{t:.0f}"


def main():
    venv = reexec_in_venv()
    import numpy as np
    import mitsuba as mi
    mi.set_variant("scalar_rgb")

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenes", default="cornell_fog,smoke,room")
    ap.add_argument("--res", type=int, default=None, help="image width, height by aspect (64)")
    ap.add_argument("--ref-spp", type=int, default=None, help="reference spp per renderer (8192)")
    ap.add_argument("--target", type=float, default=0.05)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-cpu", type=float, default=None,
                    help="stop a contender's doubling after a run of this many CPU s (60)")
    ap.add_argument("--quick", action="store_true",
                    help="32 pixels wide, 2048 reference spp, 10 CPU s per contender run")
    ap.add_argument("--out", default=os.path.join(ROOT, "target", "equal-error"))
    ap.add_argument("--hashbeam", default=os.path.join(ROOT, "target", "release", "hashbeam"))
    ap.add_argument("--ref-weights", choices=["inverse-variance", "equal"],
                    default="inverse-variance",
                    help="how the two renderers' references are combined (inverse-variance)")
    ap.add_argument("--reuse-ref", action="store_true",
                    help="reuse the reference parts in --out made with the same scene, "
                         "resolution, --ref-spp, seeds and threads")
    a = ap.parse_args()
    quick = (32, 2048, 10.0) if a.quick else (64, 8192, 60.0)
    a.res = a.res or quick[0]
    a.ref_spp = a.ref_spp or quick[1]
    a.max_cpu = a.max_cpu or quick[2]
    global HASHBEAM
    HASHBEAM = a.hashbeam
    if not os.path.exists(HASHBEAM):
        print("building hashbeam (cargo build --release)", flush=True)
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    os.makedirs(a.out, exist_ok=True)
    global MI_IMPORT_CPU
    MI_IMPORT_CPU = min(run_cpu(mi_cmd(venv, "-", "-", 0, 1, 0))[0] for _ in range(3))
    print(f"CPU time of Python importing mitsuba (subtracted): {MI_IMPORT_CPU:.2f} s", flush=True)
    head_extra = f"; mitsuba import {MI_IMPORT_CPU:.2f} CPU s subtracted"
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    head = (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {a.res} px wide; "
            f"{a.threads} threads each; target relative RMSE {a.target}; reference "
            f"{a.ref_spp} spp per renderer; Mitsuba {mi.__version__} scalar_rgb volpath; "
            f"uptime at start: {uptime}{head_extra}")
    print(head, flush=True)
    rows = []
    for name in a.scenes.split(","):
        js, xml, desc, changed = prepare(name, a.out, a.res)
        if changed:
            print(f"{name}: hard-edged spots for both renderers ({', '.join(changed)})", flush=True)
        st = desc.get("render", {})
        # reference: 2 seeds x 2 renderers (reused with --reuse-ref when made alike)
        parts = {"hashbeam": [], "mitsuba": []}
        t_ref = time.time()
        seeds = [9000, 9001]
        meta_path = os.path.join(a.out, f"{name}_ref.json")
        meta = {"scene": scene_hash(desc), "scene_xml": file_hash(xml), "res": a.res,
                "ref_spp": a.ref_spp, "seeds": seeds, "threads": a.threads,
                "mitsuba": mi.__version__}
        reuse = False
        if a.reuse_ref and os.path.exists(meta_path):
            with open(meta_path) as f:
                reuse = json.load(f) == meta
            print(f"{name}: reference parts {'reused' if reuse else 'made differently: rendering'}",
                  flush=True)
        for s, seed in enumerate(seeds):
            exr = os.path.join(a.out, f"{name}_ref_hb{s}.exr")
            if not reuse:
                run_cpu(hb_cmd(js, exr, seed, a.threads,
                               ["--integrator", "path", "--spp", str(a.ref_spp // 2)]))
            parts["hashbeam"].append(read_exr(exr))
            exr = os.path.join(a.out, f"{name}_ref_mi{s}.exr")
            if not reuse:
                run_cpu(mi_cmd(venv, xml, exr, seed, a.threads, a.ref_spp // 2), True)
            parts["mitsuba"].append(read_exr(exr))
            print(f"{name}: reference part {s + 1}/2 ({time.time() - t_ref:.0f} s)", flush=True)
        if not reuse:
            with open(meta_path, "w") as f:
                json.dump(meta, f)
        hb_ref = (parts["hashbeam"][0] + parts["hashbeam"][1]) / 2
        mi_ref = (parts["mitsuba"][0] + parts["mitsuba"][1]) / 2
        # variance of each half-mean pair: (a - b)^2 / 4 estimates var(mean of 2)
        var_hb = (parts["hashbeam"][0] - parts["hashbeam"][1]) ** 2 / 4
        var_mi = (parts["mitsuba"][0] - parts["mitsuba"][1]) ** 2 / 4
        n_hb, n_mi = float(np.mean(var_hb)), float(np.mean(var_mi))
        w_hb = 0.5
        if a.ref_weights == "inverse-variance" and n_hb > 0 and n_mi > 0:
            w_hb = n_mi / (n_hb + n_mi)
        w_mi = 1.0 - w_hb
        ref = w_hb * hb_ref + w_mi * mi_ref
        var_ref = w_hb ** 2 * var_hb + w_mi ** 2 * var_mi
        print(f"{name}: reference noise of each part: hashbeam "
              f"{math.sqrt(n_hb) / float(np.mean(hb_ref)):.4f}, Mitsuba "
              f"{math.sqrt(n_mi) / float(np.mean(mi_ref)):.4f}; weights {w_hb:.3f} / "
              f"{w_mi:.3f} ({a.ref_weights})", flush=True)
        label, box, mask = region_mask(name, desc, ref.shape)
        floor = rel_rmse(hb_ref, mi_ref, var_hb + var_mi)
        floor_r = rel_rmse(hb_ref, mi_ref, var_hb + var_mi, mask)
        mean_diff = (hb_ref.mean() - mi_ref.mean()) / ref.mean()
        noise = math.sqrt(float(np.mean(var_ref))) / float(np.mean(ref))
        box = tuple(round(float(v), 2) for v in box)
        print(f"{name}: reference noise {noise:.4f}; hashbeam vs Mitsuba references: mean "
              f"{100 * mean_diff:+.2f} %, relative RMSE beyond noise {floor:.4f} (image), "
              f"{floor_r:.4f} ({label}, box {box})", flush=True)
        # the settings before the balance: the scene's counts where it sets them, else
        # the shipped scene's counts before it left them to the balance, else the old
        # defaults (200 000 x 1)
        photons, pass_spp = BEFORE_BALANCE.get(name, (200000, 1))
        photons = st.get("photons", photons)
        pass_spp = st.get("pass_spp", pass_spp)
        # the scene's own defaults are the balance when it sets neither count
        balance_default = "photons" not in st and "pass_spp" not in st
        balance_label = ("hashbeam photon, the scene's defaults (automatic balance)"
                         if balance_default else "hashbeam photon, automatic balance")
        balance_flags = [] if balance_default else ["--photons", "auto", "--pass-spp", "auto"]
        contenders = [
            ("Mitsuba volpath", lambda n, exr, seed: mi_cmd(venv, xml, exr, seed, a.threads, n), 4),
            ("hashbeam path", lambda n, exr, seed: hb_cmd(js, exr, seed, a.threads,
                                                          ["--integrator", "path", "--spp", str(n)]), 4),
            (f"hashbeam photon, before the balance: {photons // 1000}k x {pass_spp} spp per pass",
             lambda n, exr, seed: hb_cmd(js, exr, seed, a.threads,
                                         ["--integrator", "photon", "--passes", str(n),
                                          "--photons", str(photons),
                                          "--pass-spp", str(pass_spp)]), 1),
            ("hashbeam photon, 100k x 4 spp per pass",
             lambda n, exr, seed: hb_cmd(js, exr, seed, a.threads,
                                         ["--integrator", "photon", "--passes", str(n),
                                          "--photons", "100000", "--pass-spp", "4"]), 1),
            (balance_label,
             lambda n, exr, seed: hb_cmd(js, exr, seed, a.threads,
                                         ["--integrator", "photon", "--passes", str(n)]
                                         + balance_flags), 1),
        ]
        res = []
        for label_c, make, n0 in contenders:
            pts, pts_r, n, k = [], [], n0, 0
            while True:
                exr = os.path.join(a.out, f"{name}_c{len(res)}_{n}.exr")
                cpu, wall = run_cpu(make(n, exr, 100 + k), label_c.startswith("Mitsuba"))
                img = read_exr(exr)
                e, er = rel_rmse(img, ref, var_ref), rel_rmse(img, ref, var_ref, mask)
                pts.append((cpu, e))
                pts_r.append((cpu, er))
                print(f"{name}: {label_c}: budget {n}: {cpu:.1f} CPU s ({wall:.1f} s wall), "
                      f"rel. RMSE {e:.4f} image, {er:.4f} {label}", flush=True)
                k += 1
                if (e <= a.target and er <= a.target) or cpu >= a.max_cpu:
                    break
                # Mitsuba's ldsampler renders 4^k samples per pixel (it rounds other counts
                # up): its budgets step by 4 so that no two runs render the same count
                n *= 4 if label_c.startswith("Mitsuba") else 2
            res.append((label_c, time_to(pts, a.target), time_to(pts_r, a.target)))
        rows.append((name, label, noise, floor, res, (w_hb, a.ref_weights)))
    lines = [head, "",
             "CPU seconds to reach relative RMSE " + f"{a.target}"
             + " (`~` extrapolated with t^-1/2 from the last run, `> t (stalls)` the error "
             "stopped falling: bias):", ""]
    names = [c[0] for c in rows[0][4]]
    lines.append("| scene | region | " + " | ".join(names) + " |")
    lines.append("|---|---|" + "---|" * len(names))
    for name, label, noise, floor, res, _ in rows:
        lines.append(f"| {name} | whole image | " + " | ".join(fmt(r[1]) for r in res) + " |")
        lines.append(f"| {name} | {label} | " + " | ".join(fmt(r[2]) for r in res) + " |")
    lines.append("")
    for name, label, noise, floor, res, (w, how) in rows:
        lines.append(f"- {name}: reference noise {noise:.4f} (relative RMSE, subtracted; "
                     f"weights hashbeam {w:.3f} / Mitsuba {1 - w:.3f}, {how}); "
                     f"hashbeam's and Mitsuba's references differ by {floor:.4f} beyond noise")
    table = "\n".join(lines)
    print("\n" + table)
    with open(os.path.join(a.out, "table.md"), "w") as f:
        f.write(table + "\n")
    return 0


HASHBEAM = None

if __name__ == "__main__":
    sys.exit(main())
