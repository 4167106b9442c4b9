"""Property-based fuzzing of the whole API (issue 8): schemathesis generates requests
from the OpenAPI schema of a real running service (uvicorn, SQLite file) — valid and
invalid bodies, query strings, headers and path parameters for every operation — and
every answer must be below 500 and agree with the document — every schemathesis check
(status codes, content types, response headers and schemas, negative data rejected, a
missing required header, an unsupported method, auth ignored, …) but the acceptance of
schema-valid data, which cross-field rules the schema cannot say (kt ≤ kn, the work
budget, the geometry) refuse with a 422 naming the rule; every rejected request (4xx)
must leave every table's row count as it was.

The service has both tokens (issue 17): the user routes are called with the API token,
the /v1/worker/ routes with the worker token, and with the real ids, lease token and
job header of a job the test claimed, so that fuzzed bodies reach past the fence.

Bounded: a few examples per operation and mode, derandomized (the same requests every
run), and a total time cap, so it runs in the default suite in about a minute and a half.
"""

import sqlite3
import time
from itertools import zip_longest

import pytest

from service_harness import Service, scaled, tiny_spec

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import CHECKS, load_all_checks  # noqa: E402
from schemathesis.specs.openapi.checks import positive_data_acceptance  # noqa: E402

load_all_checks()
# every check but positive data acceptance (see the docstring)
ALL_CHECKS = [c for c in CHECKS.get_all() if c is not positive_data_acceptance]

pytestmark = pytest.mark.integration

TIME_CAP_S = scaled(240.0)      # as on a quiet core; longer on a busy machine
EXAMPLES = 12                     # per operation and generation mode
TABLES = ("jobs", "sweeps", "experiments", "job_events", "schedules", "schedule_firings",
          "idempotency_keys", "stage_leases", "stage_entries", "stage_uses",
          "stage_verifications", "spec_texts", "render_locks", "login_sessions")
API_TOKEN = "fuzz-api-token-0123456789abcdef"
WORKER_TOKEN = "fuzz-worker-token-0123456789abcdef"


class TimeUp(Exception):
    pass


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    data = tmp_path_factory.mktemp("fuzz")
    # the scheduler must not fire a fuzzed schedule while row counts are compared
    svc = Service(data, env={"WETDEM_SCHEDULER_SECONDS": "100000",
                             "WETDEM_MAX_SWEEP_JOBS": "50", "WETDEM_API_TOKEN": API_TOKEN,
                             "WETDEM_WORKER_TOKEN": WORKER_TOKEN,
                             # a fuzzed long-poll claim answers well inside a call's timeout
                             "WETDEM_MAX_CLAIM_WAIT_S": "2",
                             # the test's claimed lease outlives the test: its expiry would
                             # requeue the job (a job_events row) during a fuzzed request
                             "WETDEM_LEASE_SECONDS": "3600"}).start()
    svc.client.headers["authorization"] = f"Bearer {API_TOKEN}"
    yield svc
    svc.stop()


def counts(db_path):
    with sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=30) as conn:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in TABLES}


def child_end_confirmed(db_path, case, r, before, after):
    """A worker's fail, finish or release for a job taken from it (cancelled by a fuzzed
    user call) is refused with 409, and still confirms the child gone (the lease is
    cleared, so that a retry can be claimed): its one "ended" event is the protocol."""
    grew = {t: after[t] - before[t] for t in TABLES if after[t] != before[t]}
    if not (r.status_code == 409 and case.path.startswith("/v1/worker/jobs/")
            and grew == {"job_events": 1}):
        return False
    with sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=30) as conn:
        last = conn.execute("SELECT event FROM job_events ORDER BY id DESC LIMIT 1").fetchone()
    return last == ("ended",)


def test_no_request_gets_a_5xx_and_no_rejected_request_stores_a_row(service):
    db_path = service.data_dir / "wetdem.db"
    job = service.post("/v1/jobs", {"spec": tiny_spec(1)}).json()
    sweep = service.post("/v1/sweeps", {"name": "fz", "base": tiny_spec(2)}).json()
    sched = service.post("/v1/schedules", {"name": "fz", "cron": "0 3 * * *",
                                           "sweep": {"name": "fz", "base": tiny_spec(3)}})
    assert sched.status_code == 201
    real = {"job_id": job["id"], "sweep_id": sweep["id"], "schedule_id": sched.json()["id"]}
    from engine import ENGINE_IDENTITY

    worker_auth = {"authorization": f"Bearer {WORKER_TOKEN}"}
    claimed = service.client.post("/v1/worker/claim", headers=worker_auth,
                                  json={"worker": "fuzzer", "engine": ENGINE_IDENTITY})
    assert claimed.status_code == 200, claimed.text
    lease = claimed.json()["job"]
    assert lease is not None and lease["id"] in (job["id"], *sweep["job_ids"])
    real["job_id"] = lease["id"]
    real_worker_headers = {**worker_auth, "x-wetdem-lease": lease["lease_token"],
                           "x-wetdem-job": lease["id"]}

    schema = schemathesis.openapi.from_url(service.url + "/openapi.json",
                                           headers={"authorization": f"Bearer {API_TOKEN}"})
    operations = [r.ok() for r in schema.get_all_operations()]
    assert len(operations) >= 25
    # worker and user operations in turn, so that a slow machine's time cap cuts both
    of_workers = [op for op in operations if op.path.startswith("/v1/worker/")]
    of_users = [op for op in operations if not op.path.startswith("/v1/worker/")]
    operations = [op for pair in zip_longest(of_users, of_workers) for op in pair
                  if op is not None]
    start = time.time()
    failures, seen = [], {"calls": 0, "rejected": 0, "accepted": 0}

    def run(op, strategy, headers):
        @given(strategy)
        @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                  phases=[Phase.explicit, Phase.generate],
                  suppress_health_check=list(HealthCheck))
        def one(case):
            if time.time() - start > TIME_CAP_S:
                raise TimeUp()
            before = counts(db_path)
            r = case.call(timeout=30, headers=headers)
            seen["calls"] += 1
            what = f"{case.method} {case.formatted_path} -> {r.status_code}"
            try:
                case.validate_response(r, checks=ALL_CHECKS, headers=headers)
            except BaseException as exc:      # schemathesis' FailureGroup
                failures.append(f"{what}: {str(exc)[:400]}")
            if r.status_code >= 500:
                failures.append(f"{what}: {r.text[:300]} (body {str(case.body)[:200]})")
            elif r.status_code >= 400:
                seen["rejected"] += 1
                after = counts(db_path)
                if after != before and not child_end_confirmed(db_path, case, r, before,
                                                                      after):
                    failures.append(f"{what} stored rows: {before} -> {after}")
            else:
                seen["accepted"] += 1

        try:
            one()
        except TimeUp:
            return False
        except Unsatisfiable:     # e.g. no invalid request exists for GET /healthz
            pass
        return True

    done, worker_ops = 0, 0
    for op in operations:
        is_worker = op.path.startswith("/v1/worker/")
        worker_ops += is_worker
        auth = worker_auth if is_worker else {"authorization": f"Bearer {API_TOKEN}"}
        params = {k: v for k, v in real.items() if "{" + k + "}" in op.path}
        strategies = [(op.as_strategy(generation_mode=GenerationMode.POSITIVE), auth),
                      (op.as_strategy(generation_mode=GenerationMode.NEGATIVE), auth)]
        if is_worker:     # the real lease: fuzzed bodies reach past the fence
            strategies.append((op.as_strategy(generation_mode=GenerationMode.POSITIVE,
                                              path_parameters=params),
                               real_worker_headers))
        elif params and "{name}" not in op.path:
            strategies.append((op.as_strategy(generation_mode=GenerationMode.POSITIVE,
                                              path_parameters=params), auth))
        if not all(run(op, s, h) for s, h in strategies):
            break
        done += 1
    print(f"fuzzed {done} of {len(operations)} operations in {time.time() - start:.0f} s: "
          f"{seen}")
    assert not failures, "\n".join(failures[:20])
    assert worker_ops >= 10, worker_ops
    assert done >= len(operations) // 2, f"only {done} operations fuzzed in {TIME_CAP_S} s"
    assert seen["rejected"] > 100 and seen["accepted"] > 20, seen
    # the service still serves
    assert service.get("/healthz").json()["status"] in ("ok", "degraded")
