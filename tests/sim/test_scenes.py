"""Scene families: loading, validation errors, and properties of 1,000 sampled layouts each."""

import os
import sys
import textwrap

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sim_helpers as H

from rspt_jax.sim import scenes
from rspt_jax.sim.env import EnvConfig
from rspt_jax.sim.model import AGENT_RADIUS
from rspt_jax.sim.scenes import FamilyError

SLOTS = {"box": 24, "cylinder": 16}  # holds every shipped family


def test_shipped_families_load_with_env_slot_budget():
    assert scenes.available_families() == sorted(H.FAMILIES)
    assert (H.NB, H.NC) == (SLOTS["box"], SLOTS["cylinder"])
    for name in H.FAMILIES:
        fam = scenes.load_family(name, SLOTS)
        assert fam.name == name
        assert fam.split == ("train" if name == scenes.TRAIN_FAMILY else "unseen")
        need = fam.slot_counts()
        assert need["box"] <= SLOTS["box"] and need["cylinder"] <= SLOTS["cylinder"]
        assert fam.groups
    assert set(scenes.UNSEEN_FAMILIES) | {scenes.TRAIN_FAMILY} == set(H.FAMILIES)


# ---------------------------------------------------------------------------- broken files

BASE = """
name = "broken"
split = "unseen"
{top}

[arena]
size = {arena}
walls = true

[spawn]
distance = {distance}

[[groups]]
shape = "box"
count = {count}
placement = "{placement}"
size_x = {size_x}
size_y = [0.5, 1.0]
height = [0.5, 1.0]
{group_extra}
"""

GOOD = {"top": "", "arena": "[20.0, 20.0]", "count": "[2, 4]", "placement": "uniform", "size_x": "[0.5, 1.0]",
        "group_extra": "", "distance": "2.5"}


def _write(tmp_path, name, text):
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(text))
    return str(p)


def test_base_file_is_valid(tmp_path):
    fam = scenes.load_family(_write(tmp_path, "good", BASE.format(**GOOD)), SLOTS)
    assert fam.groups[0].count == (2, 4) and fam.arena == (20.0, 20.0)


BROKEN = {
    "unknown_top_key": ({"top": 'colour = "red"'}, "colour"),
    "unknown_group_key": ({"group_extra": "colour = 3"}, "groups[0].colour"),
    "negative_size": ({"size_x": "[-1.0, 2.0]"}, "groups[0].size_x"),
    "count_min_gt_max": ({"count": "[5, 2]"}, "groups[0].count"),
    "too_many_for_slots": ({"count": f"[2, {SLOTS['box'] + 1}]"}, "groups"),
    "spawn_cannot_clear": ({"arena": "[5.0, 5.0]"}, "spawn"),
    "bad_placement": ({"placement": "spiral"}, "groups[0].placement"),
    # non-finite numbers (NaN gave a nan table, inf an OverflowError traceback)
    "nan_arena": ({"arena": "[nan, 20.0]"}, "arena.size"),
    "inf_arena": ({"arena": "[inf, 20.0]"}, "arena.size"),
    "nan_spawn": ({"distance": "nan"}, "spawn.distance"),
    "inf_size": ({"size_x": "[0.5, inf]"}, "groups[0].size_x"),
    "nan_keep": ({"group_extra": "keep = nan"}, "groups[0].keep"),
    # wrong types and values out of their stated range
    "bool_count": ({"count": "true"}, "groups[0].count"),
    "huge_arena": ({"arena": "[5000.0, 20.0]"}, "arena.size"),
    "huge_jitter": ({"placement": "grid", "group_extra": "jitter = 500.0"}, "groups[0].jitter"),
    "jitter_over_half_spacing": ({"placement": "grid", "group_extra": "jitter = 3.5"}, "groups[0].jitter"),
    "nan_row": ({"placement": "rows", "group_extra": "rows = [nan]"}, "groups[0].rows"),
    # what would ask for GBs once vmapped over the envs: bounded before anything is allocated
    "tiny_spacing": ({"placement": "grid", "group_extra": "spacing = [0.1, 0.1]"}, "groups[0].spacing"),
    "huge_tries": ({"distance": "2.5\ntries = 1000000"}, "spawn.tries"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_family_raises_naming_file_and_field(tmp_path, case):
    over, field = BROKEN[case]
    path = _write(tmp_path, case, BASE.format(**{**GOOD, **over}))
    with pytest.raises(FamilyError) as e:
        scenes.load_family(path, SLOTS)
    msg = str(e.value)
    assert path in msg
    assert f"'{field}'" in msg, msg


def test_empty_family_rejected_unless_allowed(tmp_path):
    """An empty file, or one with no [[groups]], is refused (it trained in an empty room with exit 0);
    allow_empty = true makes an empty room explicit."""
    with pytest.raises(FamilyError, match="the file is empty"):
        scenes.load_family(_write(tmp_path, "empty", ""))
    name_only = _write(tmp_path, "name_only", 'name = "x"\n')
    with pytest.raises(FamilyError, match=r"'groups': no obstacle groups.*allow_empty = true"):
        scenes.load_family(name_only)
    fam = scenes.load_family(_write(tmp_path, "room", 'name = "x"\nallow_empty = true\n'), SLOTS)
    assert fam.groups == () and fam.slot_counts() == {"box": 0, "cylinder": 0}


def test_layout_memory_bounded_before_allocation(tmp_path):
    """Many in-range groups together would still allocate too much per env: refused at load, with the
    estimate; the shipped families need a few kB."""
    group = '[[groups]]\nshape = "cylinder"\ncount = 256\nsize_x = 0.3\nheight = 1.0\n'
    path = _write(tmp_path, "heavy", "[spawn]\ntries = 64\n" + group * 8)
    with pytest.raises(FamilyError, match=r"'groups': drawing one layout would need 1\.1 MiB per environment"):
        scenes.load_family(path)
    assert max(scenes.layout_bytes(scenes.load_family(n)) for n in H.FAMILIES) < 8_000


def test_invalid_toml(tmp_path):
    path = _write(tmp_path, "bad_toml", 'name = "x"\n[arena\nsize = 3\n')
    with pytest.raises(FamilyError) as e:
        scenes.load_family(path)
    assert path in str(e.value) and "TOML" in str(e.value)


def test_missing_family_lists_known_families(tmp_path):
    with pytest.raises(FamilyError) as e:
        scenes.load_family("no_such_family")
    for name in H.FAMILIES:
        assert name in str(e.value)
    missing = str(tmp_path / "nope.toml")
    with pytest.raises(FamilyError) as e:
        scenes.load_family(missing)
    assert missing in str(e.value)


# ---------------------------------------------------------------------------- sampling


def _same(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def test_keys_determine_layouts():
    _, fn = H.sampler("flexible_room")  # the jitted sampler of the 1,000 layouts (no recompile)
    _, lay = H.family_layouts("flexible_room")
    keys = H.layout_keys()
    assert _same(fn(keys), lay)  # same keys, same layouts
    # a layout depends on its own key only: reorder and duplicate keys. (Only with threefry
    # keys: the "rbg" PRNG that tests/conftest.py may select is not batch-invariant under vmap.)
    if jax.config.jax_default_prng_impl == "threefry2x32":
        perm = np.random.default_rng(0).permutation(H.NUM_LAYOUTS)
        keys2 = keys[perm].at[1].set(keys[perm[0]])
        lay2 = jax.tree_util.tree_map(np.asarray, fn(keys2))
        exp = jax.tree_util.tree_map(lambda x: x[np.r_[perm[0], perm[0], perm[2:]]], lay)
        assert _same(lay2, exp)
    # different keys give different layouts (spawn and obstacles)
    assert len(np.unique(np.round(lay.tracker_pose, 4), axis=0)) == H.NUM_LAYOUTS
    flat = np.concatenate([lay.box_pos.reshape(H.NUM_LAYOUTS, -1), lay.cyl_pos.reshape(H.NUM_LAYOUTS, -1)], 1)
    assert len(np.unique(np.round(flat, 4), axis=0)) == H.NUM_LAYOUTS
    # and another seed another set
    other = fn(H.layout_keys(seed=1))
    assert not np.allclose(np.asarray(other.box_pos), lay.box_pos)


@pytest.fixture(scope="module", params=H.FAMILIES)
def sampled(request):
    return H.all_family_layouts()[request.param]


def _obstacle_sdf(lay, p):
    """Signed distances (N, NB + NC) from points p (N, 2) to every slot's footprint."""
    bd = H.box_sdf(p[:, None], lay.box_pos[..., :2], lay.box_half[..., :2], lay.box_yaw)
    cd = H.circle_sdf(p[:, None], lay.cyl_pos[..., :2], lay.cyl_size[..., 0])
    return bd, cd


def test_agents_clear_of_obstacles(sampled):
    fam, lay = sampled
    for name in ("tracker_pose", "target_pose"):
        p = getattr(lay, name)[:, :2].astype(np.float64)
        bd, cd = _obstacle_sdf(lay, p)
        bd = np.where(lay.box_active, bd, np.inf)
        cd = np.where(lay.cyl_active, cd, np.inf)
        worst = min(bd.min(), cd.min())
        assert worst >= AGENT_RADIUS, f"{fam.name}: {name} {worst:.3f} m from an obstacle"
        # documented: obstacles (not walls) are kept spawn.clearance away from both agents
        obs = min(bd[:, scenes.NUM_WALLS:].min(), cd.min())
        assert obs >= fam.spawn_clearance - 1e-4, f"{fam.name}: {name} {obs:.3f} m from an obstacle"


def test_agents_inside_arena(sampled):
    fam, lay = sampled
    hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
    for name in ("tracker_pose", "target_pose"):
        p = getattr(lay, name)
        assert (np.abs(p[:, 0]) <= hx - AGENT_RADIUS).all() and (np.abs(p[:, 1]) <= hy - AGENT_RADIUS).all()
        assert (np.abs(p[:, 0]) <= hx - fam.spawn_margin + 1e-4).all()
        assert (np.abs(p[:, 1]) <= hy - fam.spawn_margin + 1e-4).all()
    # the walls enclose the arena exactly when the family says so
    assert (lay.box_active[:, :scenes.NUM_WALLS] == fam.walls).all()
    if fam.walls:
        w = lay.box_pos[0, :scenes.NUM_WALLS]
        wh = lay.box_half[0, :scenes.NUM_WALLS]
        inner = np.abs(w[:, :2]).max(1) - wh[np.arange(4), [1, 1, 0, 0]]
        np.testing.assert_allclose(inner, [hy, hy, hx, hx], atol=1e-5)


def test_target_starts_in_view(sampled):
    _fam, lay = sampled
    d = lay.target_pose[:, :2] - lay.tracker_pose[:, :2]
    rho = np.linalg.norm(d, axis=1)
    theta = H.wrap(np.arctan2(d[:, 1], d[:, 0]) - lay.tracker_pose[:, 2])
    np.testing.assert_allclose(rho, 2.5, atol=1e-4)
    np.testing.assert_allclose(theta, 0.0, atol=1e-4)
    cfg = EnvConfig()
    assert ((rho <= cfg.fan_radius) & (np.abs(theta) <= np.deg2rad(cfg.fan_half_angle_deg))).all()


def test_line_of_sight_clear(sampled):
    fam, lay = sampled
    a = lay.tracker_pose[:, None, :2].astype(np.float64)
    b = lay.target_pose[:, None, :2].astype(np.float64)
    hit = H.segment_hits_box(a, b, lay.box_pos[..., :2], lay.box_half[..., :2], lay.box_yaw)
    assert not (hit & lay.box_active).any(), f"{fam.name}: a box blocks the line of sight"
    cd = H.segment_circle_dist(a, b, lay.cyl_pos[..., :2], lay.cyl_size[..., 0])
    assert not ((cd <= 0) & lay.cyl_active).any(), f"{fam.name}: a cylinder blocks the line of sight"
    # documented: the line of sight is kept spawn.clearance clear (sampled along the segment)
    s = np.linspace(0, 1, 201)[None, :, None]
    pts = (a + s * (b - a)).reshape(-1, 2)
    rep = lambda x: np.repeat(x, 201, axis=0)
    bd = H.box_sdf(pts[:, None], rep(lay.box_pos[..., :2]), rep(lay.box_half[..., :2]), rep(lay.box_yaw))
    cdd = H.circle_sdf(pts[:, None], rep(lay.cyl_pos[..., :2]), rep(lay.cyl_size[..., 0]))
    bd = np.where(rep(lay.box_active), bd, np.inf)[:, scenes.NUM_WALLS:]
    cdd = np.where(rep(lay.cyl_active), cdd, np.inf)
    assert min(bd.min(), cdd.min()) >= fam.spawn_clearance - 1e-3


def test_inactive_slots_parked_below_floor(sampled):
    _fam, lay = sampled
    for pos, top, act in ((lay.box_pos, lay.box_half[..., 2], lay.box_active),
                          (lay.cyl_pos, lay.cyl_size[..., 1], lay.cyl_active)):
        assert (pos[..., 2][~act] == scenes.PARK_Z).all()
        assert (pos[..., 2][~act] + top[~act] < 0).all()
        # active obstacles stand on the floor
        np.testing.assert_allclose(pos[..., 2][act], top[act], atol=1e-5)


def test_active_counts_within_family_ranges(sampled):
    fam, lay = sampled
    slices, used = H.group_slices(fam)
    total = 0
    for g, shape, sl in slices:
        act = (lay.box_active if shape == "box" else lay.cyl_active)[:, sl]
        n = act.sum(1)
        assert (n <= g.count[1]).all(), f"{fam.name}: {g} has {n.max()} active"
        if g.placement == "uniform":
            # the drawn count is within [min, max]; spawn conflicts may only park some of them
            assert n.max() >= g.count[0] and n.mean() >= 0.5 * g.count[0], (fam.name, g, n.mean())
        total += n
    # unused slots are never active
    assert not lay.box_active[:, used["box"]:].any()
    assert not lay.cyl_active[:, used["cylinder"]:].any()
    assert total.min() > 0 and total.mean() >= 3


def test_obstacles_respect_group_sizes(sampled):
    fam, lay = sampled
    slices, _ = H.group_slices(fam)
    for g, shape, sl in slices:
        if shape == "box":
            act = lay.box_active[:, sl]
            full = 2 * lay.box_half[:, sl][act]
            lo = np.array([g.size_x[0], g.size_y[0], g.height[0]]) - 1e-4
            hi = np.array([g.size_x[1], g.size_y[1], g.height[1]]) + 1e-4
        else:
            act = lay.cyl_active[:, sl]
            full = 2 * lay.cyl_size[:, sl][act]
            lo = np.array([g.size_x[0], g.height[0]]) - 1e-4
            hi = np.array([g.size_x[1], g.height[1]]) + 1e-4
        assert ((full >= lo) & (full <= hi)).all(), (fam.name, g)
