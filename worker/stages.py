"""The stage cache as a job's engine run sees it: the service's store plus stage leases,
over HTTP.

`HttpStageStore` is what the worker passes to `engine.run(stage_cache=...)`: the
StageStore interface (`get`, `put`) over `GET`/`PUT /v1/worker/stages/{key}` (the
service's DirStageStore in `<data_dir>/stages/`, capped at `stage_cache_bytes`), and
`lease(keys)` over `POST /v1/worker/jobs/{id}/stage-leases` (queue.lease_stages, valid
while the job's lease is): it takes the stages no other running job computes now and
names the holders of the others, so that jobs starting together compute a shared prefix
once; a run that needs a stage another job holds does not wait in its slot: it stops
(engine.protocol.stopping.StageWait) and the supervisor gives the job back to wait,
queued, for that stage (service/queue/stage_waits.py). Every call carries the job's lease
token. A call the service does not answer is a
miss (get: None; put: dropped; lease: nothing held), so the run computes the stage
itself. Picklable: it goes to the job's child process. `branch_width` says how many
slots a claimed job may use.
"""

from service.client.worker import LeaseLost, ServiceDown, WorkerClient


class HttpStageStore:
    gives_back = True   # a stage another job computes: stop, wait queued (StageWait)

    def __init__(self, url, token, job_id, lease_token):
        self.url, self.token = url, token
        self.job_id, self.lease_token = job_id, lease_token
        self._client = None

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_client"}

    def __setstate__(self, state):
        self.__dict__.update(state, _client=None)

    @property
    def client(self):
        if self._client is None:
            self._client = WorkerClient(self.url, self.token, f"job {self.job_id}")
        return self._client

    def get(self, key):
        try:
            return self.client.get_stage(key, self.job_id, self.lease_token)
        except (LeaseLost, ServiceDown):
            return None

    def put(self, key, data):
        try:
            self.client.put_stage(key, data, self.job_id, self.lease_token)
        except (LeaseLost, ServiceDown):
            pass

    def lease(self, keys):
        try:
            held = self.client.lease_stages(self.job_id, self.lease_token, list(keys))
        except (LeaseLost, ServiceDown):
            return {}
        return {key: f"job {job}" for key, job in held.items()}


def branch_width(job, free):
    """Slots for a claimed job: one, plus up to `free` more for its parallel branches (at
    most one per wetting stress and the reference curve) when no other job waits."""
    if free <= 0 or job.get("waiting", True):
        return 1
    from engine.io.spec import load_spec

    p = load_spec(job["spec_json"]).protocol
    return 1 + min(free, len(p.wet_at_mpa) + int(p.reference_curve))
