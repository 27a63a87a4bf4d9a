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
    # (op_names as a GPU profile of the update names them)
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


def _xla_bytes(compiled) -> float:
    cost = compiled.cost_analysis()
    return (cost[0] if isinstance(cost, (list, tuple)) else cost)["bytes accessed"]


def test_hlo_traffic_counts_loops_as_often_as_they_run():
    """Against XLA's own count of the same work written without a loop: XLA's ``cost_analysis``
    counts a scan of n matmuls as one (checked here, the reason for the walk), the walk of the
    scanned program counts n, within the loop's own bookkeeping; stages come from named scopes;
    of a conditional the larger branch counts."""
    x = jnp.ones((128, 128))

    def step(c):
        with jax.named_scope("ppo_tracker"):
            return jnp.tanh(c @ c)

    def scanned(n):
        return lambda x: jax.lax.scan(lambda c, _: (step(c), None), x, None, length=n)[0]

    def unrolled(n):
        def f(x):
            for _ in range(n):
                x = step(x)
            return x
        return f

    one = jax.jit(unrolled(1)).lower(x).compile()
    body = _xla_bytes(one)
    assert profile.hlo_traffic(one.as_text())["bytes"] == body  # loop-free: XLA's count exactly
    for n in (7, 30):
        scan = jax.jit(scanned(n)).lower(x).compile()
        assert _xla_bytes(scan) < 2 * body  # XLA: the body once, whatever n
        ref = _xla_bytes(jax.jit(unrolled(n)).lower(x).compile())
        t = profile.hlo_traffic(scan.as_text())
        assert ref <= t["bytes"] <= 1.1 * ref, (n, t["bytes"], ref)
        assert t["by_stage"]["ppo_tracker"] >= 0.9 * ref and not t["unknown_loops"]
    big = jax.jit(lambda p, x: jax.lax.cond(p, lambda y: step(step(step(y))), lambda y: y + 1.0, x))
    t = profile.hlo_traffic(big.lower(True, x).compile().as_text())
    assert t["bytes"] >= 3 * body


def test_hlo_traffic_lists_while_loops_of_unknown_length():
    x = jnp.ones((64, 64))
    f = jax.jit(lambda x: jax.lax.while_loop(lambda c: c.sum() < 1e9, lambda c: jnp.tanh(c @ c) * 2.0 + 1.0, x))
    text = f.lower(x).compile().as_text()
    one, five = profile.hlo_traffic(text), profile.hlo_traffic(text, unknown_trips=5)
    assert len(one["unknown_loops"]) == 1
    assert 3.0 < five["bytes"] / one["bytes"] <= 5.0  # the body five times, the copies around it once


def test_hlo_traffic_counts_an_in_place_update_by_its_slice():
    """A dynamic-update-slice into a donated 64 MiB buffer moves its 1 MiB slice, not the buffer
    (XLA updates it in place); the walk counts the slice read and written."""
    buf, v = jnp.zeros((64, 1024, 256)), jnp.ones((1024, 256))
    c = jax.jit(lambda b, v, i: b.at[i].set(jnp.tanh(v)), donate_argnums=0).lower(buf, v, jnp.int32(3)).compile()
    t = profile.hlo_traffic(c.as_text())["bytes"]
    assert 2 * v.nbytes <= t <= 3 * v.nbytes, t


def test_hlo_traffic_counts_a_gather_by_the_rows_it_reads():
    """A minibatch of 256 rows taken from 65,536 (PPO's gather by index) reads 256 rows."""
    data, idx = jnp.ones((65536, 64)), jnp.arange(256) * 7
    c = jax.jit(lambda d, i: jnp.tanh(jnp.take(d, i, axis=0))).lower(data, idx).compile()
    rows = 256 * 64 * 4
    t = profile.hlo_traffic(c.as_text())["bytes"]
    assert 2 * rows <= t <= 3 * rows + idx.nbytes, (t, data.nbytes)


def test_hlo_traffic_sees_a_gather_through_a_bitcast():
    """The grid map's readout: (N, 160, 160) grids flattened to (N, 25,600) (a bitcast inside the
    fusion) and 6,400 cells gathered per grid read those cells, not the grids; the flattened grid
    used whole (a sum) still counts whole."""
    n = 8
    grid, idx = jnp.ones((n, 160, 160)), (jnp.arange(6400) * 3)[None].repeat(n, 0)
    gather = lambda g, i: jnp.tanh(jnp.take_along_axis(g.reshape(n, -1), i, 1))  # noqa: E731
    c = jax.jit(gather).lower(grid, idx).compile()
    cells = n * 6400 * 4
    t = profile.hlo_traffic(c.as_text())["bytes"]
    assert t <= 3 * cells < grid.nbytes, (t, grid.nbytes)  # indices, cells read, result
    whole = jax.jit(lambda g, i: gather(g, i) + g.reshape(n, -1).sum(1, keepdims=True)).lower(grid, idx).compile()
    assert profile.hlo_traffic(whole.as_text())["bytes"] >= grid.nbytes
