"""Fixed limits that keep a spec's cell grid and time step sane (README "Limits").

Pure arithmetic on the spec's numbers, before anything is allocated: each check returns
(dotted field path, message) pairs. Units as in the spec (mm, N/m, kg/m³, 1/s).
"""

import math

MIN_RADIUS_MM = 1e-6           # smallest radius (1 nm)
MAX_SIZE_RATIO = 100.0         # largest / smallest radius (fragments included)
MAX_BOX_TO_RADIUS = 1e6        # box width or height / smallest radius
MAX_GRID_CELLS = 4_000_000     # cells of side one largest diameter over the box
MAX_DAMPING_PER_STEP = 1.0     # damping_per_s · Δt: eq. (1) must not reverse velocities
PLACEMENT_PACKING = 0.40       # engine.physics.specimen: solid fraction of the random placement


def generated_box(radii_mm, fractions, count, width_mm):
    """(width, height) [mm] of the random placement of a generated specimen: the height
    holds `count` disks at the placement packing (as
    engine.physics.specimen.dense_packing)."""
    top = max(fractions)
    f = [x / top for x in fractions]  # by the largest: no overflow for 1e308
    mean_r2 = sum(fi * r * r for fi, r in zip(f, radii_mm)) / sum(f)
    return width_mm, count * math.pi * mean_r2 / (PLACEMENT_PACKING * width_mm)


def check_geometry(radii_field, box_field, rmin, rmax, width, height, generated):
    """The box (width × height [mm]) against the radii [mm]; the fields name the inputs
    that set the radii and the box."""
    if rmin < MIN_RADIUS_MM:
        return [(radii_field, f"the smallest radius {rmin:.3g} mm is below the limit of "
                              f"{MIN_RADIUS_MM:g} mm")]
    out = []
    field = box_field
    if rmax / rmin > MAX_SIZE_RATIO:
        out.append((radii_field, f"the radii span {rmin:.4g} to {rmax:.4g} mm, a size ratio of "
                           f"{rmax / rmin:.4g}, more than the limit of {MAX_SIZE_RATIO:g}"))
    if generated and height < 2 * rmax:
        out.append((field, f"{width:.4g} mm is too wide for the disks: the specimen would "
                           f"be {height:.3g} mm tall, less than the largest diameter "
                           f"({2 * rmax:.4g} mm)"))
    span = max(width, height)
    if span / rmin > MAX_BOX_TO_RADIUS:
        out.append((field, f"the box is {width:.4g} × {height:.4g} mm, {span / rmin:.3g} "
                           f"times the smallest radius ({rmin:.4g} mm), more than the "
                           f"limit of {MAX_BOX_TO_RADIUS:g}"))
    cells = (width / (2 * rmax) + 1) * (height / (2 * rmax) + 1)
    if cells > MAX_GRID_CELLS:
        out.append((field, f"the cell grid over the {width:.4g} × {height:.4g} mm box would "
                           f"have {cells:.3g} cells of one largest diameter, more than the "
                           f"limit of {MAX_GRID_CELLS}"))
    return out


def time_step(rmin_mm, density, kn, dt_safety, mass_floor_radius_mm):
    """The automatic step Δt = dt_safety·√(m_min/kn) [s] (docs/model.md §2) of the lightest
    disk, with the mass floor."""
    r = max(rmin_mm, mass_floor_radius_mm) * 1e-3
    return dt_safety * math.sqrt(density * math.pi * r * r / kn)


def check_time_step(dt, damping):
    if damping * dt > MAX_DAMPING_PER_STEP:
        return [("material.damping_per_s",
                 f"{damping:.4g}/s × the time step {dt:.4g} s = {damping * dt:.3g}, more "
                 f"than the limit of {MAX_DAMPING_PER_STEP:g} per step (eq. 1 would "
                 f"reverse velocities)")]
    if not (math.isfinite(dt) and dt > 0):
        return [("numerics.dt_safety", f"the time step {dt!r} s is not a positive number")]
    return []
