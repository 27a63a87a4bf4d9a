"""Where the map changes the tracker's decision (the map issue's failure states).

    python docs/maps/influence.py run --checkpoint docs/runs/gpu_rspt --name older
    python docs/maps/influence.py run --checkpoint docs/results/runs/rspt/seed0 --name head_s0
    python docs/maps/influence.py run --checkpoint docs/runs/gpu_rspt --name older_hide --protocol open_v1 \
        --detectors perfect --families flexible_room scenes/families/curriculum/flexible_room_mid.toml \
        --set env.nav_goal=hide env.nav_speed=0.8,1.5 env.nav_hide_prob=0.9 env.nav_hide_offset=0.2,1.0
    python docs/maps/influence.py report            # raw/*.npz -> influence.json / influence.md (rows merged)

``run`` replays, per family, what ``eval.py --checkpoint RUN --protocol cluttered_v2 [--ablate map]``
evaluates (the same seeds and the same jitted sensing step: family F from ``PRNGKey(seed + i_F)``;
``--set`` adds eval.py's overrides)
twice: with the map seen and with it blanked (``--ablate map``, zeros). At every step of both it
also asks the tracker, on the same observation, what it would do with the *other* map input (the
counterfactual action: the policy is memoryless, so this is exactly its decision in that state),
and records a light trace: the detector's found flag, C_inv, the true in-fan flag, the true and
estimated target position, the executed and the counterfactual action, and the map's content in
the camera's fan (occupied / unknown cells) and around the target. ``raw/<name>_<cond>_<family>.npz``
(not committed; ``run`` writes them again, and skips one that exists: one made with other ``--set``
overrides, which it records, is refused with one line).

``report`` counts, per policy and detector: how often the map flips the decision, split by the
detector's state and by the map's density in the fan; and for the episodes the map loses (failed
with it, kept without it, same episode), the states of their last 50 steps.
"""

from __future__ import annotations

import argparse
import glob
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.evaluate import ablate as ablate_lib
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import metrics as M
from rspt_jax.evaluate import protocols
from rspt_jax.perception import gridmap
from rspt_jax.rl import act as act_lib
from rspt_jax.rl import loop
from rspt_jax.sensing import sensing
from rspt_jax.sim import actions

HERE = os.path.dirname(os.path.abspath(__file__))
RAW = os.path.join(HERE, "raw")
FAMILIES = ("urban_city", "urban_road", "scenes/families/cluttered/holdout/warehouse.toml")
PERFECT = ("perception.localize.detector.noise_enabled=false", "perception.localize.detector.min_visible_fraction=0")
DETECTORS = {"dimp": (), "perfect": PERFECT}
OCC, FREE = 0.6, 0.4  # occupied: p > OCC and observed; free: p < FREE and observed
NEAR_M = 1.0  # "around the target": cells whose centre lies within this of it
FAN_R, FAN_HALF = 7.5, np.deg2rad(45.0)
WINDOW = 50  # steps before a failure's end


def cell_centres(g: gridmap.GridMapConfig) -> np.ndarray:
    """(L, L, 2) ego (x, y) of the readout cells' centres (``local_map`` is indexed [x, y])."""
    c = np.asarray(gridmap.local_cell_centres(g))
    return np.stack(np.meshgrid(c, c, indexing="ij"), -1)


def fan_mask(g: gridmap.GridMapConfig) -> np.ndarray:
    xy = cell_centres(g)
    r, ang = np.hypot(xy[..., 0], xy[..., 1]), np.arctan2(xy[..., 1], xy[..., 0])
    return (r <= FAN_R) & (np.abs(ang) <= FAN_HALF) & (r > 0.5)


def ego(tracker: jax.Array, p: jax.Array) -> jax.Array:
    """World (x, y) ``p`` (N, 2) in the frame of tracker poses (N, 3)."""
    d = p - tracker[:, :2]
    c, s = jnp.cos(tracker[:, 2]), jnp.sin(tracker[:, 2])
    return jnp.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)


def map_features(local_map: jax.Array, fan: jax.Array, xy: jax.Array, target_ego: jax.Array, est: jax.Array):
    """Per env: occupied / unknown share of the fan, occupied share near the true and the
    estimated target (ego frame, m)."""
    p, seen = local_map[..., 0], local_map[..., 1] > 0.5
    occ = seen & (p > OCC)
    unknown = ~seen | ((p >= FREE) & (p <= OCC))
    n_fan = fan.sum()

    def near(pt):
        m = jnp.linalg.norm(xy[None] - pt[:, None, None, :], axis=-1) <= NEAR_M
        return (occ & m).sum((1, 2)) / jnp.maximum(m.sum((1, 2)), 1)

    return dict(occ_fan=(occ & fan).sum((1, 2)) / n_fan, unk_fan=(unknown & fan).sum((1, 2)) / n_fan,
                occ_near_true=near(target_ego), occ_near_est=near(est))


def rollout_fn(sys_, num_steps: int, blank: bool):
    """The greedy policy with its map seen (``blank`` False) or blanked, recording the decision
    it would take with the other map input at every step."""
    cfg = sys_.cfg
    sensor = sys_.sensor
    ablate = ablate_lib.make_ablate_fn(cfg, ablate_lib.parse(("map",)))
    g = cfg.perception.gridmap
    fan, xy = jnp.asarray(fan_mask(g)), jnp.asarray(cell_centres(g))

    def rollout(params, env_state0, key):
        tr_params, pred_params = params
        pol = act_lib.Policies(sys_.tracker_net, tr_params)
        n = env_state0.t.shape[0]
        k_p0, k_run = jax.random.split(key)
        state0 = sensing.start(sensor, env_state0, k_p0)

        def step(carry, key):
            state, acc = carry
            es, percept = state.env, state.percept
            _, k_p = jax.random.split(key)  # the second half, as eval.py's rollout
            obs = loop.observe(sys_, pred_params, percept, es)
            blanked = obs.replace(tracker=ablate(obs.tracker))
            seen_dec = act_lib.act(pol, obs, greedy=True).tracker
            blank_dec = act_lib.act(pol, blanked, greedy=True).tracker
            a0 = blank_dec.action if blank else seen_dec.action
            action = jnp.stack([a0, jnp.full_like(a0, actions.STOP)], -1)
            tracker, target = es.data.qpos[:, 0:3], es.data.qpos[:, 3:6]
            t_ego = ego(tracker, target[:, :2])
            feats = map_features(percept.local_map, fan, xy, t_ego, percept.vis[:, 2:4])
            state, stepped = sensing.step(sensor, state, action, k_p, auto_reset=False)
            acc = M.accumulator_update(acc, stepped.reward[:, 0], stepped.done)
            rec = dict(action_seen=seen_dec.action, action_blank=blank_dec.action, found=percept.found,
                       c_inv=percept.vis[:, 4], target_ego=t_ego, est=percept.vis[:, 2:4], visible=stepped.visible,
                       done=stepped.done, **feats)
            return (state, acc), rec

        (_, acc), trace = jax.lax.scan(step, (state0, M.accumulator_init(n)), jax.random.split(k_run, num_steps))
        return acc, trace

    return rollout


def run(args):
    os.makedirs(RAW, exist_ok=True)
    method = E.load_trained(args.checkpoint)
    for det in args.detectors:
        for fam in args.families:
            path = protocols.family_path(args.protocol, fam)
            spec = E.EvalSpec(protocol=args.protocol, overrides=DETECTORS[det] + tuple(args.set))
            cfg = E.eval_config(method.cfg, path, spec)
            sys_ = loop.build_system(cfg)
            reset = jax.jit(jax.vmap(sys_.env.reset))
            seed_index = args.seed + E.family_index(path, list(args.families))
            for cond in ("seen", "blank"):
                out = os.path.join(RAW, f"{args.name}_{det}_{cond}_{E.family_label(fam)}.npz")
                if os.path.exists(out):
                    with np.load(out) as old:
                        made = tuple(str(x) for x in old["overrides"]) if "overrides" in old else None
                    if made is not None and made != spec.overrides:
                        raise SystemExit(f"influence.py: {out} was made with other overrides ({' '.join(made)}); "
                                         "delete it or give another --name")
                    print(f"{out} exists", flush=True)
                    continue
                roll = jax.jit(rollout_fn(sys_, cfg.env.episode_length, cond == "blank"))
                k_reset, k_roll = jax.random.split(jax.random.PRNGKey(seed_index))
                env_state0 = reset(jax.random.split(k_reset, args.episodes))
                acc, trace = jax.device_get(roll((method.tracker_params, method.predictor_params), env_state0, k_roll))
                stats = M.accumulator_stats(acc, max_length=cfg.env.episode_length)
                np.savez_compressed(out, ar=np.asarray(stats.reward), el=np.asarray(stats.length),
                                    success=np.asarray(stats.success), overrides=np.asarray(spec.overrides, dtype=str),
                                    **{k: np.asarray(v) for k, v in trace.items()})
                print(f"{args.name} {det} {cond} {E.family_label(fam)}: {M.format_cell(M.summarize(stats))} -> {out}",
                      flush=True)


# ----------------------------------------------------------------------------- report
def _alive(d) -> np.ndarray:
    """(T, N) steps inside each episode (before its end)."""
    T = d["found"].shape[0]
    return np.arange(T)[:, None] < d["el"][None, :]


def _share(x, m) -> float | None:
    return round(float(x[m].mean()), 3) if m.any() else None


def flip_table(d) -> dict:
    """How often the map flips the greedy decision, over the steps of one rollout."""
    alive = _alive(d)
    flip = d["action_seen"] != d["action_blank"]
    found = d["found"].astype(bool)
    occ = d["occ_fan"]
    q = np.quantile(occ[alive], [0.25, 0.5, 0.75]) if alive.any() else [0, 0, 0]
    out = dict(steps=int(alive.sum()), flip=_share(flip, alive), flip_found=_share(flip, alive & found),
               flip_lost=_share(flip, alive & ~found), found=_share(found, alive),
               occ_fan=_share(occ, alive), unk_fan=_share(d["unk_fan"], alive),
               occ_near_true=_share(d["occ_near_true"], alive), occ_near_est=_share(d["occ_near_est"], alive),
               occ_fan_quartiles=[round(float(v), 3) for v in q])
    bins = np.digitize(occ, q)
    out["flip_by_occ_quartile"] = [_share(flip, alive & (bins == b)) for b in range(4)]
    # what the map turns the decision into: (action with the map, action without), most common pairs
    pairs = {}
    m = alive & flip
    for a, b in zip(d["action_seen"][m], d["action_blank"][m]):
        k = f"{actions.ACTION_NAMES[a]}<-{actions.ACTION_NAMES[b]}"
        pairs[k] = pairs.get(k, 0) + 1
    out["flip_pairs_top"] = dict(sorted(pairs.items(), key=lambda kv: -kv[1])[:5])
    # the dominant flip, forward without the map turned backward with it: by whether the cells
    # around the estimated target hold anything occupied, and by the true target distance
    back = (d["action_seen"] == actions.BACKWARD) & (d["action_blank"] == actions.FORWARD)
    near = d["occ_near_est"] > 0
    dist = np.linalg.norm(d["target_ego"], axis=-1)
    out["back_for_forward"] = dict(
        all=_share(back, alive), found_near_occupied=_share(back, alive & found & near),
        found_near_free=_share(back, alive & found & ~near), found_near_occupied_share=_share(near, alive & found),
        by_distance={f"{lo}-{hi} m": dict(steps=int((alive & found & (dist >= lo) & (dist < hi)).sum()),
                                          flip=_share(back, alive & found & (dist >= lo) & (dist < hi)),
                                          backward_seen=_share(d["action_seen"] == actions.BACKWARD,
                                                               alive & found & (dist >= lo) & (dist < hi)),
                                          backward_blank=_share(d["action_blank"] == actions.BACKWARD,
                                                                alive & found & (dist >= lo) & (dist < hi)))
                     for lo, hi in ((0, 2), (2, 2.5), (2.5, 3), (3, 8))})
    return out


def lost_by_map(seen, blank) -> dict:
    """The episodes failed with the map and kept without it, and their last WINDOW steps (seen
    rollout) against those of the episodes failed either way."""
    lost = ~seen["success"] & blank["success"]
    both = ~seen["success"] & ~blank["success"]
    saved = seen["success"] & ~blank["success"]

    def window_stats(eps):
        if not eps.any():
            return None
        T = seen["found"].shape[0]
        t = np.arange(T)[:, None]
        m = (t < seen["el"][None, :]) & (t >= seen["el"][None, :] - WINDOW) & eps[None, :]
        flip = seen["action_seen"] != seen["action_blank"]
        found = seen["found"].astype(bool)
        est_err = np.linalg.norm(seen["est"] - seen["target_ego"], axis=-1)
        # the WINDOW steps before the last detection (the loss itself: the episode ends lost_steps later)
        last = np.array([np.max(np.nonzero(seen["found"][:, e])[0]) if seen["found"][:, e].any() else 0
                         for e in range(len(eps))])
        mb = (t < last[None, :]) & (t >= last[None, :] - WINDOW) & eps[None, :]
        back = (seen["action_seen"] == actions.BACKWARD) & (seen["action_blank"] == actions.FORWARD)
        return dict(episodes=int(eps.sum()), flip_before_loss=_share(flip, mb), back_for_forward_before_loss=_share(back, mb),
                    found_before_loss=_share(found, mb), occ_near_est_before_loss=_share(seen["occ_near_est"] > 0, mb),
                    flip=_share(flip, m), flip_found=_share(flip, m & found),
                    flip_lost=_share(flip, m & ~found), found=_share(found, m), occ_fan=_share(seen["occ_fan"], m),
                    occ_near_true=_share(seen["occ_near_true"], m), occ_near_est=_share(seen["occ_near_est"], m),
                    est_err_m_found=_share(est_err, m & found))

    return dict(lost_by_map=int(lost.sum()), saved_by_map=int(saved.sum()), failed_both=int(both.sum()),
                window_lost_by_map=window_stats(lost), window_failed_both=window_stats(both))


def report(args):
    """Rows from raw/; rows already in influence.json whose raw files are gone are kept as they were."""
    json_path = os.path.join(HERE, "influence.json")
    rows = {}
    if os.path.exists(json_path):
        with open(json_path) as fh:
            rows = json.load(fh)["rows"]
    for f in sorted(glob.glob(os.path.join(RAW, "*_seen_*.npz"))):
        base = os.path.basename(f)[:-4]
        name_det, fam = base.split("_seen_")
        seen, blank = np.load(f), np.load(f.replace("_seen_", "_blank_"))
        rows.setdefault(name_det, {})[fam] = dict(
            sr_seen=round(float(seen["success"].mean()), 3), sr_blank=round(float(blank["success"].mean()), 3),
            flips_seen_rollout=flip_table(seen), **lost_by_map(seen, blank))
    with open(json_path, "w") as fh:
        json.dump(dict(families=list(FAMILIES), occupied=OCC, free=FREE, near_m=NEAR_M, window=WINDOW, rows=rows),
                  fh, indent=1)
    lines = ["| policy, detector | family | SR seen / blanked | lost / saved by the map | flip (found / lost) | "
             "backward for forward: found, near est. occupied / free | backward seen / blanked at 2.5-3 m | "
             "50 steps before the map's losses: flip, backward for forward, found | same, failed either way |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for nd, fams in rows.items():
        for fam, r in fams.items():
            ft, w, wb = r["flips_seen_rollout"], r["window_lost_by_map"], r["window_failed_both"]
            def win(x):
                return (f"{x['flip_before_loss']}, {x['back_for_forward_before_loss']}, {x['found_before_loss']}"
                        if x else "–")
            bf, far = ft["back_for_forward"], ft["back_for_forward"]["by_distance"]["2.5-3 m"]
            lines.append(f"| {nd} | {fam} | {r['sr_seen']} / {r['sr_blank']} | {r['lost_by_map']} / {r['saved_by_map']} | "
                         f"{ft['flip']} ({ft['flip_found']} / {ft['flip_lost']}) | "
                         f"{bf['found_near_occupied']} / {bf['found_near_free']} | "
                         f"{far['backward_seen']} / {far['backward_blank']} | {win(w)} | {win(wb)} |")
    with open(os.path.join(HERE, "influence.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--checkpoint", required=True)
    r.add_argument("--name", required=True)
    r.add_argument("--families", nargs="+", default=list(FAMILIES))
    r.add_argument("--detectors", nargs="+", default=["dimp", "perfect"], choices=sorted(DETECTORS))
    r.add_argument("--protocol", default="cluttered_v2")
    r.add_argument("--episodes", type=int, default=50)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                   help="eval.py's --set, after the detector's (e.g. cluttered_v2's hiding target under open_v1)")
    sub.add_parser("report")
    args = ap.parse_args()
    run(args) if args.cmd == "run" else report(args)


if __name__ == "__main__":
    main()
