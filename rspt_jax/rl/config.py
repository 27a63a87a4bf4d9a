"""What defines a training run: :class:`TrainConfig` (saved beside every checkpoint), the default
config and its validation. What a method reads is its entry in :mod:`rspt_jax.methods`.

Training (:mod:`rspt_jax.rl.loop`), the run folders (:mod:`rspt_jax.runs`) and evaluation
(:mod:`rspt_jax.evaluate`) import this module; it imports no training program.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, ClassVar

import tyro

from rspt_jax import methods
from rspt_jax.layers import ConvConfig
from rspt_jax.perception import pipeline as perception
from rspt_jax.predict import PREDICTORS, PredictorConfig
from rspt_jax.ranges import Range
from rspt_jax.rl import ppo
from rspt_jax.rl.networks import TargetNetConfig, TrackerNetConfig
from rspt_jax.sensing import sensing
from rspt_jax.sim.env import ADVERSARY_MODES, EnvConfig


@dataclasses.dataclass(frozen=True)
class TeacherConfig:
    """The frozen teacher of a method that imitates one (``MethodSpec.teacher``: TS), as its run was
    trained: not flags, ``train.py --teacher-from RUN`` copies them from that run's config (and they
    are saved with the student's, so its checkpoints rebuild the run alone). The student's rollouts
    show the teacher what its run saw (the grounded map, Vis_t of the true target); the student
    executes every action (beta = 0) against the teacher run's frozen target
    (:mod:`rspt_jax.rl.distill` says why).

    Attributes:
      method: the teacher run's method ("" = no teacher: every method trained by RL).
      gt_target / gt_occlusion: the teacher run's ``gt_target`` / ``gt_occlusion`` (what its Vis_t
        is: the true target position, or the localised one).
      net: the teacher run's tracker network (its sizes, and the inputs its method reads).
      run: the run directory it was taken from (for people; nothing reads it).
    """

    method: str = ""
    gt_target: bool = False
    gt_occlusion: bool = False
    net: TrackerNetConfig = TrackerNetConfig()
    run: str = ""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved beside every checkpoint).

    Attributes:
      env: environment (scene family, physics, camera, rewards, scripted target).
      perception: localisation, grid map, noise switches.
      predictor: trajectory predictor (kind, sizes, optimiser).
      tracker_ppo / target_ppo: PPO constants of each agent.
      tracker_net / target_net: network sizes (tracker_net's use_map / use_pred are derived
        from ``method`` in ``__post_init__``, not flags).
      conv: how every map CNN computes its convolutions (``layers.ConvConfig``: impl, dtype;
        the tracker's, the target's and the predictor's follow it, set in ``__post_init__``).
      method: a registered method (:mod:`rspt_jax.methods`: the paper's ablations "vist", "vist_rs",
        "vist_pt", "rspt"; VT+RL "vt_rl"; the comparison methods on a policy image,
        ``TrackerObs.image``: "seg_vt", "advat", "object_mask", "target_mask", and "e2e" (no paper
        row); TS's teacher "ts_teacher" and its student "ts", trained by imitation,
        :mod:`rspt_jax.rl.distill`); its entry says what the tracker reads and quotes the paper's
        sentence that defines it. The derived switches are the properties below (``use_map``,
        ``use_pred``, ``use_vis``, ``image``).
      gt_target: tracker sees the ground-truth target position ("RSPT with GT"; TS's teacher).
      gt_occlusion: with ``gt_target``, the true position only while the target is visible (at
        least one of its pixels in the hit-id image); hidden behind an obstacle it is not found,
        as a perfect detector would miss it (this project's reading of the paper's RSPT with GT,
        whose run has it; the paper does not say). Off: found whenever the target is inside the
        camera fan, even behind a wall (TS's teacher: the privileged one, see
        :mod:`rspt_jax.rl.distill`).
      adversarial: train the target by PPO (asymmetric dueling); False = scripted target. With
        ``env.target_mode="mixed"`` the adversary plays only some episodes and learns from those.
      num_envs: parallel environments (2048 default scale).
      rollout_steps: control steps per env per update (T).
      total_env_steps: stop after this many env steps (num_envs x T x updates).
      predictor_batch: windows per predictor update (random subset of the rollout's T x N).
      seed: PRNG seed.
      image_size: side S of the image methods' policy image (the camera's sides must be multiples of
        it; default 32: the 64 x 64 depth render in 2 x 2 blocks).
      image_frames: frames the end-to-end trackers (AD-VAT, TS's student, "e2e") stack for their
        LSTM (default 4 = 0.4 s; the other image methods see one frame).
      num_seeds: independent seeds trained side by side in one program (seeds seed,
        seed + 1, ...; see rspt_jax/runs/seeds.py); 1 = a plain single-seed run.
      teacher: the teacher of an imitating method (:class:`TeacherConfig`; set by
        ``train.py --teacher-from``, not a flag); its default (no teacher) for every other method.
      map_dropout: share of the tracker's rollout steps, drawn per env and step, at which its map
        input is the map of no information (``gridmap.unknown_map``: what it reads at an episode's
        start) for acting and for the PPO update of that step; the predictor still reads the real
        map. 0 (default, the paper's training) draws nothing. A remedy of this project's to try
        against a policy that leans on the map where it misleads (no paper row has it); needs a
        method that reads the map.
    """

    env: EnvConfig = EnvConfig(target_mode="policy")
    perception: perception.PerceptionConfig = perception.PerceptionConfig()
    predictor: PredictorConfig = PredictorConfig()
    tracker_ppo: ppo.PPOConfig = ppo.PPOConfig()
    target_ppo: ppo.PPOConfig = ppo.PPOConfig()
    tracker_net: TrackerNetConfig = TrackerNetConfig()
    target_net: TargetNetConfig = TargetNetConfig()
    conv: ConvConfig = ConvConfig()
    method: Annotated[str, tyro.conf.arg(help=methods.method_help())] = "rspt"
    gt_target: bool = False
    gt_occlusion: bool = False
    adversarial: bool = True
    num_envs: int = 2048
    rollout_steps: int = 32
    total_env_steps: int = 50_000_000
    predictor_batch: int = 4096
    seed: int = 0
    num_seeds: int = 1
    image_size: int = 32
    image_frames: int = 4
    teacher: tyro.conf.Suppress[TeacherConfig] = TeacherConfig()
    map_dropout: float = 0.0

    #: the ints that may be < 1 (rspt_jax.ranges; train.py checks them): the seed may be any int
    INT_MIN: ClassVar[dict[str, int | None]] = {"seed": None}
    #: the floats' allowed values (rspt_jax.ranges)
    RANGES: ClassVar[dict[str, Range]] = {"map_dropout": Range(0.0, 1.0, hi_open=True)}

    def __post_init__(self):
        # the tracker's inputs follow the method (a saved or passed tracker_net.use_map is overridden)
        image = self.image
        derived = {"use_map": self.use_map, "use_pred": self.use_pred, "use_vis": self.use_vis, "use_box": self.spec.box,
                   "image_kind": image.kind if image else "", "image_frames": image.frames if image else 1,
                   "conv": self.conv}
        if any(getattr(self.tracker_net, k) != v for k, v in derived.items()):
            object.__setattr__(self, "tracker_net", dataclasses.replace(self.tracker_net, **derived))
        # one conv config for every map CNN (the teacher's network included: it changes no parameter)
        for name in ("target_net", "predictor"):
            if getattr(self, name).conv != self.conv:
                object.__setattr__(self, name, dataclasses.replace(getattr(self, name), conv=self.conv))
        if self.teacher.net.conv != self.conv:
            object.__setattr__(self, "teacher", dataclasses.replace(
                self.teacher, net=dataclasses.replace(self.teacher.net, conv=self.conv)))

    @property
    def spec(self) -> methods.MethodSpec:
        """What the method reads (:mod:`rspt_jax.methods`); an unregistered name reads Vis_t only
        (:func:`validate` refuses it)."""
        return methods.METHODS.get(self.method) or methods.MethodSpec(self.method, self.method)

    @property
    def use_vis(self) -> bool:
        return self.spec.vis

    @property
    def image(self) -> sensing.ImageConfig | None:
        """The policy image of an image method (None for the others)."""
        spec = self.spec
        if not spec.image:
            return None
        return sensing.ImageConfig(kind=spec.image, size=self.image_size,
                                   frames=self.image_frames if spec.image_frames else 1)

    @property
    def use_map(self) -> bool:
        return self.spec.map

    @property
    def use_pred(self) -> bool:
        return self.spec.pred

    @property
    def noise_reaches(self) -> dict[str, bool]:
        """Which evaluation noise (depth, pose) reaches a trained tracker of this config."""
        return self.spec.noise_reaches(self.gt_target, PREDICTORS[self.predictor.kind].reads_map)

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout_steps

    @property
    def num_updates(self) -> int:
        return max(self.total_env_steps // self.steps_per_update, 1)


def default_config(camera: int | None = None) -> TrainConfig:
    """The default :class:`TrainConfig`; with ``camera``, its camera renders ``camera`` x ``camera``
    pixels (the camera's other fields as they are). The baselines' config of ``eval.py --camera``,
    ``scene_stats --camera`` and viz's rollout GIF."""
    cfg = TrainConfig()
    if camera is None:
        return cfg
    cam = dataclasses.replace(cfg.env.camera, height=camera, width=camera)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, camera=cam))


def learn_shards(cfg: TrainConfig, num_devices: int) -> int:
    """The ``shards`` of :func:`make_train_parts` for a run over ``num_devices`` devices: one
    block of envs per device when the env batch is sharded over them (one seed, N divisible by
    the count), else 1."""
    return num_devices if num_devices > 1 and cfg.num_seeds == 1 and cfg.num_envs % num_devices == 0 else 1


def validate(cfg: TrainConfig, num_devices: int = 1) -> None:
    """Raises ValueError with a message that says what to change (before any compile)."""
    methods.get(cfg.method)  # a registered method, else ValueError
    if cfg.adversarial and cfg.env.target_mode not in ADVERSARY_MODES:
        raise ValueError("adversarial training needs --env.target-mode policy (or mixed: the adversary in some "
                         "episodes, the navigating target in the others); pass --no-adversarial to train against "
                         "a scripted target")
    if not cfg.adversarial and cfg.env.target_mode in ADVERSARY_MODES:
        raise ValueError(f"without --adversarial the target must be scripted (--env.target-mode "
                         f"{cfg.env.target_mode} needs the adversary): set --env.target-mode navigate or random_walk")
    if cfg.num_envs < 1 or cfg.rollout_steps < 1:
        raise ValueError("--num-envs and --rollout-steps must be positive")
    cam = cfg.env.camera
    if cfg.spec.image and (cam.height % cfg.image_size or cam.width % cfg.image_size):
        raise ValueError(f"--image-size {cfg.image_size} must divide the camera's {cam.height} x {cam.width} "
                         "(--env.camera.height / --env.camera.width)")
    if cfg.num_seeds < 1:
        raise ValueError(f"--num-seeds must be >= 1, got {cfg.num_seeds}")
    want = cfg.spec.teacher
    if cfg.teacher.method and cfg.teacher.method != want:
        raise ValueError(f"--method {cfg.method} " + (f"imitates a --method {want} run, not a --method "
                         f"{cfg.teacher.method} one" if want else "is trained by RL: it takes no teacher (--teacher-from)"))
    if cfg.map_dropout and not cfg.use_map:
        raise ValueError(f"--map-dropout blanks the tracker's map, and --method {cfg.method} reads none: "
                         "drop --map-dropout, or train a method that reads the map (rspt, vist_rs)")
    if cfg.gt_occlusion and not cfg.gt_target:
        raise ValueError("--gt-occlusion applies to the ground-truth target: add --gt-target, or drop --gt-occlusion")
    if cfg.num_seeds > 1 and num_devices > 1:
        raise ValueError(f"--num-seeds {cfg.num_seeds} runs on one device, not sharded over {num_devices}: "
                         "make one device visible (e.g. CUDA_VISIBLE_DEVICES=0), or train one seed per run")
    if cfg.num_envs % num_devices:
        raise ValueError(f"--num-envs {cfg.num_envs} is not divisible by the {num_devices} devices: "
                         f"use a multiple of {num_devices}")
    blocks = learn_shards(cfg, num_devices)
    share = cfg.steps_per_update // blocks  # what each learning block shuffles (ppo.ppo_update's shards)
    what = (f"num_envs x rollout_steps = {share}" if blocks == 1 else
            f"the {blocks} devices' share of num_envs x rollout_steps, {share},")
    for name, p in (("tracker", cfg.tracker_ppo), ("target", cfg.target_ppo)):
        if share % p.num_minibatches:
            raise ValueError(f"{what} is not divisible by --{name}-ppo.num-minibatches {p.num_minibatches}")
    if PREDICTORS[cfg.predictor.kind].trainable and cfg.use_pred and cfg.predictor_batch % blocks:
        raise ValueError(f"--predictor-batch {cfg.predictor_batch} does not split over the {blocks} devices: "
                         f"use a multiple of {blocks}")
    if cfg.predictor_batch > cfg.steps_per_update:
        raise ValueError(f"--predictor-batch {cfg.predictor_batch} exceeds the {cfg.steps_per_update} "
                         "windows of one rollout: lower it")

