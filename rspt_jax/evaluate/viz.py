"""Pictures: scene galleries, top-down views, depth images and tracker-centric map frames.

    python -m rspt_jax.evaluate.viz scenes --out docs/scenes.png       # one row per family
    python -m rspt_jax.evaluate.viz rollout --out docs/rollout.gif      # map frames (paper Fig. 4)
    python -m rspt_jax.evaluate.viz curve runs/<name> --out docs/learning_curve.png

Drawing functions take plain NumPy arrays of one env, so eval and tests can reuse them.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Sequence
from typing import Annotated, Literal, Union

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from matplotlib import patches, transforms  # noqa: E402

from rspt_jax.cli_style import UsageError, parse
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import metrics as M
from rspt_jax.perception.camera_model import world_to_ego
from rspt_jax.rl import config
from rspt_jax.sim import actions, scenes
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig, TrackingEnv


def draw_topdown(ax, layout, tracker_pose, target_pose, arena, fan_radius=7.5, fan_half_deg=45.0,
                 trail=None):
    """Top-down view of one env: obstacles, walls, both agents and the camera fan."""
    lay = {k: np.asarray(getattr(layout, k)) for k in ("box_pos", "box_half", "box_yaw", "box_active",
                                                       "cyl_pos", "cyl_size", "cyl_active")}
    for p, h, yaw, a in zip(lay["box_pos"], lay["box_half"], lay["box_yaw"], lay["box_active"]):
        if not a:
            continue
        rect = patches.Rectangle((-h[0], -h[1]), 2 * h[0], 2 * h[1], facecolor="0.35", edgecolor="0.1", lw=0.5)
        rect.set_transform(transforms.Affine2D().rotate(yaw).translate(p[0], p[1]) + ax.transData)
        ax.add_patch(rect)
    for p, s, a in zip(lay["cyl_pos"], lay["cyl_size"], lay["cyl_active"]):
        if a:
            ax.add_patch(patches.Circle((p[0], p[1]), s[0], facecolor="0.5", edgecolor="0.1", lw=0.5))
    tp, gp = np.asarray(tracker_pose), np.asarray(target_pose)
    ax.add_patch(patches.Wedge((tp[0], tp[1]), fan_radius, np.rad2deg(tp[2]) - fan_half_deg,
                               np.rad2deg(tp[2]) + fan_half_deg, facecolor=(0.2, 0.5, 1.0, 0.15),
                               edgecolor=(0.2, 0.5, 1.0, 0.6), lw=0.8))
    if trail is not None and len(trail) > 1:
        tr = np.asarray(trail)
        ax.plot(tr[:, 0], tr[:, 1], color="tab:red", lw=1, alpha=0.7)
    for p, color in ((tp, "tab:blue"), (gp, "tab:red")):
        ax.add_patch(patches.Circle((p[0], p[1]), 0.3, color=color, zorder=5))
        ax.arrow(p[0], p[1], 0.6 * np.cos(p[2]), 0.6 * np.sin(p[2]), width=0.06, color=color, zorder=6)
    hx, hy = arena[0] / 2, arena[1] / 2
    ax.set_xlim(-hx - 1, hx + 1)
    ax.set_ylim(-hy - 1, hy + 1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_depth(ax, depth, hit_id=None, target_geom_id=None, max_range=10.0):
    """Depth image (no hit = black), with the target's pixel mask outlined in red."""
    d = np.asarray(depth)
    shown = np.where(d > 0, d, np.nan)
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="black")
    ax.imshow(shown, cmap=cmap, vmin=0, vmax=max_range, interpolation="nearest")
    if hit_id is not None and target_geom_id is not None:
        mask = np.asarray(hit_id) == target_geom_id
        if mask.any():
            ax.contour(mask.astype(float), levels=[0.5], colors="red", linewidths=1.0)
    ax.set_xticks([])
    ax.set_yticks([])


def map_rgb(local_map):
    """RGB image of a tracker map (40, 40, 2): obstacles white, free black, unexplored gray.

    The image is oriented with the tracker's heading up: row = -ego x, column = -ego y.
    """
    m = np.asarray(local_map)
    occ, seen = m[..., 0], m[..., 1] > 0
    img = np.where(seen[..., None], np.repeat(occ[..., None], 3, -1), 0.5)
    return np.flip(img, axis=(0, 1)).copy()


def _ego_to_img(xy, cells=40, cell_m=0.5):
    """Ego (x fwd, y left) metres -> image (col, row) of :func:`map_rgb`."""
    i = (np.asarray(xy)[..., 0] + cells * cell_m / 2) / cell_m - 0.5
    j = (np.asarray(xy)[..., 1] + cells * cell_m / 2) / cell_m - 0.5
    return np.stack([cells - 1 - j, cells - 1 - i], -1)


def draw_local_map(ax, local_map, target_xy=None, history=None, history_mask=None, density=None):
    """Paper Fig. 4 style: map, tracker (blue) at the centre, target (red), history line,
    predicted density (green)."""
    ax.imshow(map_rgb(local_map), interpolation="nearest")
    if density is not None:
        dens = np.flip(np.asarray(density), axis=(0, 1))
        dens = dens / max(dens.max(), 1e-9)
        green = np.zeros(dens.shape + (4,))
        green[..., 1] = 0.9
        green[..., 3] = 0.75 * dens
        ax.imshow(green, interpolation="nearest")
    c = _ego_to_img(np.zeros(2))
    ax.plot(c[0], c[1], "o", color="tab:blue", ms=6)
    if history is not None:
        h = np.asarray(history)[np.asarray(history_mask, bool)]
        if len(h):
            pts = _ego_to_img(h)
            ax.plot(pts[:, 0], pts[:, 1], "-", color="orange", lw=1.5)
    if target_xy is not None:
        t = _ego_to_img(target_xy)
        ax.plot(t[0], t[1], "o", color="tab:red", ms=6)
    ax.set_xlim(-0.5, 39.5)
    ax.set_ylim(39.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def scene_gallery(out: str, families=None, seed: int = 0, size: int = 64) -> str:
    """One row per family: a sampled layout top-down and the tracker's depth image."""
    families = families or scenes.available_families()
    fig, axes = plt.subplots(len(families), 2, figsize=(6.4, 3.0 * len(families)),
                             gridspec_kw={"width_ratios": [1.4, 1]})
    axes = np.atleast_2d(axes)
    for row, fam in enumerate(families):
        env = TrackingEnv(EnvConfig(family=fam, camera=CameraConfig(height=size, width=size)))
        state = jax.jit(env.reset)(jax.random.PRNGKey(seed + row))
        depth, ids = jax.jit(env.render)(state)
        draw_topdown(axes[row, 0], state.layout, state.tracker_pose, state.target_pose, env.family.arena,
                     env.cfg.fan_radius, env.cfg.fan_half_angle_deg)
        axes[row, 0].set_title(f"{fam} ({env.family.split})", fontsize=9)
        draw_depth(axes[row, 1], depth, ids, env.target_geom_id, env.cfg.camera.max_range)
        axes[row, 1].set_title("tracker depth (target outlined)", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def write_gif(out: str, times, draw, ncols: int, figsize: tuple[float, float], fps: float,
              width_ratios: Sequence[float] | None = None) -> str:
    """Writes the GIF ``out``: one frame per step ``t`` of ``times``, a row of ``ncols`` panels
    (``figsize`` inches, ``width_ratios`` where given) that ``draw(axes, t)`` fills, ``fps``
    frames a second, looping. The frame loop of :func:`rollout_gif` and of
    :func:`render_gifs`; makes ``out``'s folder. Returns ``out``."""
    import imageio.v2 as imageio

    frames = []
    for t in times:
        fig, axes = plt.subplots(1, ncols, figsize=figsize,
                                 **({} if width_ratios is None else {"gridspec_kw": {"width_ratios": width_ratios}}))
        draw(axes, t)
        fig.tight_layout()
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    imageio.mimsave(out, frames, duration=1.0 / fps, loop=0)
    return out


def plot_sr(table, path: str) -> str:
    """Bar chart of SR per family (and Mean), one bar group per family, one colour per method."""
    fams = M.table_families(table)
    cols = fams + [M.MEAN_COLUMN]
    methods = list(table)
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(cols), 3.2))
    x = np.arange(len(cols))
    for i, m in enumerate(methods):
        cells = M._row(table[m], fams, True)  # same Mean rule as the tables
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, [c.sr if c else 0.0 for c in cells], width, label=m)
    ax.set_xticks(x)
    ax.set_xticklabels(cols, rotation=20, fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("SR")
    ax.legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def render_gifs(res: E.FamilyResult, out_dir: str, tag: str, fan_radius: float = 7.5, fan_half_deg: float = 45.0,
                stride: int = 2, fps: float = 5.0) -> list[str]:
    """One GIF per recorded episode: top-down with the target's trail, the depth frame and the
    tracker map (history, localised target, predicted density when there is one)."""
    tr = res.trace
    paths = []
    os.makedirs(out_dir, exist_ok=True)
    for e in range(tr.action.shape[1]):
        done = np.asarray(tr.done[:, e])
        end = int(np.argmax(done)) + 1 if done.any() else done.shape[0]
        layout = jax.tree_util.tree_map(lambda x, e=e: x[e], res.layouts)

        def draw(axes, t, e=e, layout=layout):
            a0, ad, a1 = axes
            draw_topdown(a0, layout, tr.tracker_pose[t, e], tr.target_pose[t, e], res.arena, fan_radius,
                             fan_half_deg, trail=tr.target_pose[: t + 1, e, :2])
            a0.set_title(f"{tag}  t={t}", fontsize=8)
            draw_depth(ad, tr.depth[t, e], tr.hit_id[t, e], res.target_geom_id)
            ad.set_title("depth (target outlined)", fontsize=8)
            dens = tr.density[t, e] if np.any(tr.density[t, e]) else None
            draw_local_map(a1, tr.local_map[t, e], tr.target_est[t, e] if tr.found[t, e] else None,
                               tr.history[t, e], tr.history_mask[t, e], dens)
            a1.set_title(f"{actions.ACTION_NAMES[int(tr.action[t, e])]}  r={float(tr.reward[t, e]):.2f}", fontsize=8)

        times = list(range(0, end, stride)) + ([end - 1] if (end - 1) % stride else [])
        paths.append(write_gif(os.path.join(out_dir, f"{tag}_ep{e}.gif"), times, draw, 3, (9.6, 3.2), fps))
    return paths


def rollout_gif(out: str, family: str = "flexible_room", steps: int = 150, seed: int = 0,
                size: int = 64, every: int = 2, fps: int = 8, method: str = "rule") -> str:
    """A GIF of one episode driven by a baseline (VT+Rule by default, or VT+Planner): top-down
    view beside the tracker-centric map (obstacles white, free black, unexplored gray, tracker
    blue, target red, the localised history orange), as in the paper's Fig. 4.

    The episode is the evaluation rollout's (:func:`rspt_jax.evaluate.evaluate.evaluate_family`
    with one recorded episode: the sensing environment's step, each frame rendered once), with
    the scripted navigating target, a ``size`` x ``size`` camera and ``steps`` steps at most."""
    cfg = config.default_config(camera=size)
    res = E.evaluate_family(E.baseline(method, cfg), family, E.EvalSpec(episodes=1, episode_length=steps, record=1),
                            seed_index=seed)
    tr = res.trace
    layout = _first(res.layouts)
    env_cfg = E.eval_config(cfg, family).env

    def draw(axes, t):
        tp, gp = np.asarray(tr.tracker_pose[t, 0]), np.asarray(tr.target_pose[t, 0])
        draw_topdown(axes[0], layout, tp, gp, res.arena, env_cfg.fan_radius, env_cfg.fan_half_angle_deg,
                     trail=np.asarray(tr.target_pose[: t + 1, 0, :2]))
        axes[0].set_title(f"{E.family_label(family)}  t={t}", fontsize=9)
        draw_local_map(axes[1], tr.local_map[t, 0], np.asarray(world_to_ego(tp, gp[:2])), tr.history[t, 0],
                       tr.history_mask[t, 0])
        axes[1].set_title("tracker-centric map M0_t", fontsize=9)

    return write_gif(out, range(0, int(np.asarray(res.stats.length)[0]), every), draw, 2, (7.2, 3.6), fps,
                     width_ratios=[1.2, 1])


def _first(layout):
    """The first env's layout of a recorded batch (leaves (R, ...))."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], layout)


def learning_curve(run_dir: str, out: str, smooth: int = 5) -> str:
    """Tracker episode return (AR), episode length (EL) and success rate (SR) against env
    steps, from ``runs/<name>/metrics.csv`` (episodes that ended in each logged update)."""
    import csv

    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = [r for r in csv.DictReader(f)]
    if not rows:
        raise ValueError(f"{run_dir}/metrics.csv has no rows yet")
    x = np.array([float(r["env_steps"]) for r in rows])
    keys = [("episode/return_tracker", "AR (tracker episode return)"), ("episode/length", "EL (steps)"),
            ("episode/success", "SR (reached 500 steps)")]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, (k, label) in zip(axes, keys):
        y = np.array([float(r[k]) for r in rows])
        n = np.array([float(r.get("episodes", 1) or 0) for r in rows])
        y = np.where(n > 0, y, np.nan)
        ax.plot(x, y, color="0.7", lw=0.8)
        if len(y) >= smooth:
            ys = np.convolve(np.nan_to_num(y, nan=np.nanmean(y)), np.ones(smooth) / smooth, mode="valid")
            ax.plot(x[smooth - 1:], ys, color="tab:blue", lw=1.5)
        ax.set_xlabel("env steps")
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(os.path.basename(os.path.normpath(run_dir)), fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


@dataclasses.dataclass(frozen=True)
class Scenes:
    """Gallery: one sampled layout and its depth image per family.

    Attributes:
      out: the PNG to write.
      families: family names or .toml paths (default: every shipped family).
      seed: family i's layout is drawn with PRNGKey(seed + i).
      size: square camera size of the depth images, pixels.
    """

    out: str = "docs/scenes.png"
    families: tuple[str, ...] | None = None
    seed: int = 0
    size: int = 64


@dataclasses.dataclass(frozen=True)
class Rollout:
    """GIF of one baseline episode: top-down view beside the tracker map (paper Fig. 4).

    Attributes:
      out: the GIF to write.
      family: scene family (name or .toml path).
      steps: episode length, steps (the GIF ends earlier if the target is lost).
      seed: the episode's seed (as eval.py's seed index of the family).
      size: square camera size, pixels.
      method: the baseline that drives the tracker: rule (VT+Rule) or planner (VT+Planner).
    """

    out: str = "docs/rollout.gif"
    family: str = "flexible_room"
    steps: int = 150
    seed: int = 0
    size: int = 64
    method: Literal["rule", "planner"] = "rule"


@dataclasses.dataclass(frozen=True)
class Curve:
    """Learning curve (AR, EL, SR against env steps) of a training run.

    Attributes:
      run_dir: the run directory (runs/<name>, with its metrics.csv).
      out: the PNG to write.
    """

    run_dir: tyro.conf.Positional[str]
    out: str = "docs/learning_curve.png"


Command = Union[Annotated[Scenes, tyro.conf.subcommand("scenes")],
                Annotated[Rollout, tyro.conf.subcommand("rollout")],
                Annotated[Curve, tyro.conf.subcommand("curve")]]


def main(argv=None) -> int:
    prog = "python -m rspt_jax.evaluate.viz"
    try:
        cmd = parse(Command, argv, prog, "rspt_jax pictures: scene gallery, rollout GIF, learning curve")
        if isinstance(cmd, Curve):
            print(learning_curve(cmd.run_dir, cmd.out))
        elif isinstance(cmd, Scenes):
            print(scene_gallery(cmd.out, list(cmd.families) if cmd.families else None, cmd.seed, cmd.size))
        else:
            print(rollout_gif(cmd.out, cmd.family, cmd.steps, cmd.seed, cmd.size, method=cmd.method))
    except (UsageError, FileNotFoundError) as e:  # also learning_curve's missing metrics.csv / rows
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:  # a bad family (FamilyError), a run without rows
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
