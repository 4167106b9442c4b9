"""What a results file holds, as the figures name it: its wetting stresses and states in
order, the paper's point letters (a, b, c, …), whether grains broke, legend labels and
title suffixes from the spec."""

import re

import numpy as np

_STATE_RE = re.compile(r"^(\d+(?:\.\d+)?MPa)_(before|after)$")


def _wetting(results):
    """[(label, summary entry)] in the summary's order (ascending stress)."""
    out = []
    for w in results.summary.get("wetting", []):
        out.append((f"{float(w['sigma_v_mpa']):.3f}MPa", w))
    return out


def _state_order(results):
    """State labels: initial first, then before/after of each wetting stress, then any
    other state in file order."""
    states = list(results.states)
    order = [s for s in ("initial",) if s in results.states]
    for label, _w in _wetting(results):
        for when in ("before", "after"):
            name = f"{label}_{when}"
            if name in results.states:
                order.append(name)
    order += sorted((s for s in states if s not in order),
                    key=lambda s: (_state_sort_key(s), s))
    return order


def _state_sort_key(label):
    m = _STATE_RE.match(label)
    if not m:
        return (0.0, 0)
    return (float(m.group(1)[:-3]), 0 if m.group(2) == "before" else 1)


def _letters(results):
    """The paper's point letters: a, b for before/after of the first wetting, c, d, …"""
    out = {}
    for k, (label, _w) in enumerate(_wetting(results)):
        out[f"{label}_before"] = _letter(2 * k)
        out[f"{label}_after"] = _letter(2 * k + 1)
    return out


def _letter(k):
    s = ""
    k += 1
    while k:
        k, rem = divmod(k - 1, 26)
        s = chr(ord("a") + rem) + s
    return s


def _n_particles(results, label):
    count = getattr(results, "n_particles", None)   # a lazily read file: from the shape
    if count is not None:
        return count(label)
    st = results.states.get(label)
    return None if st is None else int(np.size(st["r"]))


def _has_breakage(results):
    """True if any state holds a particle count different from the initial state."""
    n0 = _n_particles(results, "initial")
    if n0 is None:
        counts = [_n_particles(results, s) for s in results.states]
        return len(set(counts)) > 1
    return any(_n_particles(results, s) != n0 for s in results.states)


def _broken_after_labels(results):
    """Wetting labels whose after state has more particles than its before state (or
    breakage events reported)."""
    out = []
    for label, w in _wetting(results):
        if f"{label}_after" not in results.analysis:
            continue
        nb, na = w.get("n_particles_before"), w.get("n_particles_after")
        if (nb is not None and na is not None and int(na) != int(nb)) or \
                int(w.get("n_breakage_events") or 0) > 0:
            out.append(label)
    return out


def _series_labels(results):
    """Legend labels for the main and reference compression curves."""
    spec = results.spec or {}
    mat = spec.get("material", {}) or {}
    prot = spec.get("protocol", {}) or {}
    wet = prot.get("wetting", {}) or {}
    kind = wet.get("kind")
    if kind == "lubrication":
        mu0, mu1 = mat.get("friction"), wet.get("friction")
        main = f"dry, μ = {mu0:g}" if mu0 is not None else "dry"
        ref = f"wet from start, μ = {mu1:g}" if mu1 is not None else "wet from start"
        return main, ref
    if kind == "breakage":
        s0 = (mat.get("breakage") or {}).get("ref_strength_mpa")
        s1 = wet.get("ref_strength_mpa")
        main = f"dry, σref = {s0:g} MPa" if s0 is not None else "dry"
        ref = (f"wet from start, σref = {s1:g} MPa" if s1 is not None
               else "wet from start")
        return main, ref
    return "compression", "reference"


def _title_suffix(results):
    kind = ((results.spec or {}).get("protocol", {}) or {}).get("wetting", {}) or {}
    kind = kind.get("kind")
    return {"lubrication": " (lubrication)", "breakage": " (breakage)"}.get(kind, "")
