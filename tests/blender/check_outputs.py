"""Blender's view of vdb_isofit's outputs (run by tests/blender/run.sh inside `blender -b --python`).

Imports the meshes (PLY, OBJ) and the --write-pyramid .vdb the way a Blender user would, in Debian's
headless Blender, and checks what Blender sees against the files themselves and the known shape:
- each mesh: Blender's vertex and face counts equal the file's (PLY header, OBJ lines) and the CLI's stats,
  and its bounding box is the shape's within a tolerance (no axis conversion, no scaling);
- the pyramid: the grid names (level 0 `density` and `surface`, then `density_l<l>` / `distance_l<l>`),
  every grid loads as a float grid with level l's voxel size, and the volume object's bounding box
  contains the shape's.
Arguments after `--`: OUT_DIR LO HI TOL H, the shape's world box [LO, HI]^3, the mesh tolerance and the
input's voxel size (world units). Exit status 0 when every check passes, 1 otherwise; one line per check on stdout.
"""
import json
import os
import sys

import bpy
from mathutils import Vector

argv = sys.argv[sys.argv.index("--") + 1:]
out_dir, lo, hi, tol, h0 = argv[0], float(argv[1]), float(argv[2]), float(argv[3]), float(argv[4])
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        failures.append(what)


def world_box(obj):
    bpy.context.view_layer.update()
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    return ([min(c[i] for c in corners) for i in range(3)], [max(c[i] for c in corners) for i in range(3)])


def ply_counts(path):
    counts = {}
    with open(path, "rb") as f:
        for raw in f:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("element "):
                _, name, n = line.split()
                counts[name] = int(n)
            if line == "end_header":
                break
    return counts["vertex"], counts["face"]


def obj_counts(path):
    v = f = 0
    with open(path) as fh:
        for line in fh:
            v += line.startswith("v ")
            f += line.startswith("f ")
    return v, f


def has_operator(op):
    """bpy.ops hands out a wrapper for any name; only a registered operator has an RNA type."""
    try:
        op.get_rna_type()
        return True
    except KeyError:
        return False


def imported(op):
    """Run an import operator and return the objects it added."""
    before = set(bpy.data.objects)
    op()
    return [o for o in bpy.data.objects if o not in before]


def check_mesh(label, path, import_op, file_counts, stats_triangles):
    objs = imported(import_op)
    check(len(objs) == 1 and objs[0].type == "MESH", f"{label}: one mesh object imported")
    if not objs:
        return
    me = objs[0].data
    nv, nf = file_counts(path)
    print(f"     {label}: Blender {len(me.vertices)} vertices {len(me.polygons)} faces; "
          f"file {nv} / {nf}; stats {stats_triangles} triangles")
    check(len(me.vertices) == nv, f"{label}: vertex count {len(me.vertices)} == the file's {nv}")
    check(len(me.polygons) == nf == stats_triangles,
          f"{label}: face count {len(me.polygons)} == the file's {nf} == the stats' {stats_triangles}")
    check(all(len(p.vertices) == 3 for p in me.polygons), f"{label}: every face a triangle")
    bmin, bmax = world_box(objs[0])
    print(f"     {label}: box {['%.3f' % x for x in bmin]} .. {['%.3f' % x for x in bmax]}")
    check(all(abs(x - lo) <= tol for x in bmin) and all(abs(x - hi) <= tol for x in bmax),
          f"{label}: bounding box within {tol} of [{lo}, {hi}]^3 (no axis change, no scale)")


stats = json.load(open(os.path.join(out_dir, "stats.json")))
bpy.ops.wm.read_factory_settings(use_empty=True)
print(f"     Blender {bpy.app.version_string}")

ply = os.path.join(out_dir, "mesh.ply")
check(has_operator(bpy.ops.import_mesh.ply), "PLY import operator (import_mesh.ply) present")
check_mesh("mesh.ply", ply, lambda: bpy.ops.import_mesh.ply(filepath=ply), ply_counts,
           stats["output"]["triangles"])

obj = os.path.join(out_dir, "base.obj")
check(has_operator(bpy.ops.wm.obj_import), "OBJ import operator (wm.obj_import) present")
# OBJ files are Y-up by convention and Blender converts them to its Z-up by default; vdb_isofit writes
# the volume's own world frame, so import it unchanged.
check_mesh("base.obj", obj, lambda: bpy.ops.wm.obj_import(filepath=obj, forward_axis="Y", up_axis="Z"),
           obj_counts, stats["base_mesh"]["triangles"])

pyr = os.path.join(out_dir, "pyramid.vdb")
check(has_operator(bpy.ops.object.volume_import), "OpenVDB import operator (object.volume_import) present")
objs = imported(lambda: bpy.ops.object.volume_import(filepath=pyr, files=[{"name": os.path.basename(pyr)}],
                                                     directory=os.path.dirname(pyr)))
check(len(objs) == 1 and objs[0].type == "VOLUME", "pyramid.vdb: one volume object imported")
if objs:
    vol = objs[0].data
    check(vol.grids.load(), "pyramid.vdb: the grids load")
    names = sorted(g.name for g in vol.grids)
    print(f"     pyramid.vdb: grids {names}")
    n = len(names) // 2
    want = sorted(["density", "surface"] + [f"density_l{l}" for l in range(1, n)] +
                  [f"distance_l{l}" for l in range(1, n)])
    check(names == want, f"pyramid.vdb: grid names {want}")
    for g in vol.grids:
        g.load()
        size = g.matrix_object.to_scale()[0]
        lvl = 0 if g.name in ("density", "surface") else int(g.name.rsplit("_l", 1)[1])
        check(g.is_loaded and g.data_type == "FLOAT" and abs(size - h0 * 2 ** lvl) < 1e-4 * h0,
              f"pyramid.vdb: {g.name} loads, float, voxel {size:.4f} = h0 * 2^{lvl}")
    bmin, bmax = world_box(objs[0])
    print(f"     pyramid.vdb: box {['%.3f' % x for x in bmin]} .. {['%.3f' % x for x in bmax]}")
    check(all(x <= lo + tol for x in bmin) and all(x >= hi - tol for x in bmax),
          f"pyramid.vdb: bounding box contains the shape's [{lo}, {hi}]^3")

print(f"blender check: {len(failures)} failure(s)")
sys.exit(1 if failures else 0)
