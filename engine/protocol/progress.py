"""Honest progress: the fraction of the estimated work done, in particle-steps.

Work is particle-steps (steps × disks). Before a stage runs its steps are estimated from
the stages of its kind this run already finished, else from a prior (a ramp level takes
about 200 equilibrium checks; the specimen about 8 levels, a wetting stage 1.2, a
reference level 0.7 — measured on the shipped examples). A breakage stage needs a settle
per round: its remaining rounds are estimated from the growth of the particle count
(growth per round decaying geometrically: rounds left ≈ ln g / ln(1/q), q the ratio of
the last two growths), its future particle count from the remaining growth.

The reported fraction never decreases and reaches 1.0 only when the run ends: each bit
of work done moves it by its share of the work estimated to remain,
f ← f + (1 − f)·Δw/(Δw + remaining), so a growing estimate slows it, never reverses it.
Stages served from a stage cache are not work of this run. The ETA is the remaining work
over the measured rate (particle-steps per wall second so far).
"""

import math
import time

PRIORS = {"generate": 8.0, "compress": 1.0, "wet": 1.2, "reference_start": 0.0,
          "reference": 0.7}
CHECKS_PER_LEVEL = 200
PRIOR_ROUNDS = 3.0
MAX_ROUNDS_ESTIMATE = 50.0


class _Stage:
    __slots__ = ("kind", "steps", "n", "n0", "growth", "finished", "work")

    def __init__(self, kind):
        self.kind = kind
        self.steps = 0
        self.n = None
        self.n0 = None
        self.growth = []
        self.finished = False
        self.work = 0.0


class Tracker:
    """Follows the stages a run computes; calls callback(fraction, phase, message)."""

    def __init__(self, spec, stages, todo, callback, n_particles=None, min_interval=0.5):
        self.callback = callback
        eq = spec.protocol.equilibrium
        self.level = float(min(CHECKS_PER_LEVEL * eq.check_interval_steps, eq.max_steps))
        self.breakable = spec.material.breakage is not None
        self.wet_kind = spec.protocol.wetting.kind
        self.n_est = float(n_particles or spec.specimen.count or 1000)
        self.stages = {i: _Stage(stages[i][0]) for i in todo}
        self.labels = {i: stages[i][2] for i in todo}
        self.fraction = 0.0
        self.min_interval = min_interval
        self._last_emit = 0.0
        self._work = 0.0
        self._t0 = time.perf_counter()

    # -- estimates
    def _mean_steps(self, kind):
        done = [s.steps for s in self.stages.values() if s.finished and s.kind == kind]
        return sum(done) / len(done) if done else None

    def _rounds_left(self, st):
        g = st.growth
        if len(g) >= 2 and 0 < g[-1] < g[-2]:
            q = g[-1] / g[-2]
            return min(max(math.log(max(g[-1], 1.0)) / -math.log(q), 0.5),
                       MAX_ROUNDS_ESTIMATE)
        return float(max(len(g), 1)) if g else 0.0

    def _breaks(self, st):
        if st.kind == "wet":
            return self.wet_kind == "breakage"
        return self.breakable and st.kind in ("compress", "reference")

    def _estimate(self, st):
        """Estimated (total steps, particles at the end) of a stage."""
        mean = self._mean_steps(st.kind)
        base = mean if mean is not None else (
            PRIORS[st.kind] * (self._mean_steps("compress") or self.level))
        n = st.n if st.n is not None else self.n_est
        if not self._breaks(st) or mean is not None:
            return base, n
        # a breakage stage: a settle per round, the rounds from the particle growth
        rounds_done = len(st.growth)
        left = self._rounds_left(st) if st.growth else (
            PRIOR_ROUNDS if st.kind == "wet" else 0.0)
        per_round = base if not rounds_done else max(st.steps / (rounds_done + 1), 1.0)
        g = st.growth[-1] if st.growth else 0.0
        n_end = n + g * left
        return per_round * (rounds_done + 1 + left), n_end

    def remaining(self):
        rest = 0.0
        for st in self.stages.values():
            if st.finished:
                continue
            steps, n_end = self._estimate(st)
            left = max(steps - st.steps, 0.05 * steps)
            n = st.n if st.n is not None else self.n_est
            rest += left * 0.5 * (n + n_end)
        return rest

    def rate(self):
        dt = time.perf_counter() - self._t0
        return self._work / dt if dt > 0 and self._work > 0 else None

    def eta_seconds(self):
        rate = self.rate()
        return None if rate is None else self.remaining() / rate

    # -- updates
    def update(self, index, steps, n, phase=None, message="", force=False):
        """Stage `index` has taken `steps` steps so far and has n disks now."""
        st = self.stages.get(index)
        if st is None:
            return
        if st.n0 is None:
            st.n0 = n
        if st.n is not None and n > st.n:
            st.growth.append(n - st.n)
        d = max(steps - st.steps, 0)
        if d:
            w = d * float(n if st.n is None else st.n)
            st.work += w
            self._work += w
            rest = self.remaining()
            self.fraction += (1.0 - self.fraction) * w / (w + rest) if rest > 0 else 0.0
            self.fraction = min(self.fraction, 0.999)
        st.steps = max(st.steps, steps)
        st.n = n
        if n and st.kind == "generate":
            self.n_est = float(n)
        self.emit(phase or self.labels[index], message, force)

    def update_from_stage(self, index, steps, n, phase, message, force):
        """The StageContext callback: message None means the stage has finished."""
        if message is None:
            self.finish(index, steps, n)
        else:
            self.update(index, steps, n, phase, message, force)

    def skip(self, index):
        """Stage `index` came from elsewhere (another job put it in the stage cache)."""
        self.stages.pop(index, None)

    def finish(self, index, steps, n):
        self.update(index, steps, n, force=False)
        st = self.stages.get(index)
        if st is not None:
            st.finished = True

    def emit(self, phase, message, force=False):
        now = time.perf_counter()
        if self.callback is None or (not force and now - self._last_emit < self.min_interval):
            return
        self._last_emit = now
        eta = self.eta_seconds()
        if eta is not None and message:
            message = f"{message} · about {eta:.0f} s left"
        self.callback(self.fraction, phase, message)

    def done(self, message):
        self.fraction = 1.0
        if self.callback is not None:
            self.callback(1.0, "done", message)
