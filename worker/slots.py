"""What the supervisor keeps of each job it runs (a `Slot`: the lease, the files, the child
process and its pipe, the last progress, the transfer in flight, the outcome still to
send), and the signature by which it tells a new checkpoint from one already uploaded.

Shared by two threads: the supervisor's loop writes it, the heartbeat thread
(worker/heartbeats.py) reads the lease and the progress, sends and removes the child's
notes under `lock`, and sets `lost` when the service refuses the lease.
"""

import multiprocessing
import os
import threading
import time
from dataclasses import dataclass, field


@dataclass
class Slot:
    job_id: str
    token: str
    out_path: str
    ckpt_path: str
    attempts: int
    spec_json: str
    checkpoint: dict | None = None  # the service's checkpoint, still to download
    process: multiprocessing.Process | None = None
    pipe: object = None
    progress: float = 0.0
    phase: str | None = None
    message: str | None = None
    outcome: tuple | None = None
    last_beat: float = field(default_factory=time.monotonic)
    sent: tuple | None = None     # (mtime_ns, size, inode) of the last checkpoint uploaded
    sent_at: float = 0.0          # monotonic time of the child's start or that upload
    ending: str | None = None     # why the supervisor is ending the child
    events: list = field(default_factory=list)  # the child's notes not yet sent
    final: tuple | None = None    # (what, fn()): the call once the child is gone
    width: int = 1                # slots it uses: 1 + its parallel branches
    stage_cache: object = None    # worker/stages.py, None for force jobs
    held: bool = True             # heartbeat it: the service has not taken its outcome yet
    lost: bool = False            # the service refused its lease (set by the heartbeats)
    lock: object = field(default_factory=threading.Lock)   # over `events` being sent
    caller: object = None         # worker/calls.py: the backoff of its transfers
    transfer: object = None       # (what, Future) of the transfer in flight
    kill_at: float | None = None  # SIGKILL the child if it is still alive then


def file_signature(path):
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_mtime_ns, st.st_size, st.st_ino
