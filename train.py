"""Train the RSPT tracker (and the adversarial target) end to end in JAX.

    python train.py --small                 # newcomer run on a CPU (minutes)
    python train.py --num-envs 2048         # default scale, one GPU (all local GPUs if several)
    python train.py --resume runs/<name>    # continue after Ctrl-C / preemption
    python train.py --help                  # every flag

Writes ``runs/<name>/``: ``config.json`` (resolved config), ``metrics.csv``, TensorBoard events
(``tensorboard --logdir runs``) and ``checkpoints/`` (orbax, last 3; evaluate with
``python eval.py --checkpoint runs/<name>``). An existing non-empty folder is never written by a
new run (``--resume`` one that holds checkpoints); on resume the log rows after the restored
update are dropped, so a crash or ``kill -9`` leaves every update logged once.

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

The command lives in the package (:mod:`rspt_jax.control.train_cli`; installed as ``rspt-train``):
this file is its shim for a checkout.
"""

import sys

from rspt_jax.control.train_cli import main

if __name__ == "__main__":
    sys.exit(main())
