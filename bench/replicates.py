"""The paper from replicates, through the service: run, collect, and judge (bench/paper.py).

`run_campaign` starts `wetdem up` (2 workers) on a temporary data directory, submits the
sweep files, waits, and reads every job's summary (GET /v1/jobs/{id}/results) and fabric
(GET /v1/jobs/{id}/results/fabric). `report` prints the README's tables — mean ± 95 %
CI half-width over the seeds, t-distribution with n − 1 degrees of freedom
(scipy.stats.t) — and a verdict for each claim of the paper.
"""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
STRESSES = (0.4, 0.8, 1.2)

# what the paper states in its text (paper.txt, sections 2 and 3); its figures are not
# digitised. State f = after wetting at 1.2 MPa.
PAPER = {"lub_f": {"a_kn": 4.5, "b_kn": 9.0, "c_kn": 0.96, "b_over_a": 2.0,
                   "k0_eq10": 0.67, "k0_after": 0.60},
         "brk_n_after": {0.8: 1500, 1.2: 2500}, "brk_B": 1.36, "brk_B_range": (1.2, 1.4)}


# ---------------------------------------------------------------- statistics


def ci(values):
    """(mean, 95 % CI half-width, n) of the finite values; half-width by Student's t."""
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    n = x.size
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(x[0]), float("nan"), 1
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return float(x.mean()), half, n


def fmt_ci(values, digits=3):
    m, h, n = ci(values)
    if n == 0:
        return "—"
    if not math.isfinite(h):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {h:.{digits}f}"


def direction_verdict(values, sign, what):
    """Claim: the mean of `values` has the sign `sign` (+1/−1)."""
    m, h, n = ci(values)
    k = sum(1 for v in values if v is not None and v * sign > 0)
    if n < 2 or not math.isfinite(h):
        return "seed-dependent", f"{what}: too few seeds"
    lo, hi = m - h, m + h
    if (lo > 0 and sign > 0) or (hi < 0 and sign < 0):
        v = "reproduced"
    elif (hi < 0 and sign > 0) or (lo > 0 and sign < 0):
        v = "not reproduced"
    else:
        v = "seed-dependent"
    return v, f"{what} = {m:+.4g} ± {h:.2g} ({k} of {n} seeds {'>' if sign > 0 else '<'} 0)"


def value_verdict(values, paper, what, rel=None):
    """Claim: the quantity equals the paper's value (within `rel` if the paper says ≈)."""
    m, h, n = ci(values)
    if n < 2 or not math.isfinite(h):
        return "seed-dependent", f"{what}: too few seeds"
    lo, hi = m - h, m + h
    if rel is not None:
        lo_p, hi_p = paper * (1 - rel), paper * (1 + rel)
        ok = hi >= lo_p and lo <= hi_p
    else:
        ok = lo <= paper <= hi
    v = "reproduced" if ok else "not reproduced"
    if ok and h > 0.25 * abs(paper):  # the CI holds the paper's value but says little
        v = "seed-dependent"
    return v, f"{what} = {m:.4g} ± {h:.2g} against the paper's {paper:g}"


# ---------------------------------------------------------------- the service


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """`wetdem up` on a data directory, as a subprocess; stopped with SIGTERM."""

    def __init__(self, data_dir, workers=2):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(Path(data_dir) / "service.log", "ab")
        exe = Path(sys.executable).parent / "wetdem"
        cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]
        env = dict(os.environ, WETDEM_DATA_DIR=str(data_dir))
        self.proc = subprocess.Popen(
            cmd + ["up", "--host", "127.0.0.1", "--port", str(self.port), "--workers",
                   str(workers), "--data-dir", str(data_dir)],
            cwd=ROOT, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.client = httpx.Client(base_url=self.url, timeout=60.0)
        for _ in range(600):
            if self.proc.poll() is not None:
                raise RuntimeError(f"wetdem up exited ({self.proc.returncode}); see "
                                   f"{data_dir}/service.log")
            try:
                if self.client.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise RuntimeError("the service did not start")

    def get(self, path, **kw):
        r = self.client.get(path, **kw)
        r.raise_for_status()
        return r.json()

    def submit(self, sweep_file):
        body = tomllib.loads(Path(sweep_file).read_text())
        body.setdefault("name", Path(sweep_file).stem)
        r = self.client.post("/v1/sweeps", json=body)
        if r.status_code >= 400:
            raise RuntimeError(f"{sweep_file}: {r.status_code} {r.text}")
        return r.json()

    def wait(self, sweep_ids, every=60.0):
        t0 = time.perf_counter()
        last = -every
        while True:
            sweeps = [self.get(f"/v1/sweeps/{s}") for s in sweep_ids]
            left = sum(s["counts"].get("queued", 0) + s["counts"].get("running", 0)
                       for s in sweeps)
            now = time.perf_counter() - t0
            if now - last >= every or left == 0:
                last = now
                done = sum(s["counts"].get("succeeded", 0) for s in sweeps)
                print(f"[{now:7.0f} s] {done} succeeded, {left} queued or running",
                      file=sys.stderr, flush=True)
            if left == 0:
                return
            time.sleep(2.0)

    def jobs(self, sweep_id):
        out = []
        for j in self.get("/v1/jobs", params={"sweep": sweep_id, "limit": 10000}):
            detail = self.get(f"/v1/jobs/{j['id']}")
            rec = {"id": j["id"], "state": j["state"], "params": j["params"],
                   "spec_hash": j["spec_hash"], "spec": detail["spec"],
                   "reused_from": j["reused_from"], "seconds": _duration(detail),
                   "error": j["error"]}
            if j["state"] == "succeeded":
                rec["summary"] = self.get(f"/v1/jobs/{j['id']}/results")
                rec["fabric"] = self.get(f"/v1/jobs/{j['id']}/results/fabric")
                rec["fractal"] = self.get(f"/v1/jobs/{j['id']}/results/fractal")
                if detail["spec"]["protocol"]["wetting"]["kind"] == "breakage":
                    rec["threshold"] = self._threshold(j["id"], detail["spec"])
            out.append(rec)
        return out

    def _threshold(self, job_id, spec):
        """Per wetting stress, from the dry state before wetting (the results file,
        GET /v1/jobs/{id}/hdf5): how many grains meet eqs. 2-4 at the wet strength, and
        the wet strength Tr below which none would."""
        from engine.io.results import load

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "r.h5"
            with self.client.stream("GET", f"/v1/jobs/{job_id}/hdf5") as resp:
                resp.raise_for_status()
                with open(path, "wb") as f:
                    for chunk in resp.iter_bytes():
                        f.write(chunk)
            res = load(path)
        brk = spec["material"]["breakage"]
        tr_wet = spec["protocol"]["wetting"]["ref_strength_mpa"]
        out = {}
        for label, st in res.states.items():
            if label.endswith("_before"):
                out[label.removesuffix("_before")] = breakage_margin(
                    st, brk["a"], brk["b"], brk["ref_radius_mm"], brk["min_radius_mm"],
                    tr_wet)
        return out

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.client.close()
        self.log.close()


def _duration(job):
    from datetime import datetime

    try:
        a = datetime.fromisoformat(job["started_at"])
        b = datetime.fromisoformat(job["finished_at"])
        return (b - a).total_seconds()
    except (TypeError, ValueError, KeyError):
        return None


def breakage_margin(state, a, b, ref_radius_mm, min_radius_mm, tr_mpa):
    """Eqs. (2)-(4) on a stored state (docs/model.md section 3): the number of disks that
    meet the criterion at the strength tr_mpa, and the largest Tr [MPa] that still
    breaks one, T·(R/Rr)^b maximised over the disks with Nc >= 2 and R >= the minimum."""
    c, w = state["contacts"], state["wall_contacts"]
    n = len(state["r"])
    p = np.concatenate([c["i"], c["j"], w["p"]]).astype(np.int64)
    fn = np.concatenate([c["fn"], c["fn"], w["fn"]])
    p, fn = p[fn > 0], fn[fn > 0]
    nc = np.bincount(p, minlength=n)
    f1 = np.zeros(n)
    np.maximum.at(f1, p, fn)
    r = np.asarray(state["r"], float)
    t = np.where(nc >= 2, (2.0 / np.maximum(nc, 1)) ** a, 0.0) * f1 / (np.pi * 1.0 * r)
    ok = (nc >= 2) & (r >= min_radius_mm * 1e-3 * (1 - 1e-6))
    need = t * (r / (ref_radius_mm * 1e-3)) ** b / 1e6  # Tr [MPa] at which T = T_cr
    return {"n_meeting": int(np.sum(ok & (need >= tr_mpa))),
            "tr_max_breaking_mpa": float(need[ok].max()) if ok.any() else 0.0,
            "n_grains": int(n)}


def fractal_variants(points):
    """B of eq. (11) fitted four ways to the (D [mm], N(d >= D)) points of the summary's
    fit: as implemented (one point per distinct size >= 0.5 mm), the strict N(d > D),
    ten log-spaced diameters from 0.5 mm to the largest, and a 1 mm cutoff."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) < 2:
        return {}
    d, nge = pts[:, 0], pts[:, 1]

    def slope(x, y):
        keep = y > 0
        if keep.sum() < 2:
            return float("nan")
        return float(-np.polyfit(np.log10(x[keep]), np.log10(y[keep]), 1)[0])

    strict = np.r_[nge[1:], 0.0]  # N(d > D_k) = N(d >= D_{k+1})
    grid = np.logspace(np.log10(0.5), np.log10(d.max()), 10)
    k = np.searchsorted(d, grid * (1 - 1e-9))
    ngrid = np.where(k < d.size, nge[np.minimum(k, d.size - 1)], 0.0)
    big = d >= 1.0 * (1 - 1e-6)
    return {"B_as_implemented": slope(d, nge), "B_strict": slope(d, strict),
            "B_log_grid": slope(grid, ngrid), "B_cutoff_1mm": slope(d[big], nge[big])}


def run_campaign(files, workers=2, data_dir=None, keep=False):
    """Submit the sweep files one after the other (so that a later sweep reuses the
    stored results of an earlier one), wait for each; returns {file: [job records]}."""
    tmp = None
    if data_dir is None:
        tmp = tempfile.mkdtemp(prefix="wetdem-paper-")
        data_dir = tmp
    Path(data_dir).mkdir(parents=True, exist_ok=True)
    svc = Service(data_dir, workers)
    out = {}
    try:
        for f in files:
            sweep = svc.submit(f)
            print(f"submitted {Path(f).name}: sweep {sweep['id']}, {sweep['n_jobs']} jobs",
                  file=sys.stderr, flush=True)
            svc.wait([sweep["id"]])
            out[str(f)] = svc.jobs(sweep["id"])
    finally:
        svc.stop()
        if tmp is not None and not keep:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return out


# ---------------------------------------------------------------- per-seed quantities


def _fabric_measures(fab):
    """Fraction of contacts within [45°, 135°] and the distance from an isotropic fabric
    (½ Σ |p_k − 1/N_bins|, 0 = isotropic)."""
    th = np.asarray(fab["theta_deg"], float)
    cnt = np.asarray(fab["count"], float)
    tot = cnt.sum()
    if tot <= 0:
        return float("nan"), float("nan")
    p = cnt / tot
    vert = float(p[(th > 45.0) & (th < 135.0)].sum())
    return vert, float(0.5 * np.abs(p - 1.0 / p.size).sum())


def _at(curve, sigma, key):
    """The value of `key` on a compression curve at the level nearest sigma [MPa]."""
    if not curve:
        return None
    sv = np.asarray(curve["sigma_v_mpa"], float)
    k = int(np.argmin(np.abs(sv - sigma)))
    return curve[key][k] if abs(sv[k] - sigma) <= 0.02 * sigma else None


def per_seed(job):
    """{σ: {quantity: value}} of one succeeded job."""
    s = job["summary"]
    out = {}
    for w in s["wetting"]:
        sig = round(w["sigma_v_mpa"], 6)
        fa, fb = w["fabric_fit_after"], w["fabric_fit_before"]
        label = f"{w['sigma_v_mpa']:.3f}MPa"
        q = {k: w.get(k) for k in (
            "delta_e", "e_before", "e_after", "k0_before", "k0_after", "sigma_h_before_mpa",
            "sigma_h_after_mpa", "n_particles_before", "n_particles_after",
            "n_breakage_events", "breakage_rounds", "vertical_strain",
            "solid_area_lost_fraction", "k0_eq10_after", "k0_eq10_abs_after",
            "k0_eq10_before", "k0_eq10_abs_before", "mean_fn_before_kn", "mean_fn_after_kn",
            "mean_abs_ft_before_kn", "mean_abs_ft_after_kn")}
        q.update(a_after=fa["a_kn"], b_after=fa["b_kn"], c_after=fa["c_kn"],
                 c_abs_after=fa.get("c_abs_kn"), a_before=fb["a_kn"], b_before=fb["b_kn"],
                 c_before=fb["c_kn"], c_abs_before=fb.get("c_abs_kn"),
                 B=(w["fractal_after"] or {}).get("B"),
                 fractal_r2=(w["fractal_after"] or {}).get("r2"), converged=w["converged"])
        q["b_over_a_after"] = fa["b_kn"] / fa["a_kn"] if fa["a_kn"] else None
        q["dk0"] = w["k0_after"] - w["k0_before"]
        q["dsigma_h_mpa"] = w["sigma_h_after_mpa"] - w["sigma_h_before_mpa"]
        q["dfn_kn"] = w["mean_fn_after_kn"] - w["mean_fn_before_kn"]
        q["dft_kn"] = w["mean_abs_ft_after_kn"] - w["mean_abs_ft_before_kn"]
        q["ft_ratio"] = w["mean_abs_ft_after_kn"] / w["mean_abs_ft_before_kn"]
        q["fn_ratio"] = w["mean_fn_after_kn"] / w["mean_fn_before_kn"]
        ref = s.get("reference_compression")
        if ref:
            e_ref, k_ref = _at(ref, w["sigma_v_mpa"], "e"), _at(ref, w["sigma_v_mpa"], "k0")
            q["e_after_minus_ref"] = None if e_ref is None else w["e_after"] - e_ref
            q["k0_after_minus_ref"] = None if k_ref is None else w["k0_after"] - k_ref
            q["k0_ref"] = k_ref
        fab = job.get("fabric", {})
        if f"{label}_before" in fab and f"{label}_after" in fab:
            vb, ab = _fabric_measures(fab[f"{label}_before"])
            va, aa = _fabric_measures(fab[f"{label}_after"])
            q.update(vert_before=vb, vert_after=va, dvert=va - vb, aniso_before=ab,
                     aniso_after=aa, daniso=aa - ab)
        frac = job.get("fractal", {}).get(f"{label}_after")
        if frac:
            q.update(fractal_variants(frac["points"]))
        thr = job.get("threshold", {}).get(label)
        if thr:
            q["n_meeting_first"] = thr["n_meeting"]
            q["tr_max_breaking_mpa"] = thr["tr_max_breaking_mpa"]
        stage = s["quasi_static"]["stages"].get(f"wetting_{label}", {})
        q["max_inertial_number"] = stage.get("max_inertial_number")
        q["loading_breakage_events"] = sum(s["compression"]["breakage_events"])
        q["events_per_grain"] = w["n_breakage_events"] / w["n_particles_before"]
        q["n_ratio"] = w["n_particles_after"] / w["n_particles_before"]
        out[sig] = q
    return out


def group_jobs(jobs):
    """{(experiment, sweep axes but the seed): group} of the succeeded jobs; a group holds
    one spec (of its first seed), {seed: per_seed}, run times and spec hashes."""
    groups = {}
    for j in jobs:
        if j["state"] != "succeeded":
            continue
        kind = j["spec"]["protocol"]["wetting"]["kind"]
        axes = tuple(sorted((k, json.dumps(v)) for k, v in j["params"].items()
                            if k != "specimen.seed"))
        key = (kind, axes)
        groups.setdefault(key, {"spec": j["spec"], "seeds": {}, "seconds": [],
                                "hashes": set(), "params": j["params"]})
        groups[key]["seeds"][j["spec"]["specimen"]["seed"]] = per_seed(j)
        groups[key]["hashes"].add(j["spec_hash"])
        if j["reused_from"] is None and j["seconds"] is not None:
            groups[key]["seconds"].append(j["seconds"])
    return groups


def column(group, sigma, key):
    return [group["seeds"][s].get(sigma, {}).get(key) for s in sorted(group["seeds"])]


def paired(group, s1, s2, key):
    """Per-seed differences key(s2) − key(s1)."""
    out = []
    for seed in sorted(group["seeds"]):
        d = group["seeds"][seed]
        if s1 in d and s2 in d and d[s1].get(key) is not None and d[s2].get(key) is not None:
            out.append(d[s2][key] - d[s1][key])
    return out
