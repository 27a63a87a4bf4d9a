"""Steps-per-second benchmark of the pipeline stages, on whatever device JAX sees, with
the floor each stage cannot beat on that device.

    python -m rspt_jax.bench.bench                       # all stages, default sizes
    python -m rspt_jax.bench.bench --stages physics depth --num-envs 256 2048 8192 \\
        --depth-sizes 32 64 --json bench.json --plot bench.png
    python -m rspt_jax.bench.bench --stages predictor --predictor mdn kf regression
    python -m rspt_jax.bench.bench --plot-from bench.json --plot bench.png   # no measuring

One env step = one 0.1 s control step of both agents. Each stage is a jitted
``lax.scan`` of ``--steps`` env steps over ``num_envs`` environments (tracker actions
random, target scripted); compile time is measured apart, a warm-up call is excluded,
then ``--repeats`` timed calls give the median and spread. Peak device memory is read
from the device's allocator where it reports one.

Stages (each env stage includes the ones before it):
- ``physics``: MJX physics, rewards, lost/truncation checks, auto-reset with new layouts.
- ``depth``: + the tracker's depth and hit-id image by the analytic ray caster
  (``--casters prism general`` compares the two casters of sim/camera.py).
- ``depth_mjx``: physics + the same image by vmapped ``mjx.ray`` (for comparison only; it
  skips cylinders, so it does less work than ``depth``).
- ``perception``: depth + target localisation, grid-map update and readout, history.
- ``policies``: the acting rollout of training: perception + MDN-RNN prediction + both
  policies (adversarial target); ``--steps`` is the rollout length.
- ``train``: the whole update of ``make_train``: rollout + GAE + PPO of both agents +
  predictor update.
- ``predictor`` (apart, in samples/s, not env steps/s): the trajectory predictor of
  ``--predictor`` kinds alone on random inputs of the training shapes: the forward pass
  ``predict(params, map, history, mask) -> GMM`` at batch ``num_envs`` (what the rollout
  runs per env step; ``--steps`` forwards per timed call) and the jitted supervised update
  (``predict.trainer.make_update`` with its optax optimizer) at ``--predictor-batch``
  windows (``TrainConfig.predictor_batch``, the windows the loop cuts per predictor update;
  ``--predictor-updates`` updates per timed call; the Kalman filter has no update).
- ``brax_ppo`` (apart, not in the default list): Brax's own PPO
  (``brax.training.agents.ppo.train``) on the Brax view of the env (``rspt_jax.rl.brax_env``:
  tracker only, scripted target, Brax's default MLPs on ``[Vis_t, M0_t]``), each update one
  ``--steps`` rollout of every env and 4 epochs x 4 minibatches as ours; SPS from Brax's own
  ``training/sps`` of ``--repeats`` updates after the first (compiling) one. Beside ``train``
  it shows what our loop's single program gains over a generic trainer on the same env.

Floors: before the stages, small jitted micro-benchmarks (timed the same way) measure the
device's fp32 elementwise rate (ops/s), memory bandwidth (bytes/s) and matmul rate (FLOP/s,
fp32 at default precision; bf16 too off CPU); they go into the JSON header as ``rates``.
Each row then gets ``floor_sps = 1 / sum_i(work_i / rate_i)`` over the work one env step
(or one predictor sample) must do, counted from the configs (see :func:`env_stage_work`
and the ``*_per_step`` functions), and ``floor_basis``, which names each term's work and
rate. A floor is a lower bound on the time, so an upper bound on the SPS; "% of floor" is
how close the stage comes. ``--no-floors`` skips all this. Work per env step, by part:
physics: one env's ``mjx.Data`` bytes read + written per substep, over the bandwidth (a
loose lower bound: it ignores the solver's compute and intermediates); depth rays: pixels x
primitives x ``RAY_OPS_PER_TEST`` elementwise ops; grid map: bytes of the scatter (one cell
per pixel, one per free-space sample per image column) and of the readout gather; networks:
matmul FLOPs of the forward of both policies and the predictor; learning: 3 x those FLOPs x
PPO epochs per agent, plus the predictor update per env step.

``--plot PATH`` draws SPS against num_envs (log-log, one line per stage and depth, floors
dashed in the same colour) from the rows just measured; ``--plot-from JSON --plot PATH``
draws from a file written by ``--json`` (older files without floors too) and measures
nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
import sys
import time
from typing import Callable

import jax

from rspt_jax.bench.bench_plot import _plot_title, plot_rows
from rspt_jax.bench.bench_stages import (BRAX_STAGE, PREDICTOR_STAGE, SAMPLES_UNIT, STAGES, TRAIN_STAGES, BenchArgs,
                                         _row_caster, apply_overrides, time_brax_stage, time_predictor_stage,
                                         time_stage, time_train_stage)
from rspt_jax.bench.floors import _si, floor_basis, floor_sps, measure_rates
from rspt_jax.cli_style import UsageError, check_choices, parse
from rspt_jax.predict import PREDICTORS
from rspt_jax.rl.config import TrainConfig
from rspt_jax.sim.camera import CASTERS, CameraConfig, resolve_caster
from rspt_jax.sim.env import EnvConfig


# ============================================================================= CLI
def _load_rows(path: str) -> tuple[dict, list]:
    """(header, rows) of a JSON written by ``--json``; ValueError with the reason if not."""
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as e:
        raise ValueError(f"cannot read {path!r}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path!r} is not JSON: {e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise ValueError(f"{path!r} has no 'rows' list: expected a file written by --json")
    return data.get("header") or {}, data["rows"]


def _finish_row(row: dict, rates: dict | None) -> dict:
    """Replaces the row's ``_work`` terms by ``floor_sps`` and ``floor_basis``."""
    work = row.pop("_work", None)
    if work is not None and rates:
        row["floor_sps"] = floor_sps(work, rates)
        row["floor_basis"] = floor_basis(work, rates)
    return row


def _print_row(tag: str, row: dict) -> None:
    peak = f"{row['peak_bytes'] / 2**20:9.0f}" if row.get("peak_bytes") else f"{'-':>9}"
    fl = row.get("floor_sps")
    floor = f"{fl:14,.0f}" if fl else f"{'-':>14}"
    pct = f"{100 * row['sps_median'] / fl:7.2f}" if fl else f"{'-':>7}"
    print(f"{tag} {row['sps_median']:12,.0f} {row['sps_min']:12,.0f} {row['sps_max']:12,.0f} {floor} {pct} "
          f"{row['compile_s']:9.1f} {peak}", flush=True)


PROG = "python -m rspt_jax.bench.bench"
_CHOICES = {"stages": list(STAGES) + list(TRAIN_STAGES) + [PREDICTOR_STAGE, BRAX_STAGE],
            "casters": list(CASTERS), "predictor": list(PREDICTORS)}


def parse_args(argv=None) -> BenchArgs:
    """The command line as :class:`BenchArgs`; UsageError (one line) for anything it cannot run."""
    ns = parse(BenchArgs, argv, PROG, __doc__)
    for name, allowed in _CHOICES.items():
        check_choices(f"--{name.replace('_', '-')}", getattr(ns, name), allowed)
    if ns.plot:
        out_dir = os.path.dirname(os.path.abspath(ns.plot))
        if not os.path.isdir(out_dir):
            raise UsageError(f"--plot {ns.plot}: directory {out_dir} does not exist")
    if ns.plot_from and not ns.plot:
        raise UsageError("--plot-from needs --plot PATH (the PNG to write)")
    if (min(ns.num_envs, default=0) < 1 or ns.steps < 1 or ns.repeats < 1 or min(ns.predictor_batch, default=0) < 1
            or ns.predictor_updates < 1 or ns.num_seeds < 1):
        raise UsageError("--num-envs, --steps, --repeats, --predictor-batch, --predictor-updates and --num-seeds "
                         "must be positive")
    if min(ns.depth_sizes, default=0) < 1:
        raise UsageError("--depth-sizes must be positive")
    try:
        apply_overrides(TrainConfig(), ns.sets)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return ns


def main(argv=None) -> int:
    """Runs the benchmark the command line asks for; exit 2 with one line for a bad one."""
    try:
        args = parse_args(argv)
        if args.plot_from:
            try:
                header, rows = _load_rows(args.plot_from)
                plot_rows(rows, args.plot, _plot_title(header))
            except ValueError as e:
                raise UsageError(f"--plot-from: {e}") from None
            print(f"wrote {args.plot}")
            return 0
    except UsageError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    header = {"device": getattr(dev, "device_kind", str(dev)), "platform": dev.platform,
              "jax": jax.__version__, "python": platform.python_version(),
              "date": time.strftime("%Y-%m-%d"), "command": " ".join(sys.argv)}
    print(f"# {header['device']} ({header['platform']}), jax {header['jax']}, {header['date']}")
    rates = None
    if args.floors:
        try:
            rates = measure_rates()
        except Exception as e:  # noqa: BLE001 - e.g. out of memory: measure without floors
            print(f"# rates: micro-benchmarks failed ({type(e).__name__}: {str(e)[:200]}); no floors", flush=True)
        else:
            header["rates"] = rates
            bf16 = rates["matmul_bf16_flop_s"]
            print(f"# rates: fp32 elementwise {_si(rates['elementwise_ops_s'])}op/s, memory "
                  f"{_si(rates['mem_bytes_s'])}B/s, matmul fp32 {_si(rates['matmul_f32_flop_s'])}FLOP/s, "
                  f"bf16 {_si(bf16) + 'FLOP/s' if bf16 else '-'}", flush=True)
    print(f"{'stage':<12} {'envs':>6} {'depth':>5} {'pairs':>5} {'sub':>3} {'SPS median':>12} {'min':>12} "
          f"{'max':>12} {'floor':>14} {'% floor':>7} {'compile s':>9} {'peak MiB':>9}")
    rows = []

    def save() -> None:
        """Rewrites ``--json`` (to a temporary file, then renamed: a kill never leaves half a file)."""
        if args.json:
            tmp = args.json + ".tmp"
            with open(tmp, "w") as f:
                json.dump({"header": header, "rows": rows}, f, indent=2)
            os.replace(tmp, args.json)

    save()

    def record(tag: str, fn: Callable[[], dict], failed: dict) -> None:
        try:
            row = _finish_row(fn(), rates)
        except Exception as e:  # noqa: BLE001 - report and go on (e.g. out of memory)
            row = {**failed, "error": f"{type(e).__name__}: {str(e)[:200]}"}
            print(f"{tag} failed: {row['error']}", flush=True)
            rows.append(row)
            save()
            return
        rows.append(row)
        save()
        _print_row(tag, row)

    for stage in args.stages:
        if stage == PREDICTOR_STAGE:
            print(f"# {PREDICTOR_STAGE} rows: samples/s (not env steps/s); envs = batch; "
                  f"fwd at batch num_envs, upd at --predictor-batch", flush=True)
            for kind in args.predictor:
                pcfg = dataclasses.replace(TrainConfig().predictor, kind=kind)
                jobs = [("forward", n) for n in args.num_envs]
                jobs += [("update", b) for b in args.predictor_batch] if PREDICTORS[kind].trainable else []
                for mode, b in jobs:
                    name = f"pred/{kind[:3]}/{'fwd' if mode == 'forward' else 'upd'}"
                    tag = f"{name:<12} {b:>6} {'-':>5} {'-':>5} {'-':>3}"
                    record(tag, functools.partial(time_predictor_stage, pcfg, mode, b, args),
                           {"stage": stage, "kind": kind, "mode": mode, "num_envs": b if mode == "forward" else None,
                            "batch": b, "unit": SAMPLES_UNIT})
            continue
        if stage == BRAX_STAGE:
            print(f"# {BRAX_STAGE} rows: brax.training.agents.ppo.train on rspt_jax.rl.brax_env (Brax's MLPs, tracker "
                  f"only, scripted target); one update = --steps steps of every env, 4 epochs x 4 minibatches; "
                  f"SPS from Brax's training/sps, the first (compiling) update left out", flush=True)
            for size in args.depth_sizes:
                for n in args.num_envs:
                    tag = f"{stage:<12} {n:>6} {size:>5} {8:>5} {EnvConfig().substeps:>3}"
                    record(tag, functools.partial(time_brax_stage, n, size, args),
                           {"stage": stage, "num_envs": n, "depth": size})
            continue
        renders = stage in TRAIN_STAGES or STAGES[stage][1]
        sizes = args.depth_sizes if renders else (None,)
        physics = [(8, EnvConfig().substeps)] if renders else [(g, s) for g in args.max_geom_pairs for s in args.substeps]
        # casters by the one they resolve to on this backend ("auto" and "prism" are one on a GPU)
        casters = tuple(dict.fromkeys(resolve_caster(c) for c in args.casters)) \
            if renders and stage != "depth_mjx" else (CameraConfig().caster,)
        for size in sizes:
            for caster in casters:
                for mgp, sub in physics:
                    for n in args.num_envs:
                        name = stage + (f"/{caster[:3]}" if len(casters) > 1 else "")
                        tag = f"{name:<12} {n:>6} {size or '-':>5} {mgp:>5} {sub:>3}"
                        if stage in TRAIN_STAGES:
                            fn = functools.partial(time_train_stage, stage, n, size, args, caster)
                        else:
                            fn = functools.partial(time_stage, stage, n, size, args, mgp, sub, caster)
                        record(tag, fn, {"stage": stage, "num_envs": n, "depth": size, "max_geom_pairs": mgp,
                                         "substeps": sub, "caster": _row_caster(stage, size, caster)})
    save()
    if args.plot:
        try:
            plot_rows(rows, args.plot, _plot_title(header))
            print(f"wrote {args.plot}")
        except ValueError as e:
            print(f"no plot: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
