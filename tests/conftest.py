"""Shared test setup: CPU JAX, a persistent compilation cache, small sizes."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Compiling is most of the suite's time (each end-to-end test compiles a training or evaluation
# program). JAX's "disable most optimizations" compiles the same program (the same HLO: what the
# tests check) with XLA's CPU back end at optimisation level 0, about half the compile time of the
# default, for machine code that runs slower; values agree to float rounding, which every float
# comparison here allows. Set before jax is imported, so the subprocesses (train.py, eval.py) inherit
# it; JAX_DISABLE_MOST_OPTIMIZATIONS=0 runs the suite fully optimised.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# XLA's CPU back end then emits each fusion with its older LLVM IR emitters instead of the MLIR
# fusion emitters: the same HLO again, compiled in less than half the time (the tiny training update
# of tests/runs/test_checkpoint.py: 5.5 s instead of 12.8 s at level 0 on 2 cores; the update runs
# about 1.0 s instead of 0.73 s; same metrics). Appended to XLA_FLAGS unless that sets it already.
_XLA_FLAGS = os.environ.get("XLA_FLAGS", "")
if "xla_cpu_use_fusion_emitters" not in _XLA_FLAGS:
    os.environ["XLA_FLAGS"] = f"{_XLA_FLAGS} --xla_cpu_use_fusion_emitters=false".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = os.environ.get("RSPT_JAX_CACHE", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# The files that take longest (compiling and training, as seen in a run with an empty compilation cache),
# longest first. ``--dist loadfile`` hands whole files to the workers in collection order once
# xdist's own reorder (by number of tests per file, which queued the few-test, long files last)
# is off: the long files start at once and the many short ones fill the ends of both workers.
# test_train_loop goes first: test_seeds, test_checkpoint and test_integrity, later, load its compiled
# init and update from the persistent cache.
LONGEST_FIRST = [
    "tests/rl/test_train_loop.py",
    "tests/rl/test_methods.py",
    "tests/rl/test_distill.py",
    "tests/rl/test_rspt.py",
    "tests/evaluate/test_evaluate.py",
    "tests/rl/test_sharded.py",
    "tests/test_experiments.py",
    "tests/runs/test_seeds.py",
    "tests/evaluate/test_render_once.py",
    "tests/runs/test_checkpoint.py",
    "tests/runs/test_integrity.py",
    "tests/evaluate/test_deploy.py",
]


def _optimized(marked: bool):
    if not marked:
        yield
        return
    off = jax.config.read("jax_disable_most_optimizations")
    env = os.environ.get("JAX_DISABLE_MOST_OPTIMIZATIONS")
    jax.config.update("jax_disable_most_optimizations", False)
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "0"  # a train.py subprocess loads the same program
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", off)
        os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = env


@pytest.fixture(autouse=True)
def _optimized_compile(request):
    """A test marked ``optimized`` (one that runs its program for long, e.g. fits a model over
    hundreds of steps: at optimisation level 0 it would run several times slower than it
    compiles faster) compiles with XLA's optimisations on."""
    yield from _optimized(request.node.get_closest_marker("optimized") is not None)


@pytest.fixture(scope="module", autouse=True)
def _optimized_module(request):
    """A module marked ``optimized`` (``pytestmark = pytest.mark.optimized``) compiles with them on
    from its first fixture: autouse fixtures set up before the module's own, so its module-scoped
    fixtures (e.g. a training run shared by its tests) compile optimised too. Marked: the modules of
    ``tiny_config()`` whose update runs for longer than it compiles (test_train_loop: 80 updates;
    test_checkpoint, test_integrity, test_seeds: several runs each)."""
    marks = getattr(request.module, "pytestmark", [])
    marks = marks if isinstance(marks, list) else [marks]
    yield from _optimized(any(m.name == "optimized" for m in marks))


def pytest_configure(config):
    if hasattr(config.option, "loadscopereorder"):  # pytest-xdist's --no-loadscope-reorder
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(session, config, items):
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable: the rest as collected
