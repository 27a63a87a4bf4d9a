"""RunLog: what ``flush`` returns from is on disk, and a resume drops what comes after its update.

The TensorBoard files are read back with tests/runs/test_checkpoint.py's record reader (the
event file format, not tensorboardX's own reader).
"""

import os
import sys
import time

import pytest

from rspt_jax.runs import runlog

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_checkpoint import _events

TAGS = ("a", "b", "c")


def _rows(update):
    return {"update": update, "wall_time": 0.0, **{t: float(update) for t in TAGS}}


@pytest.fixture
def slow_writer_thread(monkeypatch):
    """tensorboardX's writer thread takes 5 ms per event: events queued when ``flush`` returns
    stay unwritten for a while (a kill -9 then loses them)."""
    from tensorboardX import event_file_writer

    write = event_file_writer.EventsWriter.write_event

    def slow(self, event):
        time.sleep(0.005)
        return write(self, event)

    monkeypatch.setattr(event_file_writer.EventsWriter, "write_event", slow)


def test_flush_leaves_every_event_on_disk(tmp_path, slow_writer_thread):
    log = runlog.RunLog(str(tmp_path), 0)
    for u in range(1, 21):
        log.write(u, _rows(u))
    log.flush()  # as train.py before a checkpoint; no close, as if killed right after
    scalars, purges = _events(str(tmp_path))
    assert sorted(scalars) == sorted((u, t) for u in range(1, 21) for t in TAGS)
    assert purges == []
    assert [int(r["update"]) for r in runlog.read_rows(str(tmp_path))] == list(range(1, 21))
    for u in range(21, 26):  # writing goes on after a flush, into a new events file
        log.write(u, _rows(u))
    log.close()
    scalars, _ = _events(str(tmp_path))
    assert sorted(scalars) == sorted((u, t) for u in range(1, 26) for t in TAGS)
    assert sum(n.startswith("events.out.tfevents") for n in os.listdir(tmp_path)) == 2


def test_resume_drops_rows_after_its_update_and_purges_events(tmp_path):
    log = runlog.RunLog(str(tmp_path), 0)
    for u in range(1, 8):
        log.write(u, _rows(u))
    log.close()
    log = runlog.RunLog(str(tmp_path), 5)  # resumed from the checkpoint of update 5
    assert [int(r["update"]) for r in runlog.read_rows(str(tmp_path))] == [1, 2, 3, 4, 5]
    log.write(6, _rows(6))
    log.flush()
    log.write(7, _rows(7))
    log.close()
    scalars, purges = _events(str(tmp_path))
    assert purges == [6]  # once, in the resumed run's first file: TensorBoard drops steps >= 6 before it
    assert sorted(u for u, t in scalars if t == "a") == [1, 2, 3, 4, 5, 6, 6, 7, 7]
    assert [int(r["update"]) for r in runlog.read_rows(str(tmp_path))] == [1, 2, 3, 4, 5, 6, 7]


def test_several_seeds_write_one_folder_each(tmp_path):
    dirs = [str(tmp_path / "seed0"), str(tmp_path / "seed1")]
    log = runlog.RunLog(str(tmp_path), 0, dirs)
    log.write(1, [{**_rows(1), "seed": 0}, {**_rows(1), "seed": 1, "a": 9.0}])
    log.flush()
    for d in dirs:
        assert sorted(_events(d)[0]) == [(1, t) for t in TAGS]
    assert [r["seed"] for r in runlog.read_rows(str(tmp_path))] == ["0", "1"]
    log.close()
