"""Colours, textures and classes of the scene (rspt_jax/sim/appearance.py): the colour image
against MuJoCo's mj_ray hits mapped through the same look in float64 NumPy, the palettes of the
family files, and bad [appearance] tables."""

import os
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sim_helpers as H

from rspt_jax.sim import appearance as A
from rspt_jax.sim import scenes
from rspt_jax.sim.camera import pixel_directions


@pytest.fixture(scope="module")
def cam16():
    return H.get_env("policy", 16)


@pytest.fixture(scope="module")
def scenes16(cam16):
    """One sampled layout of each family, its render, colour image and look."""
    sampled = H.all_family_layouts()
    lays = [H.index(sampled[f][1], 0) for f in H.FAMILIES]
    state = H.reset_batch(cam16, lays, 0)
    env = cam16.env

    @jax.jit
    def colour(state):
        def one(s):
            d, i = env.render(s)
            return d, i, env.color(s, d, i), env.look(s)
        return jax.vmap(one)(state)

    return state, jax.tree_util.tree_map(np.asarray, colour(state))


def _reference_colour(env, state, look):
    """float64 NumPy colour image from mj_ray's ids and distances and the episode's look."""
    depth, ids = H.mj_ray_image(env, state)
    cam = env.cfg.camera
    x, y, yaw = (float(v) for v in np.asarray(state.data.qpos)[:3])
    ego = pixel_directions(cam).astype(np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    dirs = np.stack([c * ego[..., 0] - s * ego[..., 1], s * ego[..., 0] + c * ego[..., 1], ego[..., 2]], -1)
    points = np.array([x, y, cam.mount_height]) + depth[..., None] * dirs
    rgb = np.asarray(look.rgb, np.float64)
    period = np.asarray(look.period, np.float64)
    gid = np.maximum(ids, 0)
    odd = np.floor(points / period[gid][..., None] + 0.5).astype(np.int64).sum(-1) % 2
    ref = rgb[gid] * (1.0 - A.CHECKER_DARKEN * odd)[..., None]
    return np.where((ids >= 0)[..., None], ref, np.asarray(look.sky, np.float64)), ids


def test_colour_image_equals_mj_ray_hits_through_the_same_look(cam16, scenes16):
    state, (depth, ids, rgb, look) = scenes16
    env = cam16.env
    checked = 0
    for i, fam in enumerate(H.FAMILIES):
        one = jax.tree_util.tree_map(lambda a: a[i], look)
        ref, ref_ids = _reference_colour(env, H.index(state, i), one)
        assert (ids[i] == ref_ids).all(), fam
        err = np.abs(rgb[i] - ref).max(-1)
        # a pixel whose hit point lies within float32 rounding of a checker edge may take the
        # other square; any other difference is a wrong albedo, texture or sky
        assert (err > 1e-5).mean() <= 0.02, f"{fam}: {(err > 1e-5).sum()} pixels differ"
        assert (err[err > 1e-5] <= A.CHECKER_DARKEN + 1e-5).all(), fam
        checked += (ref_ids >= 0).sum()
        # the checker is there: textured surfaces show both shades
        assert len(np.unique(np.round(rgb[i][ids[i] == env.index.floor], 5), axis=0)) >= 2, fam
    assert checked > 0.5 * len(H.FAMILIES) * ids[0].size  # mostly hits: a real comparison


def test_looks_come_from_the_family_palettes(cam16, scenes16):
    state, (_, ids, _, look) = scenes16
    env = cam16.env  # the training family's env renders every family's layout
    tab = env.look_table
    rgb = look.rgb[0]
    jit = tab.look.jitter
    assert jit > 0  # the training family randomises
    for gid in range(tab.geom_palette.shape[0]):
        pal = tab.palettes[tab.geom_palette[gid], : tab.sizes[tab.geom_palette[gid]]]
        lo, hi = np.clip(pal * (1 - jit), 0, 1) - 1e-6, np.clip(pal * (1 + jit), 0, 1) + 1e-6
        assert ((rgb[gid] >= lo) & (rgb[gid] <= hi)).all(-1).any(), gid
    # one look per episode: a new layout draws other colours
    assert np.abs(look.rgb[0] - look.rgb[1]).max() > 0.05
    assert (look.label[0] == tab.geom_label).all()


def test_the_look_is_a_function_of_the_layout(cam16):
    env = cam16.env
    lay = H.index(H.all_family_layouts()[H.FAMILIES[0]][1], 0)
    s0 = H.index(H.reset_batch(cam16, [lay], 0), 0)
    s1 = H.index(H.reset_batch(cam16, [lay], 5), 0)  # another reset key, same layout
    a, b = env.look(s0), env.look(s1)
    np.testing.assert_array_equal(np.asarray(a.rgb), np.asarray(b.rgb))
    np.testing.assert_array_equal(np.asarray(a.period), np.asarray(b.period))


def test_classes_are_shared_between_families_and_distractors_exist():
    fams = {f: scenes.load_family(f) for f in scenes.available_families()}
    labels = {f: {A.CLASSES[g.label] for g in fam.groups} for f, fam in fams.items()}
    assert "car" in labels["garage"] and "car" in labels["urban_road"]
    assert "tree" in labels["garden"] and "tree" in labels["snow_forest"]
    assert not labels["flexible_room"] & labels["garden"]  # unseen classes in unseen scenes
    # some unseen family has obstacles of the target's colour
    distract = [f for f, fam in fams.items() if fam.split == "unseen"
                and any(c in fam.look.target for g in fam.groups for c in g.colors)]
    assert distract, "no family holds distractors of the target's colour"


@pytest.mark.parametrize("table, field", [
    ('[appearance]\nfloor = ["#12345"]', "appearance.floor[0]"),
    ('[appearance]\nsky = 3', "appearance.sky"),
    ('[appearance]\njitter = 0.9', "appearance.jitter"),
    ('[appearance]\nfog = 1', "appearance.fog"),
    ('[appearance]\ntexture = [2.0, 1.0]', "appearance.texture"),
])
def test_bad_appearance_tables_name_the_field(tmp_path, table, field):
    path = tmp_path / "fam.toml"
    path.write_text(table + '\n[[groups]]\nshape = "box"\ncount = 1\n')
    with pytest.raises(scenes.FamilyError, match=str(path)) as e:
        scenes.load_family(str(path))
    assert field in str(e.value)


def test_unknown_group_label_lists_the_classes(tmp_path):
    path = tmp_path / "fam.toml"
    path.write_text('[[groups]]\nshape = "box"\ncount = 1\nlabel = "spaceship"\ncolors = ["#ffffff"]\n')
    with pytest.raises(scenes.FamilyError, match="groups\\[0\\].label.*car"):
        scenes.load_family(str(path))
