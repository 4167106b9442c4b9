"""What the client adds for scripting (service.client.Client inherits it): waiting for a
job or sweep, a job's results file as an `engine.io.results.Results`, a sweep's tidy rows
as a DataFrame with numeric columns (NaN where a value is missing), and as an
xarray.Dataset when xarray is installed. pandas, xarray and the engine are imported on
first use."""

import tempfile
import time
from pathlib import Path

TERMINAL_JOB = ("succeeded", "failed", "cancelled")
TERMINAL_SWEEP = ("succeeded", "failed", "cancelled")
NOT_NUMERIC = ("job_id", "state", "kind", "converged")


def tidy_frame(rows, varied=()):
    """A DataFrame of tidy rows (columns in their order) whose metric columns are float
    (None → NaN, never an object column of None); the varied paths, job_id, state, kind
    and converged keep their values as given."""
    import numpy as np
    import pandas as pd

    cols = list(dict.fromkeys(c for r in rows for c in r))
    df = pd.DataFrame(rows, columns=cols)
    for c in cols:
        if c in NOT_NUMERIC or c in varied:
            continue
        values = df[c].tolist()
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
               for v in values):
            df[c] = np.array([np.nan if v is None else v for v in values], dtype=float)
    return df


class ScriptingMixin:
    """Client methods for notebooks and scripts (see docs/scripting.md)."""

    def wait(self, id_, timeout=None, poll=1.0):
        """Wait until a job (j…) or sweep (s…) has finished; return it (the answer of
        GET /v1/jobs/{id} or /v1/sweeps/{id}). TimeoutError after `timeout` s (None:
        no limit); the state is not judged (a failed job is returned, not raised)."""
        from . import kind_of

        sweep = kind_of(id_) == "sweep"
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            got = self.sweep(id_) if sweep else self.job(id_)
            if got["state"] in (TERMINAL_SWEEP if sweep else TERMINAL_JOB):
                return got
            if deadline is not None and time.monotonic() >= deadline:
                raise TimeoutError(f"{id_} is still {got['state']} after {timeout:g} s")
            time.sleep(poll if deadline is None else
                       max(min(poll, deadline - time.monotonic()), 0.01))

    def load(self, job_id, path=None):
        """A finished job's results file as an engine.io.results.Results (DataFrames:
        .summary_frame(), .compression(), .particles(0.4, "after"), …). The HDF5 file is
        downloaded to `path` (kept) or to a temporary file (removed once read), and
        checked by engine.io.h5gate before it is opened."""
        from engine.io import h5gate
        from engine.io.results import load

        with tempfile.TemporaryDirectory() as tmp:
            out = Path(path) if path is not None else Path(tmp) / f"{job_id}.h5"
            self.download(job_id, out)
            h5gate.check(out)
            return load(out)

    def sweep_results(self, sweep_id, aggregate=None):
        """The tidy rows of a sweep as a pandas DataFrame: the columns as the route's
        (job_id, state, the varied paths, sigma_v_mpa, the metrics, converged,
        n_warnings, kind), every metric a float column with NaN where the value is
        missing (e.g. fractal_B of a lubrication run). With aggregate (a varied path)
        folded over it: n_jobs and m_mean, m_std, m_n, m_ci95_low, m_ci95_high."""
        varied = self.sweep(sweep_id)["varied"]
        return tidy_frame(self.sweep_rows(sweep_id, aggregate), varied)

    def sweep_dataset(self, sweep_id):
        """The tidy rows of a sweep as an xarray.Dataset: one variable per metric, the
        dimensions the varied paths (dots as in the rows) × sigma_v_mpa; NaN where no job
        gives a value. Needs xarray (pip install xarray): ImportError without it; a
        ValueError when two jobs share one cell (a path varied by an override)."""
        import xarray as xr

        df = self.sweep_results(sweep_id)
        varied = [p for p in self.sweep(sweep_id)["varied"] if p in df.columns]
        df = df[df["sigma_v_mpa"].notna()]
        dims = [*varied, "sigma_v_mpa"]
        metrics = [c for c in df.columns if c not in (*dims, *NOT_NUMERIC)
                   and df[c].dtype.kind == "f"]
        if df.duplicated(dims).any():
            raise ValueError(f"two jobs share a cell of {', '.join(dims)}; give the varied "
                             f"paths on a grid (not by overrides) for a Dataset")
        table = df.set_index(dims)[metrics]
        return xr.Dataset.from_dataframe(table)


def read_file(path):
    """A TOML (by its suffix) or JSON file as a dict."""
    import json
    import tomllib

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a table (an object) at its top level")
    return data
