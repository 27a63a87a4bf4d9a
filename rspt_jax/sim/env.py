"""The active-tracking environment: MJX physics of tracker and target among obstacles.

Brax-style and functional: ``env.reset(key) -> EnvState`` and
``env.step(state, action) -> EnvState`` for one environment; ``jax.vmap`` them (or use
``reset_batch`` / ``step_batch``) for ``num_envs``. ``action`` is an int32 pair
``[tracker_action, target_action]`` indexing :data:`rspt_jax.sim.actions.ACTION_TABLE`;
the target's entry is used only when ``EnvConfig.target_mode == "policy"``, else the
scripted target drives itself (``navigate``: random goals around obstacles at 0.5-1.2 m/s,
or with ``nav_goal="hide"`` goals mostly just behind an obstacle as seen from the tracker;
``random_walk``: random actions held for a random number of steps). ``mixed`` draws at each
reset which of the two an episode has: the navigating target with probability
``mixed_scripted_prob``, else the policy's actions (``TargetScript.scripted`` says which).

One env step is one 0.1 s control step of both agents: the commanded (v, w) of each agent
is turned into planar joint velocities in the world frame and imposed before each of
``substeps`` MJX physics steps; contacts with obstacles, walls and the other agent then
stop the motion through the constraint solver.

Rewards (AD-VAT+): tracker ``r0 = max(1 - |rho - rho*|/2.5 - |theta|/45deg, -1)``, target
``r1 = max(-r0 - w_pzr * (max(|rho - rho*| - 2.5, 0)/2.5 + max(|theta| - 45deg, 0)/45deg), -1)``
(partial zero-sum). ``rho, theta`` are the target's distance and bearing in the tracker
frame. The target is *visible* inside the fan (rho <= 7.5 m, |theta| <= 45 deg); the episode
*terminates* (lost) at the ``lost_steps``-th consecutive step out of the fan and is
*truncated* at ``episode_length`` steps; both flags are kept apart.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from rspt_jax.ranges import HALF_TURN, NONNEG, POS, PROB, Range
from rspt_jax.sim import appearance, scenes
from rspt_jax.sim.actions import ACTION_TABLE, NUM_ACTIONS
from rspt_jax.sim.camera import (
    CameraConfig,
    intrinsics,
    ray_scene,
    render_depth,
    world_directions,
)
from rspt_jax.sim.model import (
    AGENT_RADIUS,
    apply_layout_mjx,
    apply_layout_mujoco,
    build_model,
)

TARGET_MODES = ("policy", "navigate", "random_walk", "mixed")
#: the modes in which the policy's target action is taken (in every episode, or in some): the ones
#: that need an adversary to train (``TrainConfig.adversarial``)
ADVERSARY_MODES = ("policy", "mixed")
NAV_GOALS = ("uniform", "hide")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Environment configuration (every constant of docs/design.md is a field).

    Attributes:
      family: scene family name or path of a family TOML file (train: flexible_room).
      num_box_slots: box obstacle slots (walls come on top). None (default): as many as the
        family can draw (``Family.slot_counts``: 12 for flexible_room), so that the camera,
        the contacts and the ground-truth map test no empty slot; a number reserves that many
        (24 holds every shipped family; configs saved before this field had a default of None
        load with 24).
      num_cylinder_slots: cylinder obstacle slots; None (default): the family's (8 for
        flexible_room); configs saved earlier load with 16.
      control_dt: seconds per env step (0.1 s = 10 Hz, gym-unrealcv reference fps).
      substeps: MJX physics steps per control step (timestep = control_dt / substeps). 4:
        contacts act only once geoms overlap, so the first contact of a step overshoots by
        up to one substep of motion; with 4 substeps an agent driven at 1.5 m/s into a box
        stops 1.4 cm inside its face (1 substep: 13 cm, 2: 1.9 cm; tests/sim/test_env.py).
      max_geom_pairs: nearest candidate pairs kept per collision function (MJX custom
        numeric); 8 covers both agents (BENCHMARKS.md has the speed figures).
      solver_iterations: bound on MJX's constraint-solver iterations per substep (None: the
        arena's, 4). Under vmap every env pays every iteration (an early exit becomes a
        select), and 1 removes the solver's device loop (one iteration, straight-line code).
      ls_iterations: line-search steps per solver iteration (None: the arena's, 8). The line
        search is 84 % of the update's device-loop iterations (BENCHMARKS.md, loop census);
        1 solver iteration with 4 line-search steps still passes the contact tests of
        tests/sim/test_env.py. Both change the contacts' numbers, so the episodes.
      episode_length: steps before truncation (500, paper).
      lost_steps: consecutive steps out of the fan that terminate an episode (50 = 5 s, paper).
      fan_radius: visible fan radius in m (7.5, paper).
      fan_half_angle_deg: visible fan half angle in degrees (45, paper: 90 deg range).
      expected_distance: rho* in m (2.5, gym-unrealcv exp_distance 250 cm).
      reward_distance_scale: m dividing |rho - rho*| in r0 (2.5, AD-VAT+).
      reward_angle_scale_deg: degrees dividing |theta| in r0 (45, AD-VAT+).
      pzr_weight: w of the target's partial zero-sum penalty (1, AD-VAT+).
      target_mode: "policy" (adversary acts), "navigate" or "random_walk" (scripted), or
        "mixed": each episode, drawn at its reset, either the navigating target ("navigate",
        with ``nav_goal``'s goals; probability ``mixed_scripted_prob``) or the policy's
        (the adversary's game and a scripted target's, env by env in one batch).
      mixed_scripted_prob: with ``target_mode="mixed"``, the probability that an episode's
        target is the navigating one (0-1; 0.5). It is drawn from a key of its own, so at 1
        the episodes are those of "navigate" and at 0 those of "policy", draw for draw.
      target_speed_scale: the adversary's action table is the tracker's scaled by this
        (0.8: forward 1.2 m/s, the gym-unrealcv target top speed).
      nav_speed: (min, max) speed of the navigating target, m/s (0.5-1.2, gym-unrealcv).
      nav_goal_radius: m; a goal closer than this is reached and a new one drawn.
      nav_avoid_distance: m; obstacles nearer than this repel the navigating target.
      nav_patience: steps without progress after which the navigating target re-plans.
      nav_goal: how the navigating target draws its goals. "uniform" (default): uniform in
        the arena inside the spawn margin. "hide": with probability ``nav_hide_prob`` a point
        just behind a random active obstacle (walls excluded) whose footprint comes within
        ``nav_hide_radius`` of the target, as seen from the tracker at the moment of drawing:
        the obstacle's centre plus, along the tracker->obstacle direction turned by up to
        +-``nav_hide_spread_deg``, its footprint radius (box: half diagonal;
        cylinder: radius) + the agent radius + U(``nav_hide_offset``) m, clipped to the
        spawn area; otherwise (or with no such obstacle) a uniform goal. "hide" draws 7
        uniforms per goal instead of 3, so it is a different random stream.
      nav_hide_prob: probability that a "hide" goal is behind an obstacle (0-1).
      nav_hide_offset: (min, max) m beyond footprint + agent radius of a hiding goal.
      nav_hide_spread_deg: deg, the tracker->obstacle direction is turned by U(+-this).
      nav_hide_radius: m; only obstacles whose footprint comes this close to the target are
        hiding places (the target turns around nearby obstacles instead of crossing the arena).
      walk_hold: (min, max) steps a random-walk action is held.
      camera: the tracker's depth camera.
    """

    family: str = scenes.TRAIN_FAMILY
    num_box_slots: int | None = None
    num_cylinder_slots: int | None = None
    control_dt: float = 0.1
    substeps: int = 4
    max_geom_pairs: int = 8
    solver_iterations: int | None = None
    ls_iterations: int | None = None
    episode_length: int = 500
    lost_steps: int = 50
    fan_radius: float = 7.5
    fan_half_angle_deg: float = 45.0
    expected_distance: float = 2.5
    reward_distance_scale: float = 2.5
    reward_angle_scale_deg: float = 45.0
    pzr_weight: float = 1.0
    target_mode: str = "navigate"
    mixed_scripted_prob: float = 0.5
    target_speed_scale: float = 0.8
    nav_speed: tuple[float, float] = (0.5, 1.2)
    nav_goal_radius: float = 1.0
    nav_avoid_distance: float = 1.2
    nav_patience: int = 30
    nav_goal: str = "uniform"
    nav_hide_prob: float = 0.8
    nav_hide_offset: tuple[float, float] = (0.3, 1.5)
    nav_hide_spread_deg: float = 30.0
    nav_hide_radius: float = 5.0
    walk_hold: tuple[int, int] = (5, 20)
    camera: CameraConfig = CameraConfig()

    #: allowed values of the float fields and the ints that may be < 1 (rspt_jax.ranges; train.py checks them)
    RANGES: ClassVar[dict[str, Range]] = {
        "control_dt": POS, "fan_radius": POS, "fan_half_angle_deg": HALF_TURN, "expected_distance": POS,
        "reward_distance_scale": POS, "reward_angle_scale_deg": POS, "pzr_weight": NONNEG,
        "target_speed_scale": NONNEG, "nav_speed": NONNEG, "nav_goal_radius": POS, "nav_avoid_distance": NONNEG,
        "nav_hide_prob": PROB, "mixed_scripted_prob": PROB}
    INT_MIN: ClassVar[dict[str, int | None]] = {"num_box_slots": 0, "num_cylinder_slots": 0}

    def __post_init__(self):
        if self.target_mode not in TARGET_MODES:
            raise ValueError(f"EnvConfig.target_mode must be one of {TARGET_MODES}, got {self.target_mode!r}")
        if self.nav_goal not in NAV_GOALS:
            raise ValueError(f"EnvConfig.nav_goal must be one of {NAV_GOALS}, got {self.nav_goal!r}")
        if not 0.0 <= self.nav_hide_prob <= 1.0:
            raise ValueError(f"EnvConfig.nav_hide_prob must be in [0, 1], got {self.nav_hide_prob}")
        if not 0.0 <= self.mixed_scripted_prob <= 1.0:
            raise ValueError(f"EnvConfig.mixed_scripted_prob must be in [0, 1], got {self.mixed_scripted_prob}")
        for name in ("substeps", "episode_length", "lost_steps", "num_box_slots", "num_cylinder_slots",
                     "solver_iterations", "ls_iterations"):
            value = getattr(self, name)
            if value is None and (name.startswith("num_") or name.endswith("iterations")):
                continue
            if value < 1 and not (name.startswith("num_") and value == 0):
                raise ValueError(f"EnvConfig.{name} must be >= {0 if name.startswith('num_') else 1}, got {value}")


@struct.dataclass
class TargetScript:
    """State of the scripted target (one env).

    Attributes:
      goal: (2,) navigation goal in the world, m.
      speed: () cruise speed towards the goal, m/s.
      best_dist: () closest distance to the goal reached so far, m.
      stall: () int32 steps since ``best_dist`` last improved by 0.1 m.
      walk_action: () int32 random-walk action being held.
      walk_left: () int32 steps left to hold it.
      scripted: () bool, with ``target_mode="mixed"``: this episode's target is the navigating
        one (the policy's action is ignored); None in every other mode, where the mode says it
        (the state of those modes has no such leaf).
    """

    goal: jax.Array
    speed: jax.Array
    best_dist: jax.Array
    stall: jax.Array
    walk_action: jax.Array
    walk_left: jax.Array
    scripted: jax.Array | None = None


@struct.dataclass
class EnvState:
    """State of one environment (batch dims lead when vmapped).

    Attributes:
      data: MJX physics data; qpos = [tracker x, y, yaw, target x, y, yaw] (m, rad).
      layout: the episode's obstacle layout (:class:`~rspt_jax.sim.scenes.Layout`).
      script: scripted target state.
      key: PRNG key of this env.
      t: () int32 steps taken in this episode.
      lost: () int32 consecutive steps with the target outside the fan.
      reward: (2,) float32 [r0 tracker, r1 target] of the last step.
      visible: () bool, target inside the fan after the last step.
      terminated: () bool, lost at the last step.
      truncated: () bool, reached episode_length at the last step (and not lost).
      episode_return: (2,) float32 sum of rewards this episode.
    """

    data: mjx.Data
    layout: scenes.Layout
    script: TargetScript
    key: jax.Array
    t: jax.Array
    lost: jax.Array
    reward: jax.Array
    visible: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    episode_return: jax.Array

    @property
    def done(self) -> jax.Array:
        return self.terminated | self.truncated

    @property
    def tracker_pose(self) -> jax.Array:
        """(…, 3) [x, y, yaw] of the tracker."""
        return self.data.qpos[..., 0:3]

    @property
    def target_pose(self) -> jax.Array:
        """(…, 3) [x, y, yaw] of the target."""
        return self.data.qpos[..., 3:6]


def wrap_angle(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def relative_polar(tracker_pose, target_pose):
    """Distance rho (m) and bearing theta (rad, + = left) of the target in the tracker frame."""
    d = target_pose[..., :2] - tracker_pose[..., :2]
    rho = jnp.linalg.norm(d, axis=-1)
    theta = wrap_angle(jnp.arctan2(d[..., 1], d[..., 0]) - tracker_pose[..., 2])
    return rho, theta


def to_ego(pose, xy):
    """World points ``xy`` (..., 2) in the frame of one ``pose`` (3,): x forward, y left."""
    d = xy - pose[:2]
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    return jnp.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def rewards(cfg: EnvConfig, rho, theta):
    """[r0, r1] of the tracker and the target (AD-VAT+ with partial zero-sum)."""
    ang = jnp.abs(jnp.rad2deg(theta))
    derr = jnp.abs(rho - cfg.expected_distance)
    r0 = jnp.maximum(1.0 - derr / cfg.reward_distance_scale - ang / cfg.reward_angle_scale_deg, -1.0)
    pen = (jnp.maximum(derr - cfg.reward_distance_scale, 0.0) / cfg.reward_distance_scale
           + jnp.maximum(ang - cfg.fan_half_angle_deg, 0.0) / cfg.fan_half_angle_deg)
    r1 = jnp.maximum(-r0 - cfg.pzr_weight * pen, -1.0)
    return jnp.stack([r0, r1], -1)


def in_fan(cfg: EnvConfig, rho, theta):
    return (rho <= cfg.fan_radius) & (jnp.abs(theta) <= jnp.deg2rad(cfg.fan_half_angle_deg))


def _obstacle_distances(layout: scenes.Layout, p):
    """Signed-ish surface distance and outward unit normal of every active obstacle to p (2,)."""
    rel = p - layout.box_pos[:, :2]
    c, s = jnp.cos(layout.box_yaw), jnp.sin(layout.box_yaw)
    lx = c * rel[:, 0] + s * rel[:, 1]
    ly = -s * rel[:, 0] + c * rel[:, 1]
    qx = jnp.clip(lx, -layout.box_half[:, 0], layout.box_half[:, 0])
    qy = jnp.clip(ly, -layout.box_half[:, 1], layout.box_half[:, 1])
    ex, ey = lx - qx, ly - qy
    bd = jnp.sqrt(ex * ex + ey * ey + 1e-12)
    bn = jnp.stack([(c * ex - s * ey) / bd, (s * ex + c * ey) / bd], -1)
    rc = p - layout.cyl_pos[:, :2]
    cn_len = jnp.linalg.norm(rc, axis=-1) + 1e-9
    cd = cn_len - layout.cyl_size[:, 0]
    cn = rc / cn_len[:, None]
    dist = jnp.concatenate([jnp.where(layout.box_active, bd, jnp.inf), jnp.where(layout.cyl_active, cd, jnp.inf)])
    normal = jnp.concatenate([bn, cn], 0)
    return dist, normal


def resolve_slots(cfg: EnvConfig) -> dict[str, int]:
    """Obstacle slots of an env, per shape ({"box": NB_obs, "cylinder": NC}): the config's, or
    where it says None the family's own need (raises FamilyError for a broken family)."""
    explicit = {"box": cfg.num_box_slots, "cylinder": cfg.num_cylinder_slots}
    if None not in explicit.values():
        return explicit
    need = scenes.load_family(cfg.family).slot_counts()
    return {k: need[k] if v is None else v for k, v in explicit.items()}


class TrackingEnv:
    """Batched MJX active-tracking environment. See the module docstring."""

    def __init__(self, cfg: EnvConfig = EnvConfig()):
        self.cfg = cfg
        self.slots = resolve_slots(cfg)
        self.family = scenes.load_family(cfg.family, self.slots)
        self.mj_model, self.index = build_model(self.slots["box"], self.slots["cylinder"],
                                                cfg.max_geom_pairs, cfg.control_dt / cfg.substeps,
                                                cfg.solver_iterations, cfg.ls_iterations)
        self.mjx_model = mjx.put_model(self.mj_model)
        self._data0 = mjx.make_data(self.mj_model)
        self.K = intrinsics(cfg.camera)
        self._actions = jnp.asarray(ACTION_TABLE)
        hx, hy = self.family.arena[0] / 2, self.family.arena[1] / 2
        self._arena_half = np.array([hx, hy], np.float32)

    # ------------------------------------------------------------------ properties
    @property
    def target_geom_id(self) -> int:
        """Geom id whose pixels form the target's mask in ``hit_id``."""
        return self.index.target_geom

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    # ------------------------------------------------------------------ reset
    def sample_layout(self, key) -> scenes.Layout:
        return scenes.sample_layout(key, self.family, self.slots["box"], self.slots["cylinder"])

    @property
    def _goal_draws(self) -> int:
        """Uniforms drawn per navigation goal (3 for "uniform", 7 for "hide")."""
        return 7 if self.cfg.nav_goal == "hide" else 3

    def _new_goal(self, u, p, layout: scenes.Layout | None = None, tracker_xy=None):
        """A goal and a cruise speed from u (``_goal_draws``,) ~ U[0, 1): uniform in the arena
        (inside the margin), or with ``nav_goal="hide"`` mostly behind an obstacle as seen
        from ``tracker_xy`` (see EnvConfig). Returns (goal, speed, distance from p)."""
        m = self.family.spawn_margin
        lo = -self._arena_half + m
        goal = lo + u[:2] * (2 * (self._arena_half - m))
        speed = self.cfg.nav_speed[0] + u[2] * (self.cfg.nav_speed[1] - self.cfg.nav_speed[0])
        if self.cfg.nav_goal == "hide":
            goal = self._hide_goal(u[3:7], goal, layout, tracker_xy, p)
        return goal, speed, jnp.linalg.norm(goal - p)

    def _hide_goal(self, u, uniform_goal, layout: scenes.Layout, tracker_xy, p):
        """A point behind a random active obstacle near the target at ``p`` seen from
        ``tracker_xy``, or ``uniform_goal``: u[0] picks the obstacle, u[1] the turn, u[2] the
        offset, u[3] < ``nav_hide_prob`` decides. A family without obstacle slots (AD-VAT's empty
        room) has nothing to hide behind: ``uniform_goal``."""
        cfg = self.cfg
        nw = scenes.NUM_WALLS
        centres = jnp.concatenate([layout.box_pos[nw:, :2], layout.cyl_pos[:, :2]], 0)
        if centres.shape[0] == 0:
            return uniform_goal
        foot = jnp.concatenate([jnp.linalg.norm(layout.box_half[nw:, :2], axis=-1), layout.cyl_size[:, 0]])
        active = jnp.concatenate([layout.box_active[nw:], layout.cyl_active])
        near = jnp.linalg.norm(centres - p, axis=-1) - foot <= cfg.nav_hide_radius
        active = (active & near).astype(jnp.float32)
        cum = jnp.cumsum(active)
        total = cum[-1]
        j = jnp.argmax(cum > u[0] * total)
        c = centres[j]
        rel = c - tracker_xy
        base = jnp.arctan2(rel[1], rel[0]) + jnp.deg2rad(cfg.nav_hide_spread_deg) * (2.0 * u[1] - 1.0)
        off = cfg.nav_hide_offset[0] + u[2] * (cfg.nav_hide_offset[1] - cfg.nav_hide_offset[0])
        r = foot[j] + AGENT_RADIUS + off
        lim = self._arena_half - self.family.spawn_margin
        goal = jnp.clip(c + r * jnp.stack([jnp.cos(base), jnp.sin(base)]), -lim, lim)
        hide = (total > 0) & (u[3] < cfg.nav_hide_prob)
        return jnp.where(hide, goal, uniform_goal)

    def _walk_draw(self, u):
        """A random-walk action and hold time from u (2,) ~ U[0, 1)."""
        lo, hi = self.cfg.walk_hold
        action = jnp.minimum(jnp.floor(u[0] * NUM_ACTIONS), NUM_ACTIONS - 1).astype(jnp.int32)
        hold = (lo + jnp.floor(u[1] * (hi - lo + 1))).astype(jnp.int32)
        return action, hold

    def reset(self, key) -> EnvState:
        """A new episode with a new layout (one env)."""
        k_layout, k_rest = jax.random.split(key)
        return self.reset_with_layout(k_rest, self.sample_layout(k_layout))

    def reset_with_layout(self, key, layout: scenes.Layout) -> EnvState:
        """A new episode in a given layout (one env), e.g. from :func:`scenes.make_layout`."""
        k_draw, k_next = jax.random.split(key)
        qpos = jnp.concatenate([layout.tracker_pose, layout.target_pose])
        data = self._data0.replace(qpos=qpos, qvel=jnp.zeros_like(self._data0.qvel))
        n = self._goal_draws
        u = jax.random.uniform(k_draw, (n + 2,))
        goal, speed, dist = self._new_goal(u[:n], layout.target_pose[:2], layout, layout.tracker_pose[:2])
        walk_action, walk_left = self._walk_draw(u[n:])
        scripted = None
        if self.cfg.target_mode == "mixed":  # a key of its own: the other draws stay those of the pure modes
            scripted = jax.random.bernoulli(jax.random.fold_in(k_draw, 1), self.cfg.mixed_scripted_prob)
        script = TargetScript(goal=goal, speed=speed, best_dist=dist, stall=jnp.int32(0),
                              walk_action=walk_action, walk_left=walk_left, scripted=scripted)
        rho, theta = relative_polar(layout.tracker_pose, layout.target_pose)
        return EnvState(
            data=data, layout=layout, script=script, key=k_next,
            t=jnp.int32(0), lost=jnp.int32(0),
            reward=jnp.zeros(2, jnp.float32), visible=in_fan(self.cfg, rho, theta),
            terminated=jnp.bool_(False), truncated=jnp.bool_(False),
            episode_return=jnp.zeros(2, jnp.float32))

    # ------------------------------------------------------------------ scripted target
    def _navigate(self, u, script: TargetScript, layout: scenes.Layout, pose, tracker_xy=None):
        """(v, w) towards the goal with obstacle repulsion; new goal when reached or stuck."""
        cfg = self.cfg
        p = pose[:2]
        dist_goal = jnp.linalg.norm(script.goal - p)
        improved = dist_goal < script.best_dist - 0.1
        stall = jnp.where(improved, 0, script.stall + 1)
        best = jnp.where(improved, dist_goal, script.best_dist)
        replan = (dist_goal < cfg.nav_goal_radius) | (stall > cfg.nav_patience)
        goal_n, speed_n, dist_n = self._new_goal(u, p, layout, tracker_xy)
        script = script.replace(
            goal=jnp.where(replan, goal_n, script.goal), speed=jnp.where(replan, speed_n, script.speed),
            best_dist=jnp.where(replan, dist_n, best), stall=jnp.where(replan, 0, stall))
        to_goal = script.goal - p
        steer = to_goal / (jnp.linalg.norm(to_goal) + 1e-6)
        dist, normal = _obstacle_distances(layout, p)
        clearance = dist - AGENT_RADIUS
        w = jnp.clip((cfg.nav_avoid_distance - clearance) / cfg.nav_avoid_distance, 0.0, 1.0) ** 2
        steer = steer + 2.0 * jnp.sum(w[:, None] * normal, 0)
        want = jnp.arctan2(steer[1], steer[0])
        err = wrap_angle(want - pose[2])
        wmax = jnp.deg2rad(90.0)
        omega = jnp.clip(3.0 * err, -wmax, wmax)
        v = script.speed * jnp.clip(jnp.cos(err), 0.0, 1.0)
        return script, jnp.stack([v, omega])

    def _random_walk(self, u, script: TargetScript):
        left = script.walk_left - 1
        new = left <= 0
        action_n, hold_n = self._walk_draw(u)
        action = jnp.where(new, action_n, script.walk_action)
        left = jnp.where(new, hold_n, left)
        script = script.replace(walk_action=action, walk_left=left)
        return script, self._actions[action] * self.cfg.target_speed_scale

    # ------------------------------------------------------------------ step
    def physics(self, data: mjx.Data, layout: scenes.Layout, cmd) -> mjx.Data:
        """Advances one control step. cmd: (2, 2) [(v, w) tracker, (v, w) target]."""
        model = apply_layout_mjx(self.mjx_model, layout, self.index)

        def substep(d, _):
            yaw = d.qpos[jnp.array([2, 5])]
            v, w = cmd[:, 0], cmd[:, 1]
            qvel = jnp.stack([v * jnp.cos(yaw), v * jnp.sin(yaw), w], -1).reshape(-1)
            d = mjx.step(model, d.replace(qvel=qvel))
            return d, None

        data, _ = jax.lax.scan(substep, data, None, length=self.cfg.substeps)
        return data

    def step(self, state: EnvState, action) -> EnvState:
        """One control step of both agents (one env). action: (2,) int32."""
        cfg = self.cfg
        key, k_draw = jax.random.split(state.key)
        action = jnp.asarray(action, jnp.int32)
        tracker_cmd = self._actions[action[0]]
        pose_target = state.data.qpos[3:6]
        script = state.script
        if cfg.target_mode == "policy":
            target_cmd = self._actions[action[1]] * cfg.target_speed_scale
        elif cfg.target_mode in ("navigate", "mixed"):
            script, target_cmd = self._navigate(jax.random.uniform(k_draw, (self._goal_draws,)), script, state.layout,
                                                pose_target, state.data.qpos[0:2])
            if cfg.target_mode == "mixed":  # the navigator's state advances either way; only its command is dropped
                target_cmd = jnp.where(script.scripted, target_cmd, self._actions[action[1]] * cfg.target_speed_scale)
        else:
            script, target_cmd = self._random_walk(jax.random.uniform(k_draw, (2,)), script)
        data = self.physics(state.data, state.layout, jnp.stack([tracker_cmd, target_cmd]))
        qpos = data.qpos.at[jnp.array([2, 5])].set(wrap_angle(data.qpos[jnp.array([2, 5])]))
        data = data.replace(qpos=qpos)
        rho, theta = relative_polar(qpos[0:3], qpos[3:6])
        visible = in_fan(cfg, rho, theta)
        lost = jnp.where(visible, 0, state.lost + 1)
        t = state.t + 1
        terminated = lost >= cfg.lost_steps
        truncated = (t >= cfg.episode_length) & ~terminated
        reward = rewards(cfg, rho, theta)
        return state.replace(
            data=data, script=script, key=key, t=t, lost=lost, reward=reward, visible=visible,
            terminated=terminated, truncated=truncated, episode_return=state.episode_return + reward)

    def auto_reset(self, state: EnvState) -> EnvState:
        """Replaces a finished episode by a fresh one (new layout); keeps the done flags and
        the last reward so the caller can still see how the episode ended."""
        key, k_reset = jax.random.split(state.key)
        fresh = self.reset(k_reset)
        fresh = fresh.replace(reward=state.reward, terminated=state.terminated, truncated=state.truncated)
        done = state.done
        out = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), fresh, state)
        return out.replace(key=jnp.where(done, fresh.key, key))

    # ------------------------------------------------------------------ camera
    def render(self, state: EnvState):
        """Depth (H, W) float32 z-depth in m (0 = no hit) and hit ids (H, W) int32 (one env)."""
        model = apply_layout_mjx(self.mjx_model, state.layout, self.index)
        scene = ray_scene(model.geom_pos, model.geom_quat, model.geom_size, state.data.qpos[3:5], self.index)
        return render_depth(self.cfg.camera, state.data.qpos[0:3], scene, self.index.floor)

    @functools.cached_property
    def look_table(self) -> appearance.LookTable:
        """The family's palette and class of every geom (static; :mod:`rspt_jax.sim.appearance`)."""
        return appearance.look_table(self.family.look, self.family.groups,
                                     self.family.slot_groups(self.slots["box"], self.slots["cylinder"]),
                                     self.index, self.mj_model.ngeom)

    def look(self, state: EnvState) -> appearance.SceneLook:
        """The episode's colours, textures and classes per geom (one env): a function of its
        layout, the same at every step."""
        return appearance.sample_look(appearance.layout_key(state.layout.tracker_pose), self.look_table)

    def color(self, state: EnvState, depth, hit_id):
        """The colour image (H, W, 3) float32 in [0, 1] of a render of ``state`` (one env)."""
        cam = self.cfg.camera
        pose = state.data.qpos[0:3]
        origin = jnp.stack([pose[0], pose[1], jnp.asarray(cam.mount_height, pose.dtype)])
        dirs = world_directions(cam, pose[2]).reshape(cam.height, cam.width, 3)
        return appearance.color_image(depth, hit_id, self.look(state), origin, dirs)

    # ------------------------------------------------------------------ batched helpers
    @functools.partial(jax.jit, static_argnums=(0, 2))
    def reset_batch(self, key, num_envs: int) -> EnvState:
        return jax.vmap(self.reset)(jax.random.split(key, num_envs))

    @functools.partial(jax.jit, static_argnums=(0,))
    def step_batch(self, state: EnvState, action) -> EnvState:
        return jax.vmap(self.step)(state, action)

    @functools.partial(jax.jit, static_argnums=(0,))
    def render_batch(self, state: EnvState):
        return jax.vmap(self.render)(state)


def make_mujoco_reference(env: TrackingEnv, state: EnvState):
    """A ``mujoco.MjModel`` / ``MjData`` pair holding one (unbatched) env state, for
    reference computations with MuJoCo's C code (``mj_ray``, ``mj_step``)."""
    m = build_model(env.slots["box"], env.slots["cylinder"], env.cfg.max_geom_pairs,
                    env.cfg.control_dt / env.cfg.substeps, env.cfg.solver_iterations, env.cfg.ls_iterations)[0]
    apply_layout_mujoco(m, state.layout, env.index)
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(state.data.qpos)
    mujoco.mj_forward(m, d)
    return m, d
