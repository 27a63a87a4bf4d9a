"""rspt_jax: RSPT active object tracking, end to end in JAX and MuJoCo-MJX.

Sub-packages follow the paper's pipeline, and imports flow one way:
``sim`` (scenes, physics, depth camera) -> ``perception`` (target localisation,
occupancy grid map, noise) -> ``predict`` (MDN-RNN, Kalman filter, regression) ->
``control`` (networks, PPO, training loop) -> ``evaluate`` (metrics, baselines,
pictures, deployment, benchmark).
"""

__version__ = "0.1.0"
