"""Evaluation renders and detects each frame once: the sensing step keeps the frame it perceived
and the detector's box of it (``keep_frame``), and VT+Rule and the trace read them, instead of
rendering again or running the detector a second time.

The recorded results below were taken from the evaluation that rendered each frame twice (on a
2-core CPU): the rule's episodes under the DiMP-like detector of ``cluttered_v2`` (its key
must be the one the pipeline used) and the first two episodes' whole trace are unchanged, to float tolerance.
"""

import dataclasses

import jax
import numpy as np
import pytest

from rspt_jax.evaluate import evaluate as E
from rspt_jax.rl import loop
from rspt_jax.sim.env import TrackingEnv

CFG = E.tiny_config(camera=32, episode_length=40)


def _renders_traced(monkeypatch, kind: str, record: int) -> int:
    return _traced(monkeypatch, TrackingEnv, "render", kind, record)


def _traced(monkeypatch, owner, name: str, kind: str, record: int) -> int:
    """How often ``owner.name`` is traced while tracing the evaluation rollout of ``kind``."""
    calls = []
    real = getattr(owner, name)
    monkeypatch.setattr(owner, name, lambda *a: (calls.append(1), real(*a))[1])
    sys = loop.build_system(E.eval_config(CFG, "garage"))
    rollout = E.make_rollout(sys, kind, 5, record=record)
    env0 = jax.eval_shape(jax.vmap(sys.env.reset), jax.random.split(jax.random.PRNGKey(0), 2))
    env0 = jax.tree_util.tree_map(lambda x: np.zeros(x.shape, x.dtype) if not jax.dtypes.issubdtype(
        x.dtype, jax.dtypes.prng_key) else jax.random.split(jax.random.key(0), x.shape), env0)
    jax.eval_shape(rollout, None, env0, jax.random.PRNGKey(1))
    return len(calls)


def test_each_step_renders_once(monkeypatch):
    # traced once for the first frame (sensing.start) and once in the scan's step body
    assert _renders_traced(monkeypatch, "rule", record=1) == 2
    assert _renders_traced(monkeypatch, "rule", record=0) == 2


def test_each_frame_is_detected_once(monkeypatch):
    # the box source (its mask box) runs in the perception stage only: the first frame and the step
    # body; VT+Rule and the trace read the detection the sensing state keeps
    from rspt_jax.perception import localize

    assert _traced(monkeypatch, localize, "mask_bbox", "rule", record=1) == 2
    assert _traced(monkeypatch, localize, "mask_bbox", "rule", record=0) == 2


# Episode returns of the three episodes (40 steps, r0 in [-1, 1] each) as recorded. XLA's CPU code
# differs between processors (vector widths, FMA contraction), so the same program's float32
# results differ in the last bits: seen 4 ulp (3e-7 relative) on another machine's third return,
# and up to 2.4e-7 relative with XLA_FLAGS=--xla_cpu_max_isa=SSE4_2 here. rtol 1e-5 is ~30 times
# that; one step of the 40 decided differently (another frame, a stale detection) moves a return
# by the step's reward, ~1e-2 and more, i.e. >= 4e-4 relative.
RECORDED_RETURNS = [25.168764114379883, 28.670795440673828, 23.966821670532227]
RETURN_RTOL = 1e-5

# The trace as recorded, one fingerprint per leaf (see _fingerprint): [rms, 4 projections].
RECORDED_TRACE = {
    "tracker_pose": [4.697665, 6.264607, 10.82012, -3.459508, -2.665509],
    "target_pose": [5.680615, 7.839179, 14.48534, -2.383709, -5.008774],
    "local_map": [0.4694799, -0.2521815, 0.846116, -0.4765673, 0.009342327],
    "history": [1.769384, 0.05447724, -2.984513, 1.151372, 1.451298],
    "history_mask": [0.8824681, -0.2819575, 0.6071632, -1.091617, -0.4891056],
    "target_est": [2.02384, -1.289709, -1.845436, -2.203174, 1.783602],
    "found": [0.9354143, 0.9149336, -0.9752229, -1.38451, -1.05622],
    "bbox": [16.15914, -8.149105, -0.2475887, -18.57909, -2.877312],
    "det_found": [0.9354143, 0.9149336, -0.9752229, -1.38451, -1.05622],
    "action": [3.582946, 5.732309, -3.02708, -3.890417, -4.596966],
    "reward": [0.6921666, 0.5254798, -0.5312891, -0.5358104, -0.5191809],
    "done": [0.1581139, 0.2293588, -0.4006981, -0.4750097, -0.0273839],
    "density": [0, 0, 0, 0, 0],
    "depth": [2.329884, -2.166635, -2.171498, -0.9747518, 2.082989],
    "hit_id": [20.36172, 3.874756, -7.315497, -2.719301, 24.24637],
}
# Tolerance of the projections, as a fraction of the leaf's rms. Continuous leaves (poses, the
# history, estimates, rewards) differ between processors by float32 rounding carried over 40
# steps, ~1e-6 of their rms (SSE4.2 code against AVX: <= 7.5e-7): 1e-4 keeps a 100-fold margin.
# Pixel leaves may also see a ray that grazes an edge hit the other object (a pixel's id and depth
# jump, a box edge moves by a pixel, a map cell flips; SSE4.2 code changed 4 of the map's 256,000
# cells by up to 0.14, 7e-4 of its rms): 1e-2 absorbs a few such pixels (one depth jump of 5 m is
# 5 / sqrt(81920) = 2e-3 of the rms of depth in a projection). A real change is far outside both:
# the trace shifted by one step moves the projections by 0.1 (poses, boxes) to 1 (frames) of the
# rms, one changed action or found flag of the 80 by ~1 / sqrt(80), 3e-2 to 2e-1 of the rms.
PIXEL_LEAVES = {"depth": 1e-2, "hit_id": 1e-2, "bbox": 1e-2, "local_map": 1e-2}
TRACE_TOL = 1e-4


def _fingerprint(x, k: int = 4) -> np.ndarray:
    """[rms, k fixed random projections / sqrt(n)] of a leaf: each projection moves by the rms of
    a change of the leaf (in expectation over the fixed weights), whatever entries it touches."""
    x = np.asarray(x, np.float64).ravel()
    w = np.random.default_rng(0).standard_normal((k, x.size))
    return np.concatenate([[np.sqrt(np.mean(x * x))], w @ x / np.sqrt(x.size)])


def test_rule_results_equal_those_recorded_before():
    spec = E.EvalSpec(protocol="cluttered_v2", episodes=3, record=2)
    res = E.evaluate_family(E.baseline("rule", CFG), "garden", spec, seed_index=4)
    np.testing.assert_allclose(np.asarray(res.stats.reward, np.float64), RECORDED_RETURNS, rtol=RETURN_RTOL, atol=0)
    assert np.asarray(res.stats.length).tolist() == [40, 40, 40]
    assert [f.name for f in dataclasses.fields(res.trace)] == list(RECORDED_TRACE)
    for name, want in RECORDED_TRACE.items():
        got = _fingerprint(getattr(res.trace, name))
        tol = PIXEL_LEAVES.get(name, TRACE_TOL)
        assert got[0] == pytest.approx(want[0], rel=TRACE_TOL, abs=1e-12), name
        np.testing.assert_allclose(got[1:], want[1:], rtol=0, atol=tol * want[0] + 1e-12, err_msg=name)


def test_viz_rollout_is_the_evaluation_rollout(monkeypatch, tmp_path):
    """viz's GIF is drawn from the evaluation rollout of a baseline (the sensing environment's
    step), not from a loop of its own, and written by the frame loop evaluation's GIFs use
    (``viz.write_gif``)."""
    import imageio.v2 as imageio

    from rspt_jax.evaluate import viz

    calls = []
    real = E.evaluate_family
    real_gif = viz.write_gif
    gifs = []

    def gif_spy(out, times, draw, ncols, *a, **kw):
        gifs.append((list(times), ncols))
        return real_gif(out, times, draw, ncols, *a, **kw)

    monkeypatch.setattr(viz, "write_gif", gif_spy)

    def spy(method, family, spec, **kw):
        res = real(method, family, spec, **kw)
        calls.append((method.kind, family, spec.episodes, spec.record, int(np.asarray(res.stats.length)[0])))
        return res

    monkeypatch.setattr(E, "evaluate_family", spy)
    out = viz.rollout_gif(str(tmp_path / "r.gif"), family="garage", steps=6, size=16, every=2, method="planner")
    (kind, family, episodes, record, length), = calls
    assert (kind, family, episodes, record) == ("planner", "garage", 1, 1) and 1 <= length <= 6
    assert len(imageio.mimread(out)) == (length + 1) // 2
    assert gifs == [(list(range(0, length, 2)), 2)]


def test_write_gif_draws_one_frame_per_step(tmp_path):
    from rspt_jax.evaluate import viz

    seen = []

    def draw(axes, t):
        seen.append((len(axes), t))
        axes[t % 3].plot([0, t], [0, 1])

    out = viz.write_gif(str(tmp_path / "sub" / "g.gif"), [0, 2, 5], draw, 3, (3.0, 1.0), 5.0, width_ratios=[2, 1, 1])
    import imageio.v2 as imageio

    frames = imageio.mimread(out)
    assert out == str(tmp_path / "sub" / "g.gif") and seen == [(3, 0), (3, 2), (3, 5)] and len(frames) == 3
    assert frames[0].shape[:2] == (100, 300)  # 3 x 1 inches at matplotlib's 100 dpi
