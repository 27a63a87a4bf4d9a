"""Train the RSPT tracker (and the adversarial target) end to end in JAX.

    python train.py --small                 # newcomer run on a CPU (minutes)
    python train.py --num-envs 2048         # default scale, one GPU (all local GPUs if several)
    python train.py --resume runs/<name>    # continue after Ctrl-C / preemption
    python train.py --help                  # every flag

A shim for a checkout: the command lives in the package, :mod:`rspt_jax.runs.train_cli`
(installed as ``rspt-train``), whose docstring says what a run writes, how several seeds and
several devices work, and how a run resumes.
"""

import sys

from rspt_jax.runs.train_cli import main

if __name__ == "__main__":
    sys.exit(main())
