"""train.py compiles its update in a background thread while ``init`` compiles and runs
(``train_cli._UpdateAhead``): the same program as the jitted update, used for the run, started
before the initial state is made, and a fallback to the jitted update where it cannot serve."""

import types

import jax
import numpy as np
import pytest

from rspt_jax.rl.loop import jit_on_devices, jit_one_device
from rspt_jax.runs import seeds, train_cli
from rspt_jax.runs.cli import small_config


def _copy(tree):
    return jax.tree_util.tree_map(lambda x: x.copy(), tree)


def test_the_update_compiled_ahead_is_the_jitted_program_and_serves_the_run():
    """Lowered at init's abstract state, the update's module text equals the one lowered at the
    runner itself (so it is one program and one persistent-cache entry), and the step ``take``
    returns runs it, not the jitted fallback; its update agrees with the jitted one (1e-6: the
    same program, float order aside)."""
    cfg = small_config()
    _, init, update = seeds.make_seeded_train(cfg)
    keys = seeds.init_keys(cfg)
    key = ("test_compile_ahead", 1)
    train_cli._COMPILED.pop(key, None)
    ahead = train_cli._UpdateAhead(key, init, update, keys)
    assert ahead._thread is not None  # compiling in the background from here
    runner = jax.jit(init)(keys)
    _, jitted = jit_on_devices(update, runner, jax.devices()[:1])  # train.py's update on one device
    ahead_text = jit_one_device(update).lower(jax.eval_shape(init, keys)).as_text()  # what the thread compiles
    assert jitted.lower(runner).as_text() == ahead_text

    def fallback(r):
        raise AssertionError("the jitted fallback ran: the compiled-ahead update did not serve")

    step = ahead.take(fallback)
    assert train_cli._COMPILED[key] is ahead._out
    got, got_m = step(_copy(runner))
    want, want_m = jitted(_copy(runner))
    for a, b in zip(jax.tree_util.tree_leaves((got, got_m)), jax.tree_util.tree_leaves((want, want_m))):
        np.testing.assert_allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=1e-6, atol=1e-6)
    # a later run of the same config in this process takes the compiled program without a thread
    again = train_cli._UpdateAhead(key, init, update, keys)
    assert again._thread is None and again._out is ahead._out
    train_cli._COMPILED.pop(key, None)


def test_a_failed_compile_or_other_argument_types_fall_back_to_the_jitted_update():
    """A compile that fails hands back the fallback itself (which then compiles, and raises, where
    train() handles its errors); a runner whose types the compiled program refuses (TypeError,
    before any buffer is donated) goes to the fallback, and stays there."""
    def bad_init(k):
        raise ZeroDivisionError

    failed = train_cli._UpdateAhead(("test_compile_ahead_bad", 1), bad_init, lambda r: (r, {}), jax.random.PRNGKey(0))
    fallback_calls = []

    def fallback(r):
        fallback_calls.append(r)
        return r, {}

    assert failed.take(fallback) is fallback
    # a resume (compile_now False) with nothing compiled for its key in this process: the fallback
    idle = train_cli._UpdateAhead(("test_compile_ahead_idle", 1), bad_init, lambda r: (r, {}), jax.random.PRNGKey(0),
                                  compile_now=False)
    assert idle._thread is None and idle.take(fallback) is fallback

    refused = []

    def compiled(r):
        refused.append(r)
        raise TypeError("Argument types differ from the types for which this computation was compiled")

    ahead = train_cli._UpdateAhead.__new__(train_cli._UpdateAhead)
    ahead._key, ahead._out, ahead._thread = ("test_compile_ahead_types", 1), compiled, None
    step = ahead.take(fallback)
    step("runner 1")
    step("runner 2")
    assert refused == ["runner 1"] and fallback_calls == ["runner 1", "runner 2"]
    train_cli._COMPILED.pop(ahead._key, None)


def test_train_starts_the_compile_before_the_initial_state_and_steps_with_it(tmp_path, monkeypatch):
    """In train(): the background compile starts before the initial state is made (that is the
    overlap) and the loop's step is the one ``take`` returns (the run stops at its first step here:
    nothing is compiled)."""
    events = []

    class Stop(Exception):
        pass

    class Ahead:
        def __init__(self, key, init, update, keys, compile_now=True):
            events.append("compile starts" if compile_now else "no compile")

        def take(self, fallback):
            events.append("take")

            def step(runner):
                events.append("step")
                raise Stop

            return step

    def initial_state(*a, **k):
        events.append("initial state")
        return types.SimpleNamespace(update=np.zeros(()), env_steps=np.zeros(()))

    monkeypatch.setattr(train_cli, "_programs", lambda cfg, shards: (("stub", shards), (None, None, None)))
    monkeypatch.setattr(train_cli, "initial_state", initial_state)
    monkeypatch.setattr(train_cli, "jit_on_devices", lambda update, runner, *a, **k: (runner, None))
    monkeypatch.setattr(train_cli, "_UpdateAhead", Ahead)
    with pytest.raises(Stop):
        train_cli.main(["--small", "--no-progress", "--runs-dir", str(tmp_path), "--name", "x"])
    assert events == ["compile starts", "initial state", "take", "step"], events
