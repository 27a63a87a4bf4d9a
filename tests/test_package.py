import os

import jax

import rspt_jax


def test_compilation_cache_keeps_a_configured_folder_and_can_be_turned_off(monkeypatch):
    configured = jax.config.jax_compilation_cache_dir  # the test session's (tests/conftest.py)
    assert configured
    assert rspt_jax.enable_compilation_cache() == configured
    monkeypatch.setenv("RSPT_NO_JAX_CACHE", "1")
    assert rspt_jax.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == configured


def test_scene_files_come_from_the_package_once_installed(tmp_path, monkeypatch):
    """A wheel has the scene files in rspt_jax/scenes (setup.py copies scenes/ there; .ci/run builds,
    installs and smoke-tests one); a checkout has them in scenes/ beside the package."""
    from rspt_jax.sim import scenes

    assert os.path.isfile(os.path.join(scenes.SCENES_DIR, "arena.xml"))
    assert scenes.TRAIN_FAMILY in scenes.available_families()
    site = tmp_path / "site-packages"
    (site / "rspt_jax").mkdir(parents=True)
    monkeypatch.setattr(scenes.importlib.resources, "files", lambda pkg: site / pkg)
    assert scenes._scenes_dir() == str(site / "rspt_jax" / "scenes")  # missing: named where it belongs
    (site / "scenes").mkdir()
    (site / "scenes" / "arena.xml").write_text("<mujoco/>")
    assert scenes._scenes_dir() == str(site / "scenes")  # a checkout: the sibling folder
    (site / "rspt_jax" / "scenes").mkdir()
    (site / "rspt_jax" / "scenes" / "arena.xml").write_text("<mujoco/>")
    assert scenes._scenes_dir() == str(site / "rspt_jax" / "scenes")  # installed: the package's copy first
