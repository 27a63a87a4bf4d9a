"""Nothing trained on damaged bytes, nothing forgotten on resume, one clear line when a save fails.

Each test stands for one finding of a probe with damaged files and failing disks: a flipped bit or
random bytes in a checkpoint or a policy export (the digests), a truncated checkpoint, run options
forgotten on ``--resume`` (the second ``kill -9``), a save into a full disk or a folder that may not
be written, and folders or binary files given as scene families.

train.py runs on tiny_config() (== tests/runs/test_checkpoint.tiny_config(), the flags
TINY_FLAGS spell it): with the persistent compilation cache every run here loads the update that
test_checkpoint.py / test_train_loop.py compiled, instead of compiling it again.
"""

import errno
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import policy_export as pe
from rspt_jax.runs import runfiles
from rspt_jax.runs.runfiles import CheckpointError

# tiny_config()'s update runs for longer than it compiles here (tests/conftest.py, _optimized_module)
pytestmark = pytest.mark.optimized

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))

TINY_FLAGS = ["--method", "vist", "--no-adversarial", "--env.target-mode", "navigate",
              "--env.camera.height", "16", "--env.camera.width", "16", "--predictor.kind", "kf",
              "--num-envs", "32", "--rollout-steps", "16", "--predictor-batch", "16",
              *[x for a in ("tracker", "target")
                for k, v in (("learning-rate", "1e-3"), ("num-epochs", "4"), ("num-minibatches", "4"))
                for x in (f"--{a}-ppo.{k}", v)]]


def _main():
    from rspt_jax.runs import train_cli

    return train_cli.main


def _saved(run_dir):
    return sorted(int(d) for d in os.listdir(os.path.join(run_dir, "checkpoints")) if d.isdigit())


def _errors(err: str, prog: str = "train.py") -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith(f"{prog}: error:")]


def _biggest_file(folder) -> str:
    files = [os.path.join(r, n) for r, _, ns in os.walk(folder) for n in ns]
    return max(files, key=os.path.getsize)


def _params(run_dir, part="tracker"):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(pe.load_policy(str(run_dir))[1][part])]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    """A train.py run with checkpoints 2 and 4 (and its export of update 4); tests copy it."""
    d = tmp_path_factory.mktemp("integrity")
    assert _main()(TINY_FLAGS + ["--runs-dir", str(d), "--name", "base", "--checkpoint-every", "2",
                                 "--max-updates", "4", "--no-progress"]) == 0
    run_dir = d / "base"
    assert _saved(run_dir) == [2, 4]
    return run_dir


def _copy(base_run, tmp_path, name="run"):
    dst = tmp_path / name
    shutil.copytree(base_run, dst)
    return dst


# ----------------------------------------------------------------------------- finding 1: digests
def test_every_checkpoint_and_export_has_a_digest_written_last(base_run):
    for step in (2, 4):
        d = os.path.join(base_run, "checkpoints", str(step))
        assert runfiles.has_digest(d) and runfiles.digest_problem(d) is None
    assert runfiles.has_digest(base_run / "policy") and runfiles.digest_problem(str(base_run / "policy")) is None


def test_the_run_folder_is_readable_as_open_makes_files(base_run):
    """policy/* (params included), config.json, run_options.json and the digests get 0666 & ~umask
    (they were 0600, the atomic writer's temporary files: unreadable to others under umask 022)."""
    mask = os.umask(0)
    os.umask(mask)
    ours = ["config.json", "run_options.json", "checkpoints/2/digest.json", "checkpoints/4/digest.json",
            *(f"policy/{n}" for n in os.listdir(base_run / "policy"))]
    for rel in ours:
        assert os.stat(base_run / rel).st_mode & 0o777 == 0o666 & ~mask, (rel, oct(os.stat(base_run / rel).st_mode))


def test_bit_flip_in_a_checkpoint_falls_back_to_the_one_that_verifies(base_run, tmp_path, capsys):
    """One flipped bit in checkpoint 4's state: restore names the file and takes update 2; the resume
    sets 4 aside, trains 3 and 4 again and ends with the parameters of the undamaged run."""
    run_dir = _copy(base_run, tmp_path)
    victim = _biggest_file(run_dir / "checkpoints" / "4" / "state")
    data = bytearray(open(victim, "rb").read())
    data[len(data) // 2] ^= 0x10
    open(victim, "wb").write(data)

    _, state = ckpt.restore(str(run_dir))
    err = capsys.readouterr().err
    assert int(state.update) == 2, "restored the damaged checkpoint"
    assert victim in err and "falling back to update 2" in err, err

    assert _main()(["--resume", str(run_dir), "--max-updates", "2"]) == 0
    err = capsys.readouterr().err
    assert err.count(victim) == 1 and "4.damaged" in err, err
    assert _saved(run_dir) == [2, 4] and os.path.isdir(run_dir / "checkpoints" / "4.damaged")
    assert runfiles.digest_problem(str(run_dir / "checkpoints" / "4")) is None
    for a, b in zip(_params(run_dir), _params(base_run)):
        np.testing.assert_array_equal(a, b)


def test_random_bytes_in_every_checkpoint_refuse_with_one_line(base_run, tmp_path, capsys):
    """4 KB of random bytes in both checkpoints: nothing to fall back to, so --resume refuses (rc 2)
    with one line naming the damaged files (it restored and blamed the learning rate, rc 4)."""
    run_dir = _copy(base_run, tmp_path)
    rng = np.random.default_rng(0)
    victims = []
    for step in (2, 4):
        victim = _biggest_file(run_dir / "checkpoints" / str(step) / "state")
        data = bytearray(open(victim, "rb").read())
        data[100:100 + 4096] = rng.bytes(4096)[: max(0, len(data) - 100)]
        open(victim, "wb").write(data)
        victims.append(victim)
    assert _main()(["--resume", str(run_dir)]) == 2
    err = capsys.readouterr().err
    lines = _errors(err)
    assert len(lines) == 1 and "no checkpoint of" in lines[0] and "verifies" in lines[0], err
    assert all(v in lines[0] for v in victims), lines[0]
    assert "Traceback" not in err and "learning-rate" not in err


def test_truncated_checkpoint_falls_back(base_run, tmp_path, capsys):
    run_dir = _copy(base_run, tmp_path)
    victim = _biggest_file(run_dir / "checkpoints" / "4" / "state")
    with open(victim, "r+b") as f:
        f.truncate(1000)
    _, state = ckpt.restore(str(run_dir))
    assert int(state.update) == 2 and victim in capsys.readouterr().err
    with pytest.raises(CheckpointError, match=r"checkpoint .*/4 is damaged .*does not match its digest"):
        ckpt.restore(str(run_dir), step=4)


def test_truncated_checkpoint_without_digest_is_one_line(base_run, tmp_path):
    """A checkpoint of an older rspt_jax (no digest) with a truncated manifest: the resume says it
    cannot be verified and why it cannot be restored, in two lines (there were ~400 lines of asyncio
    "Event loop is closed" tracebacks and a TensorStore spec)."""
    run_dir = _copy(base_run, tmp_path)
    for step in (2, 4):
        (run_dir / "checkpoints" / str(step) / "digest.json").unlink(missing_ok=True)  # as an older rspt_jax wrote
    with open(run_dir / "checkpoints" / "4" / "state" / "manifest.ocdbt", "r+b") as f:
        f.truncate(50)
    env = dict(os.environ, JAX_PLATFORMS="cpu", RSPT_NO_JAX_CACHE="1")
    out = subprocess.run([sys.executable, os.path.join(REPO, "train.py"), "--resume", str(run_dir)],
                         capture_output=True, text=True, timeout=300, cwd=REPO, env=env)
    assert out.returncode == 2, out.stderr[-3000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 2, out.stderr[-3000:]
    assert "cannot be verified" in lines[0] and lines[1].startswith("train.py: error: checkpoint")
    assert "could not be restored" in lines[1] and "TensorStore" not in lines[1]


def test_checkpoints_and_exports_without_digest_load_with_one_line(base_run, tmp_path, capsys):
    run_dir = _copy(base_run, tmp_path)
    for d in (run_dir / "checkpoints" / "4", run_dir / "policy"):
        os.remove(d / runfiles.DIGEST_FILE)
    _, state = ckpt.restore(str(run_dir))
    err = capsys.readouterr().err
    assert int(state.update) == 4 and err.count("cannot be verified") == 1, err
    assert pe.load_policy(str(run_dir))[2]["update"] == 4
    err = capsys.readouterr().err
    assert err.count("cannot be verified") == 1 and "policy" in err, err


def test_damaged_policy_export_is_refused_or_replaced_by_the_checkpoint(base_run, tmp_path, capsys):
    """64 random bytes in params.msgpack: a bare export is refused with one line naming the file (it
    evaluated with weights at 1e33 and NaN); in a run directory the checkpoint is loaded instead, saying so."""
    from rspt_jax.evaluate import eval_cli

    run_dir = _copy(base_run, tmp_path)
    params = run_dir / "policy" / runfiles.PARAMS_FILE
    data = bytearray(params.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = np.random.default_rng(1).bytes(64)
    params.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"policy export .* is corrupt \(.*params\.msgpack does not match"):
        pe.load_policy(str(run_dir))
    _, got, update = ckpt.load_trained(str(run_dir))
    err = capsys.readouterr().err
    assert update == 4 and "loading the networks from the run's latest checkpoint instead" in err, err
    for a, b in zip(jax.tree_util.tree_leaves(got["tracker"]), _params(base_run)):
        np.testing.assert_array_equal(np.asarray(a), b)

    bare = tmp_path / "bare"
    shutil.copytree(run_dir / "policy", bare)
    assert eval_cli.main(["--checkpoint", str(bare), "--families", "garage", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert len(_errors(err, "eval.py")) == 1 and "params.msgpack does not match its digest" in err, err


def test_nonfinite_right_after_a_resume_suspects_the_checkpoint(base_run, tmp_path, capsys, monkeypatch):
    from rspt_jax.runs import guards

    run_dir = _copy(base_run, tmp_path)
    monkeypatch.setattr(guards, "nonfinite_metrics", lambda m: ["tracker/total_loss"])
    assert _main()(["--resume", str(run_dir)]) == 4
    err = capsys.readouterr().err
    assert "the first update after resuming from" in err and "may be damaged" in err, err
    assert f"--resume {run_dir}" in err and "checkpoints/4" in err


# ----------------------------------------------------------------------------- finding 2: run options
def _run_until(cmd, line_prefix, env, deadline_s=400):
    """Runs ``cmd`` until it prints a line starting with ``line_prefix``, then kills it with SIGKILL;
    returns the lines seen."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO, env=env)
    seen, t0 = [], time.time()
    try:
        for line in proc.stdout:
            seen.append(line)
            if line.startswith(line_prefix):
                os.kill(proc.pid, signal.SIGKILL)
                break
            assert time.time() - t0 < deadline_s, "".join(seen[-30:])
    finally:
        proc.kill()
        proc.wait()
    return seen


def test_second_kill_9_loses_at_most_one_cadence(tmp_path, capsys):
    """--checkpoint-every 2, killed at update 3, resumed with --resume alone (it fell back to every 50
    updates and a progress bar), killed again at update 7: the second resume starts from update 6."""
    run_dir = tmp_path / "k"
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir,
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5")
    train = [sys.executable, os.path.join(REPO, "train.py")]
    seen = _run_until(train + TINY_FLAGS + ["--runs-dir", str(tmp_path), "--name", "k", "--checkpoint-every", "2",
                                            "--no-progress"], "update 3/", env)
    assert _saved(run_dir) == [2], "".join(seen[-20:])
    # the run options of the killed run, with --max-updates (never kept) as the only flag
    seen = _run_until(train + ["--resume", str(run_dir), "--max-updates", "6"], "update 7/", env)
    assert any(ln.startswith("resumed") and "update 2" in ln for ln in seen), "".join(seen[-20:])
    assert any(ln.startswith("update 7/") for ln in seen), "".join(seen[-20:])
    assert _saved(run_dir)[-1] == 6, (_saved(run_dir), "".join(seen[-20:]))
    assert _main()(["--resume", str(run_dir), "--max-updates", "1"]) == 0
    out = capsys.readouterr().out
    assert "resumed" in out and "at update 6" in out and "update 7/" in out, out


def test_run_options_are_kept_unless_given(tmp_path):
    from rspt_jax.runs import cli

    run = cli.RunArgs(checkpoint_every=4, log_every=3, no_progress=True, devices=1)
    cli.save_run_options(str(tmp_path), run)
    # parse() needs a run directory with a config for --resume
    from rspt_jax.runs.config_codec import save_config
    from rspt_jax.runs.cli import small_config

    save_config(str(tmp_path), small_config())
    _, got = cli.parse(["--resume", str(tmp_path)])
    assert (got.checkpoint_every, got.log_every, got.no_progress, got.devices) == (4, 3, True, 1)
    _, got = cli.parse(["--resume", str(tmp_path), "--checkpoint-every", "7", "--max-updates", "2"])
    assert (got.checkpoint_every, got.log_every, got.max_updates) == (7, 3, 2)
    # a fresh run does not read them
    _, fresh = cli.parse(["--small"])
    assert fresh.checkpoint_every == 50 and fresh.devices is None


# ----------------------------------------------------------------------------- finding 3: failed saves
@pytest.mark.parametrize("code, cause", [(errno.ENOSPC, "no space left"), (errno.EACCES, "no permission")])
def test_a_failed_save_is_one_line_and_leaves_no_partial_save(tmp_path, capsys, monkeypatch, code, cause):
    """The writer fails at the checkpoint of update 4 (a full disk, a folder made read-only) after
    leaving a partial save: rc 2, one line with the cause, the last good checkpoint and the resume
    command; the partial save is gone (it was a traceback of 66 to 1,480 lines, rc 1)."""
    import orbax.checkpoint as ocp

    real_save = ocp.CheckpointManager.save

    def failing_save(self, step, *a, **k):
        if step < 4:
            return real_save(self, step, *a, **k)
        part = os.path.join(str(self.directory), f"{step}.orbax-checkpoint-tmp-1765000000", "state")
        os.makedirs(part)
        open(os.path.join(part, "half"), "wb").write(b"\0" * 100)
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(ocp.CheckpointManager, "save", failing_save)
    run_dir = tmp_path / "f"
    rc = _main()(TINY_FLAGS + ["--runs-dir", str(tmp_path), "--name", "f", "--checkpoint-every", "2",
                               "--max-updates", "6", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2, err[-3000:]
    lines = _errors(err)
    assert len(lines) == 1 and "Traceback" not in err, err[-3000:]
    assert cause in lines[0] and f"{run_dir}/checkpoints/2" in lines[0] and f"--resume {run_dir}" in lines[0], lines[0]
    assert sorted(os.listdir(run_dir / "checkpoints")) == ["2"]
    assert runfiles.digest_problem(str(run_dir / "checkpoints" / "2")) is None


def test_a_full_disk_is_one_line(base_run, tmp_path, capsys):
    """A real full disk (a tmpfs with room for the run but not its next checkpoint): the save of
    update 6 fails with one line (orbax's logged thread tracebacks held back), rc 2, checkpoints 2
    and 4 intact. Skipped where tmpfs cannot be mounted."""
    disk = tmp_path / "disk"
    disk.mkdir()
    used = sum(os.path.getsize(os.path.join(r, n)) for r, _, ns in os.walk(base_run) for n in ns)
    size_k = used // 1024 + 1024  # ~1 MB free: less than one checkpoint of tiny_config
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_k}k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        shutil.copytree(base_run, disk / "run")
        assert _main()(["--resume", str(disk / "run"), "--max-updates", "3"]) == 2
        err = capsys.readouterr().err
        lines = _errors(err)
        assert len(lines) == 1 and "Traceback" not in err and "ERROR:absl" not in err, err[-3000:]
        assert "no space left" in lines[0] and "checkpoints/4" in lines[0], lines[0]
        assert sorted(os.listdir(disk / "run" / "checkpoints")) == ["2", "4"]
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


# Runs a command with the permission bits binding root too: root's CAP_DAC_OVERRIDE and
# CAP_DAC_READ_SEARCH dropped from the bounding set, then exec (exit 77 where that is not allowed).
_NO_ROOT_OVERRIDE = """import ctypes, os, sys
if os.geteuid() == 0:
    libc = ctypes.CDLL(None, use_errno=True)
    if any(libc.prctl(24, cap, 0, 0, 0) != 0 for cap in (1, 2)):  # PR_CAPBSET_DROP
        sys.exit(77)
os.execv(sys.executable, [sys.executable] + sys.argv[1:])
"""


def test_a_read_only_run_folder_is_refused_before_compiling(base_run, tmp_path):
    """A --runs-dir and a run folder that may not be written: one line, rc 2, before anything
    compiles (a PermissionError traceback after 7 s). train.py runs without root's override of
    permission bits."""
    ro_runs = tmp_path / "runs"
    shutil.copytree(base_run, ro_runs / "base")
    for root, dirs, files in os.walk(ro_runs):
        for n in files:
            os.chmod(os.path.join(root, n), 0o444)
        for n in dirs:
            os.chmod(os.path.join(root, n), 0o555)
    os.chmod(ro_runs, 0o555)
    env = dict(os.environ, JAX_PLATFORMS="cpu", RSPT_NO_JAX_CACHE="1")
    try:
        for args in (TINY_FLAGS + ["--runs-dir", str(ro_runs), "--name", "new"], ["--resume", str(ro_runs / "base")]):
            t0 = time.time()
            out = subprocess.run([sys.executable, "-c", _NO_ROOT_OVERRIDE, os.path.join(REPO, "train.py"), *args],
                                 capture_output=True, text=True, timeout=300, cwd=REPO, env=env)
            if out.returncode == 77:
                pytest.skip("root cannot give up its override of permission bits here (no CAP_SETPCAP)")
            assert out.returncode == 2, out.stderr[-3000:]
            lines = out.stderr.strip().splitlines()
            assert len(lines) == 1 and "cannot write to" in lines[0], out.stderr[-3000:]
            assert "no permission" in lines[0] or "read-only" in lines[0], lines[0]
            assert "compiling" not in out.stderr and time.time() - t0 < 120
    finally:
        for root, dirs, _ in os.walk(ro_runs):
            os.chmod(root, 0o755)
            for n in dirs:
                os.chmod(os.path.join(root, n), 0o755)


# ----------------------------------------------------------------------------- findings 4, 5: bad files
def test_folders_and_binary_files_as_scene_families_are_one_line(tmp_path, capsys):
    from rspt_jax.evaluate import eval_cli
    from rspt_jax.sim import scenes

    folder = tmp_path / "fams"
    folder.mkdir()
    binary = tmp_path / "blob.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    for path, what in ((folder, "is a folder, not a family file"), (binary, "not a text file")):
        with pytest.raises(scenes.FamilyError, match=what):
            scenes.load_family(str(path))
        assert eval_cli.main(["--method", "rule", "--families", str(path), "--episodes", "1"]) == 2
        err = capsys.readouterr().err
        assert len(_errors(err, "eval.py")) == 1 and what in err and "Traceback" not in err, err
        assert _main()(["--small", "--env.family", str(path), "--runs-dir", str(tmp_path / "runs")]) == 2
        err = capsys.readouterr().err
        assert len(_errors(err)) == 1 and what in err and "Traceback" not in err, err
    assert not (tmp_path / "runs").exists()


# ----------------------------------------------------------------------------- finding 6: wording
def test_messages_say_what_is_wrong(tmp_path, capsys):
    from rspt_jax.runs import cli
    from rspt_jax.evaluate import eval_cli, protocols
    from rspt_jax.sim import scenes

    # a nonexistent folder does not exist (it was "not a run directory")
    with pytest.raises(CheckpointError, match="does not exist"):
        ckpt.load_config(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="does not exist"):
        cli.parse(["--resume", str(tmp_path / "nowhere")])
    # an export without its params file: no train.py --resume advice (it cannot work there)
    export = tmp_path / "export"
    shutil.copytree(os.path.join(REPO, "docs", "runs", "gpu_rspt", "policy"), export)
    os.remove(export / runfiles.PARAMS_FILE)
    assert eval_cli.main(["--checkpoint", str(export), "--families", "garage"]) == 2
    err = capsys.readouterr().err
    assert "without its params.msgpack" in err and "--resume" not in err, err
    # an empty family file: [arena] is optional, and what it then is
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(scenes.FamilyError, match=r"\[arena\] and \[spawn\] are optional .*26 x 26 m"):
        scenes.load_family(str(empty))
    # a cluttered_v2 file asked for under open_v1 is evaluated under cluttered_v2, and says so
    garage = protocols.family_path("cluttered_v2", "garage")
    notes = eval_cli.protocol_notes("open_v1", [garage, "garage"])
    assert notes == [f"note: {garage} is a family file of protocol cluttered_v2: it is evaluated under "
                     "cluttered_v2, not open_v1"]
    assert eval_cli.protocol_notes("cluttered_v2", [garage]) == []
    # the files are named by the protocol the families are evaluated under, not by --protocol
    room = os.path.join(REPO, "scenes", "families", "curriculum", "flexible_room.toml")
    assert eval_cli.file_protocol("cluttered_v2", [room]) == "open_v1"
    assert eval_cli.file_protocol("open_v1", [garage]) == "cluttered_v2"
    assert eval_cli.file_protocol("open_v1", [garage, "garage"]) == "open_v1"  # mixed: as asked
    assert eval_cli.overrides_note([]) == []
    assert "env.nav_goal=hide" in eval_cli.overrides_note(["env.nav_goal=hide"])[0]


# ----------------------------------------------------------------------------- clean edges
def _signal_once(sig=signal.SIGINT):
    """A function that sends ``sig`` to this process on its first call (the handler runs at once:
    the test runs in the main thread)."""
    sent = []

    def send():
        if not sent:
            sent.append(sig)
            os.kill(os.getpid(), sig)
    return send


def test_a_second_ctrl_c_during_the_interrupts_save_is_one_line(base_run, tmp_path, capsys, monkeypatch):
    """Ctrl-C after update 5, a second one while its save runs: the save completes, then one line with
    the resume command, rc 130 (it was a 25-line double KeyboardInterrupt traceback and no resume line:
    the abort flag stayed set, so the handler saved again and raised again)."""
    from rspt_jax.runs import guards

    run_dir = _copy(base_run, tmp_path)
    first, second = _signal_once(), _signal_once()
    real_check, real_save = guards.nonfinite_metrics, ckpt.Checkpointer.save

    def check(m):
        first()
        return real_check(m)

    def save(self, runner):
        second()
        return real_save(self, runner)

    monkeypatch.setattr(guards, "nonfinite_metrics", check)
    monkeypatch.setattr(ckpt.Checkpointer, "save", save)
    try:
        rc = _main()(["--resume", str(run_dir), "--max-updates", "4", "--checkpoint-every", "100"])
    except KeyboardInterrupt:
        pytest.fail("the second Ctrl-C escaped as a KeyboardInterrupt traceback")
    err = capsys.readouterr().err
    assert rc == 130, err[-3000:]
    assert err.count(f"interrupted; resume with: python train.py --resume {run_dir}") == 1, err[-3000:]
    assert "Traceback" not in err and _saved(run_dir) == [2, 4, 5]
    assert runfiles.digest_problem(str(run_dir / "checkpoints" / "5")) is None


def _accepted_again(tmp_path, name) -> bool:
    """Whether train.py's same command line (``--name``) may start the run again."""
    from rspt_jax.runs import cli

    cfg, run = cli.parse(TINY_FLAGS + ["--runs-dir", str(tmp_path), "--name", name])
    try:
        cli.resolve_run_dir(cfg, run)
    except ValueError:
        return False
    return True


def test_a_run_stopped_before_its_first_checkpoint_can_start_again(tmp_path, capsys, monkeypatch):
    """A double Ctrl-C before the first checkpoint (as during the first compile) and a first save that
    fails: one line each, and the folder the run made is removed, so the same --name starts it again
    (the message said "start again" but the folder stayed and --name refused it)."""
    import orbax.checkpoint as ocp

    from rspt_jax.runs import guards

    real_check = guards.nonfinite_metrics
    twice = [_signal_once(), _signal_once()]

    def check(m):
        for send in twice:
            send()
        return real_check(m)

    monkeypatch.setattr(guards, "nonfinite_metrics", check)
    flags = TINY_FLAGS + ["--runs-dir", str(tmp_path), "--checkpoint-every", "2", "--max-updates", "2", "--no-progress"]
    assert _main()(flags + ["--name", "ctrl_c"]) == 130
    err = capsys.readouterr().err
    assert "interrupted before the first checkpoint: removed" in err and "Traceback" not in err, err[-3000:]
    assert not (tmp_path / "ctrl_c").exists() and _accepted_again(tmp_path, "ctrl_c")
    monkeypatch.undo()

    def full_disk(self, step, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(ocp.CheckpointManager, "save", full_disk)
    assert _main()(flags + ["--name", "full"]) == 2
    err = capsys.readouterr().err
    lines = _errors(err)
    assert len(lines) == 1 and "no space left" in lines[0] and "removed" in lines[0], err[-3000:]
    assert not (tmp_path / "full").exists() and _accepted_again(tmp_path, "full")


def test_eval_tables_record_the_update_and_digest_they_evaluated(base_run, tmp_path, capsys, monkeypatch):
    """eval.json / eval.md name the folder, update and digest of what was evaluated: the export of
    update 4, or, with the export and checkpoint 4 damaged, checkpoint 2 (only stderr said so).
    The rollouts are stood in for (this is about the files, not the numbers)."""
    import hashlib
    import json

    eval_cli = _stand_in_evaluate(monkeypatch)
    whole, damaged = _copy(base_run, tmp_path, "whole"), _copy(base_run, tmp_path, "damaged")
    for victim in (damaged / "policy" / runfiles.PARAMS_FILE, _biggest_file(damaged / "checkpoints" / "4" / "state")):
        data = bytearray(open(victim, "rb").read())
        data[len(data) // 2] ^= 0x10
        open(victim, "wb").write(bytes(data))
    for run_dir, folder, update in ((whole, whole / "policy", 4), (damaged, damaged / "checkpoints" / "2", 2)):
        assert eval_cli.main(["--checkpoint", str(run_dir), "--families", "garage", "--episodes", "1"]) == 0
        capsys.readouterr()
        source = json.loads((run_dir / "eval" / "eval.json").read_text())["sources"][run_dir.name]
        digest = hashlib.sha256((folder / runfiles.DIGEST_FILE).read_bytes()).hexdigest()
        assert source == {"path": str(folder), "update": update, "digest": digest}, source
        assert f"update {update} of {folder} (digest.json sha256 {digest})" in (run_dir / "eval" / "eval.md").read_text()


def test_experiment_cells_record_the_update_and_digest_they_evaluated(base_run, tmp_path, monkeypatch):
    """An experiment cell (``experiments cell``) records per seed the folder, update and digest it
    evaluated: with the export and checkpoint 4 damaged, checkpoint 2 (the cell said nothing of it).
    The rollouts are stood in for."""
    import hashlib
    import types

    from rspt_jax.evaluate import evaluate as E
    from rspt_jax.evaluate import experiments as X

    row = next(r for r in X.ROWS if r.run and not r.missing)
    run_dir = tmp_path / "exp" / "runs" / row.run
    shutil.copytree(base_run, run_dir)
    for victim in (run_dir / "policy" / runfiles.PARAMS_FILE, _biggest_file(run_dir / "checkpoints" / "4" / "state")):
        data = bytearray(open(victim, "rb").read())
        data[len(data) // 2] ^= 0x10
        open(victim, "wb").write(bytes(data))
    ones = np.ones(1)
    monkeypatch.setattr(E, "evaluate_family", lambda m, fam, spec, seed_index: types.SimpleNamespace(
        stats=types.SimpleNamespace(reward=ones, length=ones, success=ones)))
    cell = X.evaluate_cell(str(tmp_path / "exp"), row, "garage", E.EvalSpec(protocol=X.PROTOCOL, episodes=1))
    folder = run_dir / "checkpoints" / "2"
    digest = hashlib.sha256((folder / runfiles.DIGEST_FILE).read_bytes()).hexdigest()
    assert [s["source"] for s in cell["seeds"].values()] == [{"path": str(folder), "update": 2, "digest": digest}], cell


def test_a_source_inside_the_working_directory_is_recorded_relative(tmp_path, monkeypatch):
    """A table committed with a repository names no machine's folders: the evaluated folder is
    recorded relative to the working directory when inside it, absolute when outside."""
    import hashlib

    from rspt_jax.runs.checkpoint import source_of

    folder = tmp_path / "repo" / "runs" / "a" / "policy"
    folder.mkdir(parents=True)
    (folder / runfiles.DIGEST_FILE).write_text("{}")
    (tmp_path / "elsewhere").mkdir()
    digest = hashlib.sha256(b"{}").hexdigest()
    monkeypatch.chdir(tmp_path / "repo")
    assert source_of(str(folder), 3) == {"path": os.path.join("runs", "a", "policy"), "update": 3, "digest": digest}
    assert source_of("runs/a/policy", 3)["path"] == os.path.join("runs", "a", "policy")
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert source_of(str(folder), 3)["path"] == str(folder)


def _stand_in_evaluate(monkeypatch):
    """eval.py with its rollouts stood in for (these tests are about its files and lines)."""
    from rspt_jax.evaluate import eval_cli
    from rspt_jax.evaluate import metrics as M

    def evaluate(methods, families, spec, log=None):
        cell = M.Summary(ar=1.0, ar_std=0.0, el=2.0, el_std=0.0, sr=1.0, sr_std=0.0, num_episodes=1)
        return {m.label: {"garage": cell} for m in methods}, {m.label: {} for m in methods}

    monkeypatch.setattr(eval_cli, "evaluate", evaluate)
    return eval_cli


def test_messages_say_what_to_do(base_run, tmp_path, capsys, monkeypatch):
    """Every checkpoint damaged: eval.py and --init-from say so without --resume advice (they said
    "start a new run without --resume"); a checkpoint whose save stopped before its digest is not
    blamed on an older rspt_jax; eval.py says an export has no digest once (it said it twice)."""
    eval_cli = _stand_in_evaluate(monkeypatch)
    run_dir = _copy(base_run, tmp_path)
    for victim in (run_dir / "policy" / runfiles.PARAMS_FILE,
                   *(_biggest_file(run_dir / "checkpoints" / s / "state") for s in ("2", "4"))):
        data = bytearray(open(victim, "rb").read())
        data[len(data) // 2] ^= 0x10
        open(victim, "wb").write(bytes(data))
    assert eval_cli.main(["--checkpoint", str(run_dir), "--families", "garage", "--episodes", "1"]) == 2
    lines = _errors(capsys.readouterr().err, "eval.py")
    assert len(lines) == 1 and "no checkpoint of" in lines[0] and "--resume" not in lines[0], lines
    assert _main()(TINY_FLAGS + ["--runs-dir", str(tmp_path), "--name", "from", "--init-from", str(run_dir)]) == 2
    lines = _errors(capsys.readouterr().err)
    assert len(lines) == 1 and "no checkpoint of" in lines[0] and "--resume" not in lines[0], lines
    assert _main()(["--resume", str(run_dir)]) == 2
    lines = _errors(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].endswith("or start a new run without --resume"), lines

    cut = _copy(base_run, tmp_path, "cut")  # stopped between orbax's commit and the digest
    (cut / "checkpoints" / "4" / runfiles.DIGEST_FILE).unlink()
    assert int(ckpt.restore(str(cut))[1].update) == 4
    err = capsys.readouterr().err
    assert "its save was stopped before its digest was written" in err and "older rspt_jax" not in err, err

    bare = tmp_path / "bare"
    shutil.copytree(base_run / "policy", bare)
    (bare / runfiles.DIGEST_FILE).unlink()
    assert eval_cli.main(["--checkpoint", str(bare), "--families", "garage", "--episodes", "1"]) == 0
    err = capsys.readouterr().err
    assert err.count("cannot be verified") == 1, err


def test_a_resume_with_another_num_envs_names_the_flag(base_run, tmp_path):
    """--resume with another --num-envs: one line naming num_envs, saved and given, and that the
    checkpoint is fine (it quoted orbax's internals and advised deleting the checkpoint). In a
    subprocess: after orbax's failed restore, tyro's ast.parse in this process can fail (test_checkpoint)."""
    run_dir = _copy(base_run, tmp_path)
    env = dict(os.environ, JAX_PLATFORMS="cpu", RSPT_NO_JAX_CACHE="1")
    out = subprocess.run([sys.executable, os.path.join(REPO, "train.py"), "--resume", str(run_dir), "--num-envs", "16"],
                         capture_output=True, text=True, timeout=300, cwd=REPO, env=env)
    assert out.returncode == 2, out.stderr[-3000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "num_envs 32 there, 16 here" in lines[0], out.stderr[-3000:]
    assert "delete" not in lines[0] and "the checkpoint is fine" in lines[0] and "without --resume" not in lines[0]


def test_a_resume_with_other_array_shapes_is_refused_before_orbax_reads(base_run, tmp_path, monkeypatch):
    """The shapes of the saved config's state are compared before any array is read: orbax's failed
    reads left coroutines whose tracebacks (1,300 lines) printed around the one line at exit."""
    import dataclasses

    run_dir = _copy(base_run, tmp_path)
    reads = []
    monkeypatch.setattr(ckpt, "_restore_state", lambda *a, **k: reads.append(a) or (_ for _ in ()).throw(OSError("x")))
    cfg = ckpt.load_config(str(run_dir))
    with pytest.raises(CheckpointError, match="num_envs 32 there, 16 here") as e:
        ckpt.restore(str(run_dir), cfg=dataclasses.replace(cfg, num_envs=16))
    assert not reads and "the checkpoint is fine" in str(e.value)


def test_a_failed_restore_with_the_same_shapes_does_not_blame_the_flags(base_run, tmp_path, monkeypatch):
    """A flag that keeps every shape (--total-env-steps) and a restore that fails all the same: the
    message is the damaged / older-layout one, not "drop the flags that change them"."""
    import dataclasses

    run_dir = _copy(base_run, tmp_path)
    monkeypatch.setattr(ckpt, "_restore_state", lambda *a, **k: (_ for _ in ()).throw(OSError("unreadable")))
    cfg = ckpt.load_config(str(run_dir))
    with pytest.raises(CheckpointError) as e:
        ckpt.restore(str(run_dir), cfg=dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps * 2))
    assert "could not be restored (" in str(e.value) and "drop the flags" not in str(e.value), str(e.value)


def test_a_later_save_that_fails_leaves_no_asyncio_tracebacks(base_run, tmp_path, capsys, caplog, monkeypatch):
    """The second save fails (a disk that fills) while orbax's writes under way leave an asyncio task
    whose exception is never retrieved and a callback into the closed event loop: one line, and
    neither traceback (4 of 7 tries on a full tmpfs printed 81-1,071 lines of them around it)."""
    import asyncio
    import gc
    import logging

    import orbax.checkpoint as ocp

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    real_save, calls = ocp.CheckpointManager.save, []

    class LateCallback:  # what TensorStore's callbacks into orbax's closed loop raise
        def __del__(self):
            raise RuntimeError("Event loop is closed")

    async def write():
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def filling_disk(self, step, *a, **k):
        calls.append(step)
        if len(calls) == 1:
            return real_save(self, step, *a, **k)
        loop = asyncio.new_event_loop()
        task = loop.create_task(write())
        loop.run_until_complete(asyncio.sleep(0.01))
        loop.close()
        del task
        LateCallback()
        gc.collect()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(ocp.CheckpointManager, "save", filling_disk)
    run_dir = _copy(base_run, tmp_path)
    with caplog.at_level(logging.ERROR):
        rc = _main()(["--resume", str(run_dir), "--max-updates", "2", "--checkpoint-every", "1"])
        gc.collect()
    err = capsys.readouterr().err
    assert rc == 2 and len(_errors(err)) == 1 and "no space left" in err and "Traceback" not in err, err[-3000:]
    assert f"{run_dir}/checkpoints/5" in _errors(err)[0], err[-3000:]
    assert not [r for r in caplog.records if "never retrieved" in r.getMessage()], caplog.text[-3000:]
    assert not [u for u in unraisable if "Event loop is closed" in str(u.exc_value)], unraisable


class _Suspend:
    def __await__(self):
        yield


async def _read_array_index_and_device_put():  # named as orbax's read of one array
    try:
        await _Suspend()
    finally:
        raise Exception("Encountered error while reading array index: (slice(0, 128, 1),)")  # noqa: TRY002


def test_orbax_reads_collected_after_a_failed_restore_print_nothing(monkeypatch):
    """orbax's read coroutines that failed after the first failure raise when they are collected
    (CI printed 1,300 lines of them, TensorStore's spec, after a refused resume): the restore's hook
    drops those and keeps every other unraisable error."""
    import gc

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    ckpt._quiet_closed_loop()
    c = _read_array_index_and_device_put()
    c.send(None)
    del c
    gc.collect()
    assert seen == []

    class Other:
        def __del__(self):
            raise ValueError("not orbax's")

    Other()
    gc.collect()
    assert len(seen) == 1 and isinstance(seen[0].exc_value, ValueError)
