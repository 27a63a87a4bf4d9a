"""The files of a run directory (``runs/<name>/``, layout in :mod:`rspt_jax.runs.checkpoint`):
their names, the error that says which one is missing or damaged and what to do, and the
atomic write every writer of the folder uses (a reader sees the old file or the new one)."""

from __future__ import annotations

import os

CKPT_DIR = "checkpoints"
CONFIG_FILE = "config.json"
POLICY_DIR = "policy"
PARAMS_FILE = "params.msgpack"
META_FILE = "meta.json"
POLICY_PARTS = ("tracker", "target", "predictor")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not fit the config; the message says what to do."""


def one_line(e: BaseException, limit: int = 300) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())[:limit]


def atomic_write(path: str, data: bytes) -> None:
    """Writes ``data`` to ``path`` through a unique temporary file in the same folder (flushed
    and fsynced, then renamed), so a reader sees the old file or the new one, never a part."""
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", prefix=os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
