"""The profiler summary (rspt_jax/evaluate/profile.py): kernels of a traced call are mapped to the
named scope of the code that made them, through the optimised HLO's op_name metadata."""

import json
import os

import jax
import jax.numpy as jnp

from rspt_jax.evaluate import profile


def test_trace_is_summed_by_stage(tmp_path):
    def f(x):
        with jax.named_scope("physics"):
            y = jnp.sin(x) * 2.0
        with jax.named_scope("ppo_tracker"):
            z = jnp.tanh(y @ y.T).sum()
        return z + jnp.cos(x).sum()  # outside every scope: "other"

    x = jnp.ones((128, 128))
    compiled = jax.jit(f).lower(x).compile()
    compiled(x).block_until_ready()
    summary = profile.profile_call(lambda: compiled(x), compiled.as_text(), str(tmp_path), "t")
    assert {"physics", "ppo_tracker"} <= set(summary["stages"]), summary["stages"]
    assert summary["kernels"] >= 2 and summary["device_ms"] > 0
    assert abs(sum(v["share"] for v in summary["stages"].values()) - 1.0) < 1e-3
    tops = {r["stage"] for r in summary["top"]}
    assert tops <= set(profile.STAGES) | {profile.OTHER} or any("more" in t for t in tops)
    for name in ("t.json", "t.md", "t.hlo.txt.gz"):
        assert os.path.getsize(tmp_path / name) > 0
    assert json.load(open(tmp_path / "t.json"))["stages"] == summary["stages"]
    assert "| physics |" in open(tmp_path / "t.md").read()


def test_stage_of_takes_the_outermost_known_scope():
    assert profile.stage_of("jit(update)/while/body/physics/render/add") == "physics"
    assert profile.stage_of("jit(update)/ppo_target/transpose(jvp(conv))") == "ppo_target"
    assert profile.stage_of("jit(update)/while/cond") == profile.OTHER
    assert profile.stage_of(None) == profile.OTHER
    # scopes opened inside a vmapped / differentiated function carry the transformation's name
    # (op_names of the 2026-12-15 H200 profile of the update)
    assert profile.stage_of("jit(update)/while/body/eval_jaxpr/vmap(render)/reduce") == "render"
    assert profile.stage_of("jit(update)/while/body/eval_jaxpr/vmap(perception)/jit(clip)/min") == "perception"
    assert profile.stage_of("jit(update)/while/transpose(jvp(predict))/add") == "predict"
    assert profile.stage_of("jit(update)/while/body/jit(clip)/min") == profile.OTHER


def test_hlo_op_names_reads_instruction_metadata():
    text = ('  %fusion.12 = f32[4]{0} fusion(%p), kind=kLoop, calls=%c, metadata={op_name="jit(f)/physics/sin" '
            'stack_frame_id=3}\n  ROOT %copy-start.3 = f32[4]{0} copy(%fusion.12), metadata={op_name="jit(f)/gae/x"}')
    names = profile.hlo_op_names(text)
    assert names["fusion_12"] == "jit(f)/physics/sin" and names["copy_start_3"] == "jit(f)/gae/x"


def test_loop_census_counts_body_runs_through_nesting():
    """A hand-counted program: a 5-step scan (scope "physics") holding a 3-step scan and a
    while loop (2 trips assumed), a fully unrolled 4-step scan holding a 6-step scan, and a
    cond whose larger branch holds a 7-step scan."""
    import jax.numpy as jnp
    from rspt_jax.evaluate.profile import loop_census

    def inner(c, _):
        c = jax.lax.scan(lambda a, _: (a + 1.0, None), c, None, length=3)[0]
        return jax.lax.while_loop(lambda a: a < 100.0, lambda a: a * 2.0, c), None

    def f(x):
        with jax.named_scope("physics"):
            x = jax.lax.scan(inner, x, None, length=5)[0]
        x = jax.lax.scan(lambda c, _: (jax.lax.scan(lambda a, _: (a - 1.0, None), c, None, length=6)[0], None),
                         x, None, length=4, unroll=True)[0]
        return jax.lax.cond(x > 0, lambda y: jax.lax.scan(lambda a, _: (a + 1.0, None), y, None, length=7)[0],
                            lambda y: y, x)

    rows = loop_census(jax.make_jaxpr(f)(jnp.float32(1.0)).jaxpr, while_trips=2)
    assert rows == {("physics", "scan", "length 5"): 5, ("physics", "scan", "length 3"): 15,
                    ("physics", "while", "2 trips"): 10, ("other", "scan", "length 6"): 24,
                    ("other", "scan", "length 7"): 7}
