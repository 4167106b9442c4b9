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
reference level 0.7. A breakage stage settles once per round. After a round the next
settle is estimated from this stage's settles after a breakage (prior 5 levels), and the
rounds to come as a cascade: the disks a round breaks are Poisson with a mean that decays
geometrically (the mean of the last 3 rounds to start, the ratio q over the stage's last
6 rounds, else from the finished stages of its kind, prior 0.6, at most 0.85); a round
happens only while every check before it broke a disk, so the expected work counts each
round to come with the chance that it happens, at the particle count the rounds before
it add (7 new disks a break). A cascade ends in a tail of rounds that break one to three
disks, each a whole settle at the largest count, for longer than its head's decay says:
at least half as many rounds as the stage has had are expected to come. A running
wetting stage is never expected to end sooner than the finished ones of its kind predict
for its stress (their work scaled as above), since its first rounds say little about the
cascade to come; wetting stages to come are scaled from the running ones until one has
finished. A wetting stage by breakage not yet started expects a first round that breaks 2/7
of its disks. The relaxation after a wetting (equilibrium.relax_steps) is counted too.
The priors were measured on the shipped breakage examples; the estimates replace them
as soon as the run has its own numbers. Stages served from a stage cache are not work of
this run. What follows the last stage (the analysis of the states, the results file)
is not in particle-steps; it takes about 0.1 % of a breakage run's wall time.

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
PRIOR_FIRST_GROWTH = 2.0       # new disks per disk at a wetting's first breakage round
PRIOR_DECAY = 0.6
MIN_DECAY, MAX_DECAY = 0.2, 0.85
NEW_PER_BREAK = 7              # one disk becomes 8
DECAY_WINDOW = 6               # the rounds q is measured over
TAIL_SHARE = 0.5               # at least this share of the rounds so far to come
LEVEL_ROUNDS = 3               # the rounds whose mean breaks start the cascade to come
MAX_ROUNDS_ESTIMATE = 400
RELAXING = "relaxing: "        # how stages.relax_steps' messages start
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
                 "break_at", "relax_at")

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
        self.relax_at = None      # the stage's steps when its relaxation began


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
        self.relax = float(eq.relax_steps)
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

    def _decay(self, st):
        """q, the ratio of the disks broken in a round to those of the round before:
        this stage's over its last rounds past its largest one (the head of a cascade
        may grow for a round or two; its tail decays slower than its head), once it has
        3 such, else the finished stages' of its kind."""
        g = st.growth
        own = g[max(range(len(g)), key=g.__getitem__):][-DECAY_WINDOW:] if g else []
        seqs = [own] if len(own) >= 3 else [
            s.growth for s in self._finished(st.kind) if len(s.growth) >= 2]
        num = sum(sum(x[1:]) for x in seqs)
        den = sum(sum(x[:-1]) for x in seqs)
        if den <= 0:
            return PRIOR_DECAY
        return min(max(num / den, MIN_DECAY), MAX_DECAY)

    @staticmethod
    def _cascade(n, lam, q):
        """Expected disk-settles of the rounds to come from n disks: round i breaks
        Poisson(lam·q^i) disks, happens only if every round before it did (each check
        found a disk to break), and is followed by a settle at the count so far."""
        work, alive = 0.0, 1.0
        for _ in range(MAX_ROUNDS_ESTIMATE):
            lam *= q
            alive *= -math.expm1(-lam)
            if alive < 1e-4:
                break
            n += NEW_PER_BREAK * lam
            work += alive * n
        return work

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
                return self._scaled_by_stress(self._wet_points(), st.sigma)
            if st.kind == "compress":     # per disk-step, at the count it starts from
                per = sum(s.work / max(s.n or 1, 1) for s in same) / len(same)
                return per * n
            return sum(works) / len(works)
        if st.kind == "wet" and st.sigma and self._wet_points():
            return self._scaled_by_stress(self._wet_points(), st.sigma)
        level = self._level_steps()
        base = PRIORS[st.kind] * level * n
        if st.kind == "wet" and self.wet_breaks:
            base += self._post_break_settle(st) * self._first_cascade(n)
        if st.kind == "wet":
            base += self.relax * n
        return base

    def _first_cascade(self, n):
        """Disk-settles of a wetting's rounds before its first: 2/7 of the disks break."""
        first = PRIOR_FIRST_GROWTH * n / NEW_PER_BREAK
        return self._cascade(n, first / PRIOR_DECAY, PRIOR_DECAY)

    def _wet_points(self):
        """(stress, work) of the finished wetting stages, else of the running ones (their
        work so far and estimated to come), for the wetting stages to come."""
        def make():
            done = [(s.sigma, s.work) for s in self._finished("wet")
                    if s.sigma and s.work > 0]
            if done:
                return done
            return [(s.sigma, s.work + self._running_work(s))
                    for s in self.stages.values() if s.kind == "wet" and not s.finished
                    and s.n is not None and s.growth and s.sigma]
        return self._memo("wet_points", make)

    def _scaled_by_stress(self, pts, sigma):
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
        relax_left = 0.0
        if st.kind == "wet" and self.relax:
            if st.relax_at is not None:   # relaxing now: no settle or round to come
                return max(self.relax - (st.steps - st.relax_at), 0.0) * n
            relax_left = self.relax * n
        taken = st.steps - st.break_at
        expect = self._settle_expected(st)
        left = expect - taken if taken < expect else 0.5 * taken   # overdue: as long again
        left = min(max(left, self.check), max(self.max_settle - taken, self.check))
        work = left * n + relax_left
        if not self._breaks(st):
            return work
        if st.growth:
            recent = st.growth[-LEVEL_ROUNDS:]
            lam = sum(recent) / len(recent) / NEW_PER_BREAK
            rounds = max(self._cascade(n, lam, self._decay(st)),
                         TAIL_SHARE * len(st.growth) * n)   # the tail (module docstring)
            work += self._post_break_settle(st) * rounds
        elif st.kind == "wet":
            work += self._post_break_settle(st) * self._first_cascade(n)
        else:
            return work
        if st.kind == "wet" and st.sigma and self._finished("wet"):
            # the finished wettings' work at this stress, until this one has done as much
            scaled = self._scaled_by_stress(self._wet_points(), st.sigma)
            work = max(work, scaled - st.work)
        return work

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
        if st.relax_at is None and message and message.startswith(RELAXING):
            st.relax_at = st.steps - min(self.check, self.relax)   # after its first chunk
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
        end = st.steps if st.relax_at is None else st.relax_at   # a relaxation: no settle
        st.settles.append(end - st.break_at)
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
