import dataclasses
import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.perception import camera_model as cm
from rspt_jax.perception import pipeline

_spec = importlib.util.spec_from_file_location("perception_scene", pathlib.Path(__file__).with_name("_scene.py"))
scene = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene)

TARGET_ID = 7


def _frame_map(cfg, detection=None):
    depth, ids = scene.render((0.0, 0.0, 0.0), walls=[(4.0, -30.0, 4.0, 30.0, 3.0, 5)],
                              cylinders=[(2.0, 0.0, 0.3, 1.6, TARGET_ID)])
    state = pipeline.init(cfg, jnp.zeros(3))
    _, percept = pipeline.step(cfg, jnp.asarray(cm.intrinsics(64, 64, 90.0)), TARGET_ID, state,
                               jax.random.PRNGKey(0), jnp.asarray(depth), jnp.asarray(ids), jnp.zeros(3),
                               detection)
    return np.asarray(percept.local_map), bool(percept.found)


def test_the_target_leaves_no_occupied_cells_in_the_map():
    """The detected target's box is kept out of the map (default), with the simulated
    detector and with an external detection; the switch off puts it back."""
    cell = int(math.floor((1.75 + 10.0) / 0.5)), int(math.floor(10.0 / 0.5))
    on = pipeline.PerceptionConfig()
    off = dataclasses.replace(on, map_excludes_target=False)
    for cfg, det, occupied in ((on, None, False), (on, (jnp.array([2.3, 0.0]), jnp.array(True)), False),
                               (off, None, True)):
        m, found = _frame_map(cfg, det)
        assert found
        assert m[cell + (1,)] == 1
        assert (m[cell + (0,)] > 0.5) == occupied, (cfg.map_excludes_target, det is None, m[cell + (0,)])
