"""Obstacle slots sized to the family (EnvConfig.num_*_slots = None) change nothing but the cost.

The default env reserves only the slots its family can fill (flexible_room: 12 boxes, 8
cylinders) instead of the 24 + 16 that hold every shipped family. The same keys must give the
same episodes: the same obstacles, the same physics, the same depth images and rewards.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig, TrackingEnv, resolve_slots

N, STEPS = 8, 12


def _rollout(env: TrackingEnv, key):
    state = env.reset_batch(key, N)

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.randint(k, (N, 2), 0, env.num_actions)
            s = jax.vmap(env.auto_reset)(jax.vmap(env.step)(s, a))
            depth, ids = jax.vmap(env.render)(s)
            return s, (s.data.qpos, s.reward, depth, ids)

        return jax.lax.scan(body, state, jax.random.split(key, STEPS))[1]

    return state, run(state, key)


def _active(layout):
    """Active boxes (pos, half, yaw) and cylinders (pos, size) of each env, as NumPy lists."""
    out = []
    for i in range(layout.box_active.shape[0]):
        b, c = np.asarray(layout.box_active[i]), np.asarray(layout.cyl_active[i])
        out.append((np.asarray(layout.box_pos[i])[b], np.asarray(layout.box_half[i])[b],
                    np.asarray(layout.box_yaw[i])[b], np.asarray(layout.cyl_pos[i])[c],
                    np.asarray(layout.cyl_size[i])[c]))
    return out


def test_family_slots_resolve_from_the_family_file():
    assert resolve_slots(EnvConfig()) == {"box": 12, "cylinder": 8}
    assert resolve_slots(EnvConfig(num_box_slots=24, num_cylinder_slots=16)) == {"box": 24, "cylinder": 16}
    assert resolve_slots(EnvConfig(num_cylinder_slots=16)) == {"box": 12, "cylinder": 16}
    assert resolve_slots(EnvConfig(family="garage"))["cylinder"] == 0


@pytest.mark.parametrize("family", ["flexible_room", "garage"])  # garage: no cylinder slot at all
def test_family_slots_give_the_episodes_of_the_full_slot_budget(family):
    cam = CameraConfig(height=16, width=16)
    small = TrackingEnv(EnvConfig(family=family, camera=cam, target_mode="navigate"))
    full = TrackingEnv(EnvConfig(family=family, camera=cam, target_mode="navigate",
                                 num_box_slots=24, num_cylinder_slots=16))
    assert len(small.index.boxes) + len(small.index.cylinders) < len(full.index.boxes) + len(full.index.cylinders)
    key = jax.random.PRNGKey(3)
    s0, (q0, r0, d0, i0) = _rollout(small, key)
    s1, (q1, r1, d1, i1) = _rollout(full, key)
    # the same obstacles, drawn by two programs (other slot counts): equal to float32 rounding (seen:
    # 6e-8 m), where another draw or a lost obstacle differs by decimetres or in the counts (shapes)
    for a, b in zip(_active(s0.layout), _active(s1.layout)):
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6)
    np.testing.assert_allclose(q0, q1, atol=1e-5)
    np.testing.assert_allclose(r0, r1, atol=1e-5)
    # the same geoms get the same ids in both models (walls, then the obstacle slots in
    # order), except the target's and the cylinders', which come after the box slots
    remap = {full.index.target_geom: small.index.target_geom,
             **dict(zip(full.index.cylinders, small.index.cylinders)),
             **dict(zip(full.index.boxes, small.index.boxes[:len(full.index.boxes)]))}
    i1_mapped = np.vectorize(lambda g: remap.get(int(g), int(g)))(np.asarray(i1))
    assert np.mean(i1_mapped == np.asarray(i0)) > 0.999
    np.testing.assert_allclose(jnp.where(i1_mapped == i0, d1, d0), d0, atol=1e-5)
    assert np.mean(np.asarray(d0) > 0) > 0.5  # the images see something
