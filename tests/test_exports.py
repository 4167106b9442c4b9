"""Exports (ParaView .vtp/.pvd read back with VTK, LAMMPS dumps read back with a parser
written against the LAMMPS `dump` documentation) and movies (frames counted with
ffprobe and pillow), from a small breakage run with snapshots."""

import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import engine
from engine.io import results, snapshots
from engine.analysis import love_weber_stress
from engine.viz import export, movie
from engine.viz.exports import quantities

SPEC = {
    "specimen": {"radii_mm": [5.0, 4.0, 3.0], "fractions": [1, 1, 1], "count": 16,
                 "width_mm": 30.0, "seed": 2},
    "material": {"friction": 0.286, "breakage": {"ref_strength_mpa": 10.0}},
    "protocol": {"wet_at_mpa": [0.6], "ramp_increment_mpa": 0.3,
                 "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                 "equilibrium": {"tolerance": 3e-3}},
    "output": {"snapshot_every_checks": 60, "snapshot_stages": ["compress", "wet"]},
}
WET = "wet_0.600MPa"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exports") / "brk.h5"
    summary = engine.run(SPEC, out)
    assert summary["wetting"][0]["n_breakage_events"] > 0
    return out


def read_vtp(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput(), vtk_to_numpy


def test_vtk_export_reads_back(run, tmp_path):
    written = export.export(run, tmp_path, "vtk")
    assert set(export.series(run)) == {"states", "compress", WET}
    for name in ("states", "compress", WET):
        # Given the .pvd of a series, Then it lists every frame in time order
        entries = ET.parse(tmp_path / f"{name}.pvd").getroot().find("Collection")
        files = [d.get("file") for d in entries]
        times = [float(d.get("timestep")) for d in entries]
        frames = list(export.frames(run, name))
        assert len(files) == len(frames) and times == sorted(times)
        assert len(set(times)) == len(times)
        if name != "states":
            assert times == [f["t"] for f in frames]
        contacts = [d.get("file") for d in
                    ET.parse(tmp_path / f"{name}_contacts.pvd").getroot().find("Collection")]
        assert len(contacts) == len(files)
        for file, cfile, fr in zip(files, contacts, frames):
            assert file in written and cfile in written
            # each .vtp: one point per particle of that state, its radii, velocities
            poly, to_np = read_vtp(tmp_path / file)
            n = len(fr["r"])
            assert poly.GetNumberOfPoints() == n and poly.GetNumberOfVerts() == n
            pd = poly.GetPointData()
            assert np.array_equal(to_np(pd.GetArray("radius")), fr["r"])
            np.testing.assert_allclose(to_np(pd.GetArray("diameter_mm")), 2e3 * fr["r"])
            v = to_np(pd.GetArray("velocity"))
            assert v.shape == (n, 3)
            assert np.array_equal(v[:, 0], fr["vx"]) and np.array_equal(v[:, 1], fr["vy"])
            assert np.array_equal(to_np(pd.GetArray("omega")), fr["omega"])
            xyz = to_np(poly.GetPoints().GetData())
            assert np.array_equal(xyz[:, 0], fr["x"]) and not xyz[:, 2].any()
            # the contact network: one line per contact between the two centres
            lines, _ = read_vtp(tmp_path / cfile)
            c = fr["contacts"]
            assert lines.GetNumberOfLines() == len(c["i"])
            assert np.array_equal(to_np(lines.GetCellData().GetArray("fn")), c["fn"])
            assert np.array_equal(to_np(lines.GetCellData().GetArray("ft")), c["ft"])
            conn = to_np(lines.GetLines().GetConnectivityArray()).reshape(-1, 2)
            assert np.array_equal(conn[:, 0], c["i"]) and np.array_equal(conn[:, 1], c["j"])
    # the named states are those of the results file, with their particle counts
    res = results.load(run)
    poly, _ = read_vtp(tmp_path / "states/0.600MPa_after.vtp")
    assert poly.GetNumberOfPoints() == len(res.states["0.600MPa_after"]["r"]) > 16


def test_vtk_walls_field_data_and_stress(run, tmp_path):
    export.export(run, tmp_path, "vtk", only=[WET])
    frames = list(export.frames(run, WET))
    k = len(frames) // 2
    fr = frames[k]
    poly, to_np = read_vtp(tmp_path / f"{WET}/{k:05d}.vtp")
    fd = poly.GetFieldData()
    for name in ("sigma_v_mpa", "e", "t", "steps", "round"):
        assert to_np(fd.GetArray(name))[0] == fr[name]
    loads = quantities.particle_loads(fr)
    pd = poly.GetPointData()
    assert np.array_equal(to_np(pd.GetArray("force"))[:, :2], loads["force"])
    stress = pd.GetArray("stress")
    assert [stress.GetComponentName(c) for c in range(3)] == ["xx", "yy", "xy"]
    assert np.array_equal(to_np(stress), loads["stress"])
    # the walls: four lines on the box of that frame, their normal forces
    walls, _ = read_vtp(tmp_path / f"{WET}/{k:05d}_walls.vtp")
    assert walls.GetNumberOfLines() == 4
    x0, x1, y0, y1 = fr["box"]
    pts = to_np(walls.GetPoints().GetData())[:, :2]
    assert pts.tolist() == [[x0, y0], [x0, y1], [x1, y0], [x1, y1],
                            [x0, y0], [x1, y0], [x0, y1], [x1, y1]]
    top = fr["wall_contacts"]["wall"] == 3
    assert to_np(walls.GetCellData().GetArray("fn"))[3] == pytest.approx(
        fr["wall_contacts"]["fn"][top].sum(), rel=1e-12)
    assert len(ET.parse(tmp_path / f"{WET}_walls.pvd").getroot().find("Collection")) \
        == len(frames)


def test_particle_stresses_average_to_the_love_weber_stress(run):
    # Σ A_p σ_p / A over a real state equals the engine's specimen average
    for fr in export.frames(run, "states"):
        s = quantities.particle_loads(fr)["stress"]
        x0, x1, y0, y1 = fr["box"]
        area = (x1 - x0) * (y1 - y0)
        avg = (np.pi * fr["r"] ** 2) @ s / area
        c, w = fr["contacts"], fr["wall_contacts"]
        lw = love_weber_stress(fr["x"], fr["y"], fr["r"], c["i"], c["j"], c["fn"], c["ft"],
                               c["nx"], c["ny"], area, wall_p=w["p"], wall_fn=w["fn"],
                               wall_ft=w["ft"], wall_nx=w["nx"], wall_ny=w["ny"])
        assert lw[1, 1] > 1e4                     # a loaded state
        np.testing.assert_allclose(avg, [lw[0, 0], lw[1, 1], lw[0, 1]], rtol=1e-9,
                                   atol=1e-9 * lw[1, 1])


def test_vtkhdf_is_three_files_a_series_that_vtk_reads(run, tmp_path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOHDF import vtkHDFReader

    written = export.export(run, tmp_path, "vtkhdf")
    assert sorted(written) == sorted(f"{s}{role}.vtkhdf" for s in ("states", "compress", WET)
                                     for role in ("", "_contacts", "_walls"))
    frames = list(export.frames(run, WET))
    readers = {}
    for role in ("", "_contacts", "_walls"):
        rd = vtkHDFReader()
        rd.SetFileName(str(tmp_path / f"{WET}{role}.vtkhdf"))
        rd.UpdateInformation()
        assert rd.GetNumberOfSteps() == len(frames)
        readers[role] = rd
    for k in (0, len(frames) // 2, len(frames) - 1):
        fr = frames[k]
        out = {}
        for role, rd in readers.items():
            rd.SetStep(k)
            rd.Update()
            out[role] = rd.GetOutput()
        disks, lines, walls = out[""], out["_contacts"], out["_walls"]
        assert disks.GetNumberOfPoints() == disks.GetNumberOfVerts() == len(fr["r"])
        pd = disks.GetPointData()
        assert np.array_equal(vtk_to_numpy(pd.GetArray("radius")), fr["r"])
        assert np.array_equal(vtk_to_numpy(pd.GetArray("stress")),
                              quantities.particle_loads(fr)["stress"])
        assert vtk_to_numpy(disks.GetFieldData().GetArray("sigma_v_mpa"))[0] == \
            fr["sigma_v_mpa"]
        assert vtk_to_numpy(disks.GetFieldData().GetArray("round"))[0] == fr["round"]
        conn = vtk_to_numpy(lines.GetLines().GetConnectivityArray()).reshape(-1, 2)
        assert np.array_equal(conn[:, 0], fr["contacts"]["i"])
        assert np.array_equal(vtk_to_numpy(lines.GetCellData().GetArray("fn")),
                              fr["contacts"]["fn"])
        assert walls.GetNumberOfLines() == 4
        assert vtk_to_numpy(walls.GetPoints().GetData())[7, 1] == fr["box"][3]


def test_exports_are_byte_identical(run, tmp_path):
    for fmt in ("vtkhdf", "lammps-dump", "vtk"):
        a = export.export(run, tmp_path / f"{fmt}_a", fmt, only=["states"])
        b = export.export(run, tmp_path / f"{fmt}_b", fmt, only=["states"])
        assert a == b
        for f in a:
            assert (tmp_path / f"{fmt}_a" / f).read_bytes() == \
                (tmp_path / f"{fmt}_b" / f).read_bytes(), f


def parse_lammps_dump(text):
    """Frames of a LAMMPS text dump (docs: `dump atom/custom` — ITEM: TIMESTEP, ITEM:
    NUMBER OF ATOMS, ITEM: BOX BOUNDS with 3 lines of lo hi, ITEM: ATOMS <columns> with
    one line per atom)."""
    lines = text.splitlines()
    frames, k = [], 0
    while k < len(lines):
        assert lines[k] == "ITEM: TIMESTEP"
        step = int(lines[k + 1])
        assert lines[k + 2] == "ITEM: NUMBER OF ATOMS"
        n = int(lines[k + 3])
        assert lines[k + 4].startswith("ITEM: BOX BOUNDS")
        flags = lines[k + 4].split()[3:]
        bounds = [tuple(map(float, lines[k + 5 + d].split())) for d in range(3)]
        assert lines[k + 8].startswith("ITEM: ATOMS ")
        columns = lines[k + 8].split()[2:]
        rows = np.array([list(map(float, ln.split())) for ln in lines[k + 9:k + 9 + n]])
        frames.append({"step": step, "n": n, "flags": flags, "bounds": bounds,
                       "atoms": {c: rows[:, m] for m, c in enumerate(columns)}})
        k += 9 + n
    return frames


def test_lammps_dump_reads_back(run, tmp_path):
    written = export.export(run, tmp_path, "lammps-dump", only=[WET, "states"])
    assert written == [f"{WET}.dump", "states.dump"]
    for name in (WET, "states"):
        frames = list(export.frames(run, name))
        dump = parse_lammps_dump((tmp_path / f"{name}.dump").read_text())
        assert len(dump) == len(frames)
        for d, fr in zip(dump, frames):
            assert d["step"] == fr["steps"] and d["n"] == len(fr["r"])
            assert d["flags"] == ["ff", "ff", "pp"]
            assert list(d["atoms"]) == ["id", "type", "x", "y", "z", "radius", "vx", "vy",
                                        "vz", "omegaz", "fx", "fy", "fz", "tqz"]
            a = d["atoms"]
            # 2D: a unit-depth slab around z = 0; spins and contact forces of the frame
            assert d["bounds"][2] == (-0.5, 0.5)
            assert np.array_equal(a["omegaz"], fr["omega"])
            loads = quantities.particle_loads(fr)
            assert np.array_equal(a["fx"], loads["force"][:, 0])
            assert np.array_equal(a["tqz"], loads["torque"]) and not a["fz"].any()
            # types by size class: the three initial radii 1-3, fragments above
            intact = np.isin(fr["r"], [5e-3, 4e-3, 3e-3])
            assert np.array_equal(a["type"][intact],
                                  np.searchsorted([-5e-3, -4e-3, -3e-3], -fr["r"][intact]) + 1)
            assert (a["type"][~intact] >= 4).all()
            assert np.array_equal(a["id"], np.arange(1, d["n"] + 1))
            assert np.array_equal(a["radius"], fr["r"])   # %.17g: exact round trip
            assert np.array_equal(a["x"], fr["x"]) and np.array_equal(a["vy"], fr["vy"])
            assert not a["z"].any() and not a["vz"].any()
            (x0, x1), (y0, y1) = d["bounds"][0], d["bounds"][1]
            assert (x0, x1, y0, y1) == tuple(float(v) for v in fr["box"])
            assert a["x"].min() > x0 and a["y"].max() < y1
    last = parse_lammps_dump((tmp_path / "states.dump").read_text())[-1]["atoms"]
    assert (last["type"] > 3).sum() > 0          # the fragments after the wetting


def test_export_rejects_unknown_series_and_format(run, tmp_path):
    with pytest.raises(KeyError, match="wet_9.000MPa"):
        export.export(run, tmp_path, "vtk", only=["wet_9.000MPa"])
    with pytest.raises(ValueError, match="format"):
        export.export(run, tmp_path, "xyz")


@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffmpeg is not installed")
def test_mp4_has_one_frame_per_snapshot(run, tmp_path):
    out = tmp_path / "collapse.mp4"
    seen = []
    n = movie.render(run, out, WET, force_chains=True, progress=lambda d, t: seen.append(d))
    assert n == snapshots.groups(run)[WET] and seen == list(range(1, n + 1))
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams",
                            "v:0", "-show_entries",
                            "stream=nb_read_frames,codec_name,width,height",
                            "-of", "default=noprint_wrappers=1", str(out)],
                           capture_output=True, text=True, check=True).stdout
    assert f"nb_read_frames={n}" in probe and "codec_name=h264" in probe
    # the frame size is the still's (one figure drawn the same way)
    from PIL import Image

    movie.still(run, tmp_path / "f.png", WET, 0, force_chains=True)
    with Image.open(tmp_path / "f.png") as im:
        assert f"width={im.size[0]}" in probe and f"height={im.size[1]}" in probe
    assert im.size[0] == movie.WIDTH_PX
    # and its first frame, decoded, is that still up to the H.264 loss
    subprocess.run(["ffmpeg", "-v", "error", "-i", str(out), "-frames:v", "1",
                    str(tmp_path / "first.png")], check=True)
    with Image.open(tmp_path / "f.png") as a, Image.open(tmp_path / "first.png") as b:
        diff = np.abs(np.asarray(a.convert("RGB"), float) - np.asarray(b.convert("RGB"), float))
    assert diff.mean() < 4
    assert not list(tmp_path.glob("*.tmp*"))


def test_gif_has_one_frame_per_snapshot(run, tmp_path):
    from PIL import Image

    out = tmp_path / "compress.gif"
    n = movie.render(run, out, "compress", color_by="speed")
    with Image.open(out) as im:
        assert im.n_frames == n == snapshots.groups(run)["compress"] > 1


def test_still_is_one_frame_of_the_movie(run, tmp_path):
    from PIL import Image

    movie.still(run, tmp_path / "f.png", WET, 2, force_chains=True)
    with Image.open(tmp_path / "f.png") as im:
        assert im.size[0] == movie.WIDTH_PX and im.size[1] % 2 == 0
    with pytest.raises(IndexError, match="no snapshot"):
        movie.still(run, tmp_path / "g.png", WET, 10_000)


def test_movie_command_reports_errors(run, tmp_path):
    err = tmp_path / "err.txt"
    assert movie.main([str(run), "--stage", "wet", "--sigma", "0.9", "--out",
                       str(tmp_path / "x.mp4"), "--error-file", str(err)]) == 1
    assert "wet_0.900MPa" in err.read_text()
    with pytest.raises(ValueError, match="needs sigma"):
        snapshots.resolve("wet")


def test_cli_export_and_movie_of_a_local_file(run, tmp_path):
    import sys

    def wetdem(*args):
        return subprocess.run([sys.executable, "-m", "service.cli", *args],
                              capture_output=True, text=True, timeout=300)

    p = wetdem("export", str(run), "--format", "lammps-dump", "--out", str(tmp_path / "d"))
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in (tmp_path / "d").iterdir()) == [
        "compress.dump", "states.dump", f"{WET}.dump"]
    assert "100 %" in p.stderr                         # the progress (not a terminal)
    p = wetdem("movie", str(run), "--stage", "compress", "--out", str(tmp_path / "c.gif"))
    assert p.returncode == 0, p.stderr
    assert "frames" in p.stderr and (tmp_path / "c.gif").exists()
    p = wetdem("movie", str(run), "--stage", "wet", "--out", str(tmp_path / "c.gif"))
    assert p.returncode == 2 and "needs sigma" in p.stderr
    p = wetdem("movie", str(tmp_path / "nope.h5"), "--sigma", "1", "--out", "x.mp4")
    assert p.returncode == 2 and "no such results file" in p.stderr
