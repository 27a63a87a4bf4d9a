"""The env batch sharded over 2 (forced host) devices trains like 1 device, within float tolerance.

Runs in a subprocess: the device count is fixed when JAX starts
(``XLA_FLAGS=--xla_force_host_platform_device_count=2``). Same key and the same two learning
blocks of envs (``make_train(cfg, shards=2)``, what train.py builds for 2 devices), 2 updates on
one device and sharded over both (``jit_on_devices``, train.py's placement): parameters, env
state and metrics must agree, and the sharded update compiles once. The sharded run's
checkpoint (``Checkpointer``, as train.py saves it) then restores in a second process with one
device, bit for bit and on that device (a checkpoint written on several GPUs resumes on one GPU
or the CPU; there train.py builds one block, the plain shuffle).
"""

import os
import subprocess
import sys

# both scripts: the PRNG and conftest's compilation cache. rbg compiles ~3x faster on CPU than
# threefry; sharding does not change its bits here (checked: this test passes with it).
# PRNG=threefry2x32 runs the same check with the default PRNG.
PREAMBLE = r'''
import os, sys, time
import jax
jax.config.update("jax_default_prng_impl", os.environ.get("PRNG", "rbg"))
cache = os.environ.get("RSPT_JAX_CACHE")
if cache:
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
import numpy as np
def plain(tree):  # every leaf as a numpy array (keys as their data)
    return [np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
            for x in jax.tree_util.tree_leaves(tree)]
'''

SCRIPT = PREAMBLE + r'''
from rspt_jax.control.loop import TrainConfig, make_train, jit_on_devices
from rspt_jax.control.ppo import PPOConfig
from rspt_jax.sim.env import EnvConfig
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.predict import PredictorConfig
assert jax.device_count() == 2, jax.devices()
p = PPOConfig(num_epochs=1, num_minibatches=2)
cfg = TrainConfig(env=EnvConfig(target_mode="navigate", camera=CameraConfig(height=16, width=16)),
                  method="vist", adversarial=False, predictor=PredictorConfig(kind="kf"),
                  num_envs=4, rollout_steps=4, predictor_batch=4, tracker_ppo=p, target_ppo=p)
_, init, update = make_train(cfg, shards=2)
init = jax.jit(init)
step = jax.jit(update)
def run(r, n=2, keep=None, step=step):
    ms = []
    for _ in range(n):
        r, m = step(r); ms.append(jax.device_get(m))
    if keep is not None:
        keep.append(r)
    return jax.device_get(r), ms
t = time.time()
r1, m1 = run(init(jax.random.PRNGKey(0)))
t1 = time.time()
try:  # an update built for one learning block cannot be placed on two devices
    jit_on_devices(update, init(jax.random.PRNGKey(0)), shards=1)
    raise AssertionError("a 1-block update was placed on 2 devices")
except ValueError as e:
    assert "learn_shards(cfg, 2)" in str(e), e
rs, sharded_step = jit_on_devices(update, init(jax.random.PRNGKey(0)), shards=2)  # train.py's placement
sh = rs.env.data.qpos.sharding
kept = []
r2, m2 = run(rs, keep=kept, step=sharded_step)
# one program: the update hands the runner back at the shardings it took (a leaf handed back
# replicated would make the second update compile again)
assert sharded_step._cache_size() == 1, sharded_step._cache_size()
t2 = time.time()
print(f"unsharded {t1-t:.0f}s sharded {t2-t1:.0f}s", file=sys.stderr)
# the sharded run really was partitioned over both devices
assert len(sh.device_set) == 2 and not sh.is_fully_replicated, sh
worst = 0.0
for name, a, b in [("tracker", r1.tracker.params, r2.tracker.params), ("env.qpos", r1.env.data.qpos, r2.env.data.qpos)]:
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-4, err_msg=name)
        worst = max(worst, float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64)))))
for a, b in zip(m1, m2):
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-4, err_msg=k)
changed = max(float(np.max(np.abs(np.asarray(x) - np.asarray(y)))) for x, y in zip(
    jax.tree_util.tree_leaves(r1.tracker.params), jax.tree_util.tree_leaves(jax.device_get(init(jax.random.PRNGKey(0)).tracker.params))))
assert changed > 1e-5, "training did not change the parameters"
# the sharded run's checkpoint, as train.py writes it, for RESUME_SCRIPT (one device), with every
# array of the saved state beside it
from rspt_jax.control.checkpoint import Checkpointer
run_dir = sys.argv[1]
w = Checkpointer(run_dir, cfg)
assert w.save(kept[0]) == 2
w.close()
np.savez(os.path.join(run_dir, "saved_state.npz"), *plain(kept[0]))
print("OK", worst, changed)
'''

RESUME_SCRIPT = PREAMBLE + r'''
from rspt_jax.control import checkpoint, seeds
assert jax.device_count() == 1, jax.devices()
run_dir = sys.argv[1]
cfg, runner = checkpoint.restore(run_dir)
assert int(seeds.counter(runner.update)) == 2
for x in jax.tree_util.tree_leaves(runner):
    if isinstance(x, jax.Array):
        assert len(x.sharding.device_set) == 1, x.sharding
# the restored state is the saved one, bit for bit, on the one device
ref = np.load(os.path.join(run_dir, "saved_state.npz"))
leaves = plain(runner)
assert len(leaves) == len(ref.files) > 0
for i, x in enumerate(leaves):
    np.testing.assert_array_equal(x, ref[f"arr_{i}"])
print("RESUMED")
'''


def test_two_device_sharded_run_matches_one_device_and_resumes_on_one(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip())
    # the persistent compilation cache of conftest, shared with the subprocess
    env.setdefault("RSPT_JAX_CACHE", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".jax_cache")))
    run_dir = str(tmp_path / "sharded_run")
    out = subprocess.run([sys.executable, "-c", SCRIPT, run_dir], capture_output=True, text=True, env=env, timeout=1200)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-5000:]
    assert "OK" in out.stdout, out.stdout
    # the checkpoint written on 2 devices restores on 1 (a CPU), bit for bit
    one = dict(env, XLA_FLAGS=os.environ.get("XLA_FLAGS", ""))
    out = subprocess.run([sys.executable, "-c", RESUME_SCRIPT, run_dir], capture_output=True, text=True, env=one,
                         timeout=1200)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-5000:]
    assert "RESUMED" in out.stdout, out.stdout
