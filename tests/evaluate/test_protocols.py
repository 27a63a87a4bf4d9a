"""Evaluation protocols (rspt_jax.evaluate.protocols): open_v1 changes nothing; cluttered_v2
maps each unseen family to a denser file, turns the hiding target (up to the tracker's top
speed) and the DiMP-like detector on through eval_config only, keeps the family's seed;
its target passes behind obstacles of a fixed layout (occluded steps inside the fan);
eval.py's --protocol.

Compiles: 12 layout samplers (4 layouts each) and one VT+Rule rollout (32 px, 150 steps,
cluttered garage, 4 hand-made envs).
"""

import dataclasses
import os

import jax
import numpy as np
import pytest

from rspt_jax.evaluate import eval_cli as EC
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import protocols
from rspt_jax.evaluate import scene_stats as S
from rspt_jax.sim import actions, scenes
from rspt_jax.sim.env import TrackingEnv, resolve_slots

CLUTTERED = protocols.get("cluttered_v2")


def test_open_v1_is_the_old_evaluation():
    cfg = E.tiny_config()
    assert protocols.apply_config(cfg, "open_v1") is cfg
    assert protocols.family_paths("open_v1", list(scenes.UNSEEN_FAMILIES)) == list(scenes.UNSEEN_FAMILIES)
    for fam in ("garage", os.path.join(scenes.FAMILIES_DIR, "garden.toml")):
        # eval_config before protocols existed: family, navigating target, no adversary
        old = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, family=fam, target_mode="navigate"),
                                  adversarial=False)
        assert E.eval_config(cfg, fam) == old
        assert protocols.of_family(fam).name == "open_v1"
    assert EC.parse_args(["--method", "rule"]).protocol == "open_v1"


def test_cluttered_v2_config_through_eval_config_only():
    cfg = dataclasses.replace(E.tiny_config(camera=24), env=dataclasses.replace(E.tiny_config().env, num_box_slots=12))
    for name in scenes.UNSEEN_FAMILIES:
        path = protocols.family_path(CLUTTERED, name)
        assert os.path.dirname(path) == protocols.CLUTTERED_DIR and E.family_label(path) == name
        assert protocols.of_family(path) is CLUTTERED
        assert E.family_index(path, [path]) == E.family_index(name, [name])  # same seeds as open_v1
        ev = E.eval_config(cfg, path)
        env, det = ev.env, ev.perception.localize.detector
        assert env.family == path and env.nav_goal == "hide" and env.target_mode == "navigate"
        assert env.nav_speed[1] == pytest.approx(float(actions.ACTION_TABLE[actions.FORWARD, 0]))  # 1.5 m/s
        assert env.num_box_slots is None and env.num_cylinder_slots is None  # the denser family fits
        scenes.load_family(path, resolve_slots(env))
        assert det.noise_enabled and 0.2 <= det.min_visible_fraction <= 0.6
        assert (det.hfov_deg, det.camera_height) == (cfg.env.camera.hfov_deg, cfg.env.camera.mount_height)
        assert E.eval_config(ev, path) == ev  # idempotent (apply_method beforehand is harmless)
        # the open family of the same name is untouched by it
        assert E.eval_config(cfg, name).perception == cfg.perception and E.eval_config(cfg, name).env.nav_goal == "uniform"
    with pytest.raises(ValueError, match="unknown protocol"):
        protocols.get("nope")
    with pytest.raises(scenes.FamilyError, match="no family 'nope'"):
        protocols.family_path(CLUTTERED, "nope")


def test_target_overrides_give_another_protocol_the_protocols_target():
    from rspt_jax.runs.config_codec import apply_overrides
    cfg = E.tiny_config()
    sets = protocols.target_overrides(CLUTTERED)
    room = protocols.family_path("open_v1", "flexible_room")
    moved = E.eval_config(cfg, room, E.EvalSpec(protocol="open_v1", overrides=sets)).env
    own = protocols.apply_config(cfg, CLUTTERED).env  # the protocol's own target settings
    keys = ("nav_goal", "nav_speed", "nav_hide_prob", "nav_hide_offset", "nav_hide_spread_deg", "nav_hide_radius")
    assert {k: getattr(moved, k) for k in keys} == {k: getattr(own, k) for k in keys}
    assert moved.nav_goal == "hide" != cfg.env.nav_goal and moved.family == room  # the room stays
    assert apply_overrides(cfg, sets).env.nav_speed == (0.8, 1.5)
    assert protocols.target_overrides("open_v1") == ()


def test_a_held_out_family_is_evaluated_under_its_protocol_and_in_no_table():
    """scenes/families/cluttered/holdout/: the protocol's held-out families (the check of a fix on
    a family nobody tuned on) get cluttered_v2's target and detector, their own slots and a seed of
    their own, and are neither a table family nor a training family."""
    path = os.path.join(protocols.CLUTTERED_DIR, protocols.HOLDOUT, "warehouse.toml")
    assert protocols.of_family(path) is CLUTTERED
    assert "warehouse" not in protocols.families(CLUTTERED) and "warehouse" not in scenes.UNSEEN_FAMILIES
    assert "warehouse" not in scenes.available_families()
    ev = E.eval_config(E.tiny_config(camera=24), path)
    assert ev.env.nav_goal == "hide" and ev.perception.localize.detector.noise_enabled
    fam = scenes.load_family(path, resolve_slots(ev.env))
    assert fam.split == "unseen" and E.family_index(path, [path]) == len(E.FAMILY_ORDER)
    # another folder's subfolder named holdout is not the protocol's
    assert protocols.of_family(os.path.join(scenes.FAMILIES_DIR, protocols.HOLDOUT, "x.toml")).name == "open_v1"


def test_cluttered_families_are_denser_than_their_namesakes():
    for name in scenes.UNSEEN_FAMILIES:
        dense, _ = S.layout_coverage(protocols.family_path(CLUTTERED, name), 4)
        sparse, _ = S.layout_coverage(name, 4)
        assert dense > 1.3 * sparse and dense > 0.03, (name, dense, sparse)


def test_hiding_target_passes_behind_obstacles_of_a_fixed_layout():
    """Rows of parked cars and pillars around the spawn (the cluttered garage's protocol):
    the target hides inside the fan and the straight path to it gets blocked."""
    path = protocols.family_path(CLUTTERED, "garage")
    cfg = E.tiny_config(camera=32, episode_length=150)
    env = TrackingEnv(E.eval_config(cfg, path).env)
    cars = [(x, y, 0.0, 1.8, 4.4, 1.6) for x in (-5.0, -2.5, 2.5, 5.0, 7.5) for y in (-4.0, 4.5)]
    pillars = [(x, y, 0.0, 0.7, 0.7, 3.0) for x in (-6.0, 0.0, 6.0) for y in (-8.0, 0.5, 8.0) if (x, y) != (0.0, 0.5)]
    lay = scenes.make_layout(env.slots["box"], env.slots["cylinder"], (-3.0, 0.5, 0.0), (-0.5, 0.5, 0.0),
                             boxes=cars + pillars, arena=(28.0, 28.0))
    n = 4
    lays = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), lay)
    state0 = jax.vmap(env.reset_with_layout)(jax.random.split(jax.random.PRNGKey(3), n), lays)
    res = E.evaluate_family(E.baseline("rule", cfg), path, E.EvalSpec(episodes=n, record=n), env_state0=state0)
    fr = S.trace_fractions(res.trace, res.layouts, res.target_geom_id)
    assert fr["steps"] > 100
    assert fr["occluded_in_fan"] > 0 and fr["blocked"] > 0, fr
    assert fr["missed_in_fan"] >= fr["occluded_in_fan"]


def test_eval_cli_protocol_errors(capsys):
    assert EC.main(["--method", "rule", "--protocol", "cluttered_v2", "--families", "nope"]) == 2
    assert "no family 'nope'" in capsys.readouterr().err
    assert EC.main(["--method", "rule", "--protocol", "bogus"]) == 2
    assert "--protocol: unknown 'bogus'" in capsys.readouterr().err
