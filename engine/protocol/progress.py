"""Honest progress: the share of the estimated work done, in particle-steps, and the ETA.

Work is particle-steps (steps × disks). The fraction reported is done / (done + left),
`left` the estimate of the work still to come, so it tracks the work, never the stages
counted; it never decreases (when the estimate grows — a breakage round finds more to
break than expected — it holds until the work catches up) and reaches 1.0 only when the
run ends (before, at most 0.999, reached only when less than 0.1 % is estimated to be
left). It is honest as far as the estimate is, hence the care below.

Estimates, best first: a stage running now from its own settles (steps per settle, the
particle count); a stage to come from the finished stages of its kind in this run (their
particle-steps; a wetting stage's scaled with the stress by the power law through the
finished ones, linearly from one); else a prior, in units of a ramp level (the mean of
the finished ones, else 200 equilibrium checks): specimen 8 levels, wetting 1.2,
reference level 0.7. A breakage stage settles once per round: after a round the next
settle is estimated from this stage's settles after a breakage (prior 5 levels), the
rounds to come from the growth of the particle count, decaying geometrically (ratio q
from the rounds so far, prior 0.6; rounds left ≈ ln(g/7)/ln(1/q), g the last growth,
7 the new disks of one break), and their particle counts from that growth. A wetting
stage by breakage not yet started expects 5 rounds, the first adding 2 disks per disk.
The priors were measured on the shipped breakage examples; the estimates replace them
as soon as the run has its own numbers. Stages served from a stage cache are not work of
this run.

The ETA is the work left over the rate measured over the last minute (particle-steps per
wall second, compilation not counted); the message ends with it as ETA_FORMAT, which
split_eta reads back (the service rebases it to the time it answers).
"""

import math
import re
import time

PRIORS = {"generate": 8.0, "compress": 1.0, "wet": 1.2, "reference_start": 0.0,
          "reference": 0.7}
CHECKS_PER_LEVEL = 200
POST_BREAK_SETTLE_LEVELS = 5.0
PRIOR_WET_BREAKS = 5.0
PRIOR_FIRST_GROWTH = 2.0       # new disks per disk at a wetting's first breakage round
PRIOR_DECAY = 0.6
MAX_DECAY = 0.7
NEW_PER_BREAK = 7              # one disk becomes 8
MAX_BREAKS_ESTIMATE = 50.0
RATE_WINDOW_S = 60.0
ETA_FORMAT = " · about {:.0f} s left"
_ETA_RE = re.compile(r" · about (\d+) s left$")


def split_eta(message):
    """(the message without its ETA, the ETA in seconds or None)."""
    if not message:
        return message, None
    m = _ETA_RE.search(message)
    if m is None:
        return message, None
    return message[:m.start()], float(m.group(1))


class _Stage:
    __slots__ = ("kind", "sigma", "steps", "n", "work", "finished", "growth", "settles",
                 "break_at")

    def __init__(self, kind, sigma):
        self.kind = kind
        self.sigma = sigma
        self.steps = 0
        self.n = None
        self.work = 0.0
        self.finished = False
        self.growth = []          # new disks at each breakage round
        self.settles = []         # steps of each finished settle (before each round)
        self.break_at = 0         # the stage's steps at its last breakage round


class Tracker:
    """Follows the stages a run computes; calls callback(fraction, phase, message)."""

    def __init__(self, spec, stages, todo, callback, n_particles=None, min_interval=0.5):
        self.callback = callback
        eq = spec.protocol.equilibrium
        self.check = float(eq.check_interval_steps)
        self.max_settle = float(eq.max_steps)
        self.level = float(min(CHECKS_PER_LEVEL * eq.check_interval_steps, eq.max_steps))
        self.breakable = spec.material.breakage is not None
        self.wet_breaks = spec.protocol.wetting.kind == "breakage"
        self.n_est = float(n_particles or spec.specimen.count or 1000)
        self.stages = {i: _Stage(stages[i][0], stages[i][1]) for i in todo}
        self.labels = {i: stages[i][2] for i in todo}
        self.fraction = 0.0
        self.min_interval = min_interval
        self._last_emit = 0.0
        self._work = 0.0
        self._samples = []        # (time, work done) for the rate
        self._memos = {}

    # -- estimates
    def _breaks(self, st):
        if st.kind == "wet":
            return self.wet_breaks
        return self.breakable and st.kind in ("compress", "reference")

    def _memo(self, key, make):
        """One value per estimate (remaining() clears them): the plan may have 2,000
        ramp levels, so no per-stage scan of all the stages."""
        if key not in self._memos:
            self._memos[key] = make()
        return self._memos[key]

    def _finished(self, kind):
        return self._memo(("finished", kind), lambda: [
            s for s in self.stages.values() if s.finished and s.kind == kind])

    def _level_steps(self):
        def make():
            done = self._finished("compress")
            return sum(s.steps for s in done) / len(done) if done else self.level
        return self._memo("level", make)

    def _n_now(self):
        """The particle count a dry stage to come starts from: the latest dry one's."""
        def make():
            ns = [s.n for s in self.stages.values()
                  if s.kind in ("generate", "compress") and s.n]
            return float(ns[-1]) if ns else self.n_est
        return self._memo("n_now", make)

    def _post_break_settle(self, st):
        mine = st.settles[1:][-2:]          # the settles shorten as the breakage ends
        if mine:
            return sum(mine) / len(mine)
        other = self._memo(("post", st.kind), lambda: [
            x for s in self.stages.values() if s.kind == st.kind for x in s.settles[1:]])
        if other:
            return sum(other) / len(other)
        return min(POST_BREAK_SETTLE_LEVELS * self._level_steps(), self.max_settle)

    def _decay(self, g):
        if len(g) >= 2 and sum(g[:-1]) > 0:
            return min(max(sum(g[1:]) / sum(g[:-1]), 0.2), MAX_DECAY)
        return PRIOR_DECAY

    def _future_rounds(self, n, g_last, q, breaks):
        """Work of `breaks` more rounds (a settle each) from n disks, growth decaying."""
        work, whole = 0.0, int(math.floor(breaks))
        for i in range(1, whole + 2):
            share = 1.0 if i <= whole else breaks - whole
            if share <= 0:
                break
            n += g_last * q ** i
            work += share * n
        return work

    def _breaks_left(self, g_last, q):
        if g_last <= NEW_PER_BREAK or q >= 1.0:
            return 0.0
        return min(math.log(g_last / NEW_PER_BREAK) / -math.log(q), MAX_BREAKS_ESTIMATE)

    def _prior_work(self, st):
        """Work of a stage not started."""
        n = self.n_est if st.kind == "reference_start" else (
            self._n_now() if st.kind in ("compress", "wet") else self.n_est)
        same = self._finished(st.kind)
        if same:
            works = [s.work for s in same if s.work > 0]
            if not works:
                return 0.0
            if st.kind == "wet" and st.sigma:
                return self._scaled_by_stress(same, st.sigma)
            if st.kind == "compress":     # per disk-step, at the count it starts from
                per = sum(s.work / max(s.n or 1, 1) for s in same) / len(same)
                return per * n
            return sum(works) / len(works)
        level = self._level_steps()
        base = PRIORS[st.kind] * level * n
        if st.kind == "wet" and self.wet_breaks:
            g = PRIOR_FIRST_GROWTH * n
            settle = self._post_break_settle(st)
            base += settle * self._future_rounds(n, g / PRIOR_DECAY, PRIOR_DECAY,
                                                 PRIOR_WET_BREAKS)
        return base

    def _scaled_by_stress(self, same, sigma):
        pts = [(s.sigma, s.work) for s in same if s.sigma and s.work > 0]
        if not pts:
            return 0.0
        if len(pts) == 1:
            p = 1.0
        else:
            xs = [math.log(x) for x, _ in pts]
            ys = [math.log(y) for _, y in pts]
            mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
            sxx = sum((x - mx) ** 2 for x in xs)
            p = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else 1.0
            p = min(max(p, 0.0), 3.0)
        near = min(pts, key=lambda t: abs(math.log(t[0] / sigma)))
        return near[1] * (sigma / near[0]) ** p

    def _settle_expected(self, st):
        """Steps the settle running now in stage st is expected to take in all."""
        if st.kind == "generate":
            return PRIORS["generate"] * self._level_steps()
        if self._breaks(st) and st.growth:
            return self._post_break_settle(st)
        same = self._finished(st.kind)
        if same:
            first = [s.settles[0] for s in same if s.settles]
            if first:
                return sum(first) / len(first)
        return PRIORS[st.kind] * self._level_steps()

    def _running_work(self, st):
        """Work left of a stage that has started."""
        n = float(st.n or self.n_est)
        taken = st.steps - st.break_at
        expect = self._settle_expected(st)
        left = expect - taken if taken < expect else 0.5 * taken   # overdue: as long again
        left = min(max(left, self.check), max(self.max_settle - taken, self.check))
        work = left * n
        if not self._breaks(st):
            return work
        if st.growth:
            q = self._decay(st.growth)
            g = float(st.growth[-1])
            breaks = min(self._breaks_left(g, q), len(st.growth) + 2.0)
        elif st.kind == "wet":
            q = PRIOR_DECAY
            g = PRIOR_FIRST_GROWTH * n / q
            breaks = PRIOR_WET_BREAKS
        else:
            return work
        return work + self._post_break_settle(st) * self._future_rounds(n, g, q, breaks)

    def remaining(self):
        self._memos = {}
        rest = 0.0
        for st in self.stages.values():
            if st.finished:
                continue
            if st.n is not None:
                rest += self._running_work(st)
            else:   # the same for every stage of a kind to come (a wetting's: its stress)
                rest += self._memo(("prior", st.kind, st.sigma if st.kind == "wet" else None),
                                   lambda: self._prior_work(st))
        return rest

    def rate(self):
        s = self._samples
        if len(s) < 2 or s[-1][0] <= s[0][0] or s[-1][1] <= s[0][1]:
            return None
        return (s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0])

    def eta_seconds(self):
        rate = self.rate()
        return None if rate is None else self.remaining() / rate

    # -- updates
    def update(self, index, steps, n, phase=None, message="", force=False):
        """Stage `index` has taken `steps` steps so far and has n disks now."""
        st = self.stages.get(index)
        if st is None:
            return
        if not n:             # not yet a scene (compiling, loading)
            self.emit(phase or self.labels[index], message, force)
            return
        d = max(steps - st.steps, 0)
        if d:
            w = d * float(n if st.n is None else st.n)
            st.work += w
            self._work += w
            now = time.perf_counter()
            self._samples.append((now, self._work))
            while len(self._samples) > 2 and now - self._samples[1][0] > RATE_WINDOW_S:
                self._samples.pop(0)
        st.steps = max(st.steps, steps)
        if st.n is not None and n > st.n:
            st.growth.append(n - st.n)
            st.settles.append(st.steps - st.break_at)
            st.break_at = st.steps
        st.n = n
        if st.kind == "generate":
            self.n_est = float(n)
        self.emit(phase or self.labels[index], message, force)

    def _refraction(self):
        rest = self.remaining()
        total = self._work + rest
        raw = self._work / total if total > 0 else 0.0
        self.fraction = min(max(self.fraction, raw), 0.999)
        return rest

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
        st = self.stages.get(index)
        if st is None:
            return
        self.update(index, steps, n, force=False)
        st.settles.append(st.steps - st.break_at)
        st.finished = True

    def emit(self, phase, message, force=False):
        now = time.perf_counter()
        if self.callback is None or (not force and now - self._last_emit < self.min_interval):
            return
        self._last_emit = now
        rest, rate = self._refraction(), self.rate()
        eta = None if rate is None else rest / rate
        if eta is not None and message:
            message = message + ETA_FORMAT.format(eta)
        self.callback(self.fraction, phase, message)

    def done(self, message):
        self.fraction = 1.0
        if self.callback is not None:
            self.callback(1.0, "done", message)
