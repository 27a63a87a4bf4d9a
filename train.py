"""Train the RSPT tracker (and the adversarial target) end to end in JAX.

    python train.py --small                 # newcomer run on a CPU (minutes)
    python train.py --num-envs 2048         # default scale, one GPU (all local GPUs if several)
    python train.py --resume runs/<name>    # continue after Ctrl-C / preemption
    python train.py --help                  # every flag

Writes ``runs/<name>/``: ``config.json`` (resolved config), ``metrics.csv``, TensorBoard events
(``tensorboard --logdir runs``) and ``checkpoints/`` (orbax, last 3; evaluate with
``python eval.py --checkpoint runs/<name>``).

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
    from rspt_jax.control.loop import make_mesh, make_train, shard_runner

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

    _, init, update = make_train(cfg)
    saver = ckpt.Checkpointer(run_dir, cfg)
    try:
        if run.resume is not None and saver.latest_step() is not None:
            _, runner = ckpt.restore(run_dir, cfg=cfg, init=init)
            print(f"resumed {run_dir} at update {int(runner.update)}")
        else:
            runner = jax.jit(init)(jax.random.PRNGKey(cfg.seed))
    except ckpt.CheckpointError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    if jax.device_count() > 1:
        runner = shard_runner(runner, make_mesh())
    step_fn = jax.jit(update, donate_argnums=0)

    start = int(jax.device_get(runner.update))
    end = cfg.num_updates if run.max_updates is None else min(cfg.num_updates, start + run.max_updates)
    if start >= end:
        print(f"{run_dir} is already at update {start} of {cfg.num_updates}; raise --total-env-steps to go on")
        return 0

    writer = csv_file = csv_writer = None
    if lead:
        from tensorboardX import SummaryWriter

        writer = SummaryWriter(run_dir)
        csv_path = os.path.join(run_dir, "metrics.csv")
        csv_file = open(csv_path, "a", newline="")
        new_csv = csv_file.tell() == 0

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
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                finite = bool(ckpt.params_finite(runner))
            except jax.errors.JaxRuntimeError as e:
                if ckpt.is_oom(e):
                    print(f"\ntrain.py: out of device memory with --num-envs {cfg.num_envs}: lower --num-envs "
                          f"(e.g. {max(cfg.num_envs // 2, 1)}) or --rollout-steps; last checkpoint: "
                          f"{_last(run_dir, last_saved)}", file=sys.stderr)
                    rc = 3
                    return rc
                raise
            bad = ckpt.nonfinite_metrics(metrics)
            if bad or not finite:
                what = ", ".join(bad) if bad else "parameters"
                print(f"\ntrain.py: non-finite values at update {i + 1} ({what}); stopped without saving this "
                      f"state. Last good checkpoint: {_last(run_dir, last_saved)}. Try a lower learning rate, "
                      f"e.g. --tracker-ppo.lr {cfg.tracker_ppo.lr / 3:.2g} --target-ppo.lr "
                      f"{cfg.target_ppo.lr / 3:.2g}, and resume with: {resume_hint}", file=sys.stderr)
                rc = 4
                return rc
            now = time.perf_counter()
            sps = cfg.steps_per_update / max(now - t_prev, 1e-9)
            t_prev = now
            u = i + 1
            if lead:
                bar.update(1)
                bar.set_postfix(sps=f"{sps:.0f}", ret=_fmt(metrics["episode/return_tracker"]),
                                succ=_fmt(metrics["episode/success"]), r=_fmt(metrics["step/reward_tracker"]))
                if u % run.log_every == 0 or u == end:
                    row = {"update": u, "env_steps": float(runner.env_steps), "env_steps_per_s": sps,
                           "wall_time": time.time(), **metrics}
                    for k, v in row.items():
                        if k not in ("update", "wall_time"):
                            writer.add_scalar(k, v, u)
                    if csv_writer is None:
                        csv_writer = csv.DictWriter(csv_file, fieldnames=list(row))
                        if new_csv:
                            csv_writer.writeheader()
                    csv_writer.writerow(row)
                    csv_file.flush()
                    if run.no_progress:
                        print(f"update {u}/{end} env_steps {row['env_steps']:.0f} sps {sps:.0f} "
                              f"return {_fmt(metrics['episode/return_tracker'])} "
                              f"success {_fmt(metrics['episode/success'])} "
                              f"reward/step {_fmt(metrics['step/reward_tracker'])}", flush=True)
            if u % run.checkpoint_every == 0 or u == end:
                last_saved = saver.save(runner)
            if stop["requested"]:
                last_saved = saver.save(runner)
                print(f"interrupted; resume with: {resume_hint}", file=sys.stderr)
                return 130
    except KeyboardInterrupt:
        # second Ctrl-C (or one during compile): save only a state whose buffers are still alive
        alive = not any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree_util.tree_leaves(runner))
        if alive and int(jax.device_get(runner.update)) > (last_saved or 0):
            last_saved = saver.save(runner)
        print(f"\ninterrupted; resume with: {resume_hint}" if last_saved is not None
              else "\ninterrupted before the first checkpoint; start again (nothing to resume)", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, old_handler)
        signal.signal(signal.SIGTERM, old_term)
        bar.close()
        saver.close()
        if writer is not None:
            writer.close()
            csv_file.close()
    if lead:
        print(f"done: {end} updates, {int(float(runner.env_steps))} env steps; run dir {run_dir}")
        with open(os.path.join(run_dir, "last_metrics.json"), "w") as f:
            json.dump(metrics, f, indent=2)
    return rc


def _last(run_dir: str, step) -> str:
    return f"{run_dir}/checkpoints/{step} (resume with: python train.py --resume {run_dir})" if step is not None \
        else "none (start again)"


def cli_default_name(cfg) -> str:
    from rspt_jax.control.cli import default_name

    return default_name(cfg)


if __name__ == "__main__":
    sys.exit(main())
