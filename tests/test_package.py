import jax

import rspt_jax


def test_compilation_cache_keeps_a_configured_folder_and_can_be_turned_off(monkeypatch):
    configured = jax.config.jax_compilation_cache_dir  # the test session's (tests/conftest.py)
    assert configured
    assert rspt_jax.enable_compilation_cache() == configured
    monkeypatch.setenv("RSPT_NO_JAX_CACHE", "1")
    assert rspt_jax.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == configured
