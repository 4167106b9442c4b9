"""Specimens: seeded dense packings, CSV input/output, spatial ordering for locality."""

import dataclasses
import io
import math
import os

import numpy as np

from . import particles_csv
from ._jit import jit
from .dynamics import advance, sigma_v as platen_stress
from .equilibrium import check_finite, settle
from .material import Material, Servo
from .scene import Scene

CSV_HEADER = particles_csv.CSV_HEADER
PLACEMENT_PACKING = 0.40   # solid fraction of the random placement before compaction
AFFINE_STRAIN = 1.5e-3     # vertical strain per compaction chunk [-]
CHUNK_STEPS = 40


def counts_from_fractions(fractions, count):
    """Integer numbers per size from number fractions (largest remainder, ties to the
    earlier size): they sum to `count` exactly."""
    f = np.asarray(fractions, dtype=np.float64)
    if f.ndim != 1 or f.size == 0 or np.any(~np.isfinite(f)) or np.any(f < 0) or f.max() <= 0:
        raise ValueError(f"fractions must be non-negative numbers with a positive sum, "
                         f"got {list(fractions)!r}")
    if int(count) != count or count < 1:
        raise ValueError(f"count must be a positive integer, got {count!r}")
    with np.errstate(over="ignore"):
        total = f.sum()
    if not math.isfinite(total):  # e.g. [1e308, 1e308]: scale by the largest first
        f = f / f.max()
        total = f.sum()
    exact = f / total * int(count)
    n = np.floor(exact).astype(np.int64)
    rest = int(count) - int(n.sum())
    order = np.argsort(-(exact - n), kind="stable")
    n[order[:rest]] += 1
    return n


@jit
def _place_random(radii, width, height, u):
    """Random sequential placement without overlap, in the given order of radii.

    u holds uniform numbers consumed two per attempt. Returns (x, y, n_placed)."""
    n = radii.shape[0]
    rmax = radii.max()
    cell = 2.0 * rmax
    ncx = int(width / cell) + 1
    ncy = int(height / cell) + 1
    head = np.full(ncx * ncy, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    x = np.zeros(n)
    y = np.zeros(n)
    k = 0
    for i in range(n):
        ri = radii[i]
        placed = False
        while not placed and k + 1 < u.shape[0]:
            xi = ri + u[k] * (width - 2.0 * ri)
            yi = ri + u[k + 1] * (height - 2.0 * ri)
            k += 2
            cx = int(xi / cell)
            cy = int(yi / cell)
            free = True
            for yy in range(max(cy - 1, 0), min(cy + 2, ncy)):
                for xx in range(max(cx - 1, 0), min(cx + 2, ncx)):
                    j = head[yy * ncx + xx]
                    while j >= 0 and free:
                        dx = x[j] - xi
                        dy = y[j] - yi
                        s = radii[j] + ri
                        if dx * dx + dy * dy < s * s:
                            free = False
                        j = nxt[j]
            if free:
                x[i] = xi
                y[i] = yi
                c = cy * ncx + cx
                nxt[i] = head[c]
                head[c] = i
                placed = True
        if not placed:
            return x, y, i
    return x, y, n


def dense_packing(radii, fractions, count, width, material, seed, sigma_v=5.0e4,
                  tolerance=1e-3, max_steps=2_000_000, compaction_friction=None,
                  on_steps=None):
    """A seeded dense packing of disks in an oedometer box, compacted to `sigma_v` [Pa].

    radii [m] and number fractions give the sizes (counts by largest remainder); the
    disks are placed at random without overlap at a solid fraction of 0.4 in a box of
    the given width [m], then compacted by a homogeneous vertical strain (all centres
    and the top wall scaled towards the bottom) until the skeleton carries load, and
    finally by the servo platen until stable at sigma_v (engine.settle).
    compaction_friction: μ used while compacting (None = the material's; a lower value
    gives a denser, better-connected packing), after which the material's friction is
    restored and the packing settled again. Same arguments, same packing, bitwise.
    on_steps(scene) is called between chunks of steps (progress; it must not change
    the scene).
    """
    if not isinstance(material, Material):
        raise TypeError("material must be an engine.Material")
    rad = np.asarray(radii, dtype=np.float64)
    if rad.ndim != 1 or rad.size == 0 or np.any(~np.isfinite(rad)) or np.any(rad <= 0):
        raise ValueError(f"radii must be positive lengths, got {list(radii)!r}")
    if not (math.isfinite(width) and width > 2.0 * rad.max()):
        raise ValueError(f"width must exceed the largest diameter, got {width!r}")
    n_per = counts_from_fractions(fractions, count)
    if len(n_per) != len(rad):
        raise ValueError("radii and fractions must have the same length")
    r = np.repeat(rad, n_per)
    r = np.sort(r)[::-1].copy()  # largest first places easily
    rng = np.random.default_rng(seed)
    height = float(np.sum(np.pi * r * r)) / (width * PLACEMENT_PACKING)
    x, y, placed = _place_random(r, float(width), height, rng.random(400 * r.size + 1000))
    if placed < r.size:
        raise ValueError(f"could not place disk {placed} of {r.size} without overlap")
    order = rng.permutation(r.size)  # no size ordering in memory
    scene = Scene(x[order], y[order], r[order], box=(0.0, float(width), 0.0, height))
    compact = material if compaction_friction is None else \
        dataclasses.replace(material, friction=float(compaction_friction))
    # 1. homogeneous compaction until the skeleton carries a tenth of the target
    target = max(float(sigma_v), 1.0)
    while True:
        advance(scene, compact, CHUNK_STEPS)
        check_finite(scene)
        if on_steps is not None:
            on_steps(scene)
        if platen_stress(scene, compact) >= 0.1 * target:
            break
        f = 1.0 - AFFINE_STRAIN
        xmin, xmax, ymin, ymax = scene.box
        scene.y[:] = ymin + (scene.y - ymin) * f
        scene.box = (xmin, xmax, ymin, ymin + (ymax - ymin) * f)
        if scene.box[3] - scene.box[2] < 2.0 * rad.max():
            raise RuntimeError("compaction collapsed the box: the packing never jammed")
    # 2. servo platen to the target, until stable
    check = None if on_steps is None else (lambda sc, _state: on_steps(sc))
    settle(scene, compact, servo=Servo(target), tolerance=tolerance, max_steps=max_steps,
           on_check=check)
    if compact is not material:
        settle(scene, material, servo=Servo(target), tolerance=tolerance,
               max_steps=max_steps, on_check=check)
    spatial_sort(scene)
    return scene


def spatial_sort(scene):
    """Reorder the disks by cell (rows bottom to top, cells left to right) so that
    neighbours sit close in memory. Returns the order: new disk k = old disk order[k].

    Contact history follows the disks; results do not depend on the order except in
    the last bits of summed forces (the order of summation changes)."""
    cell = 2.0 * float(np.mean(scene.r))
    cx = np.floor((scene.x - scene.x.min()) / cell).astype(np.int64)
    cy = np.floor((scene.y - scene.y.min()) / cell).astype(np.int64)
    order = np.lexsort((np.arange(scene.n), cx, cy))
    for name in ("x", "y", "r", "vx", "vy", "omega", "fx", "fy", "torque"):
        setattr(scene, name, np.ascontiguousarray(getattr(scene, name)[order]))
    if scene._contacts is not None:
        scene._contacts = scene._contacts.permute(order)
    return order


def load_csv(source, box=None):
    """A Scene from CSV text (a str) or a file (a pathlib.Path or other os.PathLike) with
    the header `x_mm,y_mm,r_mm` [mm]. A str is always the text itself, never a path.

    box [m]: (xmin, xmax, ymin, ymax); None = the disks' bounding box."""
    if isinstance(source, os.PathLike):
        with open(source, encoding="utf-8") as fh:
            source = fh.read()
    elif not isinstance(source, str):
        raise TypeError(f"load_csv needs CSV text (str) or a path (os.PathLike), "
                        f"got {type(source).__name__}")
    a = particles_csv.parse(source) * 1e-3
    x, y, r = a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy()
    if box is None:
        box = (float((x - r).min()), float((x + r).max()),
               float((y - r).min()), float((y + r).max()))
    return Scene(x, y, r, box=box)


def save_csv(scene, path=None):
    """The disks as CSV text with the header `x_mm,y_mm,r_mm`; written to path if given."""
    out = io.StringIO()
    out.write(CSV_HEADER + "\n")
    for xi, yi, ri in zip((scene.x * 1e3).tolist(), (scene.y * 1e3).tolist(),
                          (scene.r * 1e3).tolist()):
        out.write(f"{xi!r},{yi!r},{ri!r}\n")
    text = out.getvalue()
    if path is not None:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
    return text
