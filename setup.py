"""Build hook (everything else is in pyproject.toml): the wheel carries the scene files.

The repository keeps the MJCF arena and the scene family TOML files in ``scenes/`` (beside the
package, where docs/design.md puts them). A built package (``pip install .``, a wheel) copies that
folder to ``rspt_jax/scenes/``, where :mod:`rspt_jax.sim.scenes` finds it once installed; an
editable install or a checkout on ``PYTHONPATH`` reads ``scenes/`` itself.
"""

import os
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))


class BuildPyWithScenes(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):  # an editable install reads the checkout's scenes/
            return
        src = os.path.join(HERE, "scenes")
        if not os.path.isfile(os.path.join(src, "arena.xml")):
            raise FileNotFoundError(f"{src}/arena.xml: the scene files are missing from the source tree")
        dst = os.path.join(self.build_lib, "rspt_jax", "scenes")
        shutil.copytree(src, dst, dirs_exist_ok=True, ignore=shutil.ignore_patterns("__pycache__", "*.py[cod]"))


setup(cmdclass={"build_py": BuildPyWithScenes})
