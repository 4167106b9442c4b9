"""The stage cache as a job's engine run sees it: the service's store plus stage leases.

`JobStageStore` is what the worker passes to `engine.run(stage_cache=...)`: the
StageStore interface (`get`, `put`) over the service's stage directory
(`<data_dir>/stages/`, capped at `stage_cache_bytes`), and `lease(keys)`, which takes the
stages no other running job computes now for this job (queue.lease_stages, valid while
the job's lease is) and names the holders of the others, so that jobs starting together
compute a shared prefix once. Once workers reach the service only over HTTP, the same
three methods become calls to `GET`/`PUT /v1/worker/stages/{key}` and a lease route; the
engine and the supervisor do not change. Picklable: it goes to the job's child process.
"""

from engine.stage_cache import DirStageStore


class JobStageStore:
    def __init__(self, stages_dir, max_bytes, database_url, job_id, lease_token):
        self.stages_dir = str(stages_dir)
        self.max_bytes = int(max_bytes)
        self.database_url = database_url
        self.job_id = job_id
        self.lease_token = lease_token
        self._store = None
        self._db = None

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in ("_store", "_db")}

    def __setstate__(self, state):
        self.__dict__.update(state, _store=None, _db=None)

    @property
    def store(self):
        if self._store is None:
            self._store = DirStageStore(self.stages_dir, self.max_bytes)
        return self._store

    def get(self, key):
        return self.store.get(key)

    def put(self, key, data):
        self.store.put(key, data)

    def lease(self, keys):
        from service import queue
        from service.db import Database

        if self._db is None:
            self._db = Database(self.database_url)
        with self._db.write() as conn:
            held = queue.lease_stages(conn, self.job_id, self.lease_token, keys)
        return {key: f"job {job}" for key, job in held.items()}
