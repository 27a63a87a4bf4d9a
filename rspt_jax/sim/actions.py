"""The 7 discrete actions shared by tracker and target.

Index convention (used by every policy, baseline and test)::

    0 forward        v = +1.5 m/s, w =   0 deg/s
    1 backward       v = -1.0 m/s, w =   0 deg/s
    2 turn-left      v =  0.0 m/s, w = +90 deg/s
    3 turn-right     v =  0.0 m/s, w = -90 deg/s
    4 left-forward   v = +1.0 m/s, w = +45 deg/s
    5 right-forward  v = +1.0 m/s, w = -45 deg/s
    6 stop           v =  0.0 m/s, w =   0 deg/s

Positive w turns counter-clockwise seen from above (towards the agent's left).
The adversarial target uses the same table scaled by ``EnvConfig.target_speed_scale``.
"""

import numpy as np

NUM_ACTIONS = 7
FORWARD, BACKWARD, TURN_LEFT, TURN_RIGHT, LEFT_FORWARD, RIGHT_FORWARD, STOP = range(7)
ACTION_NAMES = ("forward", "backward", "turn-left", "turn-right", "left-forward",
                "right-forward", "stop")

# (linear speed m/s, angular speed rad/s) per action, shape (7, 2).
ACTION_TABLE = np.array(
    [
        [1.5, 0.0],
        [-1.0, 0.0],
        [0.0, np.deg2rad(90.0)],
        [0.0, -np.deg2rad(90.0)],
        [1.0, np.deg2rad(45.0)],
        [1.0, -np.deg2rad(45.0)],
        [0.0, 0.0],
    ],
    dtype=np.float32,
)
