"""What the service checks of an uploaded checkpoint before it keeps it: it passes the
HDF5 gate and carries the uploading job's id and spec hash (engine/io/state_io.py
`checkpoint_identity`, written by engine/protocol/stage_runner.py), so that no worker can
hand one job's (or one spec's) state to another."""

from fastapi import HTTPException


def check_checkpoint(path, job_id, spec_hash):
    """422 naming the field unless the checkpoint at `path` is job `job_id`'s, of the
    spec `spec_hash`."""
    from engine.io.h5gate import UnsafeHDF5
    from engine.io.state_io import CheckpointError, checkpoint_identity

    def refuse(field, msg):
        raise HTTPException(422, [{"loc": ["body", "checkpoint", *field],
                                   "type": "value_error", "msg": msg}])

    try:
        tree = checkpoint_identity(path)
    except (UnsafeHDF5, CheckpointError) as exc:
        refuse([], f"not a checkpoint the service accepts: {exc}")
    if tree.get("job") != job_id:
        refuse(["job"], f"the checkpoint is job {tree.get('job')!r}'s, not {job_id}'s")
    if tree.get("spec_hash") != spec_hash:
        refuse(["spec_hash"], f"the checkpoint is of spec {tree.get('spec_hash')!r}, not "
                              f"of job {job_id}'s spec {spec_hash}")
