"""Network layers shared by the policies (rl/networks.py) and the predictor (predict/mdn.py).

:class:`ImageEncoder` (at the end) encodes the policy image of the image-based comparison
methods (Seg+VT+RL, the end-to-end baseline, Object / Target Mask).

:class:`MapEncoder` (the paper's E_map / E'_map) and :class:`SeqEncoder` (E_traj / E'_traj)
exist once: the predictor and the tracker use the same modules with their own parameters and
options (the paper: "identical architecture as E_map and E_traj, but independent parameters";
the predictor centres the occupancy channel and keeps flax's default initialisers, the policies
use orthogonal ones as PPO implementations do).

:class:`StridedConv` is the 3 x 3, stride-2, "SAME"-padded convolution of the map CNNs
(E_map and E'_map). Its parameters are those of ``flax.linen.Conv`` (``kernel`` (3, 3, C_in,
C_out) and ``bias`` (C_out,), the same initialisation), so a module that names it ``Conv_<i>``
keeps the parameter tree, and the checkpoints, of one built from ``nn.Conv``. The ways to
compute it (``impl``), the same function up to float rounding (tests/rl/test_layers.py):

- ``"lax"``: ``lax.conv_general_dilated`` (cuDNN on a GPU);
- ``"im2col"``: the nine taps as strided slices of the padded input, concatenated, and one
  matrix product with the reshaped kernel: a GEMM instead of a convolution library call.
  With 1-2 input channels the convolution libraries spend much of their time converting
  layouts; the GEMM does not (docs/gpu/encoder_bench.py measures both);
- ``"s2d"``: space-to-depth: the padded input folded into 2 x 2 blocks (contiguous reshapes, no
  strided slices), a 2 x 2 window of blocks (16 C inputs, 7 of the 16 taps weighted zero) and
  one matrix product; 16/9 the multiplies of im2col for contiguous memory access;
- ``"tapsum"``: nine strided slices, each times its (C, F) tap, summed: no patch matrix;
- ``"pallas"``: the space-to-depth formulation as Pallas kernels (forward, and a custom VJP
  whose backward is two more kernels) for the GPU's Triton backend, interpreted elsewhere
  (rspt_jax/pallas_conv.py).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rspt_jax.pallas_conv import conv3x3s2_pallas

CONV_IMPLS = ("lax", "im2col", "s2d", "tapsum", "pallas")
CONV_DTYPES = ("float32", "bfloat16")


def check_conv_impl(impl: str) -> None:
    """Raises ValueError (one line naming the choices) for an unknown ``impl``."""
    if impl not in CONV_IMPLS:
        raise ValueError(f"conv_impl must be one of {CONV_IMPLS}, got {impl!r}")


def check_conv_dtype(dtype: str) -> None:
    """Raises ValueError (one line naming the choices) for an unknown conv ``dtype``."""
    if dtype not in CONV_DTYPES:
        raise ValueError(f"conv_dtype must be one of {CONV_DTYPES}, got {dtype!r}")


@dataclasses.dataclass(frozen=True)
class ConvConfig:
    """How the map CNNs compute their convolutions: one value for the run
    (``TrainConfig.conv``, flags ``--conv.impl`` / ``--conv.dtype``), which the tracker's
    E'_map, the target's map CNN and the predictor's E_map all follow. The choice changes
    speed, not the function nor the parameters (tests/rl/test_layers.py): a checkpoint trained
    with one loads and evaluates with any other.

    Attributes:
      impl: "lax" (default, cuDNN on a GPU), "im2col", "s2d", "tapsum" or "pallas"
        (:data:`CONV_IMPLS`, the module docstring).
      dtype: the dtype the policies' map CNNs compute in, "float32" (default) or "bfloat16"
        (:data:`CONV_DTYPES`; parameters, and the features after the CNN, stay float32). The
        predictor's E_map always computes in float32 (its mixture is fitted by likelihood on
        these features; bfloat16 was only ever timed for the policies).
    """

    impl: str = "lax"
    dtype: str = "float32"

    def __post_init__(self):
        check_conv_impl(self.impl)
        check_conv_dtype(self.dtype)


def _same_pads(size: int) -> tuple[int, int]:
    """(low, high) padding of "SAME" for a 3-tap stride-2 window (XLA's / flax's split)."""
    out = (size + 1) // 2
    total = max((out - 1) * 2 + 3 - size, 0)
    return total // 2, total - total // 2


def conv3x3s2_im2col(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``x`` (B, H, W, C) convolved with ``kernel`` (3, 3, C, F), stride 2, "SAME", as one
    matmul over the nine taps -> (B, ceil(H/2), ceil(W/2), F)."""
    taps, _, _ = _taps(x)
    return jnp.concatenate(taps, -1) @ kernel.reshape(9 * x.shape[-1], kernel.shape[-1])


def _taps(x: jax.Array) -> tuple[list[jax.Array], int, int]:
    """The nine (B, ceil(H/2), ceil(W/2), C) strided views of the "SAME"-padded ``x``, row-major."""
    _, h, w, _ = x.shape
    oh, ow = (h + 1) // 2, (w + 1) // 2
    xp = jnp.pad(x, ((0, 0), _same_pads(h), _same_pads(w), (0, 0)))
    return [xp[:, dy:dy + 2 * oh - 1:2, dx:dx + 2 * ow - 1:2, :] for dy in range(3) for dx in range(3)], oh, ow


def conv3x3s2_tapsum(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """As :func:`conv3x3s2_im2col`, as the sum of nine per-tap matrix products."""
    taps, _, _ = _taps(x)
    return sum(t @ kernel[i // 3, i % 3] for i, t in enumerate(taps))


def conv3x3s2_s2d(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """As :func:`conv3x3s2_im2col`, by space-to-depth: output (i, j) reads padded rows
    2i..2i+2 and columns 2j..2j+2, i.e. the 2 x 2 blocks (i, j)..(i+1, j+1) of the padded input
    folded into (ceil(H/2)+1, ceil(W/2)+1) blocks of 4 C; the fourth row / column of that window
    gets zero weight."""
    b, h, w, c = x.shape
    oh, ow = (h + 1) // 2, (w + 1) // 2
    (ph, _), (pw, _) = _same_pads(h), _same_pads(w)
    # pad to 2 (oh + 1) x 2 (ow + 1): the "SAME" low pad, the rest after
    xp = jnp.pad(x, ((0, 0), (ph, 2 * oh + 2 - h - ph), (pw, 2 * ow + 2 - w - pw), (0, 0)))
    blocks = xp.reshape(b, oh + 1, 2, ow + 1, 2, c).transpose(0, 1, 3, 2, 4, 5).reshape(b, oh + 1, ow + 1, 4 * c)
    cols = jnp.concatenate([blocks[:, by:by + oh, bx:bx + ow] for by in (0, 1) for bx in (0, 1)], -1)
    # block kernel (by, bx, sy, sx, c, f): tap (dy, dx) = (2 by + sy, 2 bx + sx), zero where 3
    kp = jnp.pad(kernel, ((0, 1), (0, 1), (0, 0), (0, 0)))
    kb = kp.reshape(2, 2, 2, 2, c, -1).transpose(0, 2, 1, 3, 4, 5)
    return cols @ kb.reshape(16 * c, kernel.shape[-1])


_CONV_FNS = {"im2col": conv3x3s2_im2col, "s2d": conv3x3s2_s2d, "tapsum": conv3x3s2_tapsum,
             "pallas": conv3x3s2_pallas}


class StridedConv(nn.Module):
    """3 x 3 stride-2 "SAME" convolution + bias, parameters as ``nn.Conv``'s (module docstring).

    Attributes:
      features: output channels.
      kernel_init: initialiser of the (3, 3, C_in, features) kernel (``nn.Conv``'s default
        when None).
      impl: "lax", "im2col", "s2d", "tapsum" or "pallas" (:data:`CONV_IMPLS`, module docstring).
      dtype: dtype of the computation (the parameters stay float32).
    """

    features: int
    kernel_init: Callable[..., Any] | None = None
    impl: str = "lax"
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        check_conv_impl(self.impl)
        init = self.kernel_init or nn.linear.default_kernel_init
        kernel = self.param("kernel", init, (3, 3, x.shape[-1], self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        x, kernel = x.astype(self.dtype), kernel.astype(self.dtype)
        if self.impl in _CONV_FNS:
            y = _CONV_FNS[self.impl](x, kernel)
        else:
            y = jax.lax.conv_general_dilated(x, kernel, (2, 2), "SAME",
                                             dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return y + bias.astype(self.dtype)


def orthogonal(scale: float) -> nn.initializers.Initializer:
    """Orthogonal initialiser with gain ``scale`` (the policies' layers)."""
    return nn.initializers.orthogonal(scale)


def _flatten_lead(x: jax.Array, n_trailing: int) -> tuple[jax.Array, tuple[int, ...]]:
    """``x`` with its leading dims (all but the last ``n_trailing``) merged into one, and them."""
    lead = x.shape[:x.ndim - n_trailing]
    return x.reshape((-1,) + x.shape[x.ndim - n_trailing:]), lead


class MapEncoder(nn.Module):
    """E_map: CNN over grid maps ``(..., S, S, C) -> (..., features)``: 3 x 3 stride-2
    convolutions + ReLU, then dense + ReLU.

    Attributes:
      conv_features: output channels of the convolutions (40 -> 20 -> 10 -> 5 cells for three).
      features: size of the output feature vector.
      conv: how the convolutions are computed and in which dtype (:class:`ConvConfig`;
        parameters stay float32, the features come out float32).
      centre_occupancy: feed channel 0 (occupancy probability) as ``2 p - 1``, so that
        unknown (0.5) is 0 (the predictor's E_map).
      orthogonal_init: orthogonal kernels with gain sqrt(2) (the policies' E'_map) instead of
        flax's defaults.
    """

    conv_features: Sequence[int] = (16, 32, 32)
    features: int = 128
    conv: ConvConfig = ConvConfig()
    centre_occupancy: bool = False
    orthogonal_init: bool = False

    @nn.compact
    def __call__(self, grid_map: jax.Array) -> jax.Array:
        x, lead = _flatten_lead(grid_map.astype(jnp.float32), 3)
        if self.centre_occupancy:
            x = jnp.concatenate([2.0 * x[..., :1] - 1.0, x[..., 1:]], axis=-1)
        dtype = jnp.dtype(self.conv.dtype)
        conv_init = orthogonal(math.sqrt(2.0)) if self.orthogonal_init else None
        x = x.astype(dtype)
        for i, f in enumerate(self.conv_features):
            x = nn.relu(StridedConv(f, conv_init, self.conv.impl, dtype, name=f"Conv_{i}")(x))
        x = x.reshape(x.shape[0], -1).astype(jnp.float32)
        dense = nn.Dense(self.features, kernel_init=orthogonal(math.sqrt(2.0))) if self.orthogonal_init \
            else nn.Dense(self.features)
        return nn.relu(dense(x)).reshape(lead + (self.features,))


class SeqEncoder(nn.Module):
    """E_traj: LSTM over a sequence ``(..., L, D)`` with an optional validity mask ``(..., L)``
    -> the last hidden state ``(..., features)``.

    With a mask, step l is fed ``[seq_l * m_l, m_l]``: invalid rows (which may hold garbage)
    cannot influence the output, yet the LSTM still sees *when* the target was missing.
    Unrolled: a short fixed-length sequence is straight-line code, no device loop per step.

    Attributes:
      features: LSTM size.
    """

    features: int = 64

    @nn.compact
    def __call__(self, seq: jax.Array, mask: jax.Array | None = None) -> jax.Array:
        x, lead = _flatten_lead(seq.astype(jnp.float32), 2)
        if mask is not None:
            m = mask.reshape(x.shape[:2] + (1,)).astype(jnp.float32)
            x = jnp.concatenate([jnp.where(m > 0, x, 0.0), m], axis=-1)
        out = nn.RNN(nn.OptimizedLSTMCell(self.features), unroll=x.shape[1])(x)
        return out[:, -1].reshape(lead + (self.features,))


class ImageEncoder(nn.Module):
    """The policy image's encoder ``(..., S, S, C) -> (..., features)``: per frame, the policies'
    map CNN (:class:`MapEncoder` with orthogonal init: 3 x 3 stride-2 convolutions + ReLU, dense +
    ReLU); with ``frames`` = k > 1 the channels are k frames of C / k channels (oldest first),
    each encoded by the same CNN, and an LSTM (:class:`SeqEncoder`) over the k frame features
    gives its last hidden state.

    The end-to-end baseline's CNN-LSTM: a short fixed window of frames (kept by the sensing state)
    instead of a hidden state carried across steps, so the PPO loop stays feed-forward.

    Attributes:
      conv_features: output channels of the convolutions (32 -> 16 -> 8 -> 4 pixels for three).
      features: size of each frame's feature vector (and the output with ``frames`` = 1).
      frames: k, frames stacked along the channels.
      rnn_features: LSTM size (the output size with ``frames`` > 1).
    """

    conv_features: Sequence[int] = (16, 32, 32)
    features: int = 128
    frames: int = 1
    rnn_features: int = 128

    @nn.compact
    def __call__(self, image: jax.Array) -> jax.Array:
        x, lead = _flatten_lead(image.astype(jnp.float32), 3)
        b, h, w, c = x.shape
        k = self.frames
        if c % k:
            raise ValueError(f"ImageEncoder: {c} channels are not {k} frames of equal size")
        frames = x.reshape(b, h, w, k, c // k).transpose(0, 3, 1, 2, 4)  # (b, k, h, w, c / k)
        # each frame by the policies' map CNN (MapEncoder), the frames' features by E_traj's LSTM
        x = MapEncoder(self.conv_features, self.features, orthogonal_init=True, name="cnn")(frames)
        if k == 1:
            return x[:, 0].reshape(lead + (self.features,))
        return SeqEncoder(self.rnn_features, name="rnn")(x).reshape(lead + (self.rnn_features,))
