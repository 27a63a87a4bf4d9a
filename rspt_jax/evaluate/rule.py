"""The VT+Rule baseline: a PID-like controller on the target's image position and size.

Paper (Experiments, baselines): "the Rule-based controller is a PID-like controller, which
outputs action based on the errors between the target location and the expectation."

Errors (one env; ``jax.vmap`` for a batch), from the bbox ``(u_min, v_min, u_max, v_max)``
in pixels of the shared pinhole camera:

* horizontal ``e_x = (u_c - cx) / cx`` with ``u_c`` the bbox centre column: in [-1, 1],
  positive when the target is right of the image centre;
* size ``e_s = ref_h / h - 1`` with ``h = v_max - v_min`` the bbox height and
  ``ref_h = fy * target_height / expected_distance`` (21.76 px for a 1.7 m target at 2.5 m
  on the 64x64, 90 deg camera). Under the pinhole model ``h = fy * H / d``, so ``e_s`` is
  the relative distance error ``(d - rho*) / rho*``: positive = too far. It is clipped to
  [-1, ``max_size_error``]. A bbox touching the top or bottom image edge is cut off by the
  image and only happens when the target is very close (for a camera 0.8 m up, under
  ~0.9 m), so it reads as ``e_s = -1`` (too close).

Controls ``c = kp e + ki I + kd D`` per error, with ``I`` the clipped time integral of
``e`` and ``D`` its finite difference over ``dt`` (0 on the first step after a detection).
Mapping to the 7 actions (``turn`` = ``|c_x| > x_deadband``, towards the sign of
``c_x``; ``hard`` = ``|c_x| > x_turn_in_place``; ``far`` = ``c_s > size_deadband``;
``near`` = ``c_s < -size_deadband``):

============================  =================================
condition                     action
============================  =================================
far and hard                  turn-left / turn-right
far and turn                  left-forward / right-forward
far                           forward
near and turn                 turn-left / turn-right (centre first: no backward turn)
near                          backward
turn                          turn-left / turn-right
otherwise                     stop
============================  =================================

Target not found: turn in place towards the side it was last seen on (left if never
seen); the integrals and the derivative memory reset.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from rspt_jax.sim import actions


@dataclasses.dataclass(frozen=True)
class RuleConfig:
    """Settings of the VT+Rule baseline.

    Attributes:
        image_width: W, pixels.
        image_height: H, pixels.
        hfov_deg: horizontal field of view, degrees; fx = fy = (W/2)/tan(hfov/2).
        target_height: physical target height for the reference size, metres.
        expected_distance: rho*, desired distance, metres.
        kp_x, ki_x, kd_x: PID gains on the horizontal error (unitless, 1/s, s).
        kp_s, ki_s, kd_s: PID gains on the size error.
        integral_limit: anti-windup bound on each integral, error * seconds.
        max_size_error: upper clip of the size error (unitless).
        x_deadband: |c_x| above which the tracker turns (unitless, fraction of cx).
        x_turn_in_place: |c_x| above which it turns in place instead of turning forward.
        size_deadband: |c_s| above which it moves forward / backward (relative distance).
        edge_margin: bbox within this many pixels of the top/bottom edge counts as cut off.
        dt: control step, seconds.
    """

    image_width: int = 64
    image_height: int = 64
    hfov_deg: float = 90.0
    target_height: float = 1.7
    expected_distance: float = 2.5
    kp_x: float = 1.0
    ki_x: float = 0.1
    kd_x: float = 0.02
    kp_s: float = 1.0
    ki_s: float = 0.02
    kd_s: float = 0.0
    integral_limit: float = 1.0
    max_size_error: float = 3.0
    x_deadband: float = 0.1
    x_turn_in_place: float = 0.4
    size_deadband: float = 0.1
    edge_margin: float = 0.5
    dt: float = 0.1

    @property
    def fx(self) -> float:
        """Focal length in pixels (fx = fy)."""
        return (self.image_width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        """Vertical focal length in pixels (square pixels)."""
        return self.fx

    @property
    def cx(self) -> float:
        """Principal point column, pixels."""
        return self.image_width / 2.0

    @property
    def reference_height(self) -> float:
        """Bbox height of the target at the expected distance, pixels."""
        return self.fy * self.target_height / self.expected_distance


@struct.dataclass
class RuleState:
    """PID memory carried across steps (one env).

    Attributes:
        integral: (2,) float32, clipped time integrals of [e_x, e_s], error * seconds.
        prev_error: (2,) float32, [e_x, e_s] of the previous step.
        prev_valid: () bool, whether the previous step had a detection.
        last_side: () float32, sign of e_x when last seen: -1 left, +1 right, 0 never seen.
    """

    integral: jax.Array
    prev_error: jax.Array
    prev_valid: jax.Array
    last_side: jax.Array


def rule_init() -> RuleState:
    """Initial PID memory (one env; ``jax.vmap`` or ``jnp.broadcast_to`` for a batch)."""
    return RuleState(
        integral=jnp.zeros((2,), jnp.float32),
        prev_error=jnp.zeros((2,), jnp.float32),
        prev_valid=jnp.array(False),
        last_side=jnp.array(0.0, jnp.float32),
    )


def bbox_errors(bbox: jax.Array, cfg: RuleConfig = RuleConfig()) -> jax.Array:
    """(2,) float32 [e_x, e_s] of a bbox (see module docstring)."""
    bbox = jnp.asarray(bbox, jnp.float32)
    u_c = 0.5 * (bbox[0] + bbox[2])
    e_x = jnp.clip((u_c - cfg.cx) / cfg.cx, -1.0, 1.0)
    h = jnp.maximum(bbox[3] - bbox[1], 1.0)
    e_s = jnp.clip(cfg.reference_height / h - 1.0, -1.0, cfg.max_size_error)
    cut = (bbox[1] <= cfg.edge_margin) | (bbox[3] >= cfg.image_height - cfg.edge_margin)
    e_s = jnp.where(cut, -1.0, e_s)
    return jnp.stack([e_x, e_s])


def _turn(c_x: jax.Array) -> jax.Array:
    return jnp.where(c_x < 0.0, actions.TURN_LEFT, actions.TURN_RIGHT)


def rule_action(
    state: RuleState, bbox: jax.Array, found: jax.Array, cfg: RuleConfig = RuleConfig()
) -> tuple[RuleState, jax.Array]:
    """One VT+Rule step for one env.

    Args:
        state: PID memory (``rule_init`` at reset).
        bbox: (4,) float32 target bbox (u_min, v_min, u_max, v_max), pixels.
        found: () bool, whether the bbox is valid this step.
        cfg: controller settings (static).

    Returns:
        (new state, () int32 action index of ``rspt_jax.sim.actions``).
    """
    found = jnp.asarray(found, bool)
    err = bbox_errors(bbox, cfg)
    lim = cfg.integral_limit
    integral = jnp.clip(state.integral + err * cfg.dt, -lim, lim)
    deriv = jnp.where(state.prev_valid, (err - state.prev_error) / cfg.dt, 0.0)
    c_x = cfg.kp_x * err[0] + cfg.ki_x * integral[0] + cfg.kd_x * deriv[0]
    c_s = cfg.kp_s * err[1] + cfg.ki_s * integral[1] + cfg.kd_s * deriv[1]

    turn = jnp.abs(c_x) > cfg.x_deadband
    hard = jnp.abs(c_x) > cfg.x_turn_in_place
    far = c_s > cfg.size_deadband
    near = c_s < -cfg.size_deadband
    turn_fwd = jnp.where(c_x < 0.0, actions.LEFT_FORWARD, actions.RIGHT_FORWARD)
    action = jnp.where(turn, _turn(c_x), actions.STOP)
    action = jnp.where(near, jnp.where(turn, _turn(c_x), actions.BACKWARD), action)
    action = jnp.where(far, jnp.where(hard, _turn(c_x), jnp.where(turn, turn_fwd, actions.FORWARD)), action)

    lost_action = jnp.where(state.last_side > 0.0, actions.TURN_RIGHT, actions.TURN_LEFT)
    action = jnp.where(found, action, lost_action).astype(jnp.int32)
    side = jnp.where(err[0] < 0.0, -1.0, 1.0)
    new_state = RuleState(
        integral=jnp.where(found, integral, 0.0),
        prev_error=jnp.where(found, err, 0.0),
        prev_valid=found,
        last_side=jnp.where(found, side, state.last_side).astype(jnp.float32),
    )
    return new_state, action
