"""rl layer of the RSPT pipeline (see the package docstring): the run config (``config.py``), networks, PPO and the training program (``loop.py``)."""
