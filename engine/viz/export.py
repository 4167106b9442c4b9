"""Exports of a results file for standard viewers: ParaView (VTK XML PolyData time series)
and OVITO (LAMMPS text dumps).

What is exported: the named states (`/states/<label>`: initial, before/after each wetting)
as the series `states`, and each snapshot group (`/snapshots/<group>`: compress,
wet_<σ>MPa, reference) as its own series. Positions in metres (z = 0), as in the results.

VTK (`fmt="vtk"`): per frame `<series>/<k>.vtp` — the disks as points with point data
`radius` [m], `diameter_mm`, `velocity` [m/s, 3 components], `omega` [rad/s] — and
`<series>/<k>_contacts.vtp`, the contact network as lines between the centres with cell
data `fn`, `ft` [N]; `<series>.pvd` and `<series>_contacts.pvd` list them with their
times (simulated time t [s] for snapshots; the state's index for `states`, whose states
branch from one compression). The .vtp files are written by VTK's vtkXMLPolyDataWriter.

LAMMPS (`fmt="lammps-dump"`): `<series>.dump`, one frame per state or snapshot, with
`ITEM: TIMESTEP` = the step count, `ITEM: BOX BOUNDS ff ff pp` = the oedometer box and
`ITEM: ATOMS id type x y z radius vx vy vz` (SI units, ids 1…n within each frame: a grain
that breaks is replaced by new particles, so ids are not kept across frames).
"""

import io
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from ..io import h5gate, snapshots

FORMATS = ("vtk", "lammps-dump")
STATES = "states"


def series(path):
    """{series name: number of frames} of a results file: `states` and every snapshot
    group."""
    with h5py.File(os.fspath(path), "r") as f:
        out = {STATES: len(f["states"])}
    out.update(snapshots.groups(path))
    return out


def frames(path, name):
    """The frames of one series in time order, one at a time (dicts as
    engine.io.snapshots.read gives), each with `t` and a `label`."""
    if name != STATES:
        for k, fr in enumerate(snapshots.iterate(path, name)):
            fr["label"] = f"{name}_{k}"
            yield fr
        return
    with h5py.File(os.fspath(path), "r") as f:
        labels = list(f["states"])
        order = ["initial"] + sorted((lb for lb in labels if lb != "initial"),
                                     key=lambda lb: (float(lb.split("MPa")[0]),
                                                     not lb.endswith("_before")))
        for label in order:
            g = f["states"][label]
            fr = {k: g[k][()] for k in ("x", "y", "r", "vx", "vy", "omega", "box")}
            fr["contacts"] = {k: g["contacts"][k][()] for k in ("i", "j", "fn", "ft")}
            fr.update({k: v.item() if hasattr(v, "item") else v for k, v in g.attrs.items()})
            fr["label"] = label
            yield fr


def export(path, out_dir, fmt="vtk", only=None, progress=None):
    """Write the exports of the results file `path` into out_dir; `only`: a list of
    series names (default all). Returns the files written (paths relative to out_dir).
    progress(done, total) is called after each frame."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    if fmt == "vtk":
        require_vtk()
    available = series(path)
    names = list(available) if only is None else list(only)
    for n in names:
        if n not in available:
            raise KeyError(f"no series {n!r} in {path} (there are: {', '.join(available)})")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    total, done, written = sum(available[n] for n in names), [0], []

    def tick():
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    for name in names:
        frs = frames(path, name)
        if fmt == "vtk":
            written += _vtk_series(out_dir, name, frs, tick)
        else:
            written.append(_lammps_series(out_dir, name, frs, tick))
    return written


# ---------------------------------------------------------------- VTK


def require_vtk():
    """VTK is an extra (`pip install 'wetdem[vtk]'`): without it, say so before writing."""
    try:
        import vtkmodules.vtkIOXML  # noqa: F401
    except ModuleNotFoundError:
        raise ModuleNotFoundError("the VTK export needs VTK, which this installation lacks: "
                                  "pip install 'wetdem[vtk]' (or use --format lammps-dump)",
                                  name="vtkmodules") from None


def _points(fr):
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkPoints

    xyz = np.column_stack([fr["x"], fr["y"], np.zeros_like(fr["x"])])
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(xyz), deep=True))
    return pts


def _array(name, values):
    from vtkmodules.util.numpy_support import numpy_to_vtk

    a = numpy_to_vtk(np.ascontiguousarray(values, dtype=float), deep=True)
    a.SetName(name)
    return a


def particles_polydata(fr):
    """The disks of one frame as vtkPolyData: points (one vertex each) with point data
    radius, diameter_mm, velocity, omega."""
    from vtkmodules.util.numpy_support import numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    n = len(fr["x"])
    poly = vtkPolyData()
    poly.SetPoints(_points(fr))
    verts = vtkCellArray()
    verts.SetData(numpy_to_vtkIdTypeArray(np.arange(n + 1, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(np.arange(n, dtype=np.int64), deep=True))
    poly.SetVerts(verts)
    pd = poly.GetPointData()
    pd.AddArray(_array("radius", fr["r"]))
    pd.AddArray(_array("diameter_mm", 2e3 * np.asarray(fr["r"])))
    pd.AddArray(_array("velocity", np.column_stack([fr["vx"], fr["vy"],
                                                    np.zeros_like(fr["vx"])])))
    pd.AddArray(_array("omega", fr["omega"]))
    pd.SetActiveScalars("radius")
    return poly


def contacts_polydata(fr):
    """The contact network of one frame as lines between the centres, cell data fn, ft."""
    from vtkmodules.util.numpy_support import numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    c = fr["contacts"]
    m = len(c["i"])
    poly = vtkPolyData()
    poly.SetPoints(_points(fr))
    conn = np.column_stack([c["i"], c["j"]]).astype(np.int64).ravel()
    lines = vtkCellArray()
    lines.SetData(numpy_to_vtkIdTypeArray(np.arange(0, 2 * m + 1, 2, dtype=np.int64),
                                          deep=True),
                  numpy_to_vtkIdTypeArray(conn, deep=True))
    poly.SetLines(lines)
    cd = poly.GetCellData()
    cd.AddArray(_array("fn", c["fn"]))
    cd.AddArray(_array("ft", c["ft"]))
    return poly


def write_vtp(poly, path):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    w = vtkXMLPolyDataWriter()
    w.SetFileName(os.fspath(path))
    w.SetInputData(poly)
    w.SetDataModeToAppended()
    w.SetCompressorTypeToZLib()
    if w.Write() != 1:
        raise OSError(f"VTK could not write {path}")


def write_pvd(path, entries):
    """A ParaView collection: entries = [(time, file relative to the .pvd)]."""
    root = ET.Element("VTKFile", type="Collection", version="0.1",
                      byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, file in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0",
                      file=str(file))
    ET.indent(root)
    ET.ElementTree(root).write(os.fspath(path), xml_declaration=True, encoding="utf-8")


def _vtk_series(out_dir, name, frs, tick):
    (out_dir / name).mkdir(exist_ok=True)
    parts, lines, written = [], [], []
    width = 5
    for k, fr in enumerate(frs):
        t = fr["t"] if name != STATES else k
        base = f"{name}/{k:0{width}d}" if name != STATES else f"{name}/{fr['label']}"
        write_vtp(particles_polydata(fr), out_dir / f"{base}.vtp")
        write_vtp(contacts_polydata(fr), out_dir / f"{base}_contacts.vtp")
        parts.append((t, f"{base}.vtp"))
        lines.append((t, f"{base}_contacts.vtp"))
        written += [f"{base}.vtp", f"{base}_contacts.vtp"]
        tick()
    write_pvd(out_dir / f"{name}.pvd", parts)
    write_pvd(out_dir / f"{name}_contacts.pvd", lines)
    return written + [f"{name}.pvd", f"{name}_contacts.pvd"]


# ---------------------------------------------------------------- LAMMPS


def lammps_frame(fr):
    """One frame of a LAMMPS text dump (`dump custom … id type x y z radius vx vy vz`)."""
    n = len(fr["x"])
    xmin, xmax, ymin, ymax = (float(v) for v in fr["box"])
    rmax = float(np.max(fr["r"])) if n else 0.0
    head = (f"ITEM: TIMESTEP\n{int(fr['steps'])}\nITEM: NUMBER OF ATOMS\n{n}\n"
            f"ITEM: BOX BOUNDS ff ff pp\n{xmin!r} {xmax!r}\n{ymin!r} {ymax!r}\n"
            f"{-rmax!r} {rmax!r}\nITEM: ATOMS id type x y z radius vx vy vz\n")
    table = np.column_stack([np.arange(1, n + 1), np.ones(n), fr["x"], fr["y"],
                             np.zeros(n), fr["r"], fr["vx"], fr["vy"], np.zeros(n)])
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=["%d", "%d"] + ["%.17g"] * 7)
    return head + buf.getvalue()


def _lammps_series(out_dir, name, frs, tick):
    with open(out_dir / f"{name}.dump", "w", encoding="ascii") as f:
        for fr in frs:
            f.write(lammps_frame(fr))
            tick()
    return f"{name}.dump"


def main(argv=None):
    """python -m engine.viz.export RESULTS --format vtk|lammps-dump --out DIR [--only S
    …]"""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m engine.viz.export", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("results", type=Path)
    p.add_argument("--format", default="vtk", choices=FORMATS)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--only", action="append", default=None, help="a series (repeatable)")
    a = p.parse_args(argv)
    try:
        h5gate.check(a.results)   # the service runs this on files that came over HTTP
        files = export(a.results, a.out, a.format, only=a.only)
    except (KeyError, ValueError, OSError) as exc:
        print(f"error: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 1
    print("\n".join(files))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
