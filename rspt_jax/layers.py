"""Network layers shared by the policies (control/networks.py) and the predictor (predict/mdn.py).

:class:`StridedConv` is the 3 x 3, stride-2, "SAME"-padded convolution of the map CNNs
(E_map and E'_map). Its parameters are those of ``flax.linen.Conv`` (``kernel`` (3, 3, C_in,
C_out) and ``bias`` (C_out,), the same initialisation), so a module that names it ``Conv_<i>``
keeps the parameter tree, and the checkpoints, of one built from ``nn.Conv``. Two ways to
compute it (``impl``), the same function up to float rounding (tests/control/test_networks.py):

- ``"lax"``: ``lax.conv_general_dilated`` (cuDNN on a GPU);
- ``"im2col"``: the nine taps as strided slices of the padded input, concatenated, and one
  matrix product with the reshaped kernel: a GEMM instead of a convolution library call.
  With 1-2 input channels the convolution libraries spend much of their time converting
  layouts; the GEMM does not (docs/gpu/encoder_bench.py measures both).
"""

from __future__ import annotations

from typing import Any, Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

CONV_IMPLS = ("lax", "im2col")


def check_conv_impl(impl: str) -> None:
    """Raises ValueError (one line naming the choices) for an unknown ``impl``."""
    if impl not in CONV_IMPLS:
        raise ValueError(f"conv_impl must be one of {CONV_IMPLS}, got {impl!r}")


def _same_pads(size: int) -> tuple[int, int]:
    """(low, high) padding of "SAME" for a 3-tap stride-2 window (XLA's / flax's split)."""
    out = (size + 1) // 2
    total = max((out - 1) * 2 + 3 - size, 0)
    return total // 2, total - total // 2


def conv3x3s2_im2col(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """``x`` (B, H, W, C) convolved with ``kernel`` (3, 3, C, F), stride 2, "SAME", as one
    matmul over the nine taps -> (B, ceil(H/2), ceil(W/2), F)."""
    _, h, w, c = x.shape
    oh, ow = (h + 1) // 2, (w + 1) // 2
    xp = jnp.pad(x, ((0, 0), _same_pads(h), _same_pads(w), (0, 0)))
    taps = [xp[:, dy:dy + 2 * oh - 1:2, dx:dx + 2 * ow - 1:2, :] for dy in range(3) for dx in range(3)]
    return jnp.concatenate(taps, -1) @ kernel.reshape(9 * c, kernel.shape[-1])


class StridedConv(nn.Module):
    """3 x 3 stride-2 "SAME" convolution + bias, parameters as ``nn.Conv``'s (module docstring).

    Attributes:
      features: output channels.
      kernel_init: initialiser of the (3, 3, C_in, features) kernel (``nn.Conv``'s default
        when None).
      impl: "lax" or "im2col" (:data:`CONV_IMPLS`).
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
        if self.impl == "im2col":
            y = conv3x3s2_im2col(x, kernel)
        else:
            y = jax.lax.conv_general_dilated(x, kernel, (2, 2), "SAME",
                                             dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return y + bias.astype(self.dtype)
