"""The metrics log of a training run (``metrics.csv`` and TensorBoard events), exact across crashes.

A resumed run continues from its latest checkpoint, so every row that a crashed or killed
invocation wrote after that checkpoint describes updates that are trained again. On resume
:class:`RunLog` therefore drops the ``metrics.csv`` rows after the restored update (an atomic
rewrite) and opens the TensorBoard writer with ``purge_step`` = restored update + 1, which tells
TensorBoard to discard the earlier files' events from that step on. :meth:`RunLog.flush` makes
both files durable; ``train.py`` calls it before every checkpoint, so each checkpoint's rows are on
disk before the checkpoint is.

TensorBoard's side: tensorboardX hands events to a writer thread through a queue, and its
``flush()`` flushes the file without waiting for that queue, so events still queued at a
``kill -9`` would be lost. :meth:`RunLog.flush` therefore closes each writer (``close()`` stops
the thread after it has written every queued event) and the next :meth:`RunLog.write` opens a new
events file: one file per flushed stretch of the run, named with the process id and a number
counted in the process (tensorboardX names files by the second and opens them for writing, so
two in one second, say a run and its resume in one process, would otherwise collide).
TensorBoard reads every events file of a folder.
"""

from __future__ import annotations

import csv
import io
import itertools
import os

from rspt_jax.runs.runfiles import atomic_write as _atomic_write

METRICS_FILE = "metrics.csv"
_FILE_NUMBERS = itertools.count()  # events files opened in this process (their names' suffix)


def read_rows(run_dir: str) -> list[dict]:
    """The rows of ``run_dir/metrics.csv`` (strings, as csv.DictReader gives them); [] if none."""
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def truncate_rows(run_dir: str, upto: int) -> int:
    """Keeps the ``metrics.csv`` rows of updates ``<= upto`` (and those whose update cannot be read:
    a torn last line is dropped). Rewrites the file atomically; returns the number of rows dropped."""
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        return 0
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames or []
        rows = list(reader)
    keep = [r for r in rows if _update_of(r) is not None and _update_of(r) <= upto
            and None not in r.values()]  # None: a torn row (fewer fields than the header)
    if len(keep) == len(rows):
        return 0
    out = io.StringIO(newline="")
    w = csv.DictWriter(out, fieldnames=fields)
    w.writeheader()
    w.writerows(keep)
    _atomic_write(path, out.getvalue().encode())
    return len(rows) - len(keep)


def _update_of(row: dict) -> int | None:
    try:
        return int(row.get("update"))
    except (TypeError, ValueError):
        return None


class RunLog:
    """``metrics.csv`` plus TensorBoard events of one run directory (process 0 only).

    Args:
      run_dir: the run directory.
      start: the update the run starts from (0 fresh, the restored update on resume): rows and
        TensorBoard events of later updates from an earlier invocation are dropped.
      event_dirs: one TensorBoard folder per row of an update (several seeds: one per seed, in
        the order of :meth:`write`'s rows); default the run directory alone.
    """

    def __init__(self, run_dir: str, start: int, event_dirs: list[str] | None = None):
        self.run_dir = run_dir
        truncate_rows(run_dir, start)
        self.event_dirs = list(event_dirs or [run_dir])
        purge = start + 1 if start > 0 else None  # in the first events file of each folder only
        self.writers = [self._open(d, purge) for d in self.event_dirs]
        path = os.path.join(run_dir, METRICS_FILE)
        self._file = open(path, "a", newline="")
        self._fields = None
        if self._file.tell() > 0:
            with open(path, newline="") as f:
                self._fields = next(csv.reader(f), None)
        self._csv = None
        self.last_update = start  # the newest update that has its row

    def write(self, update: int, rows: dict | list[dict]) -> None:
        """Appends the row(s) of ``update`` (keys: column names; ``update``, ``seed`` and
        ``wall_time`` are not sent to TensorBoard; row i's scalars go to event folder i)."""
        rows = [rows] if isinstance(rows, dict) else rows
        if self.writers is None:  # flushed: a new events file per folder
            self.writers = [self._open(d) for d in self.event_dirs]
        for writer, row in zip(self.writers, rows, strict=True):
            for k, v in row.items():
                if k not in ("update", "seed", "wall_time"):
                    writer.add_scalar(k, v, update)
        if self._csv is None:
            new = self._fields is None
            self._csv = csv.DictWriter(self._file, fieldnames=self._fields or list(rows[0]), extrasaction="ignore")
            if new:
                self._csv.writeheader()
        self._csv.writerows(rows)
        self._file.flush()
        self.last_update = update

    @staticmethod
    def _open(folder: str, purge_step: int | None = None):
        from tensorboardX import SummaryWriter

        return SummaryWriter(folder, purge_step=purge_step, filename_suffix=f".{os.getpid()}.{next(_FILE_NUMBERS)}")

    def flush(self) -> None:
        """Makes every row written so far durable: the csv fsynced, every TensorBoard event
        written to its file (the writers closed; see the module docstring)."""
        self._file.flush()
        os.fsync(self._file.fileno())
        for w in self.writers or ():
            w.close()
        self.writers = None

    def close(self) -> None:
        self.flush()
        self._file.close()
