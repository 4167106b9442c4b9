"""Summaries and results reads (issue 17, items 7 and 3): a malformed summary at finish
is a 422 naming the field (unknown keys and missing ones are fine, older and newer
workers); a malformed summary already in the database (written around the service)
makes no results, sweep or page route answer 500; the results routes read only the
datasets they serve; the results cache is bounded in bytes; WETDEM_MAX_DATASET_BYTES
follows the work budget. On SQLite and PostgreSQL, through a real service."""

import json

import h5py
import numpy as np
import pytest
import sqlalchemy as sa

import engine
from engine.io import h5gate
from engine.viz import plots
from service import queue
from service.reads import BytesLRU
from service.settings import Settings
from service.contract.summary_check import stored
from service.sweeps.result_rows import result_rows
from service_harness import tiny_spec
from untrusted_helpers import claimed_job, client, finish, start_service, stored_files, tampered


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    out = tmp_path_factory.mktemp("honest") / "honest.h5"
    summary = engine.run(tiny_spec(8), out)
    return out, summary


@pytest.fixture(scope="module")
def svc(tmp_path_factory, module_database_url):
    s = start_service(tmp_path_factory.mktemp("summaries"), module_database_url)
    s.database_url = module_database_url
    yield s
    s.stop()


def _entry(**kw):
    return json.dumps({"wetting": [{"sigma_v_mpa": 0.4, **kw}]}).encode()


REFUSED = [
    (b'{"wetting": "x"}', "summary.wetting: Input should be a valid list"),
    (_entry(delta_e="big"), "summary.wetting.0.delta_e: Input should be a valid number"),
    (b'{"wetting": [{"delta_e": -0.01}]}', "summary.wetting.0.sigma_v_mpa: Field required"),
    (_entry(n_particles_after=3.5), "summary.wetting.0.n_particles_after"),
    (_entry(n_particles_after=True), "summary.wetting.0.n_particles_after"),
    (_entry(converged="yes"), "summary.wetting.0.converged: Input should be a valid boolean"),
    (_entry(fractal_after={"points": "x"}), "summary.wetting.0.fractal_after.points"),
    (b'{"compression": {"e": [0.5, "x"]}}', "summary.compression.e.1"),
    (b'{"warnings": [1]}', "summary.warnings.0: Input should be a valid string"),
    (b'{"timing": {"steps": "many"}}', "summary.timing.steps"),
    (b'{"quasi_static": {"stages": {"compression": 1}}}', "summary.quasi_static.stages"),
    (b'{"later_key": NaN}', "summary.later_key: must be a finite number"),
    (b'{"wetting": [{"sigma_v_mpa": 1e400}]}', "summary.wetting.0.sigma_v_mpa: must be a "
                                               "finite number"),
    (b'[1]', "summary: not a JSON object"),
    (b'{"a": ', "summary: not valid JSON"),
]


@pytest.mark.parametrize("summary, message", REFUSED, ids=[m for _, m in REFUSED])
def test_malformed_summary_is_refused_at_finish(svc, honest, summary, message):
    jid, lease = claimed_job(svc)
    before = stored_files(svc)
    r = finish(svc, jid, lease, summary, honest[0])
    assert r.status_code == 422, r.text
    assert any(message in d["msg"] for d in r.json()["detail"]), r.json()
    assert r.json()["detail"][0]["loc"][:2] == ["body", "summary"]
    assert stored_files(svc) == before
    assert svc.get(f"/v1/jobs/{jid}").json()["state"] == "running"


def test_older_and_newer_workers_summaries_are_taken(svc, honest):
    s = json.loads(json.dumps(honest[1]))
    w = s["wetting"][0]
    del w["k0_eq10_abs_after"], s["quasi_static"]          # an older worker sends less
    w["e_before"] = None                                      # NaN is written as null
    s["a_later_key"] = {"anything": [1, "two", None]}         # a newer one sends more
    w["a_later_metric"] = "text"
    jid, lease = claimed_job(svc)
    r = finish(svc, jid, lease, json.dumps(s).encode(), honest[0])
    assert r.status_code == 200, r.text
    assert svc.get(f"/v1/jobs/{jid}/results").json() == s


def _db(svc):
    url = svc.database_url or f"sqlite:///{svc.data_dir / 'wetdem.db'}"
    return sa.create_engine(url)


MALFORMED = [
    '{"wetting": "x"}',
    '{"wetting": [1, "s", {"sigma_v_mpa": "x"}, {"sigma_v_mpa": 0.1, "delta_e": "q", '
    '"converged": "no", "fractal_after": 5, "fabric_fit_after": [], "kind": 3}], '
    '"warnings": {"a": 1}, "compression": {"e": "x", "sigma_v_mpa": [1, "a"]}, '
    '"quasi_static": {"stages": [1]}, "timing": 7}',
    '[1, 2]', '"just a string"', 'not json at all {', '{}', 'null',
    '{"wetting": [{"sigma_v_mpa": NaN, "delta_e": Infinity}], "extra": 1e999}',
    '{"compression": {"sigma_v_mpa": [0.1, 0.2], "e": [0.5]}, "wetting": null, '
    '"warnings": 3}',
    '{"wetting": {"0.400MPa": {"sigma_v_mpa": 0.4}}}',
    '{"wetting": ' + "[" * 5000 + "]" * 5000 + "}",
]


def test_no_route_answers_500_for_any_stored_summary(svc, honest):
    r = svc.post("/v1/sweeps", {"name": "odd", "base": tiny_spec(77), "force": True,
                                "grid": {"specimen.seed": [771, 772]}})
    sweep = r.json()
    a, b = sweep["job_ids"]
    for _ in range(2):
        job = client(svc).claim()["job"]
        assert finish(svc, job["id"], job["lease_token"], json.dumps(honest[1]).encode(),
                      honest[0]).status_code == 200
    sid = sweep["id"]
    job_routes = [f"/v1/jobs/{a}", f"/v1/jobs/{a}/results"] + [
        f"/v1/jobs/{a}/results/{k}" for k in ("void-ratio", "stress-path", "k0", "wetting",
                                               "gsd", "fractal", "fabric")] + [
        f"/v1/jobs/{a}/plots", f"/v1/jobs/{a}/plots/compression.png", f"/jobs/{a}"]
    agg = "aggregate=specimen.seed"
    sweep_routes = [f"/v1/sweeps/{sid}/{t}{q}" for t in ("summary", "results")
                    for q in ("", "?format=csv", f"?{agg}", f"?{agg}&format=csv")] + [
        f"/v1/sweeps/{sid}", f"/sweeps/{sid}", f"/sweeps/{sid}?{agg}", f"/v1/jobs?sweep={sid}"]
    engine_ = _db(svc)
    for k, text in enumerate(MALFORMED):
        with engine_.begin() as conn:   # and a new results mark: no cached tidy read
            conn.execute(sa.text("UPDATE jobs SET summary_json = :s, finished_at = "
                                 "finished_at + :d WHERE id = :id"),
                         {"s": text, "d": 0.001 * (k + 1), "id": a})
            # and its rows of the results table, as a finish or migration 0012 writes them
            queue.store_results(conn, a, result_rows(text))
        names = svc.get(f"/v1/sweeps/{sid}/plots")
        assert names.status_code == 200, (text[:60], names.text[:300])
        figures = [f"/v1/sweeps/{sid}/plots/{n}.png" for n in names.json()["plots"]]
        for route in job_routes + sweep_routes + figures:
            got = svc.get(route)
            assert got.status_code < 500, (text[:60], route, got.text[:300])
        rows = svc.get(f"/v1/sweeps/{sid}/results").json()
        assert [r["sigma_v_mpa"] for r in rows if r["job_id"] == b] == [0.1]   # intact
        mine = [r for r in rows if r["job_id"] == a]
        if text == MALFORMED[1]:
            # the one usable entry is kept, its malformed values null
            assert len(mine) == 1 and mine[0]["sigma_v_mpa"] == 0.1
            assert mine[0]["delta_e"] is None and mine[0]["converged"] is None
            wide = svc.get(f"/v1/sweeps/{sid}/summary").json()["rows"]
            row = [r for r in wide if r["job_id"] == a][0]
            assert row["delta_e@0.1MPa"] is None and "e_before@0.1MPa" in row
        else:
            assert [r["sigma_v_mpa"] for r in mine] == [None]      # no usable entry
        if text == MALFORMED[0]:
            vr = svc.get(f"/v1/jobs/{a}/results/void-ratio").json()
            assert vr == {"compression": {"sigma_v_mpa": None, "e": None}, "wetting": []}
    engine_.dispose()


def _unreadable_contacts(f):
    # every state's contact forces replaced by data no reader can decode (an unknown
    # filter): the gate passes the file, a route that reads them fails
    for label in f["states"]:
        g = f["states"][label]["contacts"]
        n = g["fn"].shape[0]
        del g["fn"]
        d = g.create_dataset("fn", shape=(max(n, 1),), dtype="f8", chunks=(max(n, 1),),
                             compression=32123, allow_unknown_filter=True)
        d.id.write_direct_chunk((0,), b"not a chunk")


def test_results_routes_read_only_the_datasets_they_serve(svc, honest, tmp_path):
    path = tampered(honest[0], tmp_path / "no-forces.h5", _unreadable_contacts)
    jid, lease = claimed_job(svc)
    assert finish(svc, jid, lease, json.dumps(honest[1]).encode(), path).status_code == 200
    res = engine.io.results.load(honest[0])
    gsd = svc.get(f"/v1/jobs/{jid}/results/gsd")
    assert gsd.status_code == 200
    for label, an in res.analysis.items():
        np.testing.assert_array_equal(gsd.json()[label]["count"], an["gsd"]["count"])
    for route in ("fabric", "fractal", "wetting"):
        assert svc.get(f"/v1/jobs/{jid}/results/{route}").status_code == 200, route
    names = svc.get(f"/v1/jobs/{jid}/plots").json()["plots"]
    assert names == plots.plot_names(res)    # from the file's index alone
    assert svc.get(f"/v1/jobs/{jid}/plots/specimen_initial.png").status_code == 200
    r = svc.get(f"/v1/jobs/{jid}/plots/forcechains_initial.png")    # reads the forces
    assert r.status_code == 409 and "cannot be read" in r.json()["detail"]


def test_the_results_cache_is_bounded_in_bytes():
    cache = BytesLRU(1000)
    for k in range(3):
        cache.put(k, np.zeros(50), 400)
    assert cache.get(0) is None and cache.get(1) is not None and cache.total == 800
    cache.put(3, np.zeros(50), 400)      # 1 was used last: 2 goes
    assert cache.get(2) is None and cache.get(1) is not None and cache.total == 800
    cache.put(4, np.zeros(500), 4000)    # larger than the whole cache: not kept
    assert cache.get(4) is None and cache.total == 800


def test_max_dataset_bytes_follows_the_work_budget(monkeypatch):
    monkeypatch.delenv("WETDEM_MAX_DATASET_BYTES", raising=False)
    monkeypatch.delenv("WETDEM_MAX_PARTICLES", raising=False)
    assert Settings().max_dataset_bytes == h5gate.DEFAULT_MAX_DATASET_BYTES
    monkeypatch.setenv("WETDEM_MAX_PARTICLES", "400000")
    assert Settings().max_dataset_bytes == 2 * h5gate.DEFAULT_MAX_DATASET_BYTES
    monkeypatch.setenv("WETDEM_MAX_DATASET_BYTES", "12345")
    assert Settings().max_dataset_bytes == 12345


def test_stored_summaries_read_as_well_typed_values():
    assert stored('{"wetting": "x"}') == {"wetting": None}
    assert stored("[1]") == {} and stored("{") == {} and stored(None) == {}
    s = stored('{"wetting": [1, {"sigma_v_mpa": 0.2, "steps": 2.0, "delta_e": "x"}], '
               '"warnings": [1, "w"], "timing": {"wall_seconds": NaN}, "new": {"k": 1}}')
    assert s == {"wetting": [{"sigma_v_mpa": 0.2, "steps": 2.0, "delta_e": None}],
                 "warnings": ["w"], "timing": {"wall_seconds": None}, "new": {"k": 1}}


def test_concurrent_reads_of_one_file_through_the_gate(svc, honest, tmp_path):
    # the gate's walk and its confined reads of one file in parallel requests: HDF5
    # refuses a dataset open with other prefixes while another handle has it open
    from concurrent.futures import ThreadPoolExecutor

    import httpx

    def get(route):
        with httpx.Client(base_url=svc.url, timeout=120) as c:
            return route, c.get(route).status_code

    names = plots.plot_names(engine.io.results.load(honest[0]))
    for k in range(3):     # each a file never read: every request opens it
        path = tampered(honest[0], tmp_path / f"{k}.h5", lambda f: f.attrs.create("n", k))
        jid, lease = claimed_job(svc)
        assert finish(svc, jid, lease, json.dumps(honest[1]).encode(),
                      path).status_code == 200
        routes = [f"/v1/jobs/{jid}/plots/{n}.png" for n in names] + [
            f"/v1/jobs/{jid}/results/{r}" for r in ("gsd", "fabric", "fractal", "wetting")]
        with ThreadPoolExecutor(16) as pool:
            got = list(pool.map(get, routes))
        assert [g for g in got if g[1] != 200] == []
