"""wetdem's workers: processes that claim jobs from the service over HTTP and run the
engine on them.

May import only `engine`, `service.client` (its `worker` module speaks /v1/worker/)
and `service.settings` (README "Layout"): the queue, models and database stay behind the service's
/v1/worker/ routes (tests/test_worker_protocol.py and tests/test_layout.py check it).
supervisor.py claims and tends the jobs; heartbeats.py renews their leases on a thread of
its own, transfers.py carries their files on others, calls.py retries calls with backoff;
slots.py is what it keeps per job, outcomes.py what it tells the service when a job's
child is gone; child.py runs engine.run in a job's process; stages.py is the stage cache over HTTP; verify.py recomputes stored
stages for the service's verification.
"""
