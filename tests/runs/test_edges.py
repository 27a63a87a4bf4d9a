"""The edges of train.py / eval.py: files others can read, exit codes by convention, one line per fault.

Each test stands for one finding of a probe with bad inputs and faults (nothing was lost, but a user
read a traceback, or got files nobody else could read). Cheap: no test here compiles a program; the
ones that train use tests/runs/test_integrity.py's run.
"""

import os
import stat

import pytest

from rspt_jax.runs import cli, runfiles
from rspt_jax.runs.cli import small_config
from rspt_jax.runs.config_codec import save_config


@pytest.fixture
def umask():
    """Sets the process's umask for one test (restored after)."""
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


# ----------------------------------------------------------------------------- finding 3: file modes
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077], ids=oct)
def test_written_files_get_the_mode_open_gives(tmp_path, umask, mask):
    """Every writer of a run folder goes through atomic_write: its files get 0666 & ~umask, as a plain
    open() gives (they kept the temporary file's 0600: unreadable to others under umask 022)."""
    umask(mask)
    runfiles.atomic_write(str(tmp_path / "plain"), b"x")
    save_config(str(tmp_path), small_config())
    cli.save_run_options(str(tmp_path), cli.RunArgs())
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "a").write_bytes(b"a")
    runfiles.write_digest(str(tmp_path / "ckpt"))
    with open(tmp_path / "reference", "w"):
        pass
    want = _mode(tmp_path / "reference")
    assert want == 0o666 & ~mask
    for p in ("plain", runfiles.CONFIG_FILE, runfiles.RUN_OPTIONS_FILE, f"ckpt/{runfiles.DIGEST_FILE}"):
        assert _mode(tmp_path / p) == want, (p, oct(_mode(tmp_path / p)), oct(want))
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]


# ----------------------------------------------------------------------------- finding 7: exit codes
TINY = ["--small", "--no-progress"]  # nothing is built with it here: any config that passes the checks


def _nothing_built(monkeypatch, mod, during_init):
    """train.py with no program built or compiled: ``during_init()`` runs where the initial state is
    made (a signal sent from the test lands there), then the runner is a stand-in at update 0."""
    import types

    import numpy as np

    def initial_state(*a, **k):
        during_init()
        return types.SimpleNamespace(update=np.zeros(()), env_steps=np.zeros(()))

    monkeypatch.setattr(mod, "_programs", lambda cfg, shards: (("stub", shards), (None, None, None)))
    monkeypatch.setattr(mod, "initial_state", initial_state)
    monkeypatch.setattr(mod, "jit_on_devices", lambda update, runner, *a, **k: (runner, None))


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_an_interrupt_exits_128_plus_the_signal(tmp_path, capsys, monkeypatch, sig, code):
    """SIGTERM exits 143 (the convention, 128 + 15; it exited 130, Ctrl-C's), SIGINT 130."""
    import signal

    from rspt_jax.runs import train_cli

    _nothing_built(monkeypatch, train_cli, lambda: os.kill(os.getpid(), getattr(signal, sig)))
    assert train_cli.main(TINY + ["--runs-dir", str(tmp_path), "--name", "x"]) == code
    assert "interrupted before the first update" in capsys.readouterr().err


def test_an_unknown_experiment_row_exits_2(tmp_path, capsys):
    """``experiments cell --row nosuch`` exits 2 with one line, as every other bad input (it exited 1)."""
    from rspt_jax.evaluate import experiments

    with pytest.raises(SystemExit) as e:
        experiments.main(["cell", "--out", str(tmp_path), "--row", "nosuch", "--family", "garage"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and err[0].startswith("experiments: error: unknown row 'nosuch'"), err
