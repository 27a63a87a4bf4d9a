"""Trajectory-prediction experiment: MDN-RNN vs constant-velocity KF vs regression.

    python -m rspt_jax.evaluate.prediction [--num-envs 32 --steps 400 --train-updates 1500
        --batch 256 --families urban_city garage ... --plot docs/prediction.png]

1. Rollouts with the scripted *navigating* target (``--nav-goal hide``: the hiding goals, paths
   that bend round obstacles), the tracker driven by a scripted
   ground-truth follower (:func:`follower_action`) so the target stays mostly in view; the
   perception stage runs clean (no depth / pose / detector noise, the
   :class:`~rspt_jax.perception.pipeline.PerceptionConfig` defaults). One jitted
   ``lax.scan`` of ``--steps`` steps per scene family: over ``--train-envs`` envs in the
   training family (``--train-family``, default ``flexible_room``), over ``--num-envs`` in each
   held-out unseen family.
2. Windows by :func:`~rspt_jax.predict.trainer.cut_windows` with the *localised* history
   (``est_world``, valid where the target was detected) and the ground-truth future; kept
   when >= 2 history rows are valid and all F future rows are.
3. MDN-RNN and regression trained by NLL on the training-family windows (random
   minibatches, jitted update); the KF has no parameters.
4. Held-out metrics per unseen family: NLL (masked mean, nats per future step), ADE / FDE of
   the mode (MDN: heaviest component per step; KF / regression: their single mean), and
   minADE_5 / minFDE_5 over 5 trajectories *sampled* from each predictor's distribution by
   :func:`~rspt_jax.predict.gmm.sample` (the same rule for all three methods; the JSON also
   has the MDN's best-of-its-5-component-means as ``min_fde_comp``).
5. Markdown tables on stdout, ``metrics.json`` in ``--out-dir``, optionally a figure of
   held-out frames (map, history, true future and predicted density of MDN and KF).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.cli_style import UsageError, parse
from rspt_jax.evaluate import viz
from rspt_jax.perception import pipeline as perception
from rspt_jax.predict import (
    PREDICTORS,
    PredictionBatch,
    PredictorConfig,
    cut_windows,
    init_train_state,
    make_predictor,
    make_update,
)
from rspt_jax.predict import gmm as gmm_lib
from rspt_jax.sensing import sensing
from rspt_jax.sim import actions as A
from rspt_jax.sim import groundtruth, scenes
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import NAV_GOALS, EnvConfig, TrackingEnv

UNSEEN_FAMILIES = scenes.UNSEEN_FAMILIES
METHODS = tuple(PREDICTORS)  # every registered predictor (rspt_jax/predict/registry.py)
METRICS = ("nll", "ade", "fde", "min_ade", "min_fde")
METRIC_LABELS = ("NLL", "ADE", "FDE", "minADE_5", "minFDE_5")  # their names in tables
NUM_SAMPLES = 5


# ----------------------------------------------------------------------------- follower
def follower_action(rel_xy: jax.Array, near: float = 1.5, far: float = 2.5,
                    aligned_deg: float = 15.0, arc_deg: float = 60.0) -> jax.Array:
    """Scripted ground-truth follower: target position in the tracker frame -> action.

    ``rel_xy`` (..., 2) is (x forward, y left), metres. With rho the distance and theta the
    bearing (+ = left):
      - |theta| <= aligned_deg: forward if rho > far, backward if rho < near, else stop;
      - otherwise turn towards the target: left-/right-forward when rho > far and
        |theta| <= arc_deg (turning while closing in), else turn-left / turn-right in place.
    Returns int32 (...,) indices of :data:`rspt_jax.sim.actions.ACTION_TABLE`.
    """
    rel_xy = jnp.asarray(rel_xy, jnp.float32)
    rho = jnp.linalg.norm(rel_xy, axis=-1)
    theta = jnp.rad2deg(jnp.arctan2(rel_xy[..., 1], rel_xy[..., 0]))
    aligned = jnp.abs(theta) <= aligned_deg
    left = theta > 0
    straight = jnp.where(rho > far, A.FORWARD, jnp.where(rho < near, A.BACKWARD, A.STOP))
    arc = (rho > far) & (jnp.abs(theta) <= arc_deg)
    turn = jnp.where(left, jnp.where(arc, A.LEFT_FORWARD, A.TURN_LEFT),
                     jnp.where(arc, A.RIGHT_FORWARD, A.TURN_RIGHT))
    return jnp.where(aligned, straight, turn).astype(jnp.int32)


# ----------------------------------------------------------------------------- rollouts
@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """Sizes of one experiment run (the command line's flags, :class:`PredictionArgs`).

    Attributes:
      num_envs: envs rolled out side by side per held-out family.
      train_envs: envs of the training family's rollout (None: ``num_envs``). An env runs one
        episode, or a few where one ends (target lost, time limit) and the env resets, so this
        sets about how many distinct paths the trained predictors see.
      steps: rollout steps per family.
      train_updates: supervised updates of the MDN-RNN and of the regression.
      batch: windows per predictor update.
      camera: depth image side, pixels.
      train_family: the family the predictors are trained on.
      nav_goal: how the scripted navigating target draws its goals (``EnvConfig.nav_goal``):
        "uniform" (anywhere in the arena) or "hide" (mostly just behind an obstacle as seen from
        the tracker, so that the path bends around it and the target can drop out of view).
      families: held-out families (names or .toml paths).
      history_len: H, past positions fed to the predictors.
      future_len: F, future positions predicted.
      kf_meas_std: the Kalman filter's measurement noise, m.
      kf_accel_std: the Kalman filter's acceleration noise, m/s^2.
      learning_rate: Adam learning rate of the trained predictors.
      seed: PRNG seed of the rollouts and the training.
      eval_chunk: held-out windows per evaluation call (memory only; results do not depend on it).
      log_every: updates per training log line.
    """

    num_envs: int = 32
    train_envs: int | None = None
    steps: int = 400
    train_updates: int = 1500
    batch: int = 256
    camera: int = 32
    train_family: str = scenes.TRAIN_FAMILY
    nav_goal: Literal["uniform", "hide"] = "uniform"
    families: tuple[str, ...] = UNSEEN_FAMILIES
    history_len: int = 10
    future_len: int = 10
    kf_meas_std: float = 0.3
    kf_accel_std: float = 1.0
    learning_rate: float = 3e-4
    seed: int = 0
    eval_chunk: int = 512
    log_every: int = 100

    def __post_init__(self):
        sizes = {"num_envs": self.num_envs, "steps": self.steps, "train_updates": self.train_updates,
                 "batch": self.batch, "camera": self.camera, "history_len": self.history_len,
                 "future_len": self.future_len, "eval_chunk": self.eval_chunk, "log_every": self.log_every}
        if self.train_envs is not None:
            sizes["train_envs"] = self.train_envs
        for name, v in sizes.items():  # named by their flags: the command line is where they come from
            if v < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be at least 1, got {v}")
        if self.nav_goal not in NAV_GOALS:
            raise ValueError(f"--nav-goal must be one of {', '.join(NAV_GOALS)}, got {self.nav_goal!r}")
        if not self.families:
            raise ValueError("--families is empty: name at least one held-out family")


def make_collect(env: TrackingEnv, pcfg: perception.PerceptionConfig, num_envs: int, steps: int):
    """``collect(key) -> record`` (jitted): dict of (T, N, ...) arrays of one rollout.

    Record keys: target_world (T,N,2), tracker_pose (T,N,3), est_world (T,N,2), found (T,N),
    local_map (T,N,40,40,2), done (T,N), visible (T,N) (target inside the fan after the step).
    The stepping is the training loop's (:func:`rspt_jax.sensing.sensing.step`), with the follower in
    place of the tracker policy and the env's scripted target.
    """
    sensor = sensing.Sensor(env=env, perception=pcfg)
    n = num_envs

    def step(carry: sensing.SenseState, key):
        es, pc = carry.env, carry.percept
        tq, gq = es.data.qpos[:, 0:3], es.data.qpos[:, 3:6]
        rel = jax.vmap(lambda p, g: groundtruth.relative_pose(p, g)[:2])(tq, gq)
        a0 = follower_action(rel)
        action = jnp.stack([a0, jnp.full_like(a0, A.STOP)], -1)
        nxt, stepped = sensing.step(sensor, carry, action, key)
        rec = {"target_world": gq[:, :2], "tracker_pose": tq, "est_world": sensing.estimated_target_world(pc),
               "found": pc.found, "local_map": pc.local_map, "done": stepped.done,
               "visible": stepped.visible}
        return nxt, rec

    @jax.jit
    def collect(key):
        k_env, k_p, k_roll = jax.random.split(key, 3)
        state = sensing.reset(sensor, jax.random.split(k_env, n), k_p)
        _, rec = jax.lax.scan(step, state, jax.random.split(k_roll, steps))
        return rec

    return collect


def windows_of(rec: dict, history_len: int, future_len: int) -> tuple[PredictionBatch, dict]:
    """Kept windows (>= 2 valid history rows, all F future rows valid) and rollout stats."""
    w = cut_windows(rec["target_world"], rec["tracker_pose"], rec["local_map"], rec["done"],
                    history_len, future_len, history_world=rec["est_world"],
                    history_valid=rec["found"])
    keep = (np.asarray(w.history_mask).sum(-1) >= 2) & np.asarray(w.future_mask).all(-1)
    idx = np.nonzero(keep)[0]
    kept = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[idx]), w)
    stats = {"windows": int(keep.size), "kept": int(idx.size),
             "found_rate": float(np.mean(rec["found"])), "visible_rate": float(np.mean(rec["visible"])),
             "episodes_ended": int(np.sum(rec["done"])), **path_bends(np.asarray(kept.future))}
    return kept, stats


def path_bends(future: np.ndarray, moving: float = 0.02) -> dict[str, float | int | None]:
    """How far the true futures (B, F, 2) bend: the angle, deg, between the target's first and last
    step of each future, over the windows moving >= ``moving`` m a step at both ends
    (``turn_windows`` of them): its median and the share above 45 deg. 0 for straight paths; what
    a constant-velocity predictor cannot follow. None where no window counts (F < 3: the first
    and last step overlap; or no window moves)."""
    if future.shape[1] < 3:
        return {"turn_windows": 0, "turn_deg_median": None, "turn_over_45": None}
    first, last = future[:, 1] - future[:, 0], future[:, -1] - future[:, -2]
    n1, n2 = np.linalg.norm(first, axis=-1), np.linalg.norm(last, axis=-1)
    ok = (n1 >= moving) & (n2 >= moving)
    if not ok.any():
        return {"turn_windows": 0, "turn_deg_median": None, "turn_over_45": None}
    cos = np.sum(first[ok] * last[ok], -1) / (n1[ok] * n2[ok])
    turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return {"turn_windows": int(ok.sum()), "turn_deg_median": float(np.median(turn)),
            "turn_over_45": float(np.mean(turn > 45.0))}


# ----------------------------------------------------------------------------- train / eval
def predictor_config(cfg: ExperimentConfig, kind: str) -> PredictorConfig:
    return PredictorConfig(kind=kind, history_len=cfg.history_len, future_len=cfg.future_len,
                           kf_meas_std=cfg.kf_meas_std, kf_accel_std=cfg.kf_accel_std,
                           learning_rate=cfg.learning_rate)


def train_predictor(cfg: ExperimentConfig, kind: str, data: PredictionBatch, key, log=print):
    """Trains ``kind`` ("mdn" / "regression") on ``data``; returns (params, history list)."""
    pcfg = predictor_config(cfg, kind)
    predictor = make_predictor(pcfg)
    k_init, k_train = jax.random.split(key)
    state = init_train_state(pcfg, predictor, k_init)
    update = make_update(pcfg, predictor)
    n_data = data.future.shape[0]
    chunk = max(1, min(cfg.log_every, cfg.train_updates))

    # A Python loop over one jitted update: on XLA:CPU the same update inside lax.scan
    # ran ~8x slower (measured 4.9 s vs 0.6 s per update at batch 256).
    @jax.jit
    def one(state, key, data_):
        idx = jax.random.randint(key, (cfg.batch,), 0, n_data)
        return update(state, jax.tree_util.tree_map(lambda x: x[idx], data_))

    hist, acc, t0 = [], [], time.time()
    for i, k in enumerate(jax.random.split(k_train, cfg.train_updates)):
        state, m = one(state, k, data)
        acc.append(m)
        if (i + 1) % chunk == 0 or i + 1 == cfg.train_updates:
            m = {k_: float(np.mean([float(a[k_]) for a in acc])) for k_ in acc[0]}
            acc = []
            m["update"] = i + 1
            hist.append(m)
            log(f"  [{kind}] update {i + 1}/{cfg.train_updates}: train nll {m['nll']:.3f} "
                f"fde {m['fde']:.2f} ({time.time() - t0:.0f}s)")
    return state.params, hist


def make_evaluate(cfg: ExperimentConfig, kind: str):
    """``evaluate(params, windows, key) -> metrics dict`` over all windows, chunked."""
    pcfg = predictor_config(cfg, kind)
    predictor = make_predictor(pcfg)
    ch = cfg.eval_chunk

    @jax.jit
    def chunk_metrics(params, b: PredictionBatch, key):
        g = predictor.predict(params, b.map, b.history, b.history_mask)
        ade, fde = gmm_lib.ade_fde(gmm_lib.mode(g), b.future, b.future_mask)
        samples = gmm_lib.sample(key, g, NUM_SAMPLES)
        min_ade, min_fde = gmm_lib.best_of_k_ade_fde(samples, b.future, b.future_mask)
        min_ade_comp, min_fde_comp = gmm_lib.best_of_k_ade_fde(gmm_lib.component_trajectories(g), b.future,
                                                    b.future_mask)
        weight = jnp.sum(b.future_mask[:, -1])
        return {"nll": gmm_lib.nll(g, b.future, b.future_mask), "ade": ade, "fde": fde,
                "min_ade": min_ade, "min_fde": min_fde, "min_ade_comp": min_ade_comp,
                "min_fde_comp": min_fde_comp}, weight

    def evaluate(params, windows: PredictionBatch, key) -> dict[str, float]:
        n = windows.future.shape[0]
        pad = (-n) % ch
        padded = jax.tree_util.tree_map(
            lambda x: jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)]), windows)
        sums, total = {}, 0.0
        for i, k in zip(range(0, n + pad, ch), jax.random.split(key, (n + pad) // ch)):
            b = jax.tree_util.tree_map(lambda x: x[i:i + ch], padded)
            m, w = chunk_metrics(params, b, k)
            w = float(w)
            for name, v in m.items():
                sums[name] = sums.get(name, 0.0) + float(v) * w
            total += w
        return {name: v / max(total, 1.0) for name, v in sums.items()} | {"n": int(n)}

    return evaluate


# ----------------------------------------------------------------------------- plot
def plot_frames(path: str, windows: PredictionBatch, params_mdn, cfg: ExperimentConfig,
                family: str, n_frames: int = 4, seed: int = 0) -> str:
    """Held-out frames: map + history (orange) + true future (red) + predicted density
    (green, mean over the F steps) of the MDN (top row) and the KF (bottom row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fut = np.asarray(windows.future)
    hmask = np.asarray(windows.history_mask)
    travel = np.linalg.norm(fut[:, -1] - fut[:, 0], axis=-1)
    cand = np.nonzero((hmask.sum(-1) >= cfg.history_len - 2) & (travel > 0.6))[0]
    if cand.size < n_frames:
        cand = np.arange(fut.shape[0])
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(cand, size=min(n_frames, cand.size), replace=False))
    b = jax.tree_util.tree_map(lambda x: x[pick], windows)
    mdn = make_predictor(predictor_config(cfg, "mdn"))
    kf = make_predictor(predictor_config(cfg, "kf"))
    gm = mdn.predict(params_mdn, b.map, b.history, b.history_mask)
    gk = kf.predict({}, b.map, b.history, b.history_mask)
    dens = {"MDN-RNN": np.asarray(gmm_lib.density_on_grid(gm)),
            "KF": np.asarray(gmm_lib.density_on_grid(gk))}
    nll_each = {"MDN-RNN": -np.asarray(gmm_lib.log_prob(gm, b.future)).mean(-1),
                "KF": -np.asarray(gmm_lib.log_prob(gk, b.future)).mean(-1)}
    fig, axes = plt.subplots(2, len(pick), figsize=(2.6 * len(pick), 5.6), squeeze=False)
    for r, name in enumerate(dens):
        for c in range(len(pick)):
            ax = axes[r, c]
            h, m = np.asarray(b.history[c]), np.asarray(b.history_mask[c])
            viz.draw_local_map(ax, b.map[c], target_xy=h[m][-1], history=h, history_mask=m,
                               density=dens[name][c])
            f = viz._ego_to_img(np.asarray(b.future[c]))
            ax.plot(f[:, 0], f[:, 1], "--", color="tab:red", lw=1.2)
            ax.plot(f[-1, 0], f[-1, 1], "x", color="tab:red", ms=6)
            # zoom on the tracker, history and future (a 1 s future spans only a few cells)
            pts = np.concatenate([np.zeros((1, 2)), h[m], np.asarray(b.future[c])])
            lo, hi = pts.min(0) - 1.5, pts.max(0) + 1.5
            half = max(float((hi - lo).max()) / 2, 3.0)
            mid = (lo + hi) / 2
            corners = viz._ego_to_img(np.array([mid - half, mid + half]))
            ax.set_xlim(corners[:, 0].min() - 0.5, corners[:, 0].max() + 0.5)
            ax.set_ylim(corners[:, 1].max() + 0.5, corners[:, 1].min() - 0.5)
            ax.set_title(f"{name}  NLL {nll_each[name][c]:.2f}", fontsize=8)
    fig.suptitle(f"held-out {family} (zoomed): tracker (blue), localised history (orange), true "
                 f"future (red dashed, x = t+F), predicted density over t+1..t+F (green)", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- driver
def markdown_tables(results: dict[str, Any], families) -> str:
    names = {m: PREDICTORS[m].label for m in METHODS}
    lines = ["| method | " + " | ".join(METRIC_LABELS) + " |", "|---|" + "---|" * len(METRICS)]
    for m in METHODS:
        a = results["average"][m]
        lines.append(f"| {names[m]} | " + " | ".join(f"{a[k]:.3f}" for k in METRICS) + " |")
    lines += ["", "| family | " + " | ".join(f"{names[m]} NLL / minFDE_5" for m in METHODS) + " |",
              "|---|" + "---|" * len(METHODS)]
    for fam in families:
        r = results["families"][fam]
        lines.append(f"| {fam} (n={r['mdn']['n']}) | "
                     + " | ".join(f"{r[m]['nll']:.3f} / {r[m]['min_fde']:.3f}" for m in METHODS) + " |")
    return "\n".join(lines)


def run(cfg: ExperimentConfig, out_dir: str | None = None, plot: str | None = None,
        log=print) -> dict[str, Any]:
    """The whole experiment; returns the results dict (also written as JSON to out_dir)."""
    t_start = time.time()
    key = jax.random.PRNGKey(cfg.seed)
    pcfg = perception.PerceptionConfig(history_length=cfg.history_len)
    cam = CameraConfig(height=cfg.camera, width=cfg.camera)

    def env_config(family):  # every rollout's env: the scripted navigating target, this camera
        return EnvConfig(family=family, target_mode="navigate", nav_goal=cfg.nav_goal, camera=cam)

    def rollout(family, k, num_envs=cfg.num_envs):
        t0 = time.time()
        env = TrackingEnv(env_config(family))
        rec = make_collect(env, pcfg, num_envs, cfg.steps)(k)
        rec = jax.tree_util.tree_map(np.asarray, rec)
        w, stats = windows_of(rec, cfg.history_len, cfg.future_len)
        stats["seconds"] = round(time.time() - t0, 1)
        log(f"rollout {family}: {stats}")
        return w, stats

    k_train_roll, k_eval_roll, k_fit, k_eval = jax.random.split(key, 4)
    train_w, train_stats = rollout(cfg.train_family, k_train_roll, cfg.train_envs or cfg.num_envs)
    if train_w.future.shape[0] == 0:
        raise RuntimeError("no training windows kept: more steps or envs needed")
    params = {m: {} for m in METHODS if not PREDICTORS[m].trainable}
    train_hist = {}
    trained = [m for m in METHODS if PREDICTORS[m].trainable]
    for kind, k in zip(trained, jax.random.split(k_fit, len(trained))):
        t0 = time.time()
        params[kind], train_hist[kind] = train_predictor(cfg, kind, train_w, k, log=log)
        train_hist[kind + "_seconds"] = round(time.time() - t0, 1)
    evaluators = {m: make_evaluate(cfg, m) for m in METHODS}
    results: dict[str, Any] = {"families": {}, "rollouts": {cfg.train_family: train_stats}}
    fit_w = jax.tree_util.tree_map(lambda x: x[:cfg.eval_chunk * 2], train_w)  # a subset
    results["train_fit"] = {m: evaluators[m](params[m], fit_w, k_eval) for m in METHODS}
    del train_w
    plot_data = None
    for fam, k in zip(cfg.families, jax.random.split(k_eval_roll, len(cfg.families))):
        w, stats = rollout(fam, k)
        results["rollouts"][fam] = stats
        results["families"][fam] = {m: evaluators[m](params[m], w, k_eval) for m in METHODS}
        if plot and plot_data is None:
            plot_data = (w, fam)
    results["average"] = {m: {k_: float(np.mean([results["families"][f][m][k_] for f in cfg.families]))
                              for k_ in METRICS + ("min_ade_comp", "min_fde_comp")} for m in METHODS}
    results["config"] = dataclasses.asdict(cfg)
    # what the rollouts ran with (the env and perception defaults of this code), for the record
    results["env_config"] = dataclasses.asdict(env_config(cfg.train_family))
    results["perception_config"] = dataclasses.asdict(pcfg)
    results["train_history"] = train_hist
    results["metric_notes"] = (
        "nll: masked mean negative log-likelihood per future step (nats, positions in metres); "
        "ade/fde: mode (MDN heaviest component per step; KF/regression mean); min_ade/min_fde: "
        f"best of {NUM_SAMPLES} trajectories sampled per step from each predictor's GMM; "
        "min_ade_comp/min_fde_comp: best of the MDN's K component means (= ade/fde for K=1); "
        "train_fit: the same metrics on (a subset of) the training windows. Averages are "
        "unweighted means over the unseen families.")
    if plot and plot_data is not None:
        results["plot"] = plot_frames(plot, plot_data[0], params["mdn"], cfg, plot_data[1], seed=cfg.seed)
    results["seconds"] = round(time.time() - t_start, 1)
    results["markdown"] = markdown_tables(results, cfg.families)
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        with open(os.path.join(out_dir, "metrics.json"), "w") as fh:
            json.dump(_json_safe(results), fh, indent=1, allow_nan=False)
    return results


def _json_safe(x):
    """``x`` with every float that is not finite (a metric over no windows) as None: JSON has no NaN."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


@dataclasses.dataclass(frozen=True)
class PredictionArgs(ExperimentConfig):
    """The experiment's command line: :class:`ExperimentConfig` and where its outputs go.

    Attributes:
      out_dir: folder of metrics.json.
      plot: write a figure of held-out frames (MDN vs KF) to this PNG (default: none).
    """

    out_dir: str = "runs/prediction/"
    plot: str | None = None


PROG = "python -m rspt_jax.evaluate.prediction"


def main(argv=None) -> int:
    try:
        ns = parse(PredictionArgs, argv, PROG, __doc__)
        for fam in (ns.train_family, *ns.families):
            scenes.load_family(fam)  # FamilyError (a ValueError) names the file and field
        cfg = ExperimentConfig(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(ExperimentConfig)})
        try:  # before the run, not after it
            os.makedirs(ns.out_dir, exist_ok=True)
            if not os.access(ns.out_dir, os.W_OK):
                raise PermissionError("permission denied")
        except OSError as e:
            raise ValueError(f"cannot write --out-dir {ns.out_dir}: {e.strerror or e}; pass a writable folder") from None
    except (UsageError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    res = run(cfg, out_dir=ns.out_dir, plot=ns.plot, log=lambda s: print(s, flush=True))
    print(res["markdown"])
    print(f"\nwrote {os.path.join(ns.out_dir, 'metrics.json')} ({res['seconds']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
