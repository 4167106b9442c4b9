"""Exports of a results file for standard viewers: ParaView (VTK XML PolyData series or
VTKHDF) and OVITO (LAMMPS text dumps).

What is exported: the named states (`/states/<label>`: initial, before/after each wetting)
as the series `states`, and each snapshot group (`/snapshots/<group>`: compress,
wet_<σ>MPa, reference) as its own series. Positions in metres (z = 0), as in the results.
Every frame carries, for each disk, `radius` [m], `diameter_mm`, `velocity` [m/s, 3
components], `omega` [rad/s], `force` [N, 3] (the sum of its contact forces), `torque`
[N·m] and `stress` [Pa, components xx, yy, xy] (its Love–Weber stress, see
engine.viz.exports.quantities); the field data `sigma_v_mpa`, `e`, `steps`, `round`, `t`,
`check`, `n_particles`; the contacts as lines (cell data `fn`, `ft` [N]) and the four
walls as lines (cell data `wall` 0-3 = left, right, bottom, top, and its `fn` [N]).

VTK (`fmt="vtk"`): per frame `<series>/<k>.vtp`, `<k>_contacts.vtp`, `<k>_walls.vtp`
(VTK's vtkXMLPolyDataWriter), listed with their times by `<series>.pvd`,
`<series>_contacts.pvd`, `<series>_walls.pvd` (simulated time t [s] for snapshots; the
state's index for `states`, whose states branch from one compression).

VTKHDF (`fmt="vtkhdf"`): the same data in three files per series, `<series>.vtkhdf`,
`<series>_contacts.vtkhdf`, `<series>_walls.vtkhdf`, each one temporal PolyData (VTK ≥ 9.3,
ParaView ≥ 5.12 read it).

LAMMPS (`fmt="lammps-dump"`): `<series>.dump`, one frame per state or snapshot; see
engine.viz.exports.lammps for the columns, types and box.
"""


import os
from pathlib import Path

import h5py

from ..io import h5gate, snapshots
from .exports import lammps, quantities, vtk_xml, vtkhdf
from .exports.vtk_xml import contacts_polydata, particles_polydata, walls_polydata  # noqa: F401
from .exports.vtk_xml import write_pvd, write_vtp  # noqa: F401

FORMATS = ("vtk", "lammps-dump", "vtkhdf")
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
            fr["contacts"] = {k: g["contacts"][k][()] for k in g["contacts"]}
            fr["wall_contacts"] = {k: g["wall_contacts"][k][()] for k in g["wall_contacts"]}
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
    with h5py.File(os.fspath(path), "r") as f:
        classes = quantities.size_classes(f["states"]["initial"]["r"][()])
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
        if fmt == "lammps-dump":
            written += lammps.write_series(out_dir, name, frs, tick, classes)
        else:
            writer = vtk_xml if fmt == "vtk" else vtkhdf
            written += writer.write_series(out_dir, name, frs, tick, name == STATES)
    return written


# ---------------------------------------------------------------- VTK


def require_vtk():
    """VTK is an extra (`pip install 'wetdem[vtk]'`): without it, say so before writing."""
    try:
        import vtkmodules.vtkIOXML  # noqa: F401
    except ModuleNotFoundError:
        raise ModuleNotFoundError("the VTK export needs VTK, which this installation lacks: "
                                  "pip install 'wetdem[vtk]' (or use --format vtkhdf or "
                                  "lammps-dump)",
                                  name="vtkmodules") from None


def lammps_frame(fr, classes=None):
    """One frame of a LAMMPS text dump (engine.viz.exports.lammps); `classes`, the
    initial radii classes, default to the frame's own radii."""
    return lammps.frame(fr, quantities.size_classes(fr["r"]) if classes is None
                        else classes)


def main(argv=None):
    """python -m engine.viz.export RESULTS --format vtk|vtkhdf|lammps-dump --out DIR
    [--only S …]"""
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
