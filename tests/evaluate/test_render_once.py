"""Evaluation renders and detects each frame once: the sensing step keeps the frame it perceived
and the detector's box of it (``keep_frame``), and VT+Rule and the trace read them, instead of
rendering again or running the detector a second time.

The recorded results below were taken from the evaluation that rendered each frame twice (on a
2-core CPU): the rule's episodes under the DiMP-like detector of ``cluttered_v2`` (its key
must be the one the pipeline used) and the first two episodes' whole trace are unchanged.
"""

import hashlib

import jax
import numpy as np

from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import protocols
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


def test_rule_results_equal_those_recorded_before():
    res = E.evaluate_family(E.baseline("rule", CFG), protocols.family_path("cluttered_v2", "garden"), 3, 4,
                            record=2)
    assert [float(x).hex() for x in np.asarray(res.stats.reward)] == [
        "0x1.92b3420000000p+4", "0x1.cabb940000000p+4", "0x1.7f781a0000000p+4"]
    assert np.asarray(res.stats.length).tolist() == [40, 40, 40]
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(res.trace):
        h.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    assert h.hexdigest() == "401ab6063bf005b616b610706fbc21db938d47dfbd9aa3e4c4b79c8d9ea233f0"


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

    def spy(method, family, episodes, seed_index, **kw):
        res = real(method, family, episodes, seed_index, **kw)
        calls.append((method.kind, family, episodes, kw.get("record"), int(np.asarray(res.stats.length)[0])))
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
