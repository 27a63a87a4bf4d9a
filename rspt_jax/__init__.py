"""rspt_jax: RSPT active object tracking, end to end in JAX and MuJoCo-MJX.

Sub-packages follow the paper's pipeline, and imports flow one way:
``sim`` (scenes, physics, depth camera) -> ``perception`` (target localisation,
occupancy grid map, noise) -> ``predict`` (MDN-RNN, Kalman filter, regression) ->
``control`` (networks, PPO, training loop) -> ``evaluate`` (metrics, baselines,
pictures, deployment, benchmark).
"""

__version__ = "0.1.0"


def _quiet_optional_backends() -> None:
    """MuJoCo-MJX tries its optional Warp backend on import and prints two ``Failed to import warp``
    lines when it is not installed (it is not needed here): import it once with those lines dropped,
    so every command's output starts with its own lines. Any other output is passed on."""
    import contextlib
    import io
    import sys

    if "mujoco.mjx.warp" in sys.modules:
        return
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            import mujoco.mjx.warp  # noqa: F401
        except Exception:  # noqa: BLE001 - mjx itself reports a broken install when it is used
            pass
    rest = [ln for ln in buf.getvalue().splitlines() if not ln.startswith(("Failed to import warp",
                                                                            "Failed to import mujoco_warp"))]
    if rest:
        print("\n".join(rest))


_quiet_optional_backends()


def enable_compilation_cache() -> str | None:
    """Turns on JAX's persistent compilation cache for the command-line entry points
    (``train.py``, ``eval.py``), so a program compiled once (minutes for the training update
    or an evaluation rollout) loads from disk in later runs of the same config. Folder
    ``~/.cache/rspt_jax/jax``; ``JAX_COMPILATION_CACHE_DIR`` overrides it, and
    ``RSPT_NO_JAX_CACHE=1`` turns it off. Returns the folder in use, or None when off.
    """
    import os

    import jax

    if os.environ.get("RSPT_NO_JAX_CACHE") == "1":
        return None
    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/rspt_jax/jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return jax.config.jax_compilation_cache_dir
