"""Why noise helps (issue 26): light per-step traces of every evaluation episode, and a
classifier of the failed ones.

    python docs/noise/failures.py run --conditions clean depth sample --episodes 30
    python docs/noise/failures.py classify          # docs/noise/raw/*.npz -> failures.json / .md
    python docs/noise/failures.py classify --conditions clean sample   # -> failures_clean_sample.*
    python docs/noise/failures.py gif --family urban_road --episode 19 --conditions clean sample depth

``--dir DIR`` keeps another policy's traces and tables apart (``DIR/raw/``, ``DIR/failures*``),
e.g. ``run --checkpoint docs/results/mixed/runs/rspt/seed0/policy --episodes 50 --conditions clean
depth pose depthpose --dir docs/noise/mixed_s0`` (50 episodes: the paper tables' cells' episodes).

``run`` replays exactly what ``eval.py --checkpoint docs/runs/gpu_rspt --protocol cluttered_v2``
evaluates (same seeds: ``evaluate.evaluate_family``'s key derivation, the same jitted
``sensing.step``), but records per step only what a failure needs: both true poses, the
tracker's action and logits, the detector's found flag and C_inv, the ground-truth
in-fan flag and the step's reward (no frames, no maps). One ``raw/<cond>_<family>.npz`` per
(condition, family), written as it finishes.

Conditions: ``clean`` (greedy argmax), ``depth`` / ``pose`` / ``depthpose`` (greedy with
the noise switches of ``--noise-table``), ``sample`` (clean, sampled actions), and the same
with a suffix ``_tb`` for a tie-broken argmax (see ``--argmax``).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.sensing import sensing
from rspt_jax.rl import act as act_lib
from rspt_jax.rl import loop
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import metrics as M
from rspt_jax.evaluate import protocols
from rspt_jax.sim import actions, scenes

HERE = os.path.dirname(os.path.abspath(__file__))
CONDITIONS = {  # name: (depth noise, pose noise, sample)
    "clean": (False, False, False), "depth": (True, False, False), "pose": (False, True, False),
    "depthpose": (True, True, False), "sample": (False, False, True),
}


def raw_dir(args) -> str:
    """Where the traces of ``args.dir`` live: ``DIR/raw`` (the default: docs/noise/raw)."""
    return os.path.join(args.dir, "raw")


def light_rollout(sys_, num_steps: int, sample: bool):
    """``evaluate.make_rollout`` for the policy, recording a light trace of every env."""
    sensor = sys_.sensor

    def rollout(params, env_state0, key):
        tr_params, pred_params = params
        n = env_state0.t.shape[0]
        k_p0, k_run = jax.random.split(key)
        state0 = sensing.start(sensor, env_state0, k_p0)

        def step(carry, key):
            state, acc = carry
            es, percept = state.env, state.percept
            k_act, k_p = jax.random.split(key)
            obs = loop.observe(sys_, pred_params, percept, es)
            decision = act_lib.act(act_lib.Policies(sys_.tracker_net, tr_params), obs, k_act, greedy=not sample).tracker
            a0, logits = decision.action, decision.logits
            action = jnp.stack([a0, jnp.full_like(a0, actions.STOP)], -1)
            state, stepped = sensing.step(sensor, state, action, k_p, auto_reset=False)
            acc = M.accumulator_update(acc, stepped.reward[:, 0], stepped.done)
            rec = dict(tracker=es.data.qpos[:, 0:3], target=es.data.qpos[:, 3:6], action=a0,
                       logits=logits.astype(jnp.float16), found=percept.found, c_inv=percept.vis[:, 4],
                       p1_last=percept.vis[:, 2:4], visible=stepped.visible, reward=stepped.reward[:, 0],
                       done=stepped.done)
            return (state, acc), rec

        (_, acc), trace = jax.lax.scan(step, (state0, M.accumulator_init(n)), jax.random.split(k_run, num_steps))
        return acc, trace

    return rollout


def run(args):
    os.makedirs(raw_dir(args), exist_ok=True)
    method = E.load_trained(args.checkpoint)
    for cond in args.conditions:
        depth, pose, sample = CONDITIONS[cond]
        for fam in args.families:
            out = os.path.join(raw_dir(args), f"{cond}_{fam}.npz")
            if os.path.exists(out) and not args.force:
                print(f"{out} exists", flush=True)
                continue
            t0 = time.perf_counter()
            path = protocols.family_path(args.protocol, fam)
            cfg = E.eval_config(method.cfg, path, E.EvalSpec(depth_noise=depth, pose_noise=pose))
            sys_ = loop.build_system(cfg)
            reset = jax.jit(jax.vmap(sys_.env.reset))
            roll = jax.jit(light_rollout(sys_, cfg.env.episode_length, sample))
            seed_index = args.seed + E.family_index(path, [path])
            k_reset, k_roll = jax.random.split(jax.random.PRNGKey(seed_index))
            env_state0 = reset(jax.random.split(k_reset, args.episodes))
            acc, trace = jax.device_get(roll((method.tracker_params, method.predictor_params), env_state0, k_roll))
            stats = M.accumulator_stats(acc, max_length=cfg.env.episode_length)
            s = M.summarize(stats)
            np.savez_compressed(out, ar=np.asarray(stats.reward), el=np.asarray(stats.length),
                                success=np.asarray(stats.success), **{k: np.asarray(v) for k, v in trace.items()})
            print(f"{cond:<10} {fam:<12} {M.format_cell(s):>16}  ({time.perf_counter() - t0:.0f} s) -> {out}",
                  flush=True)


# ----------------------------------------------------------------------------- classification
FAN_R, FAN_HALF = 7.5, np.deg2rad(45.0)
DT = 0.1
MOVING = np.array([v != 0 for v, _ in actions.ACTION_TABLE])
SPEED = np.abs(actions.ACTION_TABLE[:, 0])
EXPECTED, GHOST_TOL = 2.5, 0.75  # EnvConfig.expected_distance; m


def episode_features(d, e: int, window: int = 100) -> dict:
    """Features of episode ``e`` over its last ``window`` steps before the end."""
    T = int(d["el"][e])
    lo = max(0, T - window)
    a = d["action"][lo:T, e]
    trk = d["tracker"][lo:T + 1 if T < d["tracker"].shape[0] else T, e]
    disp = np.linalg.norm(np.diff(d["tracker"][lo:T, e, :2], axis=0), axis=-1)
    cmd = SPEED[a[:-1]] * DT
    moving_cmd = cmd > 0
    blocked = moving_cmd & (disp < 0.25 * cmd)
    rel = d["target"][lo:T, e, :2] - d["tracker"][lo:T, e, :2]
    dist = np.linalg.norm(rel, axis=-1)
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - d["tracker"][lo:T, e, 2]
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    yaw = np.unwrap(d["tracker"][lo:T, e, 2])
    # two-action oscillation: the most common ordered pair (a, b), a != b, alternating
    pairs = list(zip(a[:-1], a[1:]))
    alt = sum(1 for (x, y), (y2, x2) in zip(pairs[:-1], pairs[1:]) if x != y and x == x2 and y == y2)
    # turn-left/turn-right style: actions with opposite turning sign in consecutive steps
    w = actions.ACTION_TABLE[a, 1]
    flips = int(np.sum(np.sign(w[1:]) * np.sign(w[:-1]) < 0))
    lg = d["logits"][lo:T, e].astype(np.float32)
    srt = np.sort(lg, -1)
    prob = np.exp(lg - lg.max(-1, keepdims=True))
    prob /= prob.sum(-1, keepdims=True)
    hidden = ~d["found"][lo:T, e].astype(bool)
    # longest run of steps without a detection before the end
    run_, longest = 0, 0
    for h in d["found"][:T, e]:
        run_ = 0 if h else run_ + 1
        longest = max(longest, run_)
    counts = np.bincount(a, minlength=7)
    # detection losses of 10+ steps (the history, the predictor's input, is empty by then) and
    # how many of them end in a new detection before the episode ends
    runs, recovered, n = 0, 0, 0
    for h in d["found"][:T, e]:
        if h:
            if n >= 10:
                recovered += 1
            n = 0
        else:
            n += 1
            runs += int(n == 10)
    fb = np.isin(a, (actions.FORWARD, actions.BACKWARD))
    fb_flip = np.mean([{x, y} == {actions.FORWARD, actions.BACKWARD} for x, y in pairs]) if pairs else 0.0
    # the stale last-seen position held at the reward's expected distance straight ahead
    p1 = d["p1_last"][lo:T, e]
    ghost = hidden & (np.abs(p1[:, 0] - EXPECTED) < GHOST_TOL) & (np.abs(p1[:, 1]) < GHOST_TOL)
    fan = d["visible"][:T, e].astype(bool)
    left = int(np.max(np.nonzero(fan)[0])) + 1 if fan.any() else 0  # the step the target left the fan for good
    hid = ~d["found"][:T, e].astype(bool)
    k = left - 1
    while k >= 0 and hid[k] and fan[k]:
        k -= 1
    hidden_in_fan = left - 1 - k  # steps in the fan but not detected just before it left
    return dict(
        episode=e, length=T, success=bool(d["success"][e]), window=len(a),
        action_share={actions.ACTION_NAMES[i]: round(float(c) / max(len(a), 1), 3) for i, c in enumerate(counts)},
        top_action=actions.ACTION_NAMES[int(np.argmax(counts))], top_action_share=round(float(counts.max()) / max(len(a), 1), 3),
        alternation=round(alt / max(len(pairs) - 1, 1), 3), turn_flips=round(flips / max(len(a) - 1, 1), 3),
        path_m=round(float(disp.sum()), 2), net_disp_m=round(float(np.linalg.norm(d["tracker"][T - 1, e, :2] - d["tracker"][lo, e, :2])), 2),
        yaw_net_deg=round(float(np.rad2deg(yaw[-1] - yaw[0])), 1),
        yaw_path_deg=round(float(np.rad2deg(np.abs(np.diff(yaw)).sum())), 1),
        blocked_share=round(float(blocked.sum()) / max(int(moving_cmd.sum()), 1), 3),
        blocked_steps=int(blocked.sum()), moving_cmd_steps=int(moving_cmd.sum()),
        undetected_share=round(float(hidden.mean()), 3), longest_undetected=int(longest),
        last_seen_step=int(np.max(np.nonzero(d["found"][:T, e])[0])) if d["found"][:T, e].any() else -1,
        dist_end_m=round(float(dist[-1]), 2), dist_mean_m=round(float(dist.mean()), 2),
        bearing_end_deg=round(float(np.rad2deg(bearing[-1])), 1),
        target_behind_share=round(float(np.mean(np.abs(bearing) > np.pi / 2)), 3),
        losses_10=runs, losses_10_recovered=recovered,
        fb_share=round(float(fb.mean()), 3), fb_flip=round(float(fb_flip), 3),
        ghost_share=round(float(ghost.mean()), 3), left_fan_step=left, hidden_in_fan_before_leaving=int(hidden_in_fan),
        p_undetected={actions.ACTION_NAMES[i]: round(float(prob[hidden, i].mean()), 3) if hidden.any() else None
                      for i in range(7)},
        margin_median=round(float(np.median(srt[:, -1] - srt[:, -2])), 3),
        margin_small_share=round(float(np.mean(srt[:, -1] - srt[:, -2] < 0.1)), 3),
    )


def label(f: dict) -> str:
    """One failure label (first match, in this order)."""
    if f["success"]:
        return "success"
    if f["blocked_share"] >= 0.5 and f["moving_cmd_steps"] >= 0.3 * f["window"]:
        return "blocked"  # drives into an obstacle: commanded motion, no displacement
    if f["fb_share"] >= 0.8 and f["fb_flip"] >= 0.3:
        return "fb_dither"  # forward / backward alternate: the tracker stays where it is
    if f["alternation"] >= 0.3 or f["turn_flips"] >= 0.3:
        return "oscillation"  # two other actions alternate (e.g. turn-left / turn-right)
    if f["path_m"] < 2.0 and abs(f["yaw_net_deg"]) < 90:
        return "stall"  # neither moves nor turns
    if f["top_action_share"] >= 0.7 and f["top_action"] in ("turn-left", "turn-right"):
        return "spin"  # turns on the spot
    if f["top_action_share"] >= 0.7:
        return "one_action"
    return "other"


def classify(args):
    rows, summary = [], {}
    for p in sorted(glob.glob(os.path.join(raw_dir(args), "*.npz"))):
        cond, fam = os.path.basename(p)[:-4].split("_", 1)
        if args.conditions and cond not in args.conditions:
            continue
        d = dict(np.load(p))
        for e in range(d["el"].shape[0]):
            f = episode_features(d, e, args.window)
            f.update(condition=cond, family=fam, label=label(f))
            rows.append(f)
    for r in rows:
        s = summary.setdefault(r["condition"], {})
        s[r["label"]] = s.get(r["label"], 0) + 1
        if r["label"] == "fb_dither" and r["ghost_share"] >= 0.3:
            s["fb_dither_at_ghost"] = s.get("fb_dither_at_ghost", 0) + 1
        if not r["success"]:
            s["failed"] = s.get("failed", 0) + 1
            s["failed_undetected_in_fan_ge10"] = s.get("failed_undetected_in_fan_ge10", 0) + int(
                r["hidden_in_fan_before_leaving"] >= 10)
        s["episodes"] = s.get("episodes", 0) + 1
    for r in rows:
        s = summary[r["condition"]]
        s["losses_10"] = s.get("losses_10", 0) + r["losses_10"]
        s["losses_10_recovered"] = s.get("losses_10_recovered", 0) + r["losses_10_recovered"]
    # the same families under every condition (the comparable counts)
    fams = {}
    for r in rows:
        fams.setdefault(r["condition"], set()).add(r["family"])
    common = sorted(set.intersection(*fams.values())) if fams else []
    summary_common = {}
    for r in rows:
        if r["family"] not in common:
            continue
        s = summary_common.setdefault(r["condition"], {})
        for k in ("episodes", r["label"]) + (("failed",) if not r["success"] else ()):
            s[k] = s.get(k, 0) + 1
        if r["label"] == "fb_dither" and r["ghost_share"] >= 0.3:
            s["fb_dither_at_ghost"] = s.get("fb_dither_at_ghost", 0) + 1
        s["losses_10"] = s.get("losses_10", 0) + r["losses_10"]
        s["losses_10_recovered"] = s.get("losses_10_recovered", 0) + r["losses_10_recovered"]
    per_family = {}
    for r in rows:
        c = per_family.setdefault(r["condition"], {}).setdefault(r["family"], {"episodes": 0, "success": 0})
        c["episodes"] += 1
        c["success"] += int(r["success"])
        if not r["success"]:
            c[r["label"]] = c.get(r["label"], 0) + 1
    # paired: episodes failing greedy-clean that succeed under another condition
    by = {(r["condition"], r["family"], r["episode"]): r for r in rows}
    paired = {}
    for (c, f, e), r in by.items():
        if c == "clean" or (("clean", f, e) not in by):
            continue
        base = by[("clean", f, e)]
        k = paired.setdefault(c, {"clean_fail_other_ok": [], "clean_ok_other_fail": []})
        if not base["success"] and r["success"]:
            k["clean_fail_other_ok"].append(f"{f}/{e}:{base['label']}")
        if base["success"] and not r["success"]:
            k["clean_ok_other_fail"].append(f"{f}/{e}:{r['label']}")
    out = dict(window=args.window, families_common=common, summary_common=summary_common, summary=summary,
               per_family=per_family, paired=paired, episodes=rows)
    # a markdown table of the comparable counts
    labels = ["fb_dither", "blocked", "oscillation", "stall", "spin", "one_action", "other"]
    lines = ["| condition | SR " + " ".join(f"| {f}" for f in common) + " | failed | " + " | ".join(labels)
             + " | of fb_dither: P1_last at 2.5 m | 10-step losses recovered |",
             "| --- " * (len(common) + 5 + len(labels)) + "|"]
    for c in sorted(summary_common):
        s = summary_common[c]
        pf = per_family[c]
        srs = " ".join(f"| {pf[f]['success']}/{pf[f]['episodes']}" for f in common)
        lines.append(f"| {c} | {s.get('success', 0) / s['episodes']:.2f} {srs} | {s.get('failed', 0)} | "
                     + " | ".join(str(s.get(k, 0)) for k in labels)
                     + f" | {s.get('fb_dither_at_ghost', 0)} | {s['losses_10_recovered']}/{s['losses_10']} |")
    table = "\n".join(lines)
    tag = "" if not args.conditions else "_" + "_".join(args.conditions)
    with open(os.path.join(args.dir, f"failures{tag}.md"), "w") as fh:
        fh.write(table + "\n")
    with open(os.path.join(args.dir, f"failures{tag}.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    print(table)
    print("families under every condition:", common)
    for c, s in sorted(summary_common.items()):
        print(c, dict(sorted(s.items())))
    for c, k in paired.items():
        print(c, {a: len(b) for a, b in k.items()}, k["clean_fail_other_ok"])


def gif(args):
    """Top-down GIF of one episode under two conditions side by side (from the raw traces; the
    layout from the same reset as ``run``): both agents, the fan, the target's trail, and the
    tracker's stale last-seen position P1_last (x, world frame) while the target is undetected."""
    import matplotlib.pyplot as plt  # noqa: F401
    from rspt_jax.evaluate import viz

    method = E.load_trained(args.checkpoint)
    path = protocols.family_path(args.protocol, args.family)
    cfg = E.eval_config(method.cfg, path)
    sys_ = loop.build_system(cfg)
    k_reset, _ = jax.random.split(jax.random.PRNGKey(args.seed + E.family_index(path, [path])))
    states = jax.jit(jax.vmap(sys_.env.reset))(jax.random.split(k_reset, args.episodes))
    layout = jax.device_get(jax.tree_util.tree_map(lambda x: x[args.episode], states.layout))
    arena = tuple(sys_.env.family.arena)
    e = args.episode
    traces = {c: dict(np.load(os.path.join(raw_dir(args), f"{c}_{args.family}.npz"))) for c in args.conditions}
    T = int(traces[args.conditions[0]]["el"][e])
    t0 = max(0, T - args.steps)

    def draw(axes, t):
        for ax, c in zip(axes, args.conditions):
            d = traces[c]
            end = int(d["el"][e])
            tt = min(t, end - 1)
            trk, tgt = d["tracker"][tt, e], d["target"][tt, e]
            viz.draw_topdown(ax, layout, trk, tgt, arena, trail=d["target"][max(0, tt - 100): tt + 1, e, :2])
            if not d["found"][tt, e]:
                px, py = d["p1_last"][tt, e]
                cy, sy = np.cos(trk[2]), np.sin(trk[2])
                ax.plot(trk[0] + cy * px - sy * py, trk[1] + sy * px + cy * py, "x", color="k", ms=8, mew=2)
            acts = "".join("FBLRlrS"[a] for a in d["action"][max(0, tt - 11): tt + 1, e])
            state = "lost" if tt < t else ("seen" if d["found"][tt, e] else f"undetected {int(d['c_inv'][tt, e])}")
            ax.set_title(f"{c} t={tt} {state}\nlast actions {acts}", fontsize=8)
            # zoom on the two agents
            mid = 0.5 * (trk[:2] + tgt[:2])
            ax.set_xlim(mid[0] - 9, mid[0] + 9)
            ax.set_ylim(mid[1] - 9, mid[1] + 9)

    times = list(range(t0, T, 2))
    out = viz.write_gif(args.out, times, draw, len(args.conditions), (4.0 * len(args.conditions), 4.4), 6.0)
    print(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--checkpoint", default="docs/runs/gpu_rspt")
    r.add_argument("--protocol", default="cluttered_v2")
    r.add_argument("--families", nargs="+", default=list(scenes.UNSEEN_FAMILIES))
    r.add_argument("--conditions", nargs="+", default=["clean", "depth", "sample"], choices=list(CONDITIONS))
    r.add_argument("--episodes", type=int, default=30)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--force", action="store_true")
    c = sub.add_parser("classify")
    c.add_argument("--window", type=int, default=100, help="steps before the end that are classified")
    c.add_argument("--conditions", nargs="*", default=[],
                   help="only these conditions (default: every raw file); written to failures_<conditions>.json/.md")
    g = sub.add_parser("gif")
    g.add_argument("--checkpoint", default="docs/runs/gpu_rspt")
    g.add_argument("--protocol", default="cluttered_v2")
    g.add_argument("--family", required=True)
    g.add_argument("--episode", type=int, required=True)
    g.add_argument("--episodes", type=int, default=30, help="the batch the traces were run with (its seeds)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--conditions", nargs="+", default=["clean", "sample"])
    g.add_argument("--steps", type=int, default=150, help="the clean episode's last steps shown")
    g.add_argument("--out", default=os.path.join(HERE, "episode.gif"))
    for p in (r, c, g):
        p.add_argument("--dir", default=HERE, help="folder of the traces (DIR/raw/) and of failures*.json/.md "
                       "(default docs/noise: the older policy's)")
    args = ap.parse_args(argv)
    {"run": run, "classify": classify, "gif": gif}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
