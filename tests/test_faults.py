"""Faults survived: unreadable checkpoints, database outages, disk errors, cancel then
retry, the wall-time limit and niced children — on the engine and with real components
(uvicorn, worker processes, a SQLite file)."""

import json
import os

import pytest

import engine
from engine.protocol import Interrupted
from service_harness import medium_spec, tiny_spec


def interrupted_checkpoint(spec, path, tmp_path):
    """A real checkpoint of `spec`: the run stopped once its first checkpoint is saved."""

    def stop(fraction, phase, message):
        if os.path.exists(path):
            raise Interrupted("stop")

    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "stopped.h5", progress=stop, checkpoint=path)
    assert os.path.getsize(path) > 1000


def corrupt(path, how, spec, tmp_path):
    if how == "garbage":
        path.write_bytes(os.urandom(5000))
    elif how == "empty":
        path.write_bytes(b"")
    else:  # truncated: a real checkpoint cut in half
        interrupted_checkpoint(spec, str(path), tmp_path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    return path.read_bytes()


def without_timing(summary):
    return {k: v for k, v in json.loads(json.dumps(summary)).items() if k != "timing"}


@pytest.mark.parametrize("how", ["garbage", "empty", "truncated"])
def test_an_unreadable_checkpoint_is_set_aside_and_the_run_starts_over(tmp_path, how):
    spec = medium_spec(seed=4, checkpoint_every_s=0.2)
    ckpt = tmp_path / "run.ckpt"
    damaged = corrupt(ckpt, how, spec, tmp_path)
    events, phases = [], []
    summary = engine.run(spec, tmp_path / "out.h5", checkpoint=str(ckpt),
                         on_event=lambda *e: events.append(e),
                         progress=lambda f, p, m: phases.append((p, m)))
    # Then the file is kept aside, the event names it, and the run equals a fresh one
    aside = tmp_path / "run.ckpt.corrupt"
    assert aside.read_bytes() == damaged and not ckpt.exists()
    assert [e[0] for e in events] == ["checkpoint_corrupt"]
    assert events[0][1]["moved_to"] == str(aside) and events[0][1]["path"] == str(ckpt)
    assert phases[0][0] == "checkpoint" and "starting from the beginning" in phases[0][1]
    direct = engine.run(spec, tmp_path / "direct.h5")
    assert without_timing(summary) == without_timing(direct)


def test_a_checkpoint_of_another_spec_is_still_refused(tmp_path):
    ckpt = tmp_path / "run.ckpt"
    interrupted_checkpoint(medium_spec(seed=4), str(ckpt), tmp_path)
    with pytest.raises(ValueError, match="another spec"):
        engine.run(medium_spec(seed=5), tmp_path / "out.h5", checkpoint=str(ckpt))
    assert ckpt.exists() and not (tmp_path / "run.ckpt.corrupt").exists()
