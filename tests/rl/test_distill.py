"""TS (rspt_jax/rl/distill.py): the teacher reads the grounded map and the true target, the RGB-D
student imitates it by KL(teacher || student) on its own rollouts, the teacher and the target stay
frozen; ``train.py --method ts --teacher-from RUN`` trains it after a ``ts_teacher`` run and its
export evaluates like any run; a bad ``--teacher-from`` is one line.

Sizes: test_methods.py's ``TINY`` (16 x 16 camera, 8 x 8 policy image, 4 envs x 8 steps, one epoch
of one minibatch). One module fixture jits the student's init, rollout, batch and learn steps once
(about a minute on 2 busy cores); the train.py test compiles the teacher's PPO update, the
student's update and one evaluation (two to three minutes).
"""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.evaluate import eval_cli
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import experiments as X
from rspt_jax.methods import METHODS
from rspt_jax.rl import distill
from rspt_jax.rl.config import TeacherConfig, TrainConfig
from rspt_jax.rl.loop import build_system
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import cli, policy_export
from rspt_jax.runs.config_codec import save_config
from rspt_jax.runs.train_cli import main as train_main
from rspt_jax.sim import groundtruth

TINY = ["--small", "--num-envs", "4", "--rollout-steps", "8", "--predictor-batch", "8", "--env.camera.height", "16",
        "--env.camera.width", "16", "--image-size", "8", "--predictor.kind", "kf",
        "--tracker-net.image-conv-features", "8", "--tracker-net.mlp-features", "64",
        *[x for a in ("tracker", "target") for k in ("num-epochs", "num-minibatches") for x in (f"--{a}-ppo.{k}", "1")]]
TEACHER = ["--method", "ts_teacher", "--gt-target"]
FAMILY = "garage"


def _student_config(teacher_dir: str) -> TrainConfig:
    cfg, run = cli.parse([*TINY, "--method", "ts", "--teacher-from", teacher_dir])
    cli.check(cfg, run, 1)
    return cli.with_teacher(cfg, run)


def _peaked(params, scale: float = 300.0):
    """A fixed teacher with confident, state-dependent actions: its policy head scaled up (the
    orthogonal 0.01 init of a fresh head gives near-uniform logits, nothing to imitate)."""
    params = jax.tree_util.tree_map(lambda x: x, params)
    head = params["params"]["head"]["policy"]
    head["kernel"] = head["kernel"] * scale
    return params


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """The student's parts on a teacher config written to disk (no teacher is trained here), the
    fresh runner with a peaked teacher, one rollout and its distillation batch."""
    teacher_dir = str(tmp_path_factory.mktemp("teacher"))
    tcfg, _ = cli.parse([*TINY, *TEACHER])
    save_config(teacher_dir, tcfg)
    cfg = _student_config(teacher_dir)
    parts = distill.make_distill_parts(cfg)
    runner = jax.jit(parts["init"])(jax.random.PRNGKey(0))
    runner = runner.replace(teacher=_peaked(runner.teacher))
    after, rec = jax.jit(parts["rollout"])(runner)
    batch = jax.jit(parts["batch"])(after, rec)
    return {"cfg": cfg, "tcfg": tcfg, "parts": parts, "runner": runner, "after": after, "rec": rec, "batch": batch,
            "learn": jax.jit(parts["learn"]),
            "loss": jax.jit(lambda p, b: distill.distill_loss(parts["system"].tracker_net.apply, p, b))}


def _np_log_softmax(x):
    x = np.asarray(x, np.float64)
    z = x - x.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


def test_distill_loss_is_the_kl_to_the_teacher_computed_by_hand(student):
    """KL(teacher || student) = mean over the batch of sum_a p_a (log p_a - log q_a), p the teacher's
    softmax, q the student's, against float64 numpy on the same logits (float32: 1e-5 relative)."""
    s = student
    obs = s["batch"].obs
    student_logits = np.asarray(jax.jit(s["parts"]["system"].tracker_net.apply)(s["after"].tracker.params, obs)[0])
    teacher_logits = np.asarray(jax.jit(s["parts"]["teacher_net"].apply)(
        s["after"].teacher, distill.teacher_obs(s["cfg"], s["rec"]))[0])
    log_p, log_q = _np_log_softmax(teacher_logits), _np_log_softmax(student_logits)
    p = np.exp(log_p)
    want_kl = float(np.mean(np.sum(p * (log_p - log_q), -1)))
    want_ce = float(np.mean(-np.sum(p * log_q, -1)))
    want_agree = float(np.mean(student_logits.argmax(-1) == teacher_logits.argmax(-1)))
    assert want_kl > 0.05  # a teacher the fresh student does not already match
    kl, m = s["loss"](s["after"].tracker.params, s["batch"])
    np.testing.assert_allclose(float(kl), want_kl, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(m["kl"]), want_kl, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(m["cross_entropy"]), want_ce, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(m["teacher_entropy"]), float(np.mean(-np.sum(p * log_p, -1))), rtol=1e-5)
    assert float(m["agreement"]) == pytest.approx(want_agree)
    # the batch's teacher probabilities are the teacher's at the rollout's states
    np.testing.assert_allclose(np.asarray(s["batch"].teacher_log_prob, np.float64), log_p, atol=1e-5)


def test_one_update_lowers_the_kl_and_freezes_the_teacher_and_the_target(student):
    """One distillation step on the rollout: the student's KL to the fixed teacher on that same batch
    drops; the teacher's, the target's and the predictor's parameters are bit for bit as they were."""
    s = student
    kl0, _ = s["loss"](s["after"].tracker.params, s["batch"])
    new, metrics = s["learn"](s["after"], s["rec"])
    kl1, _ = s["loss"](new.tracker.params, s["batch"])
    assert float(kl1) < float(kl0) - 1e-4, (float(kl0), float(kl1))
    # one epoch of one minibatch: the logged KL is the batch's KL before the step
    np.testing.assert_allclose(float(metrics["tracker/kl"]), float(kl0), rtol=1e-5)
    for k in ("tracker/kl", "tracker/agreement", "tracker/action_agreement", "tracker/grad_norm", "episode/success"):
        assert np.isfinite(float(metrics[k])), k
    assert not any(k.startswith("target/") for k in metrics)  # no PPO of the target

    def same(a, b):
        return all(np.array_equal(np.asarray(x), np.asarray(y))
                   for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))

    assert same(new.teacher, s["after"].teacher) and same(new.teacher, s["runner"].teacher)
    assert same(new.target.params, s["after"].target.params) and same(new.target.opt_state, s["after"].target.opt_state)
    assert same(new.predictor.params, s["after"].predictor.params)
    assert not same(new.tracker.params, s["after"].tracker.params)
    assert int(new.update) == int(s["after"].update) + 1


def test_the_student_sees_rgbd_and_the_teacher_the_grounded_map_and_target(student):
    s, cfg, rec = student, student["cfg"], student["rec"]
    # the student: the RGB-D frame stack, nothing of the teacher's inputs
    sobs = distill.student_obs(rec)
    assert sobs.local_map is None and sobs.pred is None and sobs.box is None
    assert sobs.image.dtype == np.uint8 and sobs.image.shape == (8, 4, 8, 8, 4 * 4)  # (T, N, S, S, 4 frames x rgbd)
    assert not np.asarray(sobs.vis).any()
    assert cfg.tracker_net.image_kind == "rgbd" and not cfg.tracker_net.use_vis and not cfg.tracker_net.use_map
    net, params = s["parts"]["system"].tracker_net, s["after"].tracker.params
    apply = jax.jit(net.apply)
    base = np.asarray(apply(params, sobs)[0])
    rng = np.random.default_rng(0)
    noisy_vis = sobs.replace(vis=jnp.asarray(rng.normal(size=sobs.vis.shape), jnp.float32))
    np.testing.assert_array_equal(np.asarray(apply(params, noisy_vis)[0]), base)  # Vis_t is not read
    assert not np.allclose(np.asarray(apply(params, sobs.replace(image=jnp.zeros_like(sobs.image)))[0]), base)

    # the teacher: Vis_t of the true target, the grounded map; no image
    tobs = distill.teacher_obs(cfg, rec)
    assert tobs.image is None and tobs.local_map is not None
    found = np.asarray(rec.found)
    assert found.any()
    pose, target = np.asarray(rec.tracker_pose, np.float64), np.asarray(rec.target_world, np.float64)
    c, sn = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    d = target - pose[..., :2]
    rel = np.stack([c * d[..., 0] + sn * d[..., 1], -sn * d[..., 0] + c * d[..., 1]], -1)
    np.testing.assert_allclose(np.asarray(tobs.vis)[..., :2][found], rel[found], atol=1e-4)
    # the map at the first state: the layout's exact occupancy around the true pose, every cell known
    first = s["runner"]
    grounded = jax.vmap(groundtruth.local_map)(first.env.layout, first.env.data.qpos[:, 0:3])
    np.testing.assert_array_equal(np.asarray(tobs.local_map[0, ..., 0]), np.asarray(grounded[..., 0]))
    assert (np.asarray(tobs.local_map[..., 1]) == 1).all()
    assert np.asarray(tobs.local_map[..., 0]).any()  # walls or obstacles within 10 m
    # what the rollouts sense (both agents' inputs) and what an evaluation of the student senses
    sensor = s["parts"]["sensor"]
    assert sensor.gt_map and sensor.gt_target and sensor.image.kind == "rgbd" and sensor.image.frames == 4
    evaluated = build_system(cfg).sensor
    assert not evaluated.gt_map and not evaluated.gt_target and evaluated.image == sensor.image
    # the teacher's own run senses the grounded map too (its PPO rollouts)
    assert build_system(s["tcfg"]).sensor.gt_map and build_system(s["tcfg"]).sensor.gt_target


def test_noise_reaches_the_student_as_advat_and_not_the_grounded_teacher():
    from rspt_jax.evaluate import controllers

    reach = controllers.get("policy").reaches
    assert reach(TrainConfig(method="ts")) == reach(TrainConfig(method="advat")) == {"depth": True, "pose": False}
    # the grounded map is no reconstruction: no depth noise; the true target in the pose estimate's frame
    assert reach(TrainConfig(method="ts_teacher", gt_target=True)) == {"depth": False, "pose": True}
    assert METHODS["ts"].teacher == "ts_teacher"


def _read_metrics(run_dir: str) -> list[dict]:
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = f.read().splitlines()
    header = rows[0].split(",")
    return [dict(zip(header, r.split(","))) for r in rows[1:]]


def _equal_trees(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


def test_train_py_trains_the_teacher_then_the_student_which_evaluates(tmp_path, capsys):
    runs = tmp_path / "runs"  # the experiments' layout: OUT/runs/<run>
    common = ["--max-updates", "2", "--checkpoint-every", "1", "--runs-dir", str(runs), "--no-progress"]
    # a tiny teacher (scripted target: no target PPO to compile; its fresh target is the student's opponent)
    rc = train_main([*TINY, *TEACHER, "--no-adversarial", "--env.target-mode", "navigate", *common,
                     "--name", "ts_teacher"])
    assert rc == 0, capsys.readouterr().err[-3000:]
    teacher_dir = str(runs / "ts_teacher")
    _, teacher, _ = ckpt.load_trained(teacher_dir)
    assert "map_enc" in teacher["tracker"]["params"]
    rc = train_main([*TINY, "--method", "ts", "--teacher-from", teacher_dir, *common, "--name", "ts"])
    assert rc == 0, capsys.readouterr().err[-3000:]
    run_dir = str(runs / "ts")
    rows = _read_metrics(run_dir)
    assert len(rows) == 2
    for k in ("tracker/kl", "tracker/agreement", "tracker/action_agreement", "episode/return_tracker"):
        assert all(np.isfinite(float(r[k])) for r in rows), k
    assert not any(k.startswith("target/") for k in rows[0])

    cfg, first = ckpt.restore(run_dir, step=1)
    _, second = ckpt.restore(run_dir, step=2)
    assert cfg.method == "ts" and cfg.teacher.method == "ts_teacher" and cfg.teacher.gt_target
    assert cfg.adversarial and cfg.target_net == ckpt.load_config(teacher_dir).target_net
    # the checkpoints hold the teacher run's tracker as the teacher, its target as the opponent; both frozen
    for r in (first, second):
        assert _equal_trees(r.teacher, teacher["tracker"])
        assert _equal_trees(r.target.params, teacher["target"])
    assert not _equal_trees(first.tracker.params, second.tracker.params)  # the student learnt
    # its export: an ordinary policy of an image method (the student, the teacher run's target)
    ecfg, params, meta = policy_export.load_policy(run_dir, check=True)
    assert ecfg == cfg and meta["update"] == 2 and "image_enc" in params["tracker"]["params"]
    assert _equal_trees(params["tracker"], second.tracker.params)

    # --resume: the checkpoint alone rebuilds the run, teacher included
    rc = train_main(["--resume", run_dir, "--max-updates", "1"])
    assert rc == 0, capsys.readouterr().err[-3000:]
    _, third = ckpt.restore(run_dir)
    assert int(third.update) == 3 and _equal_trees(third.teacher, teacher["tracker"])

    capsys.readouterr()
    out = tmp_path / "eval"
    rc = eval_cli.main(["--checkpoint", run_dir, "--families", FAMILY, "--episodes", "2", "--episode-length", "12",
                        "--out", str(out)])
    assert rc == 0, capsys.readouterr().err[-3000:]
    cell = json.loads((out / "eval.json").read_text())["methods"]["ts"][FAMILY]
    assert 1 <= cell["el"] <= 12 and np.isfinite(cell["ar"])
    # the experiments' Table 1 cell of the TS row (same episodes; the compiled evaluation is shared)
    row = next(r for r in X.ROWS if r.label == "TS")
    got = X.evaluate_cell(str(tmp_path), row, FAMILY, E.EvalSpec(protocol="open_v1", episodes=2, episode_length=12))
    assert got["run"] == "ts" and len(got["seeds"]["."]["ar"]) == 2


@pytest.mark.parametrize("case", ["missing", "not_a_run", "wrong_method", "rl_method", "no_teacher", "resume"])
def test_a_bad_teacher_from_is_one_line(case, tmp_path, capsys):
    """Refused before anything compiles or is written, with exit 2 and one line saying what to change."""
    wrong = tmp_path / "advat_run"
    save_config(str(wrong), dataclasses.replace(TrainConfig(), method="advat"))
    (tmp_path / "empty").mkdir()
    student_run = tmp_path / "student_run"  # a student's run folder (its config names its teacher)
    save_config(str(student_run), TrainConfig(method="ts", teacher=TeacherConfig(method="ts_teacher")))
    argv, says = {
        "missing": (["--method", "ts", "--teacher-from", str(tmp_path / "nope")], "no such run directory"),
        "not_a_run": (["--method", "ts", "--teacher-from", str(tmp_path / "empty")], "is not a run directory"),
        "wrong_method": (["--method", "ts", "--teacher-from", str(wrong)],
                         "is a --method advat run; --method ts imitates a --method ts_teacher run"),
        "rl_method": (["--method", "advat", "--teacher-from", str(wrong)], "--method advat is trained by RL"),
        "no_teacher": (["--method", "ts"], "--method ts imitates a trained --method ts_teacher run: pass --teacher-from"),
        "resume": (["--resume", str(student_run), "--teacher-from", str(wrong)], "a resumed run keeps the teacher"),
    }[case]
    rc = train_main([*TINY, *argv, "--runs-dir", str(tmp_path / "runs"), "--name", "x"] if case != "resume"
                    else argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("train.py: error: ") and says in err[0], err
    assert not (tmp_path / "runs").exists()
