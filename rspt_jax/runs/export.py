"""``python -m rspt_jax.runs.export runs/<name> [--step N] [--out DIR]`` (installed as
``rspt-export``): writes the policy export of a saved checkpoint (the trained networks alone, a few
MB; :mod:`rspt_jax.runs.policy_export`), by default to ``runs/<name>/policy``.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from typing import Annotated

import tyro

from rspt_jax.cli_style import UsageError, parse
from rspt_jax.runs import seeds
from rspt_jax.runs.checkpoint import restore
from rspt_jax.runs.policy_export import export_policies, export_policy
from rspt_jax.runs.runfiles import POLICY_DIR, CheckpointError

PROG = "python -m rspt_jax.runs.export"


@dataclasses.dataclass(frozen=True)
class ExportArgs:
    """Export the trained networks of a run from a checkpoint (small; for eval.py and deploy).

    Attributes:
      run_dir: the run directory train.py wrote (runs/<name>).
      step: update to export (default: the latest).
      out: output directory (default: <run_dir>/policy, or <run_dir>/policy-<step> with --step; a
        multi-seed run writes <dir>/seed<s>/policy[-<step>] per seed, <dir> = --out or <run_dir>).
    """

    run_dir: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RUN_DIR")]
    step: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    try:
        ns = parse(ExportArgs, argv, prog, ExportArgs.__doc__.split("\n\n")[0])
    except UsageError as e:
        print(f"export: error: {e}", file=sys.stderr)
        return 2

    name = POLICY_DIR if ns.step is None else f"{POLICY_DIR}-{ns.step}"
    try:
        cfg, runner = restore(ns.run_dir, step=ns.step)
        if cfg.num_seeds == 1 and ns.out is not None:
            outs = [export_policy(ns.out, cfg, runner)]
        else:
            outs = export_policies(ns.out or ns.run_dir, cfg, runner, name)
    except (CheckpointError, OSError) as err:
        print(f"export: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(f"wrote {', '.join(outs)} (update {int(seeds.counter(runner.update))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
