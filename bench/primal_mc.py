#!/usr/bin/env python3
"""The primal marching-cubes reference (issue 8): VTK's vtkFlyingEdges3D on the dense block that
`mc_reference INPUT.vdb --dense FILE.raw` writes (axis-aligned grids directly in world space; rotated or
sheared ones in index space, the points then mapped through the grid's affine map). Every vertex lies on a voxel edge, at the linear
interpolation of the two samples (the paper's Table 1 compares against this kind of mesh), where OpenVDB's
volumeToMesh is a dual mesher whose vertices sit inside the cells.

    python3 bench/primal_mc.py FILE.raw OUTPUT.ply [--stats FILE.json]

Needs VTK's Python bindings (Debian package python3-vtk9; scripts/install_deps.sh --bench installs it).
Exit status 0 done; 3 VTK is not installed (the caller may skip the primal reference); 1 any other error.
"""
import json
import os
import sys
import time


def main():
    args = sys.argv[1:]
    stats = None
    if "--stats" in args:
        i = args.index("--stats")
        stats = args[i + 1]
        del args[i:i + 2]
    if len(args) != 2:
        sys.exit("usage: primal_mc.py FILE.raw OUTPUT.ply [--stats FILE.json]")
    raw, out = args
    try:
        from vtkmodules.vtkIOImage import vtkImageReader2
        from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D
        from vtkmodules.vtkIOPLY import vtkPLYWriter
    except ImportError as e:
        print("primal_mc: VTK's Python bindings are missing (%s); install python3-vtk9 "
              "(bash scripts/install_deps.sh --bench)" % e, file=sys.stderr)
        sys.exit(3)
    meta = json.load(open(raw + ".json"))
    nx, ny, nz = meta["dims"]
    if os.path.getsize(raw) != 4 * nx * ny * nz:
        sys.exit("primal_mc: %s has %d bytes, expected %d for %dx%dx%d float32"
                 % (raw, os.path.getsize(raw), 4 * nx * ny * nz, nx, ny, nz))
    t0 = time.time()
    reader = vtkImageReader2()
    reader.SetFileName(raw)
    reader.SetFileDimensionality(3)
    reader.FileLowerLeftOn()  # rows in file order (the default flips y, for images stored top-down)
    reader.SetDataScalarTypeToFloat()
    reader.SetDataByteOrderToLittleEndian()
    reader.SetNumberOfScalarComponents(1)
    reader.SetDataExtent(0, nx - 1, 0, ny - 1, 0, nz - 1)
    axes = meta.get("axes")
    oblique = axes is not None and any(abs(axes[a][b]) > 1e-9 * max(map(abs, axes[a]))
                                       for a in range(3) for b in range(3) if a != b)
    if oblique:
        # A rotated or sheared grid: mesh in index space (spacing 1, origin 0) and map the points through
        # world = origin + i * axes[0] + j * axes[1] + k * axes[2] below. The map is affine, so a vertex
        # on a voxel edge stays on that edge at the same interpolation weight.
        reader.SetDataSpacing(1.0, 1.0, 1.0)
        reader.SetDataOrigin(0.0, 0.0, 0.0)
    else:
        reader.SetDataSpacing(*meta["spacing"])
        reader.SetDataOrigin(*meta["origin"])
    reader.Update()
    t1 = time.time()
    fe = vtkFlyingEdges3D()
    fe.SetInputConnection(reader.GetOutputPort())
    fe.SetValue(0, float(meta["iso"]))
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    fe.Update()
    poly = fe.GetOutput()
    if oblique:
        from vtkmodules.vtkCommonTransforms import vtkTransform
        from vtkmodules.vtkFiltersGeneral import vtkTransformPolyDataFilter
        o = meta["origin"]
        m = [axes[0][0], axes[1][0], axes[2][0], o[0],
             axes[0][1], axes[1][1], axes[2][1], o[1],
             axes[0][2], axes[1][2], axes[2][2], o[2],
             0.0, 0.0, 0.0, 1.0]
        xf = vtkTransform()
        xf.SetMatrix(m)
        tf = vtkTransformPolyDataFilter()
        tf.SetInputData(poly)
        tf.SetTransform(xf)
        tf.Update()
        poly = tf.GetOutput()
    t2 = time.time()
    tris = poly.GetNumberOfPolys()
    if tris == 0:
        sys.exit("primal_mc: no surface at iso %g" % meta["iso"])
    writer = vtkPLYWriter()
    writer.SetFileName(out + ".part.ply")
    writer.SetFileTypeToBinary()
    writer.SetInputData(poly)
    if not writer.Write():
        sys.exit("primal_mc: cannot write " + out)
    os.replace(out + ".part.ply", out)
    t3 = time.time()
    if stats:
        with open(stats, "w") as f:
            json.dump({"tool": "vtkFlyingEdges3D", "vtk": __import__("vtkmodules").__version__
                       if hasattr(__import__("vtkmodules"), "__version__") else "?",
                       "iso": meta["iso"], "vertices": poly.GetNumberOfPoints(), "triangles": tris,
                       "seconds": {"load": t1 - t0, "mesh": t2 - t1, "write": t3 - t2}}, f)


if __name__ == "__main__":
    main()
