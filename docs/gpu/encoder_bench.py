"""Micro-benchmark of the policies' map CNN (rspt_jax.layers.MapEncoder, as the policies build it): the forward at
the rollout's batch (one per env step) and forward + backward at a PPO minibatch, for each way
of computing it, on random 40 x 40 maps. Prints ms per call (median of --repeats) and the
relative error of each variant's output and gradient against float32 ``lax.conv``.

    python docs/gpu/encoder_bench.py --acting-batch 8192 --learning-batch 65536 --json out.json

Variants: ``conv_f32`` (``ConvConfig(impl="lax")``, the default), ``conv_bf16`` (``ConvConfig(dtype="bfloat16")``),
``im2col_f32`` / ``im2col_bf16`` (``ConvConfig(impl="im2col")``: the stride-2 3 x 3 convolutions as nine
shifted slices + one matmul per layer, GEMMs instead of cuDNN convolutions), ``im2col_l0`` (im2col
for the first layer only, whose 1-2 input channels suit cuDNN worst), ``s2d_f32`` (space-to-depth:
each layer as four contiguous block views of the 2 x 2-blocked input + one matmul with the
kernel scattered onto a 2 x 2 block kernel) and ``tapsum_f32`` (nine slice-matmuls summed, no
concatenated patches); these three are written here (rspt_jax/layers.py has its own s2d and
tapsum). ``pallas_f32`` / ``pallas_bf16`` (``ConvConfig(impl="pallas")``, rspt_jax/pallas_conv.py: each
convolution and its backward as Pallas Triton kernels; interpreted off a GPU) run last, and a
variant that fails (e.g. Triton does not compile it) gives a row with its ``error`` instead of
ending the run. ``--profile DIR`` writes a kernel summary (rspt_jax.bench.profile) of each
variant's fwd+bwd. ``--acting-batch 4 --learning-batch 4 --repeats 1 --only pallas_f32`` is a
quick check on a CPU.
"""

import argparse
import json
import statistics
import time
from functools import partial

import jax
import jax.numpy as jnp

from rspt_jax.layers import ConvConfig
from rspt_jax.layers import MapEncoder as _MapEncoder

MapEncoder = partial(_MapEncoder, orthogonal_init=True)  # the policies' E'_map


def _layers(params, x, conv, features=(16, 32, 32)):
    """MapEncoder's function with its parameters, conv ``i`` computed by ``conv(i, x, kernel)``."""
    p = params["params"]
    for i, _ in enumerate(features):
        k, b = p[f"Conv_{i}"]["kernel"], p[f"Conv_{i}"]["bias"]
        x = jax.nn.relu(conv(i, x, k) + b)
    x = x.reshape(x.shape[0], -1)
    d = p["Dense_0"]
    return jax.nn.relu(x @ d["kernel"] + d["bias"])


def _lax_conv(x, k):
    return jax.lax.conv_general_dilated(x, k, (2, 2), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))


def s2d_conv(x, k):
    """3 x 3 stride-2 "SAME" conv of an even-sized ``x`` (B, H, W, C) by space-to-depth: pad the
    bottom / right by 2 (SAME pads (0, 1) for even sizes, + 1 to keep the size even), fold 2 x 2
    blocks into channels, then a 2 x 2 valid window of blocks = one matmul over 16 C channels."""
    n, h, w, c = x.shape
    assert h % 2 == 0 and w % 2 == 0, "s2d_conv needs even sizes"
    oh, ow = h // 2, w // 2
    xp = jnp.pad(x, ((0, 0), (0, 2), (0, 2), (0, 0)))
    blocks = xp.reshape(n, oh + 1, 2, ow + 1, 2, c).transpose(0, 1, 3, 2, 4, 5)  # (n, by, bx, sy, sx, c)
    blocks = blocks.reshape(n, oh + 1, ow + 1, 4 * c)
    cols = jnp.concatenate([blocks[:, by:by + oh, bx:bx + ow] for by in (0, 1) for bx in (0, 1)], -1)
    kb = jnp.zeros((2, 2, 2, 2, c, k.shape[-1]), k.dtype)  # (by, bx, sy, sx, c, f)
    for dy in range(3):
        for dx in range(3):
            kb = kb.at[dy // 2, dx // 2, dy % 2, dx % 2].set(k[dy, dx])
    return cols @ kb.reshape(16 * c, k.shape[-1])


def tapsum_conv(x, k):
    """The same conv as nine strided slices, each times its (C, F) tap, summed."""
    from rspt_jax.layers import _same_pads

    _, h, w, _ = x.shape
    oh, ow = (h + 1) // 2, (w + 1) // 2
    xp = jnp.pad(x, ((0, 0), _same_pads(h), _same_pads(w), (0, 0)))
    return sum(xp[:, dy:dy + 2 * oh - 1:2, dx:dx + 2 * ow - 1:2, :] @ k[dy, dx] for dy in range(3) for dx in range(3))


def im2col_l0_apply(params, x):
    from rspt_jax.layers import conv3x3s2_im2col

    return _layers(params, x, lambda i, x, k: conv3x3s2_im2col(x, k) if i == 0 else _lax_conv(x, k))


def s2d_apply(params, x):
    return _layers(params, x, lambda i, x, k: s2d_conv(x, k) if x.shape[1] % 2 == 0 else _lax_conv(x, k))


def tapsum_apply(params, x):
    return _layers(params, x, lambda i, x, k: tapsum_conv(x, k))


def timed(fn, args, repeats):
    out = fn(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return out, 1e3 * statistics.median(times)


def rel_err(a, b):
    num = sum(float(jnp.sum((x - y).astype(jnp.float32) ** 2)) for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    den = sum(float(jnp.sum(y.astype(jnp.float32) ** 2)) for y in jax.tree_util.tree_leaves(b))
    return (num / max(den, 1e-30)) ** 0.5


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--acting-batch", type=int, default=8192)
    ap.add_argument("--learning-batch", type=int, default=65536)
    ap.add_argument("--channels", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--json", default="")
    ap.add_argument("--only", nargs="*", default=[], help="variants to run beside conv_f32 (default: all)")
    ap.add_argument("--profile", default="", help="folder for a kernel summary of each variant's fwd+bwd")
    a = ap.parse_args()
    rows = []
    key = jax.random.PRNGKey(0)
    for c in a.channels:
        ref = MapEncoder()
        params = ref.init(key, jnp.zeros((1, 40, 40, c)))
        variants = {"conv_f32": ref.apply, "conv_bf16": MapEncoder(conv=ConvConfig(dtype="bfloat16")).apply,
                    "im2col_f32": MapEncoder(conv=ConvConfig("im2col")).apply,
                    "im2col_bf16": MapEncoder(conv=ConvConfig("im2col", "bfloat16")).apply,
                    "im2col_l0": im2col_l0_apply, "s2d_f32": s2d_apply, "tapsum_f32": tapsum_apply,
                    "pallas_f32": MapEncoder(conv=ConvConfig("pallas")).apply,
                    "pallas_bf16": MapEncoder(conv=ConvConfig("pallas", "bfloat16")).apply}
        if a.only:
            variants = {k: v for k, v in variants.items() if k == "conv_f32" or k in a.only}
        for mode, batch in (("forward", a.acting_batch), ("fwd+bwd", a.learning_batch)):
            x = jax.random.uniform(jax.random.fold_in(key, batch), (batch, 40, 40, c))
            outs = {}
            for name, apply in variants.items():
                if mode == "forward":
                    fn = jax.jit(apply)
                else:
                    fn = jax.jit(jax.grad(lambda p, x, apply=apply: jnp.sum(apply(p, x) ** 2)))
                try:
                    outs[name], ms = timed(fn, (params, x), a.repeats)
                except Exception as e:  # noqa: BLE001 -- a variant that does not compile here: say so, go on
                    row = {"variant": name, "channels": c, "mode": mode, "batch": batch,
                           "error": f"{type(e).__name__}: {e}"[:2000], "device": jax.devices()[0].device_kind}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    if a.json:
                        with open(a.json, "w") as f:
                            json.dump(rows, f, indent=1)
                    continue
                if a.profile and mode == "fwd+bwd":
                    from rspt_jax.bench import profile

                    hlo = fn.lower(params, x).compile().as_text()
                    summ = profile.profile_call(lambda fn=fn, p=params, x=x: fn(p, x), hlo, a.profile, f"{name}_c{c}", top=10)
                    print(profile.markdown(summ, f"{name}_c{c}"), flush=True)
                row = {"variant": name, "channels": c, "mode": mode, "batch": batch, "ms": round(ms, 3),
                       "rel_err_vs_conv_f32": None if name == "conv_f32" else rel_err(outs[name], outs["conv_f32"]),
                       "device": jax.devices()[0].device_kind}
                rows.append(row)
                print(json.dumps(row), flush=True)
                if a.json:
                    with open(a.json, "w") as f:
                        json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
