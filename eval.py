"""Evaluate trained trackers and baselines headless on the unseen scene families (AR / EL / SR).

    python eval.py --checkpoint runs/<name> [runs/<other> ...]
    python eval.py --method rule planner --episodes 50
    python eval.py --checkpoint runs/<name> --noise-table --render 2
    python eval.py --help

See :mod:`rspt_jax.evaluate.evaluate` for what runs and what is written. The command lives in the
package (:mod:`rspt_jax.evaluate.eval_cli`; installed as ``rspt-eval``): this file is its shim for a
checkout.
"""

import sys

if __name__ == "__main__":
    from rspt_jax.evaluate.eval_cli import console_main

    sys.exit(console_main(prog="eval.py"))
