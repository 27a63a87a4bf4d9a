"""``eval.py``'s command line: flags, checks that fail before anything compiles, the tables
and files it writes (the library it drives is :mod:`rspt_jax.evaluate.evaluate`).

    python eval.py --checkpoint runs/<name> [runs/<other> ...]     # trained policies
    python eval.py --method rule planner                           # VT+Rule, VT+Planner baselines
    python eval.py --merge runs/*/eval.json --out DIR              # join tables of earlier calls
    python eval.py --checkpoint runs/<name> --ablate map pred:unknown   # inputs blanked at evaluation
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
from collections.abc import Sequence
from typing import Annotated

import tyro

from rspt_jax import enable_compilation_cache
from rspt_jax.cli_style import UsageError, check_choices, parse
from rspt_jax.evaluate import ablate as ablate_lib
from rspt_jax.evaluate import controllers, protocols
from rspt_jax.evaluate import metrics as M
from rspt_jax.evaluate.evaluate import (
    BASELINES,
    NOISE_ROWS,
    EvalSpec,
    Method,
    baseline,
    check_ablation,
    eval_config,
    evaluate,
    family_label,
    load_trained,
    noise_reaches,
    run_dir_of,
    run_label,
    write_episodes,
    write_tables,
)
from rspt_jax.evaluate.viz import plot_sr, render_gifs
from rspt_jax.methods import METHODS
from rspt_jax.rl import config
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import policy_export as pe
from rspt_jax.runs import runfiles
from rspt_jax.runs.config_codec import apply_overrides
from rspt_jax.runs.runfiles import CheckpointError
from rspt_jax.sim import scenes
from rspt_jax.sim.env import resolve_slots


# ----------------------------------------------------------------------------- command line
@dataclasses.dataclass
class EvalArgs:
    """Headless evaluation on the unseen scene families (AR/EL/SR).

    Attributes:
      checkpoint: run directories written by train.py (runs/<name>) or their policy/ exports; one
        table row each (a multi-seed run: one row per seed).
      method: baselines 'rule' (VT+Rule) and/or 'planner' (VT+Planner) without --checkpoint; with a
        checkpoint an optional check of the run's method (one of ``rspt_jax.methods.METHODS``).
      families: family names or paths of family .toml files (default: the six unseen).
      protocol: evaluation protocol (rspt_jax.evaluate.protocols), open_v1 or cluttered_v2: the
        family files, the target and the detector.
      episodes: episodes per family (envs run side by side).
      seed: base seed (family i uses seed + i).
      episode_length: override the config's episode length.
      depth_noise: ICL-NUIM depth noise on.
      pose_noise: Gaussian pose noise on.
      noise_table: rows clean / depth / pose / depth+pose (Table 4).
      sample: sample the policy's actions (default greedy argmax).
      ablate: replace trained trackers' inputs at evaluation by a value of no information, after the
        predictor has read the real ones (rspt_jax.evaluate.ablate): INPUT or INPUT:MODE, INPUT one of
        map, pred, vis; MODE zero (all zeros; the default) or unknown (map: every cell unobserved,
        occupancy 0.5; pred: the target staying at its last position, equal weights, the predictor's
        largest std; vis: a target never seen and lost for lost_steps). Rows and files are named by it.
      overrides: KEY=VALUE changes of every evaluated config (a dotted TrainConfig field), applied
        after the protocol, for diagnostics: perception.gridmap.exclusion=drop (another map rule),
        perception.localize.detector.noise_enabled=false
        perception.localize.detector.min_visible_fraction=0 (a perfect detector under cluttered_v2),
        env.nav_goal=hide env.nav_speed=0.8,1.5 (a tuple as comma-separated values). Rows and
        files are named by them.
      render: GIFs of N episodes per family + SR plot.
      camera: baselines only: square camera size in pixels (default 64).
      out: output folder (default: RUN_DIR/eval, or runs/eval for baselines).
      merge: evaluate nothing: join eval.json tables of earlier calls (e.g. one process per family on
        one GPU, so that the compiles run in parallel) into one table in the --out folder (their
        families and episodes, whatever --families / --episodes say).
    """

    checkpoint: Annotated[tuple[str, ...], tyro.conf.arg(metavar="RUN_DIR [RUN_DIR ...]")] = ()
    method: Annotated[tuple[str, ...], tyro.conf.arg(metavar="M [M ...]")] = ()
    families: Annotated[tuple[str, ...], tyro.conf.arg(metavar="F [F ...]")] = tuple(scenes.UNSEEN_FAMILIES)
    protocol: str = protocols.DEFAULT
    episodes: int = 50
    seed: int = 0
    episode_length: Annotated[int | None, tyro.conf.arg(metavar="STEPS")] = None
    depth_noise: bool = False
    pose_noise: bool = False
    noise_table: bool = False
    sample: bool = False
    ablate: Annotated[tuple[str, ...], tyro.conf.arg(metavar="INPUT[:MODE] ...")] = ()
    overrides: Annotated[tuple[str, ...], tyro.conf.arg(name="set", metavar="KEY=VALUE ...")] = ()
    render: Annotated[int, tyro.conf.arg(metavar="N")] = 0
    camera: Annotated[int | None, tyro.conf.arg(metavar="PX")] = None
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    merge: Annotated[tuple[str, ...], tyro.conf.arg(metavar="JSON [JSON ...]")] = ()


def parse_args(argv: Sequence[str] | None = None, prog: str = "eval.py") -> EvalArgs:
    """The command line as :class:`EvalArgs`; UsageError (one line) for a bad one."""
    ns = parse(EvalArgs, argv, prog, "Headless evaluation on the unseen scene families (AR/EL/SR).")
    check_choices("--protocol", ns.protocol, sorted(protocols.PROTOCOLS))
    try:
        apply_overrides(config.TrainConfig(), ns.overrides)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return ns


def merge(ns, log=print) -> dict:
    """``--merge``: reads the tables, writes the joined one (and its SR plot) to ``--out``."""
    if ns.checkpoint or ns.method:
        raise UsageError("--merge joins finished tables: drop --checkpoint / --method")
    evaluating = [f for f, on in (("--noise-table", ns.noise_table), ("--depth-noise", ns.depth_noise),
                                  ("--pose-noise", ns.pose_noise), ("--render", ns.render), ("--sample", ns.sample),
                                  ("--ablate", ns.ablate), ("--set", ns.overrides))
                  if on]
    if evaluating:
        raise UsageError(f"--merge joins finished tables and evaluates nothing: drop {evaluating[0]}")
    tables = []
    for path in ns.merge:
        try:
            with open(path) as f:
                tables.append(M.from_json(f.read()))
        except OSError as e:
            raise UsageError(f"--merge: cannot read {path}: {e.strerror}") from None
        except ValueError as e:
            raise UsageError(f"--merge: {path} is {e}; pass eval.json files written by eval.py") from None
    try:
        table = M.merge_tables(tables)
    except ValueError as e:
        raise UsageError(f"--merge: {e}; pass each (method, family) once") from None
    out = ns.out or os.path.join("runs", "eval")
    log(M.to_markdown(table))
    try:
        paths = write_tables(table, out) + [plot_sr(table, os.path.join(out, "eval_sr.png"))]
    except OSError as e:
        raise UsageError(f"--merge: cannot write to {out}: {e.strerror}; pass another --out") from None
    log("wrote " + ", ".join(paths))
    return table


def _check_families(families: Sequence[str], cfgs: Sequence[config.TrainConfig]) -> None:
    seen = set()
    for cfg in cfgs:
        for fam in families:
            env_cfg = eval_config(cfg, fam).env
            key = (fam, env_cfg.num_box_slots, env_cfg.num_cylinder_slots)
            if key not in seen:  # FamilyError names the file / field / known families
                scenes.load_family(fam, resolve_slots(env_cfg))
                seen.add(key)
    labels = [family_label(f) for f in families]
    if len(set(labels)) != len(labels):
        raise UsageError(f"--families has duplicate names {labels}: give each family once")


def _check_noise(m: Method, depth: bool, pose: bool, table: bool, where: str) -> None:
    reach = noise_reaches(m)
    asked = [n for n, on in (("depth", depth or table), ("pose", pose or table)) if on]
    dead = [n for n in asked if not reach[n]]
    if dead:
        ctrl = controllers.get(m.kind)
        flag = "--noise-table" if table else " ".join(f"--{n}-noise" for n in dead)
        other = [b for b in BASELINES if b != m.kind and all(controllers.get(b).reaches(m.cfg)[n] for n in dead)]
        raise UsageError(f"{flag} cannot change {m.label}: {where} {ctrl.no_noise_why(m.cfg)}; drop {flag} for it"
                         + (f" or evaluate --method {other[0]} / a checkpoint" if not ctrl.trained and other else ""))


def _ablation(ns) -> ablate_lib.Ablation:
    try:
        return ablate_lib.parse(ns.ablate)
    except ValueError as e:
        raise UsageError(f"--{e}") from None


def _check_ablation(m: Method, ablation: ablate_lib.Ablation, where: str) -> None:
    try:
        check_ablation(m, EvalSpec(ablate=ablate_lib.names(ablation)))
    except ValueError as e:
        raise UsageError(f"--ablate: {e}; drop --ablate for {where}") from None


def _expand_seeds(paths: list[str]) -> list[str]:
    """``--checkpoint`` paths with each multi-seed run directory replaced by its seeds' folders
    (``runs/<name>/seed<s>``, one policy each); with its checkpoints or without them (its config
    and the seeds' policy exports, as a run copied back from a GPU)."""
    out = []
    for path in paths:
        multi = (os.path.isdir(path) and pe.policy_dir(path) is None
                 and (ckpt.latest_step(path) is not None or os.path.isfile(os.path.join(path, runfiles.CONFIG_FILE))))
        out.extend((ckpt.seed_dirs(path) or [path]) if multi else [path])
    return out


def load_methods(ns) -> list[Method]:
    """Checks the command line (cheap, nothing compiled) and loads the checkpoints."""
    if ns.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {ns.episodes}")
    if ns.render < 0:
        raise UsageError(f"--render must be >= 0, got {ns.render}")
    if ns.episode_length is not None and ns.episode_length < 1:
        raise UsageError(f"--episode-length must be >= 1, got {ns.episode_length}")
    if ns.noise_table and (ns.depth_noise or ns.pose_noise):
        raise UsageError("--noise-table runs all four noise rows: drop --depth-noise / --pose-noise")
    bad = [m for m in ns.method if m not in BASELINES + tuple(METHODS)]
    if bad:
        raise UsageError(f"unknown --method {bad[0]!r}: use rule or planner (baselines), or omit it with --checkpoint")
    if not ns.checkpoint and not ns.method:
        raise UsageError("nothing to evaluate: pass --checkpoint runs/<name> (a trained run) or --method rule planner")
    ablation = _ablation(ns)
    methods: list[Method] = []
    if ns.checkpoint:
        base = [m for m in ns.method if m in BASELINES]
        if base:
            raise UsageError(f"--method {base[0]} is a baseline and takes no --checkpoint: evaluate it in a separate "
                             "call without --checkpoint, or drop --method to evaluate the checkpoint's policy")
        if ns.camera is not None:
            raise UsageError("--camera applies to baselines only: a checkpoint runs with its training camera")
        cfgs = []
        for run_dir in _expand_seeds([d.rstrip("/") for d in ns.checkpoint]):
            if not os.path.isdir(run_dir):
                raise UsageError(f"checkpoint {run_dir} does not exist: pass a run directory written by train.py "
                                 "(runs/<name>)")
            if ckpt.latest_step(run_dir) is not None:
                cfg = ckpt.load_config(run_dir)
            elif pe.policy_dir(run_dir) is not None:
                cfg = pe.load_policy(run_dir)[0]
            elif any(os.path.isfile(os.path.join(d, runfiles.META_FILE))
                     for d in (run_dir, os.path.join(run_dir, runfiles.POLICY_DIR))):
                raise UsageError(f"{run_dir} is a policy export without its {runfiles.PARAMS_FILE}: copy the folder "
                                 "again from where it was trained, or write it from the run's checkpoints "
                                 "(python -m rspt_jax.runs.export runs/<name>)")
            else:
                raise UsageError(f"{run_dir} holds no saved checkpoint (no {runfiles.CKPT_DIR}/<step> or "
                                 f"{runfiles.POLICY_DIR}/): pass a run directory train.py has saved (runs/<name>; "
                                 "a run stopped before its first save has nothing to evaluate)")
            if ns.method and cfg.method not in ns.method:
                raise UsageError(f"{run_dir} was trained with method {cfg.method!r}, not {'/'.join(ns.method)}: "
                                 "drop --method or pass a checkpoint of that method")
            cfgs.append((run_dir, cfg))
        labels = [run_label(d) for d, _ in cfgs]
        if len(set(labels)) != len(labels):
            labels = [d for d, _ in cfgs]
        for (run_dir, cfg), label in zip(cfgs, labels):
            stub = Method(kind="policy", label=label, cfg=cfg, tracker_params={}, sample=ns.sample)
            _check_noise(stub, ns.depth_noise, ns.pose_noise, ns.noise_table, run_dir)
            _check_ablation(stub, ablation, run_dir)
        _check_families(ns.families, [c for _, c in cfgs])
        for (run_dir, cfg), label in zip(cfgs, labels):
            methods.append(load_trained(run_dir, label=label, sample=ns.sample))
    else:
        if ns.sample:
            raise UsageError("--sample applies to trained policies: pass --checkpoint, or drop --sample")
        if ns.camera is not None and ns.camera < 4:
            raise UsageError(f"--camera must be >= 4 pixels, got {ns.camera}")
        cfg = config.default_config(camera=ns.camera)
        for kind in dict.fromkeys(ns.method):
            m = baseline(kind, cfg)
            _check_noise(m, ns.depth_noise, ns.pose_noise, ns.noise_table, m.label)
            _check_ablation(m, ablation, m.label)
            methods.append(m)
        _check_families(ns.families, [cfg])
    return methods


def spec_of(ns) -> EvalSpec:
    """The evaluation the command line asks for, as one value (the noise switches as given:
    ``--noise-table`` sets them per row)."""
    return EvalSpec(protocol=ns.protocol, episodes=ns.episodes, seed=ns.seed, depth_noise=ns.depth_noise,
                    pose_noise=ns.pose_noise, episode_length=ns.episode_length, record=ns.render,
                    ablate=tuple(ns.ablate), overrides=tuple(ns.overrides))


def ablation_label(spec: EvalSpec) -> str:
    """What a row's name gets for the spec's ablation and overrides: ``" (ablate map:zero,
    pred:unknown)"``, ``" (set perception.gridmap.exclusion=drop)"``, or ""."""
    out = f" (ablate {', '.join(ablate_lib.names(spec.ablation))})" if spec.ablation else ""
    return out + (f" (set {', '.join(spec.overrides)})" if spec.overrides else "")


def overrides_tag(overrides: Sequence[str]) -> str:
    """A file-name part for ``--set`` overrides: each ``KEY=VALUE`` as the key's last name and the
    value (``exclusion-drop``), joined by ``_``."""
    return "_".join(re.sub(r"[^A-Za-z0-9.-]+", "-", f"{k.rsplit('.', 1)[-1]}-{v}")
                    for k, _, v in (o.partition("=") for o in overrides))


def protocol_notes(protocol: str, families: Sequence[str]) -> list[str]:
    """One line for each family file that belongs to another protocol than ``--protocol``: a
    protocol's own files are evaluated under it (``protocols.of_family``), whatever was asked."""
    out = []
    for fam in families:
        own = protocols.of_family(fam).name
        if own != protocol:
            out.append(f"note: {fam} is a family file of protocol {own}: it is evaluated under {own}, not {protocol}")
    return out


def file_protocol(protocol: str, families: Sequence[str]) -> str:
    """The protocol a table's files are named by: the one all ``families`` are evaluated under
    (:func:`protocols.of_family`), or ``protocol`` (``--protocol``) when they are evaluated under
    several (the notes of :func:`protocol_notes` then say which is which)."""
    used = {protocols.of_family(fam).name for fam in families}
    return used.pop() if len(used) == 1 else protocol


def overrides_note(overrides: Sequence[str]) -> list[str]:
    """One line saying that ``--set`` overrides change the protocol's settings (they apply after
    it: e.g. ``env.nav_goal=hide`` under ``open_v1`` makes the target hide), or none."""
    return [f"note: --set applies after the protocol and changes it: {', '.join(overrides)}"] if overrides else []


def run(ns, methods: Sequence[Method], log=print) -> dict:
    """Evaluates, prints the table(s) and writes the outputs; returns the table."""
    out = ns.out or (os.path.join(run_dir_of(ns.checkpoint[0]), "eval") if ns.checkpoint
                     else os.path.join("runs", "eval"))
    rows = NOISE_ROWS if ns.noise_table else [(None, ns.depth_noise, ns.pose_noise)]
    name = "eval_noise" if ns.noise_table else "eval" + "".join(
        s for s, on in (("_depth", ns.depth_noise), ("_pose", ns.pose_noise)) if on)
    spec = spec_of(ns)
    protocol = file_protocol(spec.protocol, ns.families)
    name += "" if protocol == protocols.DEFAULT else "_" + protocol
    # an ablated table is never taken for a plain one: its rows and its files name the ablation
    name += "_ablate_" + ablate_lib.tag(spec.ablation) if spec.ablation else ""
    name += "_set_" + overrides_tag(spec.overrides) if spec.overrides else ""
    methods = [dataclasses.replace(m, label=m.label + ablation_label(spec)) for m in methods]
    log(f"protocol {protocol}: {protocols.get(protocol).description}")
    for line in protocol_notes(spec.protocol, ns.families) + overrides_note(spec.overrides):
        log(line)
    table: dict = {}
    all_results: dict = {}
    by_label: dict = {}
    log(f"evaluating {len(methods)} method(s) x {len(ns.families)} famil{'y' if len(ns.families) == 1 else 'ies'} x "
        f"{spec.episodes} episodes (first use of each config compiles; that takes a while)")
    for row, depth, pose in rows:
        ms = [dataclasses.replace(m, label=f"{m.label} ({row})") if row else m for m in methods]
        by_label.update({m.label: m for m in ms})
        t, res = evaluate(ms, ns.families, spec.with_noise(depth, pose), log=log)
        table.update(t)
        all_results.update(res)
    log("")
    log(M.to_markdown(table))
    paths = write_tables(table, out, name, sources={m.label: m.source for m in by_label.values() if m.source})
    paths.append(write_episodes(all_results, out, name))
    if ns.render:
        paths.append(plot_sr(table, os.path.join(out, name + "_sr.png")))
        for label, fams in all_results.items():
            m = by_label[label]
            for fam, res in fams.items():
                tag = "".join(c if c.isalnum() or c in "-_." else "_" for c in f"{label}_{fam}")
                paths += render_gifs(res, os.path.join(out, "gifs"), tag, m.cfg.env.fan_radius,
                                     m.cfg.env.fan_half_angle_deg)
    log("wrote " + ", ".join(paths[:5]) + (f" and {len(paths) - 5} more in {out}" if len(paths) > 5 else ""))
    return table


def main(argv: Sequence[str] | None = None, prog: str = "eval.py") -> int:
    """Evaluates (or merges) as the command line says: exit status 0, or 2 with one line."""
    try:
        ns = parse_args(argv, prog)
        if ns.merge:
            merge(ns)
            return 0
        ns.families = protocols.family_paths(ns.protocol, ns.families)
        methods = load_methods(ns)
    except (UsageError, CheckpointError, scenes.FamilyError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    run(ns, methods)
    return 0


def console_main(argv: Sequence[str] | None = None, prog: str = "rspt-eval") -> int:
    """The ``rspt-eval`` console script (and ``eval.py``): :func:`main` with JAX's persistent
    compilation cache on (a family's rollout compiles once per config, then loads from disk)."""
    enable_compilation_cache()
    return main(argv, prog)


if __name__ == "__main__":
    sys.exit(console_main(prog="python -m rspt_jax.evaluate.eval_cli"))
