"""ParaView series as VTKHDF (the HDF5 layout of VTK ≥ 9.3's vtkHDFReader, format 2.x):
one temporal PolyData file per series and role — `<series>.vtkhdf` (the disks as
vertices with their point data and the frame's field data), `<series>_contacts.vtkhdf`
(lines between centres, cell data fn, ft) and `<series>_walls.vtkhdf` (the four walls
as lines, cell data wall, fn; the field data). Written with h5py, frame after frame
into chunked, deflate-compressed datasets, no timestamps: the same results file gives
the same bytes."""

import os

import h5py
import numpy as np

from . import arrays, quantities

VERSION = (2, 2)
TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")
CHUNK = 1 << 14


class _Series:
    """One temporal PolyData file being written."""

    def __init__(self, path):
        self.f = h5py.File(os.fspath(path), "w", libver=("earliest", "v110"))
        self.root = self.f.create_group("VTKHDF")
        self.root.attrs["Version"] = np.array(VERSION, np.int64)
        # a fixed-length ASCII string, as VTK writes it
        self.root.attrs.create("Type", np.bytes_("PolyData"))
        self.steps = self.root.create_group("Steps")
        self.sizes = {}           # dataset path -> rows appended
        self.pending = {}         # dataset path -> rows not yet written
        self.n_steps = 0

    def _append(self, name, values, dtype=float):
        """Append rows to dataset `name` (buffered: written a whole chunk at a time, so
        no compressed chunk is rewritten); returns the row they start at."""
        values = np.asarray(values, dtype)
        if name not in self.sizes:
            self.f.create_dataset(name, shape=(0,) + values.shape[1:],
                                  maxshape=(None,) + values.shape[1:], dtype=dtype,
                                  chunks=(CHUNK,) + values.shape[1:], compression="gzip",
                                  compression_opts=1, shuffle=True)
            self.sizes[name], self.pending[name] = 0, []
        at = self.sizes[name]
        self.sizes[name] = at + len(values)
        self.pending[name].append(values)
        if self.sizes[name] - self.f[name].shape[0] >= CHUNK:
            self._flush(name)
        return at

    def _flush(self, name):
        d, rows = self.f[name], self.pending[name]
        if rows:
            block = np.concatenate(rows)
            at = d.shape[0]
            d.resize(at + len(block), axis=0)
            if len(block):
                d[at:] = block
            self.pending[name] = []

    def add(self, t, points, cells, point_data=None, cell_data=None, field_data=None):
        """One time step: points (n, 3), cells {topology: connectivity (m, k)}, arrays."""
        v = "VTKHDF/"
        s = v + "Steps/"
        cell_offsets, conn_offsets = [], []
        point_at = self._append(v + "Points", points)
        part_at = self._append(v + "NumberOfPoints", [len(points)], np.int64)
        n_cells = 0
        for topo in TOPOLOGIES:
            conn = np.asarray(cells.get(topo, np.zeros((0, 1))), np.int64)
            m, per = conn.shape[0], conn.shape[1] if conn.ndim == 2 else 1
            cell_offsets.append(self.sizes.get(v + topo + "/Offsets", 0)
                                - self.sizes.get(v + topo + "/NumberOfCells", 0))
            conn_offsets.append(self._append(v + topo + "/Connectivity", conn.ravel(),
                                             np.int64))
            self._append(v + topo + "/NumberOfConnectivityIds", [conn.size], np.int64)
            self._append(v + topo + "/NumberOfCells", [m], np.int64)
            self._append(v + topo + "/Offsets", np.arange(0, m * per + 1, per), np.int64)
            n_cells += m
        for name, vals in (point_data or {}).items():
            at = self._append(v + "PointData/" + name, vals)
            self._append(s + "PointDataOffsets/" + name, [at], np.int64)
        for name, vals in (cell_data or {}).items():
            at = self._append(v + "CellData/" + name, vals)
            self._append(s + "CellDataOffsets/" + name, [at], np.int64)
        for name, val in (field_data or {}).items():
            at = self._append(v + "FieldData/" + name, [float(val)])
            self._append(s + "FieldDataOffsets/" + name, [at], np.int64)
            self._append(s + "FieldDataSizes/" + name, [[1, 1]], np.int64)
        self._append(s + "Values", [float(t)])
        self._append(s + "PartOffsets", [part_at], np.int64)
        self._append(s + "NumberOfParts", [1], np.int64)
        self._append(s + "PointOffsets", [point_at], np.int64)
        self._append(s + "CellOffsets", [cell_offsets], np.int64)
        self._append(s + "ConnectivityIdOffsets", [conn_offsets], np.int64)
        self.n_steps += 1

    def close(self):
        for name in self.pending:
            self._flush(name)
        for g in ("PointData", "CellData", "FieldData"):
            self.root.require_group(g)
        self.steps.attrs["NSteps"] = np.int64(self.n_steps)
        self.f.close()


def write_series(out_dir, name, frames, tick, by_label):
    """`<name>.vtkhdf`, `<name>_contacts.vtkhdf`, `<name>_walls.vtkhdf`, one time step
    per frame (t [s], or the state's index for by_label); returns the files written."""
    files = [f"{name}.vtkhdf", f"{name}_contacts.vtkhdf", f"{name}_walls.vtkhdf"]
    disks, lines, walls = (_Series(out_dir / f) for f in files)
    try:
        for k, fr in enumerate(frames):
            t = k if by_label else fr["t"]
            n = len(fr["x"])
            centres = np.column_stack([fr["x"], fr["y"], np.zeros(n)])
            fields = quantities.field_data(fr)
            pd = arrays.point_data(fr)
            disks.add(t, centres, {"Vertices": np.arange(n)[:, None]}, point_data=pd,
                      field_data=fields)
            c = fr["contacts"]
            lines.add(t, centres, {"Lines": np.column_stack([c["i"], c["j"]])},
                      cell_data=arrays.contact_data(fr), field_data=fields)
            walls.add(t, arrays.wall_points(fr), {"Lines": np.arange(8).reshape(4, 2)},
                      cell_data=arrays.wall_data(fr), field_data=fields)
            tick()
    finally:
        for s in (disks, lines, walls):
            s.close()
    return files
