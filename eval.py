"""Evaluate trained trackers and baselines headless on the unseen scene families (AR / EL / SR).

    python eval.py --checkpoint runs/<name> [runs/<other> ...]
    python eval.py --method rule planner --episodes 50
    python eval.py --checkpoint runs/<name> --noise-table --render 2
    python eval.py --help

See :mod:`rspt_jax.evaluate.evaluate` for what runs and what is written.
"""

import sys

if __name__ == "__main__":
    from rspt_jax import enable_compilation_cache
    from rspt_jax.evaluate.eval_cli import main

    enable_compilation_cache()  # a family's rollout compiles once per config, then loads from disk
    sys.exit(main())
