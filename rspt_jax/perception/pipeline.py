"""The perception stage as one step: depth + hit ids + pose -> the tracker's percept.

Per env and per control step (paper Fig. 2, left half):
1. noise models (each a switch): ICL-NUIM depth noise on the depth image, Gaussian pose
   noise on the tracker pose (the pose estimate feeds the map and all frame changes);
2. target localisation: bbox of the target pixels (detector noise optional; the detector,
   a video tracker on RGB, reads the noise-free frame), CT(K, D, B) on the noisy depth
   to the target's relative position, visibility state Vis_t = [P01, P1_last, C_inv];
3. structure reconstruction: log-odds scatter of the depth points into the world grid,
   then the tracker-centric map M0_t (40 x 40 x 2);
4. the target history: last H relative positions in the current tracker frame.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from rspt_jax.perception import gridmap, history, localize, noise


@dataclasses.dataclass(frozen=True)
class PerceptionConfig:
    """Configuration of the perception stage.

    Attributes:
      gridmap: occupancy grid (world grid, log-odds model, local readout).
      localize: target localisation (detector noise, CT).
      depth_noise: ICL-NUIM depth noise switch and parameters.
      pose_noise: pose noise switch and parameters (sigma 0.5 m, paper).
      history_length: H past target positions kept (10, docs/design.md).
      map_excludes_target: pixels inside the detected target box give no occupied cells in
        the grid map (default True; the target moves, and without this its path is drawn
        into M0_t as an occupied trail). With an external ``detection`` the box of the true
        target pixels is used.
    """

    gridmap: gridmap.GridMapConfig = gridmap.GridMapConfig(world_cells=160)
    localize: localize.LocalizeConfig = localize.LocalizeConfig()
    depth_noise: noise.DepthNoiseConfig = noise.DepthNoiseConfig()
    pose_noise: noise.PoseNoiseConfig = noise.PoseNoiseConfig()
    history_length: int = 10
    map_excludes_target: bool = True


@struct.dataclass
class PerceptionState:
    """Perception memory of one env (cleared at reset).

    Attributes:
      grid: the world log-odds grid.
      vis: visibility state (positions in the frame of ``pose_est``).
      history: ring buffer of target estimates (world frame of the pose estimates).
      pose_est: (3,) the last tracker pose estimate [x, y, yaw].
      frames: (S, S, C) uint8 the last frames of the policy image (``rspt_jax.sensing.sensing``:
        only for an image of several frames, else None; perception itself never reads it).
    """

    grid: gridmap.GridMapState
    vis: localize.VisState
    history: history.HistoryState
    pose_est: jax.Array
    frames: jax.Array | None = None


@struct.dataclass
class Percept:
    """What the tracker knows after one step (one env).

    Attributes:
      local_map: (40, 40, 2) float32 M0_t [occupancy probability, observed mask].
      vis: (5,) float32 [P01 (2), P1_last (2), C_inv].
      history: (H, 2) float32 past target positions in the current tracker frame, oldest first.
      history_mask: (H,) bool validity of the history rows.
      found: () bool target detected this step.
      pose_est: (3,) float32 the pose estimate used.
      image: (S, S, C) uint8 the policy image of the image-based methods (filled in by
        ``rspt_jax.sensing.sensing.perceive``; None for every other method; ``TrackerObs.image``).
      box: (5,) float32 the video tracker's box in image space for VT+RL (filled in by
        ``perceive`` when the sensor asks for it; ``TrackerObs.box``), else None.
    """

    local_map: jax.Array
    vis: jax.Array
    history: jax.Array
    history_mask: jax.Array
    found: jax.Array
    pose_est: jax.Array
    image: jax.Array | None = None
    box: jax.Array | None = None


def init(cfg: PerceptionConfig, pose: jax.Array) -> PerceptionState:
    """Empty memory at an episode start (one env); ``pose`` is the spawn pose."""
    return PerceptionState(grid=gridmap.init_map(cfg.gridmap), vis=localize.init_vis(),
                           history=history.init_history(cfg.history_length),
                           pose_est=jnp.asarray(pose, jnp.float32))


def noisy_depth(cfg: PerceptionConfig, key: jax.Array, depth: jax.Array) -> jax.Array:
    """The depth image :func:`step` perceives with ``key``: the depth-noise model applied with
    ``key``'s first split (other readers of the frame, e.g. the policy image, see the same draw)."""
    return noise.add_depth_noise(jax.random.split(key, 3)[0], depth, cfg.depth_noise)


def step(cfg: PerceptionConfig, K, target_geom_id: int, state: PerceptionState, key: jax.Array,
         depth: jax.Array, hit_id: jax.Array, pose: jax.Array,
         detection: tuple[jax.Array, jax.Array] | None = None,
         target_box: tuple[jax.Array, jax.Array] | None = None, keep_detection: bool = False):
    """Fuses one frame (one env): ``(state, percept)``, with ``keep_detection`` ``(state, percept,
    frame_detection)``.

    Args:
      cfg: configuration (static).
      K: (3, 3) camera intrinsics.
      target_geom_id: geom id of the target's pixels.
      state: memory from the previous step.
      key: PRNG key for the noise models.
      depth: (H, W) z-depth in m (0 = no hit). hit_id: (H, W) geom ids.
      pose: (3,) the true tracker pose (the noise model turns it into the estimate).
      detection: optional (p01 (2,), found ()) replacing the localisation, e.g. the ground
        truth for the "RSPT with GT" variant or a real tracker's output.
      target_box: optional (bbox (4,), found ()) kept out of the map (``map_excludes_target``),
        e.g. a real tracker's box; default: the detector's box, or with ``detection`` the box
        of the true target pixels.
      keep_detection: also return ``frame_detection`` (static), the detector's
        :class:`~rspt_jax.perception.localize.Detection` of the noise-free frame (``depth`` as
        given) with this step's detector key: evaluation's VT+Rule and traces read it. It is the
        detection the localisation used (the detector always reads the noise-free frame; depth
        noise reaches only CT's depth, the map and the history), unless ``detection`` replaces
        the localisation; then the detector runs on the frame too. False: nothing of it is traced.
    """
    _, k_pose, k_det = jax.random.split(key, 3)
    frame_depth = depth
    depth = noisy_depth(cfg, key, depth)
    pose_est = noise.noisy_pose(k_pose, pose, cfg.pose_noise)
    if detection is None:
        # the box from the noise-free frame (a video tracker on RGB: depth noise does not reach
        # it), its position from the noisy depth (CT)
        p01, found, det = localize.localize(k_det, K, depth, hit_id, target_geom_id, cfg.localize,
                                            detector_depth=frame_depth)
        if target_box is None:
            target_box = (det.bbox, det.found)
    else:
        p01, found = detection
    vis = localize.update_vis(state.vis, p01, found, state.pose_est, pose_est)
    exclude = None
    if cfg.map_excludes_target:
        if target_box is None:  # an external detection without a box: the true target pixels'
            bbox, count = localize.mask_bbox(hit_id, target_geom_id)
            target_box = (bbox, count > 0)
        exclude = localize.bbox_mask(*target_box, depth.shape)
    grid = gridmap.update_map(state.grid, depth, pose_est, K, cfg.gridmap, exclude)
    hist = history.push_history(state.history, p01, found, pose_est)
    local = gridmap.local_map(grid, pose_est, cfg.gridmap)
    hist_xy, hist_mask = history.history_readout(hist, pose_est)
    new = state.replace(grid=grid, vis=vis, history=hist, pose_est=pose_est)  # other fields (frames) kept
    percept = Percept(local_map=local, vis=localize.vis_vector(vis), history=hist_xy,
                      history_mask=hist_mask, found=found, pose_est=pose_est)
    if not keep_detection:
        return new, percept
    if detection is None:
        frame_det = det  # the detector saw the noise-free frame
    else:
        frame_det = localize.mask_bbox_source(k_det, frame_depth, hit_id, target_geom_id, cfg.localize.detector)
    return new, percept, frame_det
