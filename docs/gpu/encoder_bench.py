"""Micro-benchmark of the policies' map CNN (rspt_jax.control.networks.MapEncoder): the forward at
the rollout's batch (one per env step) and forward + backward at a PPO minibatch, for each way
of computing it, on random 40 x 40 maps. Prints ms per call (median of --repeats) and the
relative error of each variant's output and gradient against float32 ``lax.conv``.

    python docs/gpu/encoder_bench.py --acting-batch 8192 --learning-batch 65536 --json out.json

Variants: ``conv_f32`` (flax ``nn.Conv``, the default), ``conv_bf16`` (``conv_dtype="bfloat16"``),
and ``im2col_f32`` (the same stride-2 3 x 3 convolutions as shifted slices + one matmul per
layer, so that a GPU runs them as GEMMs instead of cuDNN convolutions).
"""

import argparse
import json
import statistics
import time

import flax.linen as nn
import jax
import jax.numpy as jnp

from rspt_jax.control.networks import MapEncoder


def im2col_apply(params, x, features=(16, 32, 32)):
    """MapEncoder's function with its parameters, each conv as slices + a matmul."""
    p = params["params"]
    for i, _ in enumerate(features):
        k, b = p[f"Conv_{i}"]["kernel"], p[f"Conv_{i}"]["bias"]  # (3, 3, Cin, Cout)
        n, h, w, c = x.shape
        oh, ow = (h + 1) // 2, (w + 1) // 2
        pad_h, pad_w = max((oh - 1) * 2 + 3 - h, 0), max((ow - 1) * 2 + 3 - w, 0)
        xp = jnp.pad(x, ((0, 0), (pad_h // 2, pad_h - pad_h // 2), (pad_w // 2, pad_w - pad_w // 2), (0, 0)))
        cols = [xp[:, dy:dy + 2 * oh:2, dx:dx + 2 * ow:2, :] for dy in range(3) for dx in range(3)]
        x = jax.nn.relu(jnp.concatenate(cols, -1) @ k.reshape(9 * c, -1) + b)
    x = x.reshape(x.shape[0], -1)
    d = p["Dense_0"]
    return jax.nn.relu(x @ d["kernel"] + d["bias"])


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
    a = ap.parse_args()
    rows = []
    key = jax.random.PRNGKey(0)
    for c in a.channels:
        ref = MapEncoder()
        params = ref.init(key, jnp.zeros((1, 40, 40, c)))
        variants = {"conv_f32": ref.apply, "conv_bf16": MapEncoder(conv_dtype="bfloat16").apply,
                    "im2col_f32": im2col_apply}
        for mode, batch in (("forward", a.acting_batch), ("fwd+bwd", a.learning_batch)):
            x = jax.random.uniform(jax.random.fold_in(key, batch), (batch, 40, 40, c))
            outs = {}
            for name, apply in variants.items():
                if mode == "forward":
                    fn = jax.jit(apply)
                else:
                    fn = jax.jit(jax.grad(lambda p, x, apply=apply: jnp.sum(apply(p, x) ** 2)))
                outs[name], ms = timed(fn, (params, x), a.repeats)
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
