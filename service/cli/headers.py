"""Short display headers with units for the terminal tables (piped output keeps the real
names, which are the contract): `sigma_v_mpa` → `σv [MPa]`, `delta_e@0.4MPa` →
`Δe@0.4MPa`, `protocol.wetting.friction` → `wetting.friction` (the shortest tail of the
dotted path that no other column of the table shares), `specimen.width_mm` →
`width [mm]`."""

NAMES = {
    "sigma_v_mpa": "σv", "delta_e": "Δe", "e_before": "e before", "e_after": "e after",
    "k0_before": "K0 before", "k0_after": "K0 after", "k0_eq10_after": "K0 eq10",
    "n_particles_before": "n before", "n_particles_after": "n after",
    "n_breakage_events": "breaks", "vertical_strain": "εv", "fractal_B": "B",
    "fractal_B_after": "B", "sigma_h_before_mpa": "σh before", "sigma_h_after_mpa":
    "σh after", "job_id": "job", "mean_abs_ft_after_kn": "|Ft| after",
}
UNITS = (("_n_per_m", "N/m"), ("_kg_m3", "kg/m³"), ("_per_s", "1/s"), ("_mpa", "MPa"),
         ("_mm", "mm"), ("_kn", "kN"), ("_s", "s"))


def _unit(name):
    """(the name without its unit suffix, the unit or None)."""
    for suffix, unit in UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[:-len(suffix)], unit
    return name, None


def _short(name):
    base, unit = _unit(name)
    if name in NAMES:
        label = NAMES[name]
        return f"{label} [{unit}]" if unit and name.endswith(("_mpa", "_kn")) else label
    return f"{base} [{unit}]" if unit else name


def _tails(paths):
    """Each dotted path's shortest tail that no other path of `paths` ends with."""
    out = {}
    for p in paths:
        parts = p.split(".")
        for k in range(1, len(parts) + 1):
            tail = ".".join(parts[-k:])
            if not any(q != p and (q == tail or q.endswith("." + tail)) for q in paths):
                out[p] = tail
                break
        else:
            out[p] = p
    return out


def display(columns):
    """The display header of each column (same order)."""
    dotted = [c for c in columns if "." in c.split("@")[0] and " " not in c]
    tails = _tails(dotted)
    out = []
    for c in columns:
        head, at, tag = c.partition("@")
        rest = ""
        if " " in tag:                      # "delta_e@0.4MPa (± 95% CI)"
            tag, rest = tag.split(" ", 1)
            rest = " " + rest
        elif not at and " (" in head:      # "delta_e (± 95% CI)"
            head, rest = head.split(" (", 1)
            rest = " (" + rest
        if c in tails:
            base, unit = _unit(tails[c])
            label = f"{base} [{unit}]" if unit else base
        else:
            label = _short(head)
        if at:
            label = f"{label.split(' [')[0]}@{tag}"
        out.append(label + rest)
    return out
