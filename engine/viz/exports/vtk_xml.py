"""ParaView series as VTK XML PolyData: one .vtp per frame and role (disks, contacts,
walls), listed with their times by a .pvd collection per role. Written by VTK's
vtkXMLPolyDataWriter (appended, zlib)."""

import os
import xml.etree.ElementTree as ET

import numpy as np

from . import arrays, quantities


def _vtk_array(name, values, components=None):
    from vtkmodules.util.numpy_support import numpy_to_vtk

    a = numpy_to_vtk(np.ascontiguousarray(values, dtype=float), deep=True)
    a.SetName(name)
    for k, c in enumerate(components or ()):
        a.SetComponentName(k, c)
    return a


def _polydata(points, verts=None, lines=None):
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    poly = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, dtype=float), deep=True))
    poly.SetPoints(pts)
    for conn, per, setter in ((verts, 1, poly.SetVerts), (lines, 2, poly.SetLines)):
        if conn is None:
            continue
        conn = np.ascontiguousarray(conn, dtype=np.int64).ravel()
        cells = vtkCellArray()
        cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, len(conn) + 1, per,
                                                        dtype=np.int64), deep=True),
                      numpy_to_vtkIdTypeArray(conn, deep=True))
        setter(cells)
    return poly


def _centres(fr):
    return np.column_stack([fr["x"], fr["y"], np.zeros(len(fr["x"]))])


def add_field_data(poly, fr):
    fd = poly.GetFieldData()
    for name, v in quantities.field_data(fr).items():
        fd.AddArray(_vtk_array(name, [v]))


def particles_polydata(fr):
    """The disks of one frame: points (one vertex each) with the point data of
    arrays.point_data, and the frame's field data."""
    n = len(fr["x"])
    poly = _polydata(_centres(fr), verts=np.arange(n))
    pd = poly.GetPointData()
    for name, v in arrays.point_data(fr).items():
        pd.AddArray(_vtk_array(name, v, arrays.STRESS_COMPONENTS if name == "stress"
                               else None))
    pd.SetActiveScalars("radius")
    add_field_data(poly, fr)
    return poly


def contacts_polydata(fr):
    """The contact network of one frame as lines between the centres, cell data fn, ft."""
    c = fr["contacts"]
    poly = _polydata(_centres(fr), lines=np.column_stack([c["i"], c["j"]]))
    cd = poly.GetCellData()
    for name, v in arrays.contact_data(fr).items():
        cd.AddArray(_vtk_array(name, v))
    return poly


def walls_polydata(fr):
    """The four walls of one frame as lines (cell data wall 0-3, fn [N])."""
    poly = _polydata(arrays.wall_points(fr), lines=np.arange(8))
    cd = poly.GetCellData()
    for name, v in arrays.wall_data(fr).items():
        cd.AddArray(_vtk_array(name, v))
    add_field_data(poly, fr)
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


ROLES = (("", particles_polydata), ("_contacts", contacts_polydata),
         ("_walls", walls_polydata))


def write_series(out_dir, name, frames, tick, by_label):
    """`<name>/<k>{,_contacts,_walls}.vtp` per frame (`<label>` for by_label) and
    `<name>{,_contacts,_walls}.pvd`; returns the files written."""
    (out_dir / name).mkdir(exist_ok=True)
    entries = {suffix: [] for suffix, _ in ROLES}
    written = []
    for k, fr in enumerate(frames):
        t = k if by_label else fr["t"]
        base = f"{name}/{fr['label']}" if by_label else f"{name}/{k:05d}"
        for suffix, build in ROLES:
            write_vtp(build(fr), out_dir / f"{base}{suffix}.vtp")
            entries[suffix].append((t, f"{base}{suffix}.vtp"))
            written.append(f"{base}{suffix}.vtp")
        tick()
    for suffix, _ in ROLES:
        write_pvd(out_dir / f"{name}{suffix}.pvd", entries[suffix])
        written.append(f"{name}{suffix}.pvd")
    return written
