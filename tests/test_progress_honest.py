"""The progress of a real breakage run tracks its work, counted in particle-steps.

The work actually done is counted independently of the tracker: every call of `advance`
the run makes (specimen, settles, breakage rounds) adds its steps × disks. The bound: at
half of the run's particle-steps the reported fraction lies between 25 % and 75 %, i.e.
the estimate of the work left was within a factor 3 of the truth there (done/(done + left)
with left between done/3 and 3·done). The breakage stage is ~99 % of this run's work, its
rounds unknown in advance, so this is the estimate of rounds and growth at work.

The end of the run: a cascade ends in a tail of rounds that break one to three disks,
each followed by a whole settle at the largest particle count. The fraction must not sit
at 99 % through it: from the first report at or past 99 %, at most 5 % of the run's
particle-steps and 10 % of its wall time (after the kernels are compiled) are left, and
the fraction never decreases.
"""

import time
from functools import partialmethod

import engine
import engine.physics.equilibrium as equilibrium_mod
import engine.physics.specimen as specimen_mod
import engine.protocol.progress as progress_mod
import engine.protocol.stages as stages_mod
from engine.protocol.progress import ETA_FORMAT, Tracker, split_eta

BREAKAGE = {
    "specimen": {"radii_mm": [5.0, 4.0, 3.0], "fractions": [1, 1, 1], "count": 30,
                 "width_mm": 45.0, "seed": 1},
    "material": {"friction": 0.286, "breakage": {"ref_strength_mpa": 10.0}},
    "protocol": {"wet_at_mpa": [0.6], "ramp_increment_mpa": 0.2,
                 "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                 "equilibrium": {"tolerance": 3e-3}},
}


def test_breakage_progress_tracks_the_particle_steps_done(tmp_path, monkeypatch):
    done = [0.0]

    def counting(real):
        def advance(scene, material, k, *a, **kw):
            done[0] += float(k) * scene.n
            return real(scene, material, k, *a, **kw)
        return advance

    monkeypatch.setattr(stages_mod, "advance", counting(stages_mod.advance))
    monkeypatch.setattr(specimen_mod, "advance", counting(specimen_mod.advance))
    monkeypatch.setattr(equilibrium_mod, "advance", counting(equilibrium_mod.advance))
    seen = []   # (particle-steps done, fraction, phase, message) at each report
    clock = []  # the wall time of each report

    def progress(fraction, phase, message):
        seen.append((done[0], fraction, phase, message))
        clock.append(time.perf_counter())

    summary = engine.run(BREAKAGE, tmp_path / "brk.h5", progress=progress)
    end = time.perf_counter()
    total = done[0]
    w = summary["wetting"][0]
    assert w["n_breakage_events"] > 10 and w["breakage_rounds"] >= 3   # a real cascade
    before_end = [s for s in seen if s[2] != "done"]
    assert seen[-1][1] == 1.0 and seen[-1][2] == "done"
    assert all(f < 1.0 for _, f, _, _ in before_end)          # never 100 % before the end
    # the first report at or past half the particle-steps
    half = next(s for s in before_end if s[0] >= 0.5 * total)
    assert 0.25 <= half[1] <= 0.75, (half[1], half[0] / total)
    # never near the end with most of the work ahead
    first_half = [f for d, f, _, _ in before_end if d < 0.5 * total]
    assert max(first_half) < 0.75, max(first_half)
    # never decreasing, and no stall at 99 % at the end
    fractions = [f for _, f, _, _ in seen]
    assert all(b >= a for a, b in zip(fractions, fractions[1:]))
    high = next(i for i, s in enumerate(seen) if s[1] >= 0.99)
    assert total - seen[high][0] <= 0.05 * total, (seen[high][0] / total)
    start = clock[next(i for i, s in enumerate(seen) if s[0] > 0)]   # compiled by then
    assert end - clock[high] <= 0.10 * (end - start), (end - clock[high], end - start)
    # the ETA rides on the message in one format, read back by split_eta
    timed = [split_eta(m) for _, _, _, m in before_end if m and m.endswith("s left")]
    assert timed and all(eta is not None and eta >= 0 for _, eta in timed)
    assert ETA_FORMAT.format(12.4) == " · about 12 s left"
    assert split_eta("wet 0.6 MPa: starting · about 12 s left") == (
        "wet 0.6 MPa: starting", 12.0)
    assert split_eta("no eta here") == ("no eta here", None)


RELAXED = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 30, "width_mm": 30.0,
                 "seed": 1},
    "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                 "equilibrium": {"tolerance": 0.01, "relax_steps": 300_000}},
}


def test_the_relaxation_after_a_wetting_is_in_the_estimate(tmp_path, monkeypatch):
    """equilibrium.relax_steps past the wetting's equilibrium are most of this run's
    steps: the fraction counts them from the start rather than creeping towards 99 %."""
    done = [0.0]
    real = stages_mod.advance      # the one function all three modules import

    def advance(scene, material, k, *a, **kw):
        done[0] += float(k) * scene.n
        return real(scene, material, k, *a, **kw)

    monkeypatch.setattr(stages_mod, "advance", advance)
    monkeypatch.setattr(specimen_mod, "advance", advance)
    monkeypatch.setattr(equilibrium_mod, "advance", advance)
    # every check reported (not twice a second), so that a fast machine shows some too
    monkeypatch.setattr(progress_mod.Tracker, "__init__",
                        partialmethod(Tracker.__init__, min_interval=0.0))
    seen = []

    def progress(fraction, phase, message):
        seen.append((done[0], fraction, message or ""))

    engine.run(RELAXED, tmp_path / "relax.h5", progress=progress)
    total = done[0]
    fractions = [f for _, f, _ in seen]
    assert all(b >= a for a, b in zip(fractions, fractions[1:]))
    relaxing = [(d, f) for d, f, m in seen if m.startswith("relaxing: ")]
    assert relaxing
    assert 300_000 * 30 >= 0.5 * total            # the relaxation is most of the work
    for d, f in relaxing:                        # the fraction is the work done
        assert abs(f - d / total) <= 0.1, (f, d / total)
