"""The MuJoCo model of the arena: template + obstacle slots, and per-env layout writes.

``build_model`` compiles ``scenes/arena.xml`` with ``num_box_slots`` box obstacles and
``num_cylinder_slots`` upright cylinder obstacles appended to the world body, and returns
the ``mujoco.MjModel`` with a :class:`ModelIndex` of the geom ids the rest of the code
needs. ``apply_layout`` writes a :class:`~rspt_jax.sim.scenes.Layout` into a model's
``geom_pos`` / ``geom_quat`` / ``geom_size`` / ``geom_rbound`` (an ``mjx.Model`` inside
jit, vmapped per env; or a ``mujoco.MjModel`` in NumPy for reference tests), so the
model is the one source of truth for both physics and the depth camera.

Collision design (contacts are the cost of the physics step):
- agents are spheres of radius ``AGENT_RADIUS`` at height ``AGENT_RADIUS`` on planar joints;
- box obstacles and walls collide as boxes (sphere-box);
- each cylinder obstacle has a visual upright cylinder (seen by the camera, no contacts)
  and a collision proxy *sphere* of the same radius centred at the agents' sphere height.
  For an agent confined to the plane this is exact: the distance between the agent sphere
  and an upright cylinder of height >= ``AGENT_RADIUS`` is the horizontal centre distance
  minus both radii, which is the sphere-sphere distance. MJX's sphere-cylinder collider is
  an SDF optimisation; sphere-sphere is a closed form;
- ``max_geom_pairs`` (a custom numeric of the template) keeps only the nearest candidate
  pairs per collision function (MJX broad phase on ``geom_rbound``).
"""

from __future__ import annotations

import dataclasses
import os

import jax.numpy as jnp
import mujoco
import numpy as np

from rspt_jax.sim.scenes import NUM_WALLS, SCENES_DIR, Layout

TEMPLATE = os.path.join(SCENES_DIR, "arena.xml")
AGENT_RADIUS = 0.3  # m, collision sphere and visual cylinder radius of both agents
CAMERA_HEIGHT = 0.8  # m, matches the "camera" site of the template


@dataclasses.dataclass(frozen=True)
class ModelIndex:
    """Geom ids and sizes of a compiled arena (static Python ints / tuples).

    Attributes:
      floor: geom id of the floor plane.
      boxes: geom ids of the box slots (walls first, then obstacles), length NB = 4 + NB_obs.
      cylinders: geom ids of the visual cylinder slots, length NC.
      cylinder_proxies: geom ids of the collision proxy spheres of the cylinder slots.
      tracker_body / target_body: body ids.
      tracker_geom / target_geom: visual cylinder geom ids (the target's gives its pixel mask).
      tracker_collision / target_collision: collision sphere geom ids.
      tracker_visual_size / target_visual_size: (radius, half height) of the visual cylinders.
      qpos_tracker / qpos_target: qpos slices (start index; 3 dofs x, y, yaw each).
    """

    floor: int
    boxes: tuple[int, ...]
    cylinders: tuple[int, ...]
    cylinder_proxies: tuple[int, ...]
    tracker_body: int
    target_body: int
    tracker_geom: int
    target_geom: int
    tracker_collision: int
    target_collision: int
    tracker_visual_size: tuple[float, float]
    target_visual_size: tuple[float, float]
    qpos_tracker: int
    qpos_target: int


def build_model(num_box_slots: int = 24, num_cylinder_slots: int = 16,
                max_geom_pairs: int = 8, timestep: float = 0.05, solver_iterations: int | None = None,
                ls_iterations: int | None = None) -> tuple[mujoco.MjModel, ModelIndex]:
    """Compiles the arena template with the obstacle slots appended; ``solver_iterations`` /
    ``ls_iterations`` override the template's constraint-solver and line-search iteration
    bounds (None: the template's, 4 and 8)."""
    spec = mujoco.MjSpec.from_file(TEMPLATE)
    world = spec.worldbody
    for i in range(num_box_slots):
        world.add_geom(name=f"box{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.1],
                       pos=[200.0 + i, 200.0, -50.0], contype=1, conaffinity=1, condim=1,
                       material="obstacle", group=0)
    for i in range(num_cylinder_slots):
        world.add_geom(name=f"cyl{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.1, 0.1, 0],
                       pos=[200.0 + i, 210.0, -50.0], contype=0, conaffinity=0,
                       material="obstacle", group=0)
    for i in range(num_cylinder_slots):
        world.add_geom(name=f"cylproxy{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0],
                       pos=[200.0 + i, 220.0, -50.0], contype=1, conaffinity=1, condim=1, group=3,
                       rgba=[0, 0, 0, 0])
    for num in spec.numerics:
        if num.name == "max_geom_pairs":
            num.data = [float(max_geom_pairs)]
    spec.option.timestep = timestep
    if solver_iterations is not None:
        spec.option.iterations = solver_iterations
    if ls_iterations is not None:
        spec.option.ls_iterations = ls_iterations
    m = spec.compile()

    def gid(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)

    def bid(name):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    def jadr(name):
        return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])

    idx = ModelIndex(
        floor=gid("floor"),
        boxes=tuple([gid(f"wall{i}") for i in range(NUM_WALLS)] + [gid(f"box{i}") for i in range(num_box_slots)]),
        cylinders=tuple(gid(f"cyl{i}") for i in range(num_cylinder_slots)),
        cylinder_proxies=tuple(gid(f"cylproxy{i}") for i in range(num_cylinder_slots)),
        tracker_body=bid("tracker"),
        target_body=bid("target"),
        tracker_geom=gid("tracker_visual"),
        target_geom=gid("target_visual"),
        tracker_collision=gid("tracker_body"),
        target_collision=gid("target_body"),
        tracker_visual_size=tuple(float(s) for s in m.geom_size[gid("tracker_visual")][:2]),
        target_visual_size=tuple(float(s) for s in m.geom_size[gid("target_visual")][:2]),
        qpos_tracker=jadr("tracker_x"),
        qpos_target=jadr("target_x"),
    )
    # Slots are re-posed per env: C MuJoCo must not take the "same frame as the body"
    # shortcut it compiled for their identity quaternions (MJX never takes it).
    m.geom_sameframe[list(idx.boxes + idx.cylinders + idx.cylinder_proxies)] = 0
    return m, idx


def yaw_quat(yaw, xp=jnp):
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about z; shape (..., 4)."""
    h = yaw / 2
    z = xp.zeros_like(h)
    return xp.stack([xp.cos(h), z, z, xp.sin(h)], -1)


def layout_geom_arrays(layout: Layout, geom_pos, geom_quat, geom_size, geom_rbound,
                       idx: ModelIndex, xp=jnp):
    """Returns the model's geom arrays with ``layout`` written into the slots.

    Works on JAX arrays (``xp=jnp``, inside jit/vmap) and NumPy arrays (``xp=np``).
    """
    boxes = np.asarray(idx.boxes, np.int32)
    cyls = np.asarray(idx.cylinders, np.int32)
    prox = np.asarray(idx.cylinder_proxies, np.int32)
    if xp is jnp:
        def put(a, i, v):
            return a.at[i].set(v)
    else:
        def put(a, i, v):
            a = a.copy()
            a[i] = v
            return a
    r = layout.cyl_size[:, 0]
    hh = layout.cyl_size[:, 1]
    proxy_pos = xp.stack([layout.cyl_pos[:, 0], layout.cyl_pos[:, 1],
                          xp.where(layout.cyl_active, AGENT_RADIUS, layout.cyl_pos[:, 2])], -1)
    geom_pos = put(geom_pos, boxes, layout.box_pos)
    geom_pos = put(geom_pos, cyls, layout.cyl_pos)
    geom_pos = put(geom_pos, prox, proxy_pos)
    geom_quat = put(geom_quat, boxes, yaw_quat(layout.box_yaw, xp))
    geom_size = put(geom_size, boxes, layout.box_half)
    geom_size = put(geom_size, cyls, xp.stack([r, hh, xp.zeros_like(r)], -1))
    geom_size = put(geom_size, prox, xp.stack([r, xp.zeros_like(r), xp.zeros_like(r)], -1))
    geom_rbound = put(geom_rbound, boxes, xp.linalg.norm(layout.box_half, axis=-1))
    geom_rbound = put(geom_rbound, cyls, xp.sqrt(r * r + hh * hh))
    geom_rbound = put(geom_rbound, prox, r)
    return geom_pos, geom_quat, geom_size, geom_rbound


def apply_layout_mjx(mx, layout: Layout, idx: ModelIndex):
    """An ``mjx.Model`` with the layout written in (per env; vmap over layout)."""
    pos, quat, size, rbound = layout_geom_arrays(layout, mx.geom_pos, mx.geom_quat, mx.geom_size,
                                                 mx.geom_rbound, idx, jnp)
    return mx.replace(geom_pos=pos, geom_quat=quat, geom_size=size, geom_rbound=rbound)


def apply_layout_mujoco(m: mujoco.MjModel, layout: Layout, idx: ModelIndex) -> None:
    """Writes one (unbatched, NumPy-convertible) layout into a ``mujoco.MjModel`` in place."""
    lay = Layout(**{f.name: np.asarray(getattr(layout, f.name)) for f in dataclasses.fields(Layout)})
    pos, quat, size, rbound = layout_geom_arrays(lay, m.geom_pos, m.geom_quat, m.geom_size,
                                                 m.geom_rbound, idx, np)
    m.geom_pos[:] = pos
    m.geom_quat[:] = quat
    m.geom_size[:] = size
    m.geom_rbound[:] = rbound
