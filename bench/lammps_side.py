"""The same run in LAMMPS, for the side-by-side figures of bench/engine_throughput.py.

The packing the engine is timed on goes to a LAMMPS data file; LAMMPS then runs the same
physics for the same steps: 2D disks (`fix nve/sphere disc`: I = m r²/2), `gran/hooke/
history` with the engine's kn, kt and μ and no contact damping, `fix wall/gran` for the
four fixed walls, mass-proportional damping by `fix viscous` (α·m per disk type; LAMMPS
has no rotational counterpart, the engine damps spin too), the engine's Δt and skin, the
list rebuilt when a disk moved half the skin. Its serial `Loop time` divided by particle
steps is the figure; its own breakdown (Pair, Neigh, Modify, …) and the stress and
coordination it ends with are returned, to show that both runs did the same work.
"""

import os
import re
import shutil
import subprocess
import tempfile

import numpy as np

INPUT = """\
units si
dimension 2
boundary f f p
atom_style sphere
atom_modify map array
comm_modify vel yes
newton on
read_data {data}
{masses}
pair_style gran/hooke/history {kn!r} {kt!r} 0.0 0.0 {mu!r} 0
pair_coeff * *
neighbor {skin!r} bin
neigh_modify delay 0 every 1 check yes
fix integrate all nve/sphere disc
fix damp all viscous 1.0 {scales}
fix xwalls all wall/gran hooke/history {kn!r} {kt!r} 0.0 0.0 {mu_wall!r} 0 xplane {x0!r} {x1!r}
fix ywalls all wall/gran hooke/history {kn!r} {kt!r} 0.0 0.0 {mu_wall!r} 0 yplane {y0!r} {y1!r}
fix 2d all enforce2d
timestep {dt!r}
compute cn all contact/atom
compute zsum all reduce sum c_cn
compute p all pressure NULL pair
thermo_style custom step c_zsum c_p[2]
thermo_modify norm no
thermo {steps}
run {warm}
run {steps}
"""


def available():
    return shutil.which("lmp") is not None


def version():
    out = subprocess.run(["lmp", "-h"], capture_output=True, text=True).stdout
    m = re.search(r"Simulator - (.*)", out)
    return m.group(1).strip() if m else "unknown"


def _data(scene, mass):
    kinds, kind = np.unique(scene.r, return_inverse=True)
    x0, x1, y0, y1 = scene.box
    x, y, r = scene.x.tolist(), scene.y.tolist(), scene.r.tolist()
    vx, vy, w = scene.vx.tolist(), scene.vy.tolist(), scene.omega.tolist()
    lines = ["wetdem packing", "", f"{scene.n} atoms", f"{len(kinds)} atom types", "",
             f"{x0!r} {x1!r} xlo xhi", f"{y0!r} {y1!r} ylo yhi", "-0.5 0.5 zlo zhi", "",
             "Atoms # sphere", ""]
    # density is overridden by `set type … mass` below (the engine's disk masses)
    lines += [f"{i + 1} {kind[i] + 1} {2 * r[i]!r} 1.0 {x[i]!r} {y[i]!r} 0.0"
              for i in range(scene.n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {vx[i]!r} {vy[i]!r} 0.0 0.0 0.0 {w[i]!r}" for i in range(scene.n)]
    type_mass = [float(mass[kind == k][0]) for k in range(len(kinds))]
    return "\n".join(lines) + "\n", type_mass


def run(scene, material, dt, skin, steps, warm=200):
    """Run LAMMPS serially on `scene` (an engine.Scene in a box, walls fixed) for `steps`
    steps after `warm`; returns a dict: seconds, ns (per particle-step, wall), cpu_ns
    (per particle-step, processor time), breakdown
    {section: percent of the loop}, coordination, sigma_yy [Pa] (pair virial)."""
    from engine.physics.dynamics import masses

    mass, _ = masses(scene.r, material)
    data, type_mass = _data(scene, mass)
    x0, x1, y0, y1 = scene.box
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "pack.data")
        with open(path, "w") as f:
            f.write(data)
        text = INPUT.format(
            data=path, kn=material.kn, kt=material.kt, mu=material.friction,
            mu_wall=material.wall_friction, skin=skin, dt=dt, steps=steps, warm=warm,
            x0=x0, x1=x1, y0=y0, y1=y1,
            masses="\n".join(f"set type {k + 1} mass {m!r}" for k, m in enumerate(type_mass)),
            scales=" ".join(f"scale {k + 1} {material.damping * m!r}"
                            for k, m in enumerate(type_mass)))
        env = dict(os.environ, OMP_NUM_THREADS="1")
        out = subprocess.run(["lmp", "-screen", "none", "-echo", "none", "-nocite",
                              "-log", os.path.join(tmp, "log")],
                             input=text, capture_output=True, text=True, env=env, cwd=tmp)
        log = open(os.path.join(tmp, "log")).read() if os.path.exists(
            os.path.join(tmp, "log")) else out.stdout
    if "Loop time" not in log:
        raise RuntimeError(f"LAMMPS failed: {(out.stderr or log)[-2000:]}")
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps", log)
    seconds, nsteps = float(loops[-1][0]), int(loops[-1][1])
    last = log[log.rfind("Loop time"):]
    # the share of the loop LAMMPS had a processor for: CPU seconds on a loaded machine
    cpu = float(re.search(r"([0-9.]+)% CPU use", last).group(1)) / 100.0 * seconds
    breakdown = {m.group(1): float(m.group(2)) for m in re.finditer(
        r"^(\w+)\s*\|.*\|\s*([0-9.]+)\s*$", last, re.M)}
    thermo = re.findall(r"^\s*(\d+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s*$", log, re.M)
    step, zsum, pyy = thermo[-1]
    area = (x1 - x0) * (y1 - y0)
    return {"seconds": seconds, "ns": seconds / (scene.n * nsteps) * 1e9,
            "cpu_ns": cpu / (scene.n * nsteps) * 1e9,
            "breakdown": breakdown, "coordination": float(zsum) / scene.n,
            # LAMMPS's 2D pressure is per area; the pair part, compression positive
            "sigma_yy": float(pyy), "area": area}
