"""Actor-critic networks of the tracker (RSPT motion controller) and the adversarial target.

Tracker (paper §Motion Controller): ``Phi_t = [Vis_t, E'_map(M_t^0), E'_traj(tau_hat_t)]``
is fed to an MLP with a categorical policy head over the 7 actions of
:mod:`rspt_jax.sim.actions` and a value head. ``E'_map`` is a small CNN over the
tracker-centric grid map and ``E'_traj`` an LSTM over the F predicted future steps of the
GMM trajectory prediction; both have their own parameters (the paper: "identical
architecture as E_map and E_traj, but independent parameters"). The switches of
:class:`TrackerNetConfig` give the paper's ablations:

=================  =========  =========  =======  ===============================
name               use_map    use_pred   use_vis  image_kind (TrackerObs.image)
=================  =========  =========  =======  ===============================
VisT               False      False      True     --
VisT+RS            True       False      True     --
VisT+PT            False      True       True     --
RSPT               True       True       True     --
Seg+VT+RL          False      False      True     seg
end-to-end (e2e)   False      False      False    depth_target (last k frames)
Object Mask        False      False      False    object_mask
Target Mask        False      False      False    target_mask
=================  =========  =========  =======  ===============================

A switched-off input is never read, so it may be ``None`` in the observation. The policy image
is decoded (:func:`decode_image`) and read by one :class:`rspt_jax.layers.ImageEncoder`: a CNN,
and for the end-to-end baseline (``image_frames`` = k > 1) an LSTM over the k frames' CNN
features. That LSTM is the one simplification of a recurrent policy: its memory is the last k
frames kept by the sensing state (``PerceptionState.frames``), not a hidden state carried across
steps and through the PPO minibatches, so the PPO loop stays feed-forward.

Target (AD-VAT+ asymmetric dueling): sees ground truth, namely both relative poses and a
ground-truth local map.

Every module accepts any number of leading batch dimensions (including none) and is
jittable and vmappable. ``apply`` returns ``(logits (..., 7), value (...))``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from tyro.conf import Suppress

from rspt_jax.layers import (
    ConvConfig,
    ImageEncoder,
    MapEncoder,
    SeqEncoder,
    orthogonal,
)
from rspt_jax.sensing.observation import (  # defined there (MJX-free), re-exported here
    KIND_CHANNELS,
    SEG_CLASSES,
    TARGET_LABEL,
    TargetObs,
    TrackerObs,
)
from rspt_jax.sim.actions import NUM_ACTIONS
from rspt_jax.sim.appearance import CLASSES


def flatten_prediction(logits: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
    """Flatten a GMM trajectory prediction into the ``TrackerObs.pred`` layout.

    Args:
      logits: (..., F, K) unnormalised mixture log-weights.
      mean: (..., F, K, 2) component means (m, tracker frame).
      std: (..., F, K, 2) component standard deviations (m).

    Returns:
      (..., F, 5K) float32: ``[softmax(logits) (K), mean (2K), std (2K)]`` per step.
    """
    lead = mean.shape[:-2]
    weights = jax.nn.softmax(logits, axis=-1)
    return jnp.concatenate(
        [weights, mean.reshape(*lead, -1), std.reshape(*lead, -1)], axis=-1
    ).astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class TrackerNetConfig:
    """Architecture of :class:`TrackerNet`. ``use_map``, ``use_pred``, ``use_vis``, ``image_kind``,
    ``image_frames`` and ``num_actions`` are not flags of train.py: a TrainConfig derives all but the
    last from its ``method``, the action table fixes the last.

    Attributes:
      use_map: feed ``E'_map(local_map)`` to the MLP (default True: RSPT; False for VisT and
        VisT+PT, paper Table ablations; set from ``TrainConfig.method``).
      use_pred: feed ``E'_traj(pred)`` to the MLP (default True: RSPT; False for VisT and
        VisT+RS; set from ``TrainConfig.method``).
      conv_features: channels of the 3x3 stride-2 conv layers of the map CNN (default
        (16, 32, 32): small CNN, our choice; the paper does not give sizes).
      map_features: width of the dense layer after the CNN (default 128, our choice).
      rnn_features: LSTM hidden size of the prediction encoder (default 64, our choice).
      mlp_features: hidden widths of the shared MLP torso (default (256, 256), our choice).
      c_inv_scale: ``C_inv`` is divided by this inside the net (default 50 steps = the lost
        termination patience, docs/design.md, so the input lies in [0, 1] before termination).
      num_actions: size of the categorical policy (default NUM_ACTIONS = 7, paper).
      conv: how the map CNN computes its convolutions (``layers.ConvConfig``: impl and
        dtype; set from ``TrainConfig.conv``, not a flag of its own).
      use_vis: feed Vis_t to the MLP (default True; False for the image-only methods; set from
        ``TrainConfig.method``).
      use_box: feed the video tracker's image-space box (``TrackerObs.box``; VT+RL; set from the
        method).
      image_kind: the policy image read (``TrackerObs.image``; a kind of ``sensing.IMAGE_KINDS``),
        "" = none (default; set from ``TrainConfig.method``).
      image_frames: frames stacked in the image (> 1: an LSTM over them; set from the method).
      image_conv_features: channels of the image CNN's 3x3 stride-2 convolutions (default
        (16, 32, 32): 32 -> 16 -> 8 -> 4 pixels; our choice).
      image_features: width of the dense layer after the image CNN (default 128, our choice).
      image_rnn_features: LSTM size over the frames' features (default 128, our choice).
    """

    use_map: Suppress[bool] = True
    use_pred: Suppress[bool] = True
    conv_features: Sequence[int] = (16, 32, 32)
    map_features: int = 128
    rnn_features: int = 64
    mlp_features: Sequence[int] = (256, 256)
    c_inv_scale: float = 50.0
    num_actions: Suppress[int] = NUM_ACTIONS
    conv: Suppress[ConvConfig] = ConvConfig()
    use_vis: Suppress[bool] = True
    use_box: Suppress[bool] = False
    image_kind: Suppress[str] = ""
    image_frames: Suppress[int] = 1
    image_conv_features: Sequence[int] = (16, 32, 32)
    image_features: int = 128
    image_rnn_features: int = 128


@dataclasses.dataclass(frozen=True)
class TargetNetConfig:
    """Architecture of :class:`TargetNet` (``num_actions`` is fixed by the action table: no flag).

    Attributes:
      use_map: feed the CNN features of the ground-truth local map (default True, docs/design.md:
        target sees "ground-truth relative poses (+ local GT map)").
      conv_features: conv channels of the map CNN (default (16, 32, 32), as the tracker).
      map_features: dense width after the CNN (default 128, as the tracker).
      mlp_features: hidden widths of the MLP torso (default (256, 256), as the tracker).
      dist_scale: distances/positions of ``rel_pose`` are divided by this (default 2.5 m =
        the expected tracking distance rho*, docs/design.md).
      num_actions: size of the categorical policy (default NUM_ACTIONS = 7).
      conv: how the map CNN computes its convolutions (as the tracker's: ``TrainConfig.conv``).
    """

    use_map: bool = True
    conv_features: Sequence[int] = (16, 32, 32)
    map_features: int = 128
    mlp_features: Sequence[int] = (256, 256)
    dist_scale: float = 2.5
    num_actions: Suppress[int] = NUM_ACTIONS
    conv: Suppress[ConvConfig] = ConvConfig()


class _ActorCriticHead(nn.Module):
    """MLP torso + policy logits (orthogonal 0.01 init) + scalar value (init 1.0)."""

    mlp_features: Sequence[int]
    num_actions: int

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        for f in self.mlp_features:
            x = nn.relu(nn.Dense(f, kernel_init=orthogonal(math.sqrt(2.0)))(x))
        logits = nn.Dense(self.num_actions, kernel_init=orthogonal(0.01), name="policy")(x)
        value = nn.Dense(1, kernel_init=orthogonal(1.0), name="value")(x)[..., 0]
        return logits, value


#: classes of the "seg" image (none, floor, wall, obstacle, target)
NUM_SEG_CLASSES = len(SEG_CLASSES)


def decode_image(image: jax.Array, kind: str) -> jax.Array:
    """The stored uint8 policy image (..., S, S, C) as the float32 channels the encoder reads, per
    frame: ``"seg"``: one-hot of the 5 classes and depth / 255; ``"object_mask"``: depth / 255 and
    one-hot of the semantic classes (``appearance.CLASSES``, the target's code as the "target"
    class); ``"target_mask"`` / ``"depth_target"``: [depth / 255, target mask]; ``"rgbd"``: colour
    and depth / 255 (depth / 255 is the z-depth over the 10 m range)."""
    x = image.astype(jnp.float32)
    if kind not in KIND_CHANNELS:
        raise ValueError(f"unknown policy image kind {kind!r}")
    per = KIND_CHANNELS[kind]
    frames = x.reshape(x.shape[:-1] + (x.shape[-1] // per, per))
    if kind == "seg":
        onehot = jax.nn.one_hot(frames[..., 0].astype(jnp.int32), NUM_SEG_CLASSES, dtype=jnp.float32)
        out = jnp.concatenate([onehot, frames[..., 1:] / 255.0], -1)
    elif kind == "object_mask":
        code = frames[..., 1].astype(jnp.int32)
        code = jnp.where(code == TARGET_LABEL, CLASSES.index("target"), jnp.minimum(code, len(CLASSES) - 1))
        out = jnp.concatenate([frames[..., :1] / 255.0, jax.nn.one_hot(code, len(CLASSES), dtype=jnp.float32)], -1)
    elif kind == "rgbd":
        out = frames / 255.0
    else:  # target_mask, depth_target
        out = jnp.concatenate([frames[..., :1] / 255.0, frames[..., 1:]], -1)
    return out.reshape(x.shape[:-1] + (-1,))


def _flat(x: jax.Array, n_trailing: int) -> jax.Array:
    """Merge all leading dims of ``x`` (all but the last ``n_trailing``) into one."""
    return x.reshape((-1,) + x.shape[x.ndim - n_trailing:])


class TrackerNet(nn.Module):
    """RSPT motion controller ``TrackerObs -> (logits (..., A), value (...))``."""

    config: TrackerNetConfig = TrackerNetConfig()

    @nn.compact
    def __call__(self, obs: TrackerObs) -> tuple[jax.Array, jax.Array]:
        cfg = self.config
        lead = obs.vis.shape[:-1]
        feats = []
        if cfg.use_vis:
            vis = _flat(obs.vis, 1).astype(jnp.float32)
            feats.append(jnp.concatenate([vis[:, :4], vis[:, 4:5] / cfg.c_inv_scale], axis=-1))
        if cfg.use_box:
            feats.append(_flat(obs.box, 1).astype(jnp.float32))
        if cfg.image_kind:
            img = decode_image(_flat(obs.image, 3), cfg.image_kind)
            feats.append(ImageEncoder(cfg.image_conv_features, cfg.image_features, cfg.image_frames,
                                      cfg.image_rnn_features, name="image_enc")(img))
        if cfg.use_map:
            m = _flat(obs.local_map, 3).astype(jnp.float32)
            feats.append(MapEncoder(cfg.conv_features, cfg.map_features, cfg.conv,
                                    orthogonal_init=True, name="map_enc")(m))
        if cfg.use_pred:
            p = _flat(obs.pred, 2).astype(jnp.float32)
            feats.append(SeqEncoder(cfg.rnn_features, name="traj_enc")(p))
        logits, value = _ActorCriticHead(cfg.mlp_features, cfg.num_actions, name="head")(
            jnp.concatenate(feats, axis=-1))
        return logits.reshape(*lead, cfg.num_actions), value.reshape(lead)


class TargetNet(nn.Module):
    """Adversarial target policy ``TargetObs -> (logits (..., A), value (...))``."""

    config: TargetNetConfig = TargetNetConfig()

    @nn.compact
    def __call__(self, obs: TargetObs) -> tuple[jax.Array, jax.Array]:
        cfg = self.config
        lead = obs.rel_pose.shape[:-1]
        pose = _flat(obs.rel_pose, 1).astype(jnp.float32)
        is_length = jnp.array([True, True, False, False, True] * 2)
        feats = [jnp.where(is_length, pose / cfg.dist_scale, pose)]
        if cfg.use_map:
            m = _flat(obs.local_map, 3).astype(jnp.float32)
            feats.append(MapEncoder(cfg.conv_features, cfg.map_features, cfg.conv,
                                    orthogonal_init=True, name="map_enc")(m))
        logits, value = _ActorCriticHead(cfg.mlp_features, cfg.num_actions, name="head")(
            jnp.concatenate(feats, axis=-1))
        return logits.reshape(*lead, cfg.num_actions), value.reshape(lead)


def param_count(params) -> int:
    """Total number of scalars in a parameter pytree."""
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))
