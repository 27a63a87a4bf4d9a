"""The DiMP-like detector's visibility rule (localize.DetectorConfig.min_visible_fraction):
the analytic full-silhouette pixel count against the ray caster's count of an unoccluded
target, the visible fraction of a target mostly hidden behind a box against the pixel ratio
of the occluded and unoccluded renders, and the detector missing it only when the rule is on.

Compiles: one jitted render of the 64 x 64 camera (batch of 8 hand-made layouts).
"""

import dataclasses

import jax
import numpy as np

from rspt_jax.perception import localize
from rspt_jax.sim import scenes
from rspt_jax.sim.env import EnvConfig, TrackingEnv

ENV = TrackingEnv(EnvConfig())
NB, NC = ENV.slots["box"], ENV.slots["cylinder"]
RENDER = jax.jit(jax.vmap(ENV.render))
TID = ENV.target_geom_id
DISTANCES = (1.5, 2.5, 4.0, 6.0)
# a 3 m tall box 1.5 m ahead whose left edge is at y = 0.1 m: of a target at 3 m (y in
# [-0.3, 0.3]) only rays with y > 0.2 at the target pass, a sixth of its width
HIDING_BOX = (1.5, -0.9, 0.0, 0.4, 2.0, 3.0)


def _renders():
    lays = [scenes.make_layout(NB, NC, (0.0, 0.0, 0.0), (d, 0.0, 0.0)) for d in DISTANCES]
    lays += [scenes.make_layout(NB, NC, (0.0, 0.0, 0.0), (3.0, 0.0, 0.0), boxes=[HIDING_BOX]),
             scenes.make_layout(NB, NC, (0.0, 0.0, 0.0), (3.0, 0.0, 0.0))]
    lays += [lays[-1]] * (8 - len(lays))
    batch = jax.tree_util.tree_map(lambda *x: np.stack(x), *lays)
    states = jax.vmap(ENV.reset_with_layout)(jax.random.split(jax.random.PRNGKey(0), 8), batch)
    depth, hit = RENDER(states)
    return np.asarray(depth), np.asarray(hit)


DEPTH, HIT = _renders()
CFG = localize.DetectorConfig(min_visible_fraction=0.35)


def test_detector_defaults_match_the_model_and_camera():
    cam = ENV.cfg.camera
    r, half_h = ENV.index.target_visual_size
    d = localize.DetectorConfig()
    assert (d.target_radius, d.target_height) == (r, 2 * half_h)
    assert (d.hfov_deg, d.camera_height) == (cam.hfov_deg, cam.mount_height)
    assert d.min_visible_fraction == 0.0  # off unless a protocol turns it on


def test_unoccluded_target_has_visible_fraction_near_one():
    for i, dist in enumerate(DISTANCES):
        count = int(np.sum(HIT[i] == TID))
        z = float(np.mean(DEPTH[i][HIT[i] == TID]))
        expected = float(localize.expected_target_pixels(z, HIT[i].shape, CFG))
        assert 0.75 < count / expected < 1.3, (dist, count, expected)
        frac = float(localize.visible_fraction(DEPTH[i], HIT[i], TID, CFG))
        assert abs(frac - count / expected) < 1e-5
        det = localize.mask_bbox_source(jax.random.PRNGKey(0), DEPTH[i], HIT[i], TID, CFG)
        assert bool(det.found)


def test_mostly_hidden_target_is_missed():
    hidden, full = len(DISTANCES), len(DISTANCES) + 1
    n_hidden, n_full = int(np.sum(HIT[hidden] == TID)), int(np.sum(HIT[full] == TID))
    assert n_hidden >= CFG.min_pixels and n_hidden < 0.3 * n_full, (n_hidden, n_full)  # a sliver shows
    frac = float(localize.visible_fraction(DEPTH[hidden], HIT[hidden], TID, CFG))
    ratio = n_hidden / n_full  # independent: the pixels the box leaves over the unoccluded render's
    assert abs(frac - ratio) < 0.1 and frac < CFG.min_visible_fraction, (frac, ratio)
    key = jax.random.PRNGKey(0)
    on = localize.mask_bbox_source(key, DEPTH[hidden], HIT[hidden], TID, CFG)
    off = localize.mask_bbox_source(key, DEPTH[hidden], HIT[hidden], TID, dataclasses.replace(CFG, min_visible_fraction=0.0))
    assert not bool(on.found) and bool(off.found)  # enough pixels for the old detector, too few for DiMP
    np.testing.assert_array_equal(on.bbox, off.bbox)
    # through the whole localisation (the pipeline's entry point) too
    p, found, _ = localize.localize(key, ENV.K, DEPTH[hidden], HIT[hidden], TID, localize.LocalizeConfig(detector=CFG))
    assert not bool(found) and np.all(np.asarray(p) == 0)
