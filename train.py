"""Train the RSPT tracker (and the adversarial target) end to end in JAX.

    python train.py --small                 # newcomer run on a CPU (minutes)
    python train.py --num-envs 2048         # default scale, one GPU (all local GPUs if several)
    python train.py --resume runs/<name>    # continue after Ctrl-C / preemption
    python train.py --help                  # every flag

Writes ``runs/<name>/``: ``config.json`` (resolved config), ``metrics.csv``, TensorBoard events
(``tensorboard --logdir runs``) and ``checkpoints/`` (orbax, last 3; evaluate with
``python eval.py --checkpoint runs/<name>``).

Several seeds in one program: ``--num-seeds S`` trains seeds ``--seed``, ``--seed`` + 1, ...
side by side (one compiled update vmapped over the seeds; each seed equals its single-seed
run). ``metrics.csv`` then has one row per update and seed with a ``seed`` column, TensorBoard
events and ``last_metrics.json`` go to ``runs/<name>/seed<s>/``, each checkpoint holds all
seeds, and each seed's policy export is ``runs/<name>/seed<s>/policy/`` (``eval.py
--checkpoint runs/<name>/seed<s>``; ``runs/<name>`` evaluates every seed). The progress line's
SPS is summed over seeds, its return and success are means over seeds.

Several local devices: the env batch is sharded over all of them (``--num-envs`` must be a
multiple of the device count). Several hosts: set ``RSPT_DISTRIBUTED=1`` and launch one process
per host with the usual ``jax.distributed`` environment (coordinator address, process count and
id, e.g. from SLURM or ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``);
``jax.distributed.initialize()`` is called first and the mesh spans every host's devices. Only
process 0 writes logs; all processes take part in checkpointing (untested: no multi-host here).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time


def main(argv: list[str] | None = None) -> int:
    if os.environ.get("RSPT_DISTRIBUTED") == "1":
        import jax

        jax.distributed.initialize()
    import jax

    # Recompiling the update takes minutes: keep compiled programs across runs
    from rspt_jax import enable_compilation_cache

    enable_compilation_cache()

    from rspt_jax.control import cli

    try:
        cfg, run = cli.parse(argv)
        cli.check(cfg, run, jax.device_count())
    except ValueError as e:  # includes FamilyError and UsageError
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    return train(cfg, run)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def train(cfg, run) -> int:
    import jax
    from tqdm import tqdm

    from rspt_jax.control import checkpoint as ckpt
    from rspt_jax.control import seeds
    from rspt_jax.control.loop import make_mesh, shard_runner

    lead = jax.process_index() == 0
    if run.resume is not None:
        run_dir = run.resume.rstrip("/")
    else:
        run_dir = os.path.join(run.runs_dir, run.name or cli_default_name(cfg))
        if ckpt.latest_step(run_dir) is not None:
            print(f"train.py: error: {run_dir} already holds checkpoints: pass --resume {run_dir} to continue "
                  "it, or pick another --name", file=sys.stderr)
            return 2
    if lead:
        ckpt.save_config(run_dir, cfg)
    resume_hint = f"python train.py --resume {run_dir}"

    _, init, update = seeds.make_seeded_train(cfg)
    saver = ckpt.Checkpointer(run_dir, cfg)
    try:
        if run.resume is not None and saver.latest_step() is not None:
            _, runner = ckpt.restore(run_dir, cfg=cfg, init=init)
            print(f"resumed {run_dir} at update {int(seeds.counter(runner.update))}")
        else:
            runner = jax.jit(init)(seeds.init_keys(cfg))
    except ckpt.CheckpointError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    if jax.device_count() > 1:
        runner = shard_runner(runner, make_mesh())
    step_fn = jax.jit(update, donate_argnums=0)

    start = int(seeds.counter(runner.update))
    end = cfg.num_updates if run.max_updates is None else min(cfg.num_updates, start + run.max_updates)
    if start >= end:
        print(f"{run_dir} is already at update {start} of {cfg.num_updates}; raise --total-env-steps to go on")
        return 0

    log = MetricsLog(run_dir, cfg) if lead else None

    # First Ctrl-C: finish the current update, save, stop. Second: abort at once.
    stop = {"requested": False}

    def on_sigint(signum, frame):
        if stop["requested"]:
            raise KeyboardInterrupt
        stop["requested"] = True
        print("\nCtrl-C/SIGTERM: saving after this update (press Ctrl-C again to abort without saving)", file=sys.stderr)

    old_handler = signal.signal(signal.SIGINT, on_sigint)
    old_term = signal.signal(signal.SIGTERM, on_sigint)  # preemption / timeout: save too
    bar = tqdm(total=end, initial=start, unit="upd", disable=run.no_progress or not lead, dynamic_ncols=True)
    if start == 0 and lead:
        print(f"compiling the update ({cfg.num_envs} envs x {cfg.rollout_steps} steps); "
              "this takes a while the first time", file=sys.stderr)
    last_saved = saver.latest_step()
    rc = 0
    t_prev = time.perf_counter()
    try:
        for i in range(start, end):
            try:
                runner, metrics = step_fn(runner)
                per_seed = seeds.split_metrics(metrics, cfg.num_seeds)
                metrics = per_seed[0] if cfg.num_seeds == 1 else _mean_over_seeds(per_seed)
                finite = bool(ckpt.params_finite(runner))
            except jax.errors.JaxRuntimeError as e:
                if ckpt.is_oom(e):
                    print(f"\ntrain.py: out of device memory with --num-envs {cfg.num_envs}: lower --num-envs "
                          f"(e.g. {max(cfg.num_envs // 2, 1)}) or --rollout-steps; last checkpoint: "
                          f"{_last(run_dir, last_saved)}", file=sys.stderr)
                    rc = 3
                    return rc
                raise
            bad = sorted({k for m in per_seed for k in ckpt.nonfinite_metrics(m)})
            if bad or not finite:
                what = ", ".join(bad) if bad else "parameters"
                print(f"\ntrain.py: non-finite values at update {i + 1} ({what}); stopped without saving this "
                      f"state. Last good checkpoint: {_last(run_dir, last_saved)}. Try a lower learning rate, "
                      f"e.g. --tracker-ppo.lr {cfg.tracker_ppo.lr / 3:.2g} --target-ppo.lr "
                      f"{cfg.target_ppo.lr / 3:.2g}, and resume with: {resume_hint}", file=sys.stderr)
                rc = 4
                return rc
            now = time.perf_counter()
            sps = cfg.num_seeds * cfg.steps_per_update / max(now - t_prev, 1e-9)  # summed over seeds
            t_prev = now
            u = i + 1
            if lead:
                bar.update(1)
                bar.set_postfix(sps=f"{sps:.0f}", ret=_fmt(metrics["episode/return_tracker"]),
                                succ=_fmt(metrics["episode/success"]), r=_fmt(metrics["step/reward_tracker"]))
                if u % run.log_every == 0 or u == end:
                    env_steps = seeds.counter(runner.env_steps)
                    log.write(u, env_steps, sps, per_seed)
                    if run.no_progress:
                        print(f"update {u}/{end} env_steps {env_steps:.0f} sps {sps:.0f} "
                              f"return {_fmt(metrics['episode/return_tracker'])} "
                              f"success {_fmt(metrics['episode/success'])} "
                              f"reward/step {_fmt(metrics['step/reward_tracker'])}"
                              + (f" ({cfg.num_seeds} seeds: sps summed, others mean)" if cfg.num_seeds > 1 else ""),
                              flush=True)
            if u % run.checkpoint_every == 0 or u == end:
                last_saved = saver.save(runner)
            if stop["requested"]:
                last_saved = saver.save(runner)
                print(f"interrupted; resume with: {resume_hint}", file=sys.stderr)
                return 130
    except KeyboardInterrupt:
        # second Ctrl-C (or one during compile): save only a state whose buffers are still alive
        alive = not any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree_util.tree_leaves(runner))
        if alive and int(seeds.counter(runner.update)) > (last_saved or 0):
            last_saved = saver.save(runner)
        print(f"\ninterrupted; resume with: {resume_hint}" if last_saved is not None
              else "\ninterrupted before the first checkpoint; start again (nothing to resume)", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, old_handler)
        signal.signal(signal.SIGTERM, old_term)
        bar.close()
        saver.close()
        if log is not None:
            log.close()
    if lead:
        print(f"done: {end} updates, {int(seeds.counter(runner.env_steps))} env steps"
              + (f" per seed ({cfg.num_seeds} seeds)" if cfg.num_seeds > 1 else "") + f"; run dir {run_dir}")
        for folder, m in zip(MetricsLog.seed_folders(run_dir, cfg), per_seed):
            with open(os.path.join(folder, "last_metrics.json"), "w") as f:
                json.dump(m, f, indent=2)
    return rc


class MetricsLog:
    """``metrics.csv`` and TensorBoard events of a run (process 0 only).

    One seed: one csv row per logged update (``update, env_steps, env_steps_per_s, wall_time``
    and the update's metrics), events in the run directory. Several seeds (long format, for
    ``pandas.read_csv(...).pivot(index="update", columns="seed", values=...)`` or
    ``groupby("seed")``): one row per logged update and seed, with a ``seed`` column (the seed's
    value, as in its ``seed<s>/`` folder) after ``update``; ``env_steps`` and ``env_steps_per_s``
    are that seed's own (sum the rows of an update for the total); events per seed in
    ``seed<s>/`` (TensorBoard shows each seed as a run).
    """

    def __init__(self, run_dir: str, cfg):
        from tensorboardX import SummaryWriter

        from rspt_jax.control import seeds

        self.cfg = cfg
        self.seed_values = [None] if cfg.num_seeds == 1 else list(seeds.seed_values(cfg))
        self.writers = [SummaryWriter(d) for d in self.seed_folders(run_dir, cfg)]
        self.file = open(os.path.join(run_dir, "metrics.csv"), "a", newline="")
        self.new_file = self.file.tell() == 0
        self.csv = None

    @staticmethod
    def seed_folders(run_dir: str, cfg) -> list[str]:
        """Where each seed's events and ``last_metrics.json`` go: the run dir for one seed."""
        if cfg.num_seeds == 1:
            return [run_dir]
        from rspt_jax.control import seeds

        return [os.path.join(run_dir, seeds.SEED_DIR.format(s)) for s in seeds.seed_values(cfg)]

    def write(self, update: int, env_steps: float, sps: float, per_seed: list[dict]) -> None:
        """Logs one update: ``sps`` summed over seeds, ``per_seed`` metrics in seed order."""
        for seed, writer, metrics in zip(self.seed_values, self.writers, per_seed):
            row = {"update": update, **({} if seed is None else {"seed": seed}), "env_steps": env_steps,
                   "env_steps_per_s": sps / self.cfg.num_seeds, "wall_time": time.time(), **metrics}
            for k, v in row.items():
                if k not in ("update", "seed", "wall_time"):
                    writer.add_scalar(k, v, update)
            if self.csv is None:
                self.csv = csv.DictWriter(self.file, fieldnames=list(row))
                if self.new_file:
                    self.csv.writeheader()
            self.csv.writerow(row)
        self.file.flush()

    def close(self) -> None:
        for w in self.writers:
            w.close()
        self.file.close()


def _mean_over_seeds(per_seed: list[dict]) -> dict:
    return {k: sum(m[k] for m in per_seed) / len(per_seed) for k in per_seed[0]}


def _last(run_dir: str, step) -> str:
    return f"{run_dir}/checkpoints/{step} (resume with: python train.py --resume {run_dir})" if step is not None \
        else "none (start again)"


def cli_default_name(cfg) -> str:
    from rspt_jax.control.cli import default_name

    return default_name(cfg)


if __name__ == "__main__":
    sys.exit(main())
