#!/usr/bin/env python3
"""The vdb_isofit benchmark driver (issue 4). Python 3, standard library only.

One command runs every case and regenerates docs/BENCHMARKS.md:

    cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2
    python3 bench/run_bench.py                # all cases (fetches the real scans with bench/fetch_data.sh)
    python3 bench/run_bench.py --smoke --check  # smallest case only, checks every metric (CTest bench-smoke)

The issue-4 cases (synthetic, brain, skull) also run with 1 and 2 threads (scaling); the issue-8 cases (four
more scans, six volumes made from meshes with `vdb_isofit_synth mesh`, every voxel size other than 1) run once.

For every case it
  1. makes the input .vdb: synthetic volumes with tools/vdb_isofit_synth, real scans fetched from Debian
     packages by bench/fetch_data.sh (into BENCH_DATA_DIR, default bench/data) and converted with tools/vdb_isofit_convert (cached in OUT/inputs);
  2. runs each tool as a separate whole process under GNU time (`/usr/bin/time -v`: wall seconds, peak RSS):
     - vdb_isofit with default settings, and with --threads 1 and --threads 2 (scaling; outputs compared
       byte for byte: the same mesh for any thread count);
     - the reference: bench/mc_reference, full-resolution marching cubes (volumeToMesh, adaptivity 0,
       quads split), same volume and iso;
     - OpenVDB's adaptive mesher (mc_reference --adaptivity A), with A searched (bisection, a few runs) so
       that its triangle count is about vdb_isofit's (20% of the reference's when vdb_isofit failed);
  3. compares every output against the reference with bench/mesh_compare and collects vdb_isofit's
     --stats JSON;
  3b. (issue 8) meshes the same samples with a primal marching cubes, VTK's vtkFlyingEdges3D
     (bench/primal_mc.py, on the dense block `mc_reference --dense` writes), and compares OpenVDB's MC, the
     adaptive mesher and vdb_isofit against it; needs python3-vtk9 (scripts/install_deps.sh --bench): required
     for a full run, skipped with a note under --smoke when VTK is missing (CI), or with --no-primal;
  4. writes OUT/results.json and the report (docs/BENCHMARKS.md, or OUT/BENCHMARKS.md with --smoke), keeping
     the lead's hand-written section between the markers <!-- lead-notes:begin --> and <!-- lead-notes:end -->.

A vdb_isofit failure is recorded in the report (exit status, last lines of stderr), not fatal. A failure of
the reference or of the comparison tool is fatal with --check (the benchmark would mean nothing).

Brain iso-value rule (ch2bet.nii.gz, skull-stripped T1, background exactly 0): iso = bg + (P1 - bg) / 2,
where bg is the smallest voxel value (the background) and P1 the 1st percentile of the voxels above bg,
i.e. halfway between the background and the darkest tissue. The histogram has an almost empty valley
between 0 and the tissue (which starts near 28), and this value falls in it; it is computed from the file
by this script (iso_rule_from_nifti), not typed in.
"""
import argparse
import datetime
import gzip
import hashlib
import json
import math
import os
import platform
import re
import shutil
import struct
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
GNU_TIME = "/usr/bin/time"
TIMEOUT_S = 1800  # per process; --timeout

# name, how to make the input, iso (None: computed by the rule), whether it is a Table-1 case
CASES = [
    {"name": "shell", "synth": ["shell"], "iso": 500.0, "volume": "128^3", "topology": (2, 0),
     "source": "synthetic: thin spherical shell, wall 3 voxels, CT-like"},
    {"name": "torus", "synth": ["torus"], "iso": 500.0, "volume": "128^3", "topology": (1, 1),
     "source": "synthetic: tilted solid torus, CT-like"},
    {"name": "vessel256", "synth": ["vessel"], "iso": 500.0, "volume": "256^3", "topology": (1, 0),
     "source": "synthetic: amphora-like open vessel, wall 3 voxels, CT-like"},
    {"name": "vessel512", "synth": ["vessel", "--size", "512"], "iso": 500.0, "volume": "512^3", "topology": (1, 0),
     "source": "synthetic: the same vessel at half the voxel size (scaling)"},
    {"name": "brain", "scan": "ch2bet.nii.gz", "iso": None, "volume": "181x217x181",
     "source": "MRI T1, skull-stripped Colin27 (Debian mricron-data)",
     # the opt-in path for guard-limited one-level runs, measured next to the default
     "variants": [("vdb_isofit --coarsen-base", ["--coarsen-base"])]},
    {"name": "skull", "scan": "skull_2.9.inr", "iso": 2.9, "volume": "64^3",
     "source": "CT skull, anisotropic voxels (Debian libcgal-demo)"},
    # Issue 8: cases the project does not tune to, every voxel size other than 1 (bench/fetch_data.sh).
    {"name": "macaque", "scan": "inia19-t1-brain.nii.gz", "iso": None, "volume": "168x206x128", "scaling": False,
     "source": "MRI T1, INIA19 rhesus macaque brain, voxel 0.5 mm (Debian mricron-data)"},
    {"name": "aniso_head", "scan": "aniso_vox.nii.gz", "iso": "otsu", "volume": "58x58x24", "scaling": False,
     "source": "MRI head, anisotropic 4 x 4 x 5 mm voxels, noisy background (Debian python3-dipy; its sform "
               "kept in the grid's transform)"},
    {"name": "liver", "scan": "liver.inr.gz", "iso": 191.0, "volume": "438x353x165", "scaling": False,
     "iso_rule": "midway between the labels 127 (vessels) and 255 (liver): the liver without its vessels",
     "source": "CT label map (0 air, 127 vessels, 255 liver), voxels 0.617 x 0.617 x 1.333 (Debian libcgal-demo)"},
    {"name": "wm_tracts", "scan": "JHU-WhiteMatter-labels-2mm.nii.gz", "iso": 0.5, "volume": "91x109x91",
     "scaling": False, "iso_rule": "0.5: any label (labels are integers 1..48, background 0)",
     "source": "label map of 48 white-matter tracts, 2 mm: thin features, narrow gaps, many handles "
               "(Debian mricron-data JHU atlas)"},
    {"name": "bunny_ls", "mesh": ("bunny00.off", 1.0, 0.005, True), "volume": "205x203x161 (band)",
     "scaling": False, "source": "level set (meshToLevelSet, half width 3) of CGAL's bunny00.off, voxel 0.005: "
                                 "narrow gap between the ears"},
    {"name": "bunny_fog", "mesh": ("bunny00.off", 1.0, 0.005, False), "volume": "211x209x167", "scaling": False,
     "source": "CT-like fog (blur 1 voxel, noise 2%) of the same bunny, voxel 0.005"},
    {"name": "armadillo_ls", "mesh": ("armadillo.off", 5.0, 3.7, True), "volume": "177x211x161 (band)",
     "scaling": False, "source": "level set of CGAL's armadillo.off scaled x5, voxel 3.7: fingers, ears, claws"},
    {"name": "armadillo_fog", "mesh": ("armadillo.off", 5.0, 3.7, False), "volume": "183x217x167",
     "scaling": False, "source": "CT-like fog of the same armadillo, voxel 3.7"},
    {"name": "hand_ls", "mesh": ("hand.off", 1.0, 0.005, True), "volume": "181x165x205 (band)", "scaling": False,
     "source": "level set of CGAL's hand.off, voxel 0.005: fingers with narrow gaps"},
    {"name": "femur_fog", "mesh": ("femur.off", 1.0, 0.004, False), "volume": "111x97x261", "scaling": False,
     "source": "CT-like fog of CGAL's femur.off, voxel 0.004: a long thin shaft"},
    # Session 17: shapes the cases above lack (found on volumes made for a check, not tuned to).
    {"name": "camel_fog", "mesh": ("camel.off", 1.0, 0.004, False), "volume": "89x257x261", "scaling": False,
     "source": "CT-like fog of CGAL's camel.off, voxel 0.004: legs and tail 1-3 voxels apart, which max "
               "dilation joins (the guard keeps level 0 alone)"},
    {"name": "knot_ls", "mesh": ("knot2.off", 1.0, 0.004, True), "volume": "193x255x121 (band)", "scaling": False,
     "source": "level set of CGAL's knot2.off, voxel 0.004: two linked knotted tubes (genus 1 each), thin "
               "in a wide box"},
]
SMOKE_CASE = "torus"

# Metrics every comparison must produce (checked by --check).
MESH_KEYS = ["vertices", "triangles", "min_angle_mean_deg", "min_angle_below_10", "min_angle_below_20",
             "min_angle_below_30", "valence6", "closed", "manifold", "components", "genus",
             "significant_components", "significant_genus"]
DIST_KEYS = ["mean", "rms", "max", "mean_voxels", "rms_voxels", "max_voxels", "mean_pct_diag",
             "rms_pct_diag", "max_pct_diag"]


# ------------------------------------------------------------------------------------------ helpers
def log(msg):
    print("run_bench: " + msg, file=sys.stderr, flush=True)


def parse_gnu_time(path):
    """Wall seconds and peak RSS (MB) from `time -v -o path`."""
    out = {"wall_s": None, "peak_mb": None, "exit_status": None}
    try:
        text = open(path).read()
    except OSError:
        return out
    m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", text)
    if m:
        parts = [float(p) for p in m.group(1).split(":")]
        secs = 0.0
        for p in parts:
            secs = secs * 60 + p
        out["wall_s"] = secs
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    if m:
        out["peak_mb"] = int(m.group(1)) / 1024.0
    m = re.search(r"Exit status: (\d+)", text)
    if m:
        out["exit_status"] = int(m.group(1))
    return out


def run_timed(cmd, logdir, tag):
    """Run cmd as a whole process under GNU time; return dict(ok, wall_s, peak_mb, rc, stderr_tail, cmd)."""
    os.makedirs(logdir, exist_ok=True)
    tfile = os.path.join(logdir, tag + ".time")
    ofile = os.path.join(logdir, tag + ".out")
    efile = os.path.join(logdir, tag + ".err")
    full = [GNU_TIME, "-v", "-o", tfile] + cmd
    log(" ".join(cmd))
    with open(ofile, "w") as so, open(efile, "w") as se:
        # Own process group, so that a timeout ends the tool as well as GNU time.
        proc = subprocess.Popen(full, stdout=so, stderr=se, start_new_session=True)
        try:
            rc = proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
            se.write("run_bench: killed after %d s (--timeout)\n" % TIMEOUT_S)
            rc = -1
    res = parse_gnu_time(tfile)
    res["rc"] = rc
    res["ok"] = rc == 0
    res["cmd"] = " ".join(cmd)
    try:
        lines = open(efile, errors="replace").read().strip().splitlines()
    except OSError:
        lines = []
    res["stderr_tail"] = lines[-5:]
    return res


def run_plain(cmd):
    log(" ".join(cmd))
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, universal_newlines=True)
    return p.returncode, p.stdout, p.stderr


def load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def get(d, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def input_key(cmd, sources):
    """What an input file depends on: the command and the text of the sources that make it."""
    h = hashlib.sha256(json.dumps(cmd).encode())
    for s in sources:
        h.update(open(s, "rb").read() if os.path.exists(s) else b"?")
    return h.hexdigest()


def fresh(target, key):
    """target exists and was made by the same command from the same sources (a sidecar .key file), so
    inputs are not regenerated when a tool is merely relinked."""
    try:
        return os.path.exists(target) and open(target + ".key").read().strip() == key
    except OSError:
        return False


def mark_fresh(target, key):
    with open(target + ".key", "w") as f:
        f.write(key + "\n")


# ------------------------------------------------------------------------------------------ iso rule
NIFTI_TYPES = {2: "B", 4: "h", 8: "i", 16: "f", 64: "d", 256: "b", 512: "H", 768: "I", 1024: "q", 1280: "Q"}


def nifti_values(path):
    """The voxel values of a NIfTI-1 file (scaled by scl_slope/scl_inter when set), as a list."""
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rb") as f:
        data = f.read()
    endian = "<" if struct.unpack("<i", data[:4])[0] == 348 else ">"
    dims = struct.unpack(endian + "8h", data[40:56])
    datatype = struct.unpack(endian + "h", data[70:72])[0]
    vox_offset = int(struct.unpack(endian + "f", data[108:112])[0])
    slope, inter = struct.unpack(endian + "2f", data[112:120])
    if datatype not in NIFTI_TYPES:
        raise RuntimeError("unsupported NIfTI datatype %d for the iso rule" % datatype)
    import array
    n = dims[1] * max(dims[2], 1) * max(dims[3], 1)
    arr = array.array(NIFTI_TYPES[datatype])
    arr.frombytes(data[vox_offset:vox_offset + n * arr.itemsize])
    if endian != ("<" if sys.byteorder == "little" else ">"):
        arr.byteswap()
    if slope != 0.0 and math.isfinite(slope) and (slope != 1.0 or inter != 0.0):
        return [v * slope + inter for v in arr]
    return list(arr)


def iso_rule_from_nifti(path):
    """bg + (P1 - bg)/2 with bg the minimum and P1 the 1st percentile of the voxels above bg (see module doc)."""
    values = nifti_values(path)
    bg = min(values)
    above = sorted(v for v in values if v > bg)
    p1 = above[int(0.01 * (len(above) - 1))] if above else bg
    return bg + 0.5 * (p1 - bg), {"background": bg, "p1_above_background": p1}


def otsu_from_nifti(path, bins=256):
    """Otsu's threshold (the split of the histogram that maximises the between-class variance), at the upper
    edge of the last bin of the lower class; for a scan whose background is noise, not a constant."""
    values = nifti_values(path)
    lo, hi = min(values), max(values)
    width = (hi - lo) / bins if hi > lo else 1.0
    hist = [0] * bins
    for v in values:
        hist[min(bins - 1, int((v - lo) / width))] += 1
    total, sum_all = len(values), sum(i * h for i, h in enumerate(hist))
    w0 = s0 = 0
    best, best_t = -1.0, 0
    for t in range(bins):
        w0 += hist[t]
        s0 += t * hist[t]
        if w0 == 0 or w0 == total:
            continue
        m0, m1 = s0 / w0, (sum_all - s0) / (total - w0)
        between = w0 * (total - w0) * (m0 - m1) ** 2
        if between > best:
            best, best_t = between, t
    return lo + (best_t + 1) * width, {"bins": bins, "max": hi}


def find_vtk_python():
    """A Python interpreter that has VTK (python3-vtk9 installs into Debian's /usr/bin/python3, which may not be
    the one running this script). Returns (path, None) or (None, why)."""
    for py in [sys.executable, "/usr/bin/python3"]:
        if py and os.access(py, os.X_OK) and subprocess.call(
                [py, "-c", "import vtkmodules.vtkFiltersCore"], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL) == 0:
            return py, None
    return None, ("VTK's Python bindings are not installed (Debian python3-vtk9: "
                  "bash scripts/install_deps.sh --bench)")


# ------------------------------------------------------------------------------------------ the run
class Bench:
    def __init__(self, args):
        self.args = args
        self.build = os.path.abspath(args.build)
        self.out = os.path.abspath(args.out)
        self.bin = {
            "vdb_isofit": os.path.join(self.build, "tools", "vdb_isofit"),
            "convert": os.path.join(self.build, "tools", "vdb_isofit_convert"),
            "synth": os.path.join(self.build, "tools", "vdb_isofit_synth"),
            "mc": os.path.join(self.build, "bench", "mc_reference"),
            "compare": os.path.join(self.build, "bench", "mesh_compare"),
        }
        self.fatal = []
        self.primal_python, self.primal_missing = (None, "--no-primal given") if args.no_primal else find_vtk_python()

    def require_tools(self):
        missing = [p for k, p in self.bin.items() if k != "vdb_isofit" and not os.access(p, os.X_OK)]
        if not os.access(GNU_TIME, os.X_OK):
            missing.append(GNU_TIME + " (Debian package 'time': scripts/install_deps.sh)")
        if missing:
            sys.exit("run_bench: missing " + ", ".join(missing) + "; build first: cmake -S . -B build && "
                     "cmake --build build -j2")

    # -- inputs
    def make_input(self, case):
        inputs = os.path.join(self.out, "inputs")
        os.makedirs(inputs, exist_ok=True)
        vdb = os.path.join(inputs, case["name"] + ".vdb")
        info = {"vdb": vdb}
        if "synth" in case:
            key = input_key(case["synth"], [os.path.join(ROOT, "tools", "vdb_isofit_synth.cpp")])
            if not fresh(vdb, key):
                rc, _, err = run_plain([self.bin["synth"]] + case["synth"] + [vdb, "--quiet"])
                if rc != 0:
                    raise RuntimeError("vdb_isofit_synth failed: " + err.strip())
                mark_fresh(vdb, key)
            info["iso"] = case["iso"]
            info["iso_rule"] = "fixed by the case (material 1000, air 0)"
            return info
        # the folder fetch_data.sh fills: BENCH_DATA_DIR, as there, else bench/data
        data_dir = os.environ.get("BENCH_DATA_DIR") or os.path.join(HERE, "data")
        scan = os.path.join(data_dir, case["scan"] if "scan" in case else case["mesh"][0])
        if not os.path.exists(scan):
            if self.args.no_fetch:
                raise RuntimeError(scan + " is missing and --no-fetch was given; run bench/fetch_data.sh")
            rc = subprocess.call(["bash", os.path.join(HERE, "fetch_data.sh")])
            if rc != 0 or not os.path.exists(scan):
                raise RuntimeError("bench/fetch_data.sh could not fetch " + case["scan"])
        if "mesh" in case:
            mesh, scale, voxel, level_set = case["mesh"]
            cmd = ["mesh", "--mesh", scan, "--scale", repr(scale), "--voxel", repr(voxel)]
            cmd += ["--level-set"] if level_set else []
            key = input_key(cmd, [scan, os.path.join(ROOT, "tools", "vdb_isofit_synth.cpp")])
            if not fresh(vdb, key):
                rc, _, err = run_plain([self.bin["synth"]] + cmd + [vdb, "--quiet"])
                if rc != 0:
                    raise RuntimeError("vdb_isofit_synth mesh failed: " + err.strip())
                mark_fresh(vdb, key)
            info["iso"] = 0.0 if level_set else 500.0
            info["iso_rule"] = ("0: the level set's zero crossing" if level_set else
                                "fixed by the case (material 1000, air 0)")
            return info
        if case["iso"] is None:
            iso, detail = iso_rule_from_nifti(scan)
            info["iso"] = iso
            info["iso_rule"] = ("bg + (P1 - bg)/2 = %g (bg = %g, P1 = %g = 1st percentile of voxels above bg)"
                                % (iso, detail["background"], detail["p1_above_background"]))
        elif case["iso"] == "otsu":
            iso, detail = otsu_from_nifti(scan)
            info["iso"] = iso
            info["iso_rule"] = ("Otsu's threshold of the histogram (%d bins over [0, %g]) = %g"
                                % (detail["bins"], detail["max"], iso))
        else:
            info["iso"] = case["iso"]
            info["iso_rule"] = case.get("iso_rule", "given with the data (file name skull_2.9)")
        key = input_key([case["scan"], repr(info["iso"])] + case.get("convert", []),
                        [scan] + [os.path.join(ROOT, p) for p in ("tools/vdb_isofit_convert.cpp",
                                                                  "src/vdb_isofit/scan_io.cpp")])
        if not fresh(vdb, key):
            rc, _, err = run_plain([self.bin["convert"], scan, vdb, "--iso", repr(info["iso"])] +
                                   case.get("convert", []))
            if rc != 0:
                raise RuntimeError("vdb_isofit_convert failed: " + err.strip())
            mark_fresh(vdb, key)
            info["convert_log"] = err.strip()
        return info

    # -- one case
    def run_case(self, case):
        name = case["name"]
        cdir = os.path.join(self.out, name)
        logs = os.path.join(cdir, "logs")
        os.makedirs(logs, exist_ok=True)
        res = {"name": name, "volume": case["volume"], "source": case["source"], "runs": {}, "compare": {},
               "failures": []}
        try:
            inp = self.make_input(case)
        except RuntimeError as e:
            res["failures"].append({"what": "input", "message": str(e)})
            self.fatal.append(name + ": input: " + str(e))
            return res
        res["input"] = inp
        vdb, iso = inp["vdb"], inp["iso"]
        isoarg = repr(float(iso))

        # Reference: full-resolution marching cubes.
        ref_ply = os.path.join(cdir, "mc_reference.ply")
        ref_json = os.path.join(cdir, "mc_reference.json")
        r = run_timed([self.bin["mc"], vdb, ref_ply, "--iso", isoarg, "--stats", ref_json, "--quiet"], logs, "mc")
        r["stats"] = load_json(ref_json)
        res["runs"]["mc"] = r
        if not r["ok"] or not r["stats"]:
            res["failures"].append({"what": "mc_reference", "message": "; ".join(r["stderr_tail"])})
            self.fatal.append(name + ": mc_reference failed")
            return res
        voxel = r["stats"]["voxel_size"]
        ref_tris = r["stats"]["triangles"]

        # vdb_isofit: defaults, then 1 and 2 threads.
        fit_tris = None
        fit_runs = [("fit", [])]
        if case.get("scaling", True):  # the issue-4 cases; the issue-8 ones run once (time of the full run)
            fit_runs += [("fit_t1", ["--threads", "1"]), ("fit_t2", ["--threads", "2"])]
        for tag, extra in fit_runs:
            ply = os.path.join(cdir, tag + ".ply")
            sjs = os.path.join(cdir, tag + ".stats.json")
            for stale in (ply, sjs):
                if os.path.exists(stale):
                    os.remove(stale)
            if not os.access(self.bin["vdb_isofit"], os.X_OK):
                fr = {"ok": False, "rc": None, "stderr_tail": ["vdb_isofit not built"], "cmd": ""}
            else:
                fr = run_timed([self.bin["vdb_isofit"], vdb, "-o", ply, "--iso", isoarg, "--stats", sjs, "--quiet"]
                               + extra, logs, tag)
            fr["stats"] = load_json(sjs)
            fr["output"] = ply if os.path.exists(ply) else None
            if fr["ok"] and not fr["output"]:
                fr["ok"] = False
                fr["stderr_tail"] = fr["stderr_tail"] + ["exit status 0 but no output mesh"]
            if fr["output"]:
                fr["sha256"] = sha256(ply)
            res["runs"][tag] = fr
            if not fr["ok"]:
                res["failures"].append({"what": "vdb_isofit " + " ".join(extra) if extra else "vdb_isofit",
                                        "message": "exit %s: %s" % (fr["rc"], " | ".join(fr["stderr_tail"]))})
            if tag == "fit" and fr["ok"]:
                rc, out, _ = run_plain([self.bin["compare"], ply, ref_ply, "--voxel", repr(voxel),
                                        "--json", os.path.join(cdir, "compare_fit.json")])
                cmp_ = load_json(os.path.join(cdir, "compare_fit.json")) if rc == 0 else None
                res["compare"]["fit"] = cmp_
                if cmp_ is None:
                    res["failures"].append({"what": "mesh_compare fit", "message": "exit %d" % rc})
                    self.fatal.append(name + ": mesh_compare on vdb_isofit's output failed")
                else:
                    fit_tris = cmp_["mesh"]["triangles"]
        # Variants (other vdb_isofit options on the same case): one run each, compared like the default.
        res["variants"] = []
        for k, (label, extra) in enumerate(case.get("variants", [])):
            tag = "variant%d" % k
            ply = os.path.join(cdir, tag + ".ply")
            sjs = os.path.join(cdir, tag + ".stats.json")
            for stale in (ply, sjs):
                if os.path.exists(stale):
                    os.remove(stale)
            vr = run_timed([self.bin["vdb_isofit"], vdb, "-o", ply, "--iso", isoarg, "--stats", sjs, "--quiet"]
                           + extra, logs, tag)
            vr["stats"] = load_json(sjs)
            cmp_ = None
            if vr["ok"] and os.path.exists(ply):
                rc, _, _ = run_plain([self.bin["compare"], ply, ref_ply, "--voxel", repr(voxel),
                                      "--json", os.path.join(cdir, "compare_%s.json" % tag)])
                cmp_ = load_json(os.path.join(cdir, "compare_%s.json" % tag)) if rc == 0 else None
            if cmp_ is None:
                res["failures"].append({"what": label, "message": " | ".join(vr.get("stderr_tail", []))})
            res["variants"].append({"label": label, "run": vr, "compare": cmp_})
        t1, t2 = res["runs"].get("fit_t1", {}), res["runs"].get("fit_t2", {})
        res["threads_identical"] = (t1.get("sha256") is not None and t1.get("sha256") == t2.get("sha256"))

        # OpenVDB's adaptive mesher at about vdb_isofit's triangle count.
        target = fit_tris if fit_tris else max(1, int(0.2 * ref_tris))
        res["adaptive_target"] = {"triangles": target,
                                  "from": "vdb_isofit" if fit_tris else "20% of the reference (vdb_isofit failed)"}
        best = self.search_adaptivity(vdb, isoarg, cdir, logs, target)
        res["runs"]["adaptive"] = best
        if best and best["ok"]:
            rc, _, _ = run_plain([self.bin["compare"], best["output"], ref_ply, "--voxel", repr(voxel),
                                  "--json", os.path.join(cdir, "compare_adaptive.json")])
            cmp_ = load_json(os.path.join(cdir, "compare_adaptive.json")) if rc == 0 else None
            res["compare"]["adaptive"] = cmp_
            if cmp_ is None:
                self.fatal.append(name + ": mesh_compare on the adaptive mesh failed")
        else:
            self.fatal.append(name + ": adaptive mesher failed")
        self.primal_compare(res, vdb, isoarg, cdir, logs, ref_ply, voxel)
        # The reference's own metrics come with every comparison ("reference" block).
        src = res["compare"].get("fit") or res["compare"].get("adaptive")
        res["reference_metrics"] = src["reference"] if src else None
        if not res["reference_metrics"]:
            self.fatal.append(name + ": no metrics of the reference")
        return res

    def primal_compare(self, res, vdb, isoarg, cdir, logs, ref_ply, voxel):
        """The primal reference (VTK's flying edges on the same samples, vertices on voxel edges) and the
        two-sided error of OpenVDB's MC, the adaptive mesher and vdb_isofit against it (issue 8)."""
        name = res["name"]
        res["primal"] = {"compare": {}}
        if not self.primal_python:
            res["primal"]["skipped"] = self.primal_missing
            if self.args.require_primal:
                self.fatal.append(name + ": primal reference: " + self.primal_missing)
            return
        raw = os.path.join(cdir, "dense.raw")
        ply = os.path.join(cdir, "primal_reference.ply")
        sjs = os.path.join(cdir, "primal_reference.json")
        rc, _, err = run_plain([self.bin["mc"], vdb, "--dense", raw, "--iso", isoarg])
        pr = None
        if rc == 0:
            pr = run_timed([self.primal_python, os.path.join(HERE, "primal_mc.py"), raw, ply, "--stats", sjs],
                           logs, "primal")
            pr["stats"] = load_json(sjs)
        for f in (raw, raw + ".json"):
            if os.path.exists(f):
                os.remove(f)
        if rc != 0 or not pr or not pr["ok"]:
            msg = err.strip() if rc != 0 else "; ".join(pr["stderr_tail"])
            res["failures"].append({"what": "primal reference", "message": msg})
            self.fatal.append(name + ": primal reference failed: " + msg)
            return
        res["primal"]["run"] = pr
        meshes = [("mc", ref_ply), ("adaptive", get(res, "runs", "adaptive", "output")),
                  ("fit", get(res, "runs", "fit", "output") if get(res, "runs", "fit", "ok") else None)]
        for tag, mesh in meshes:
            if not mesh or not os.path.exists(mesh):
                continue
            js = os.path.join(cdir, "primal_compare_%s.json" % tag)
            rc, _, _ = run_plain([self.bin["compare"], mesh, ply, "--voxel", repr(voxel), "--json", js])
            cmp_ = load_json(js) if rc == 0 else None
            res["primal"]["compare"][tag] = cmp_
            if cmp_ is None:
                self.fatal.append(name + ": mesh_compare against the primal reference failed (%s)" % tag)
        src = next((c for c in res["primal"]["compare"].values() if c), None)
        res["primal"]["reference_metrics"] = src["reference"] if src else None

    def search_adaptivity(self, vdb, isoarg, cdir, logs, target):
        """Bisection on adaptivity in [0, 1] towards `target` triangles (count falls as adaptivity grows)."""
        tried = {}

        def trial(a):
            key = round(a, 4)
            if key in tried:
                return tried[key]
            ply = os.path.join(cdir, "adaptive_%.4f.ply" % a)
            sjs = os.path.join(cdir, "adaptive_%.4f.json" % a)
            r = run_timed([self.bin["mc"], vdb, ply, "--iso", isoarg, "--adaptivity", "%.4f" % a, "--stats", sjs,
                           "--quiet"], logs, "adaptive_%.4f" % a)
            r["stats"] = load_json(sjs)
            r["adaptivity"] = a
            r["output"] = ply if r["ok"] else None
            r["triangles"] = get(r, "stats", "triangles")
            tried[key] = r
            return r

        def err(r):
            return abs(math.log(max(r["triangles"], 1) / float(target))) if r.get("triangles") else float("inf")

        lo, hi = 0.0, 1.0
        r_hi = trial(hi)
        if r_hi["ok"] and r_hi["triangles"] and r_hi["triangles"] < target:
            for _ in range(self.args.adaptive_steps):
                mid = 0.5 * (lo + hi)
                r = trial(mid)
                if not r["ok"] or not r["triangles"]:
                    break
                if r["triangles"] > target:
                    lo = mid
                else:
                    hi = mid
        ok = [r for r in tried.values() if r["ok"] and r.get("triangles")]
        best = min(ok, key=err) if ok else (list(tried.values())[0] if tried else None)
        for r in tried.values():  # keep only the chosen mesh
            if r is not best and r.get("output") and os.path.exists(r["output"]):
                os.remove(r["output"])
        if best:
            best["search"] = [{"adaptivity": r["adaptivity"], "triangles": r.get("triangles")}
                              for r in sorted(tried.values(), key=lambda x: x["adaptivity"])]
        return best


# ------------------------------------------------------------------------------------------ report
def machine_info():
    cpu = "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal"):
                mem = "%.1f GB" % (int(line.split()[1]) / 1024.0 / 1024.0)
    except OSError:
        pass
    def cmd_out(c):
        try:
            return subprocess.run(c, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                  universal_newlines=True).stdout.strip()
        except OSError:
            return "?"
    debian = open("/etc/debian_version").read().strip() if os.path.exists("/etc/debian_version") else "?"
    return {
        "cpu": cpu, "cores": os.cpu_count(), "memory": mem, "kernel": platform.release(), "debian": debian,
        "compiler": (cmd_out(["c++", "--version"]).splitlines() or ["?"])[0],
        "openvdb": cmd_out(["dpkg-query", "-W", "-f=${Version}", "libopenvdb-dev"]) or "?",
        "tbb": cmd_out(["dpkg-query", "-W", "-f=${Version}", "libtbb-dev"]) or "?",
        "commit": cmd_out(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"]) or "?",
        "dirty": bool(cmd_out(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no"])),
    }


def fmt(v, spec="%.3g", none="—"):
    if v is None:
        return none
    if isinstance(v, bool):
        return "yes" if v else "no"
    try:
        return spec % v
    except TypeError:
        return str(v)


def stage_seconds(stats):
    s = get(stats, "seconds")
    return s if isinstance(s, dict) else None


def after_loading(stats):
    s = stage_seconds(stats)
    if not s or s.get("total") is None:
        return None
    return s["total"] - (s.get("read") or 0.0)


def mark(ok):
    return "—" if ok is None else ("yes" if ok else "**no**")


def fit_path(stats):
    """The path a vdb_isofit run took, from its --stats."""
    if not stats:
        return "—"
    p = stats.get("path")
    if isinstance(p, dict):
        p = p.get("name") or p.get("path")
    if p:
        return str(p)
    lv = stats.get("levels")
    return "—" if lv is None else ("hierarchy" if lv > 1 else "one level")


def path_reason(stats):
    if not stats:
        return "—"
    p = stats.get("path")
    why = stats.get("path_reason") or (p.get("reason") if isinstance(p, dict) else None)
    lr = stats.get("level_reason")
    return "; ".join(str(x) for x in (why, lr) if x) or "—"


def render_primal(L, results):
    L.append("## Against the primal marching-cubes reference (issue 8)")
    L.append("")
    L.append("Primal reference: VTK's `vtkFlyingEdges3D` (Debian python3-vtk9, `bench/primal_mc.py`) on the same "
             "samples (the grid's active box plus one voxel of background), every vertex on a voxel edge at the "
             "linear interpolation of its two samples, as the paper's Table 1 compares. OpenVDB's "
             "`volumeToMesh` is a dual mesher (vertices inside the cells), so its own distance to the primal "
             "mesh is the floor a dual reference hides. Same two-sided measure as above.")
    L.append("")
    L.append("| case | primal triangles | primal components/genus (significant) | mesher | mean err vox | max vox | "
             "mean err % | max % |")
    L.append("|---|---|---|---|---|---|---|---|")
    for r in results:
        pr = r.get("primal") or {}
        if pr.get("skipped"):
            L.append("| %s | skipped: %s | | | | | | |" % (r["name"], pr["skipped"]))
            continue
        ref = pr.get("reference_metrics")
        if not ref:
            L.append("| %s | failed | | | | | | |" % r["name"])
            continue
        first = True
        for tag, label in (("mc", "OpenVDB MC (dual, adaptivity 0)"), ("adaptive", "OpenVDB adaptive"),
                           ("fit", "vdb_isofit")):
            c = pr["compare"].get(tag)
            if not c:
                continue
            d = c["distance"]["symmetric"]
            L.append("| %s | %s | %s | %s | %.4f | %.3f | %.4f | %.3f |" % (
                r["name"] if first else "", "%d" % ref["triangles"] if first else "",
                "%d/%d (%d/%d)" % (ref["components"], ref["genus"], ref["significant_components"],
                                   ref["significant_genus"]) if first else "",
                label, d["mean_voxels"], d["max_voxels"], d["mean_pct_diag"], d["max_pct_diag"]))
            first = False
    L.append("")


def target_cell(ok, value, goal, lower_is_better=True, spec="%.3g"):
    """'yes V' or '**no** V (Nx the goal)' / '(short by D)' for one issue-8 target."""
    if value is None:
        return "—"
    if ok:
        return "yes " + (spec % value)
    if lower_is_better and goal:
        return "**no** %s (%.1fx)" % (spec % value, value / goal)
    return "**no** %s (short by %s)" % (spec % value, spec % (goal - value))


def render_issue8(L, results):
    L.append("## Targets (issue 8), as measured")
    L.append("")
    L.append("Default settings. Error against the primal reference; topology (significant components, above 0.1% "
             "of the area, and their genus) against OpenVDB's full-resolution MC, whose sign convention "
             "vdb_isofit's base mesh follows; the triangle target applies where MC has ≥ 150k triangles; wall "
             "time against OpenVDB's full-resolution mesher in the same invocation. A miss gives the value and "
             "its ratio to the goal (or the shortfall).")
    L.append("")
    L.append("| case | closed, manifold, oriented | components & genus as MC | mean ≤ 0.02% (primal) | "
             "max ≤ 1 voxel (primal) | ≤ 25% of MC's triangles | min angle mean ≥ 50° | < 1% below 30° | "
             "valence 6 ≥ 85% | wall ≤ 3x MC | met |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        cf = get(r, "compare", "fit")
        pc = get(r, "primal", "compare", "fit")
        fit, mc = get(r, "runs", "fit", default={}), get(r, "runs", "mc", default={})
        if not cf:
            L.append("| %s | vdb_isofit failed | | | | | | | | | 0 |" % r["name"])
            continue
        m, ref = cf["mesh"], cf["reference"]
        cells, met, total = [], 0, 0

        def add(ok, text):
            nonlocal met, total
            cells.append(text)
            if ok is not None:
                total += 1
                met += 1 if ok else 0
        ok = bool(m["closed"] and m["manifold"] and m.get("oriented", True) and m.get("volume", 1) > 0)
        add(ok, "yes" if ok else "**no** (closed %s, manifold %s, oriented %s)" % (
            fmt(m["closed"]), fmt(m["manifold"]), fmt(m.get("oriented"))))
        ok = (m["significant_components"] == ref["significant_components"]
              and m["significant_genus"] == ref["significant_genus"])
        add(ok, "%s %d/%d vs %d/%d" % ("yes" if ok else "**no**", m["significant_components"],
                                        m["significant_genus"], ref["significant_components"],
                                        ref["significant_genus"]))
        if pc:
            d = pc["distance"]["symmetric"]
            add(d["mean_pct_diag"] <= 0.02, target_cell(d["mean_pct_diag"] <= 0.02, d["mean_pct_diag"], 0.02,
                                                        spec="%.4f%%"))
            add(d["max_voxels"] <= 1.0, target_cell(d["max_voxels"] <= 1.0, d["max_voxels"], 1.0, spec="%.2f"))
        else:
            add(None, "— (no primal)")
            add(None, "— (no primal)")
        tr = m["triangles"] / float(ref["triangles"])
        if ref["triangles"] >= 150000:
            add(tr <= 0.25, target_cell(tr <= 0.25, 100 * tr, 25.0, spec="%.1f%%"))
        else:
            add(None, "n/a (MC %dk) %.1f%%" % (ref["triangles"] // 1000, 100 * tr))
        add(m["min_angle_mean_deg"] >= 50, target_cell(m["min_angle_mean_deg"] >= 50, m["min_angle_mean_deg"], 50,
                                                       lower_is_better=False, spec="%.1f°"))
        b30 = 100 * m["min_angle_below_30"]
        add(b30 < 1.0, target_cell(b30 < 1.0, b30, 1.0, spec="%.2f%%"))
        v6 = 100 * m["valence6"]
        add(v6 >= 85, target_cell(v6 >= 85, v6, 85, lower_is_better=False, spec="%.1f%%"))
        wr = fit["wall_s"] / mc["wall_s"] if fit.get("wall_s") and mc.get("wall_s") else None
        add(wr is not None and wr <= 3.0, target_cell(wr is not None and wr <= 3.0, wr, 3.0, spec="%.2fx"))
        L.append("| %s | %s | %d/%d |" % (r["name"], " | ".join(cells), met, total))
    L.append("")


def render(results, machine, command, lead_notes):
    L = []
    now = datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M UTC")
    L.append("# Benchmarks")
    L.append("")
    L.append("Generated by `bench/run_bench.py` on %s from commit `%s`%s. Do not edit by hand except "
             "between the lead-notes markers (the driver keeps that section)." %
             (now, machine["commit"], " (with local changes)" if machine["dirty"] else ""))
    L.append("")
    L.append("## Machine")
    L.append("")
    L.append("- CPU: %s, %s logical cores; memory %s" % (machine["cpu"], machine["cores"], machine["memory"]))
    L.append("- Debian %s, kernel %s; %s; OpenVDB %s; TBB %s" % (machine["debian"], machine["kernel"],
                                                                 machine["compiler"], machine["openvdb"],
                                                                 machine["tbb"]))
    L.append("")
    L.append("## Command")
    L.append("")
    L.append("```")
    L.append("bash scripts/install_deps.sh --bench   # VTK for the primal reference")
    L.append("cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2")
    L.append(command)
    L.append("```")
    L.append("")
    L.append("Every tool runs as a separate whole process under GNU `time -v` (wall seconds and peak resident "
             "memory include loading the .vdb, meshing and writing the mesh). Error = two-sided distance "
             "between the mesh and the full-resolution marching-cubes reference, sampled on vertices and on "
             "points inside faces (spacing at most 1.5 voxels); mean and RMS area-weighted over the face samples, "
             "max over all samples; exact point-triangle "
             "distance; % is of the reference's bounding-box diagonal (the paper's error column).")
    L.append("")
    L.append("## Inputs")
    L.append("")
    L.append("| case | volume | source | iso | iso rule |")
    L.append("|---|---|---|---|---|")
    for r in results:
        L.append("| %s | %s | %s | %s | %s |" % (r["name"], r["volume"], r["source"], fmt(get(r, "input", "iso"), "%.4g"),
                                               get(r, "input", "iso_rule", default="—")))
    L.append("")
    L.append("## Table 1 (vdb_isofit, default settings)")
    L.append("")
    L.append("| name | volume | path | levels | failed projections | base triangles | final triangles | "
             "MC triangles | error % | seconds | peak MB | MC seconds | MC peak MB |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        fit = get(r, "runs", "fit", default={})
        st = fit.get("stats") if fit.get("ok") else None
        cmpf = get(r, "compare", "fit")
        mc = get(r, "runs", "mc", default={})
        L.append("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            r["name"], r["volume"], fit_path(st), fmt(get(st, "levels"), "%d"),
            fmt(get(st, "projection_failures"), "%d"),
            fmt(get(st, "base_mesh", "triangles"), "%d"), fmt(get(cmpf, "mesh", "triangles"), "%d"),
            fmt(get(mc, "stats", "triangles"), "%d"),
            fmt(get(cmpf, "distance", "symmetric", "mean_pct_diag"), "%.4f"),
            fmt(fit.get("wall_s") if fit.get("ok") else None, "%.2f"),
            fmt(fit.get("peak_mb") if fit.get("ok") else None, "%.0f"),
            fmt(mc.get("wall_s"), "%.2f"), fmt(mc.get("peak_mb"), "%.0f")))
    L.append("")
    reasons = [(r["name"], fit_path(get(r, "runs", "fit", "stats")), path_reason(get(r, "runs", "fit", "stats")))
               for r in results if get(r, "runs", "fit", "ok")]
    if reasons:
        L.append("Path each case took and why (from --stats: `path`/`path_reason` where the build reports them, "
                 "else `level_reason`):")
        L.append("")
        for n, pth, why in reasons:
            L.append("- %s: %s: %s" % (n, pth, why))
        L.append("")
    L.append("## Comparison against the full-resolution reference")
    L.append("")
    L.append("Distances in voxels of the input (smallest spacing) and in % of the reference's bounding-box "
             "diagonal; angles are the minimum angle of each triangle; components/genus: all (those above "
             "0.1% of the area).")
    L.append("")
    L.append("| case | mesher | triangles | mean err vox | RMS vox | max vox | mean err % | max % | min angle mean "
             "| <10° | <20° | <30° | valence 6 | closed | manifold | components | genus | wall s | peak MB |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        refm = r.get("reference_metrics")
        rows = []
        if refm:
            rows.append(("MC reference (adaptivity 0)", refm, None, get(r, "runs", "mc")))
        ad = get(r, "runs", "adaptive")
        cad = get(r, "compare", "adaptive")
        if cad:
            rows.append(("OpenVDB adaptive %.3g" % ad["adaptivity"], cad["mesh"], cad["distance"]["symmetric"], ad))
        cf = get(r, "compare", "fit")
        if cf:
            rows.append(("vdb_isofit", cf["mesh"], cf["distance"]["symmetric"], get(r, "runs", "fit")))
        for v in r.get("variants", []):
            if v["compare"]:
                rows.append((v["label"], v["compare"]["mesh"], v["compare"]["distance"]["symmetric"], v["run"]))
        for label, m, d, run in rows:
            L.append("| %s | %s | %d | %s | %s | %s | %s | %s | %.1f | %.2f%% | %.2f%% | %.2f%% | %.1f%% | %s | %s "
                     "| %d (%d) | %d (%d) | %s | %s |" % (
                         r["name"], label, m["triangles"], fmt(get(d, "mean_voxels"), "%.4f"),
                         fmt(get(d, "rms_voxels"), "%.4f"), fmt(get(d, "max_voxels"), "%.3f"),
                         fmt(get(d, "mean_pct_diag"), "%.4f"), fmt(get(d, "max_pct_diag"), "%.3f"),
                         m["min_angle_mean_deg"], 100 * m["min_angle_below_10"], 100 * m["min_angle_below_20"],
                         100 * m["min_angle_below_30"], 100 * m["valence6"], fmt(m["closed"]), fmt(m["manifold"]),
                         m["components"], m["significant_components"], m["genus"], m["significant_genus"],
                         fmt(get(run, "wall_s"), "%.2f"), fmt(get(run, "peak_mb"), "%.0f")))
        if not cf and get(r, "runs", "fit"):
            L.append("| %s | vdb_isofit | failed: %s |" % (r["name"], " ".join(get(r, "runs", "fit", "stderr_tail",
                                                                                   default=[]))[-200:]
                                                           .replace("|", "/")))
    L.append("")
    L.append("Adaptive mesher: adaptivity chosen by bisection towards the target triangle count; tried "
             "(adaptivity: triangles):")
    L.append("")
    for r in results:
        ad = get(r, "runs", "adaptive")
        if ad and ad.get("search"):
            L.append("- %s, target %s (%s): %s" % (r["name"], get(r, "adaptive_target", "triangles"),
                                                    get(r, "adaptive_target", "from"),
                                                    ", ".join("%.4g: %s" % (s["adaptivity"], s["triangles"])
                                                              for s in ad["search"])))
    L.append("")
    L.append("## Targets (issue 4, synthetic-era goals), as measured against OpenVDB's MC")
    L.append("")
    L.append("| case | mean err ≤ 0.02% | max ≤ 1 voxel | triangles ≤ 20% of MC | min angle mean ≥ 50° | "
             "< 1% below 30° | valence 6 ≥ 90% | components & genus as MC | wall ≤ 1.0x MC | peak ≤ 1.5x MC |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        cf = get(r, "compare", "fit")
        fit, mc = get(r, "runs", "fit", default={}), get(r, "runs", "mc", default={})
        if not cf:
            L.append("| %s | vdb_isofit failed | | | | | | | | |" % r["name"])
            continue
        d, m, ref = cf["distance"]["symmetric"], cf["mesh"], cf["reference"]
        synthetic = "topology" in next(c for c in CASES if c["name"] == r["name"])
        if synthetic:
            topo_ok = m["components"] == ref["components"] and m["genus"] == ref["genus"]
        else:
            topo_ok = (m["significant_components"] == ref["significant_components"]
                       and m["significant_genus"] == ref["significant_genus"])
        wr = fit["wall_s"] / mc["wall_s"] if fit.get("wall_s") and mc.get("wall_s") else None
        pr = fit["peak_mb"] / mc["peak_mb"] if fit.get("peak_mb") and mc.get("peak_mb") else None
        tr = m["triangles"] / float(ref["triangles"])
        L.append("| %s | %s %.4f%% | %s %.3f | %s %.1f%% | %s %.1f° | %s %.2f%% | %s %.1f%% | %s %d/%d vs %d/%d | %s %s | %s %s |" % (
            r["name"], mark(d["mean_pct_diag"] <= 0.02), d["mean_pct_diag"], mark(d["max_voxels"] <= 1.0),
            d["max_voxels"], mark(tr <= 0.2), 100 * tr, mark(m["min_angle_mean_deg"] >= 50), m["min_angle_mean_deg"],
            mark(m["min_angle_below_30"] < 0.01), 100 * m["min_angle_below_30"], mark(m["valence6"] >= 0.9),
            100 * m["valence6"], mark(topo_ok),
            m["significant_components"] if not synthetic else m["components"],
            m["significant_genus"] if not synthetic else m["genus"],
            ref["significant_components"] if not synthetic else ref["components"],
            ref["significant_genus"] if not synthetic else ref["genus"],
            mark(wr is not None and wr <= 1.0), fmt(wr, "%.2fx"), mark(pr is not None and pr <= 1.5), fmt(pr, "%.2fx")))
    L.append("")
    L.append("Components/genus: exact counts on the synthetic cases; on the scans, those of components above "
             "0.1% of the surface area.")
    L.append("")
    render_primal(L, results)
    render_issue8(L, results)
    L.append("## Scaling")
    L.append("")
    L.append("| case | wall 1 thread s | wall 2 threads s | speed-up (≥ 1.7) | same mesh for 1 and 2 threads | "
             "after-loading s (stats) |")
    L.append("|---|---|---|---|---|---|")
    for r in results:
        t1, t2 = get(r, "runs", "fit_t1", default={}), get(r, "runs", "fit_t2", default={})
        if not t1:
            continue
        sp = t1["wall_s"] / t2["wall_s"] if t1.get("ok") and t2.get("ok") and t2.get("wall_s") else None
        L.append("| %s | %s | %s | %s | %s | %s |" % (
            r["name"], fmt(t1.get("wall_s") if t1.get("ok") else None, "%.2f"),
            fmt(t2.get("wall_s") if t2.get("ok") else None, "%.2f"), fmt(sp, "%.2fx"),
            ("yes" if r.get("threads_identical") else "**no**") if t1.get("ok") and t2.get("ok") else "—",
            fmt(after_loading(get(r, "runs", "fit", "stats")), "%.3f")))
    by = {r["name"]: r for r in results}
    if "vessel256" in by and "vessel512" in by:
        a = after_loading(get(by["vessel256"], "runs", "fit", "stats"))
        b = after_loading(get(by["vessel512"], "runs", "fit", "stats"))
        ra = get(by["vessel256"], "runs", "fit", "stats", "seconds", "read")
        rb = get(by["vessel512"], "runs", "fit", "stats", "seconds", "read")
        L.append("")
        L.append("Vessel 512^3 / 256^3: stages after loading %s (target ≤ 5x); loading %s." % (
            fmt(b / a if a and b else None, "%.2fx"), fmt(rb / ra if ra and rb else None, "%.2fx")))
    L.append("")
    L.append("## vdb_isofit seconds per stage (from --stats)")
    L.append("")
    stage_names = []
    for r in results:
        s = stage_seconds(get(r, "runs", "fit", "stats"))
        for k in (s or {}):
            if k not in stage_names:
                stage_names.append(k)
    if stage_names:
        L.append("| case | " + " | ".join(stage_names) + " |")
        L.append("|---|" + "---|" * len(stage_names))
        for r in results:
            s = stage_seconds(get(r, "runs", "fit", "stats")) or {}
            L.append("| %s | " % r["name"] + " | ".join(fmt(s.get(k), "%.3f") for k in stage_names) + " |")
        L.append("")
        L.append("OpenVDB's io::File loads leaf buffers lazily by default, so reading time may be counted in "
                 "the first stage that touches the voxels rather than in `read`. The reference "
                 "(mc_reference) opens files with delayed loading off; its load/mesh/write split:")
    else:
        L.append("No stage seconds: vdb_isofit produced no --stats JSON in this run. The reference's "
                 "load/mesh/write split (delayed loading off):")
    L.append("")
    L.append("| case | MC load s | MC mesh s | MC write s |")
    L.append("|---|---|---|---|")
    for r in results:
        s = get(r, "runs", "mc", "stats", "seconds", default={})
        L.append("| %s | %s | %s | %s |" % (r["name"], fmt(s.get("load"), "%.3f"), fmt(s.get("mesh"), "%.3f"),
                                            fmt(s.get("write"), "%.3f")))
    L.append("")
    fails = [(r["name"], f) for r in results for f in r.get("failures", [])]
    L.append("## Failures in this run")
    L.append("")
    if fails:
        for n, f in fails:
            L.append("- %s: %s: %s" % (n, f["what"], f["message"][:300]))
    else:
        L.append("None.")
    L.append("")
    L.append("## Where we stand")
    L.append("")
    L.append("<!-- lead-notes:begin -->")
    L.append(lead_notes if lead_notes is not None else
             "_Placeholder: the lead writes this paragraph after a full run — where the targets are met, by how "
             "much the others miss, and what holds them back._")
    L.append("<!-- lead-notes:end -->")
    L.append("")
    return "\n".join(L)


def read_lead_notes(path):
    try:
        text = open(path).read()
    except OSError:
        return None
    m = re.search(r"<!-- lead-notes:begin -->\n(.*?)\n?<!-- lead-notes:end -->", text, re.S)
    return m.group(1) if m else None


# ------------------------------------------------------------------------------------------ check
def check(results):
    """Every metric present: the reference's always; vdb_isofit's when it ran, else a recorded failure."""
    problems = []
    for r in results:
        n = r["name"]
        mc = get(r, "runs", "mc")
        if not mc or not mc.get("ok") or mc.get("wall_s") is None or mc.get("peak_mb") is None:
            problems.append(n + ": reference run or its wall/peak measurement missing")
        if not get(mc, "stats", "triangles"):
            problems.append(n + ": reference stats missing")
        refm = r.get("reference_metrics")
        if not refm or any(k not in refm for k in MESH_KEYS):
            problems.append(n + ": reference metrics missing")
        else:
            want = next(c for c in CASES if c["name"] == n).get("topology")
            if want and (refm["components"], refm["genus"]) != tuple(want):
                problems.append(n + ": reference has %d components, genus %d; the synthetic case has %d, %d"
                                % (refm["components"], refm["genus"], want[0], want[1]))
            if not (refm["closed"] and refm["manifold"]):
                problems.append(n + ": reference mesh is not closed and manifold")
        cad = get(r, "compare", "adaptive")
        ad = get(r, "runs", "adaptive")
        if not cad or any(k not in cad["mesh"] for k in MESH_KEYS) or \
                any(k not in cad["distance"]["symmetric"] for k in DIST_KEYS):
            problems.append(n + ": adaptive mesher comparison metrics missing")
        elif not (cad["distance"]["symmetric"]["max"] > 0 and math.isfinite(cad["distance"]["symmetric"]["max"])):
            problems.append(n + ": adaptive mesher distance is not a positive finite number")
        if not ad or ad.get("wall_s") is None or ad.get("peak_mb") is None:
            problems.append(n + ": adaptive mesher wall/peak missing")
        scaling = next(c for c in CASES if c["name"] == n).get("scaling", True)
        pr = r.get("primal") or {}
        if not pr.get("skipped"):
            for tag in ("mc", "adaptive"):
                c = get(pr, "compare", tag)
                if not c or any(k not in c["distance"]["symmetric"] for k in DIST_KEYS):
                    problems.append(n + ": comparison against the primal reference missing (%s)" % tag)
        for tag in ("fit", "fit_t1", "fit_t2") if scaling else ("fit",):
            fr = get(r, "runs", tag)
            if fr is None:
                problems.append(n + ": " + tag + " was not run")
            elif fr.get("ok"):
                if fr.get("wall_s") is None or fr.get("peak_mb") is None:
                    problems.append(n + ": " + tag + " wall/peak missing")
                if tag == "fit":
                    cf = get(r, "compare", "fit")
                    if not cf or any(k not in cf["mesh"] for k in MESH_KEYS) or \
                            any(k not in cf["distance"]["symmetric"] for k in DIST_KEYS):
                        problems.append(n + ": vdb_isofit comparison metrics missing")
                    if not fr.get("stats"):
                        problems.append(n + ": vdb_isofit --stats JSON missing")
            elif not any(f["what"].startswith("vdb_isofit") for f in r.get("failures", [])):
                problems.append(n + ": " + tag + " failed without a recorded failure")
    return problems


def synth_check(args):
    """Each synthetic volume (vessel at 128^3 to stay fast) meshed by the reference has the topology it was
    built with, closed and manifold. Exit status 1 otherwise."""
    bench = Bench(args)
    bench.require_tools()
    out = os.path.join(bench.out, "synth_check")
    os.makedirs(out, exist_ok=True)
    failures = 0
    # A closed octahedron |x|+|y|+|z| <= 0.5 (volume 1/6) for the mesh case, at voxel 0.01 and scaled x370 at
    # voxel 3.7 (the same 100 voxels across): level set and fog.
    octa = os.path.join(out, "octahedron.off")
    with open(octa, "w") as f:
        f.write("OFF\n6 8 0\n0.5 0 0\n-0.5 0 0\n0 0.5 0\n0 -0.5 0\n0 0 0.5\n0 0 -0.5\n")
        for a, b, c in ((0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)):
            f.write("3 %d %d %d\n" % (a, b, c))
    mesh_cases = []
    for scale, voxel in ((1.0, 0.01), (370.0, 3.7)):
        for ls in (True, False):
            mesh_cases.append(("octahedron_%s_%g" % ("ls" if ls else "fog", voxel),
                               ["mesh", "--mesh", octa, "--scale", repr(scale), "--voxel", repr(voxel)]
                               + (["--level-set"] if ls else []), (1, 0), scale ** 3 / 6.0))
    for name, cmd, want, volume in [("shell", ["shell"], (2, 0), None), ("torus", ["torus"], (1, 1), None),
                                    ("vessel128", ["vessel", "--size", "128"], (1, 0), None)] + mesh_cases:
        vdb, ply, js = (os.path.join(out, name + e) for e in (".vdb", ".ply", ".json"))
        steps = [[bench.bin["synth"]] + cmd + [vdb, "--quiet"], [bench.bin["mc"], vdb, ply, "--quiet"],
                 [bench.bin["compare"], ply, ply, "--max-subdivision", "1", "--json", js]]
        if any(run_plain(c)[0] != 0 for c in steps):
            log("synth-check %s: a tool failed" % name)
            failures += 1
            continue
        m = load_json(js)["reference"]
        got = (m["components"], m["genus"])
        ok = got == want and m["closed"] and m["manifold"] and m["oriented"] and m["volume"] > 0
        # The mesh case keeps the mesh's size: MC's enclosed volume within 2% of the octahedron's (its edges and
        # corners are rounded by at most a voxel, ~1% of the volume at 100 voxels across).
        if volume is not None:
            ok = ok and abs(m["volume"] / volume - 1.0) < 0.02
        log("synth-check %s: components %d genus %d closed %s manifold %s volume %.4g%s: %s"
            % (name, got[0], got[1], m["closed"], m["manifold"], m["volume"],
               "" if volume is None else " (exact %.4g)" % volume, "ok" if ok else "WRONG"))
        failures += 0 if ok else 1
    sys.exit(1 if failures else 0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default=os.path.join(ROOT, "build"), help="CMake build directory (default: build)")
    ap.add_argument("--out", default=None, help="work directory (default: bench/out, or bench/out/smoke)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    ap.add_argument("--skip", default="", help="comma-separated case names to leave out")
    ap.add_argument("--smoke", action="store_true", help="smallest case only (%s); report in OUT" % SMOKE_CASE)
    ap.add_argument("--check", action="store_true", help="exit 1 unless every metric was produced")
    ap.add_argument("--docs", default=None, help="report path (default: docs/BENCHMARKS.md; OUT/BENCHMARKS.md "
                                                 "with --smoke)")
    ap.add_argument("--no-fetch", action="store_true", help="do not run bench/fetch_data.sh")
    ap.add_argument("--adaptive-steps", type=int, default=5, help="bisection steps of the adaptivity search")
    ap.add_argument("--timeout", type=int, default=TIMEOUT_S, help="seconds before a tool run is killed")
    ap.add_argument("--no-primal", action="store_true", help="skip the primal (VTK) marching-cubes reference")
    ap.add_argument("--require-primal", action="store_true",
                    help="a missing VTK or a failed primal reference is fatal (default for a full run, not "
                         "for --smoke, which CI runs without VTK)")
    ap.add_argument("--synth-check", action="store_true",
                    help="only check that each synthetic volume has its intended topology (CTest)")
    args = ap.parse_args()
    globals()["TIMEOUT_S"] = args.timeout
    if args.synth_check:
        if args.out is None:
            args.out = os.path.join(HERE, "out")
        synth_check(args)
    if args.out is None:
        args.out = os.path.join(HERE, "out", "smoke" if args.smoke else "")
    names = [c["name"] for c in CASES]
    if not args.smoke and not args.no_primal:
        args.require_primal = True
    if args.smoke:
        wanted = [SMOKE_CASE]
    elif args.cases:
        wanted = [s for s in args.cases.split(",") if s]
    else:
        wanted = names
    skip = set(s for s in args.skip.split(",") if s)
    unknown = [w for w in wanted + list(skip) if w not in names]
    if unknown:
        sys.exit("run_bench: unknown case(s) %s; cases are %s" % (", ".join(unknown), ", ".join(names)))
    docs = args.docs or (os.path.join(args.out, "BENCHMARKS.md") if args.smoke
                         else os.path.join(ROOT, "docs", "BENCHMARKS.md"))

    bench = Bench(args)
    bench.require_tools()
    os.makedirs(bench.out, exist_ok=True)
    t0 = time.time()
    results = []
    for c in CASES:
        if c["name"] in wanted and c["name"] not in skip:
            log("case " + c["name"])
            results.append(bench.run_case(c))
    command = "python3 bench/run_bench.py" + (" " + " ".join(sys.argv[1:]) if sys.argv[1:] else "")
    machine = machine_info()
    with open(os.path.join(bench.out, "results.json"), "w") as f:
        json.dump({"machine": machine, "command": command, "seconds": time.time() - t0, "cases": results}, f,
                  indent=1, default=str)
    os.makedirs(os.path.dirname(os.path.abspath(docs)), exist_ok=True)
    text = render(results, machine, command, read_lead_notes(docs))
    tmp = docs + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, docs)
    log("wrote %s and %s in %.0f s" % (docs, os.path.join(bench.out, "results.json"), time.time() - t0))
    problems = check(results) if args.check else []
    for p in bench.fatal + problems:
        log("problem: " + p)
    if args.check and (problems or bench.fatal):
        sys.exit(1)


if __name__ == "__main__":
    main()
