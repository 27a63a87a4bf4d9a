"""The map CNNs' stride-2 convolution (rspt_jax/layers.py): both implementations against a
float64 NumPy convolution, and the parameters of ``flax.linen.Conv``."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.layers import StridedConv
from rspt_jax.predict.mdn import MDNRNN, PredictorConfig
from rspt_jax.rl.networks import TrackerNet, TrackerNetConfig, TrackerObs


def _conv_reference(x, kernel, bias):
    """3 x 3, stride 2, "SAME" (TensorFlow's rule: the odd pixel of padding goes after) in
    float64 loops."""
    b, h, w, c = x.shape
    oh, ow = -(-h // 2), -(-w // 2)
    ph, pw = max((oh - 1) * 2 + 3 - h, 0), max((ow - 1) * 2 + 3 - w, 0)
    xp = np.zeros((b, h + ph, w + pw, c))
    xp[:, ph // 2:ph // 2 + h, pw // 2:pw // 2 + w] = x
    out = np.zeros((b, oh, ow, kernel.shape[-1]))
    for i in range(oh):
        for j in range(ow):
            patch = xp[:, 2 * i:2 * i + 3, 2 * j:2 * j + 3, :]
            out[:, i, j] = np.einsum("bhwc,hwcf->bf", patch, kernel)
    return out + bias


@pytest.mark.parametrize("impl", ["lax", "im2col", "s2d", "tapsum"])
@pytest.mark.parametrize("shape", [(3, 40, 40, 2), (2, 9, 6, 1), (2, 5, 5, 3)])
def test_strided_conv_equals_a_float64_convolution(impl, shape):
    rng = np.random.default_rng(sum(shape))
    x = rng.normal(size=shape).astype(np.float32)
    layer = StridedConv(7, impl=impl)
    params = layer.init(jax.random.PRNGKey(0), jnp.asarray(x))
    params = jax.tree_util.tree_map(lambda p: jnp.asarray(rng.normal(size=p.shape), jnp.float32), params)
    y = jax.jit(layer.apply)(params, jnp.asarray(x))
    ref = _conv_reference(x.astype(np.float64), np.asarray(params["params"]["kernel"], np.float64),
                          np.asarray(params["params"]["bias"], np.float64))
    assert y.shape == ref.shape
    np.testing.assert_allclose(np.asarray(y), ref, rtol=2e-5, atol=2e-5)


def test_strided_conv_has_the_parameters_of_flax_conv():
    x = jnp.ones((1, 40, 40, 2))
    init = nn.initializers.orthogonal(1.4)
    ours = StridedConv(16, init).init(jax.random.PRNGKey(3), x)
    flax_conv = nn.Conv(16, (3, 3), strides=(2, 2), padding="SAME", kernel_init=init).init(jax.random.PRNGKey(3), x)
    assert jax.tree_util.tree_structure(ours) == jax.tree_util.tree_structure(flax_conv)
    for a, b in zip(jax.tree_util.tree_leaves(ours), jax.tree_util.tree_leaves(flax_conv)):
        np.testing.assert_array_equal(a, b)
    y_ours = StridedConv(16, init).apply(ours, x)
    y_flax = nn.Conv(16, (3, 3), strides=(2, 2), padding="SAME", kernel_init=init).apply(flax_conv, x)
    np.testing.assert_array_equal(y_ours, y_flax)


def test_networks_give_the_same_outputs_with_either_conv_impl():
    """The policy and the predictor take the same parameters and give the same outputs
    (float rounding) whichever way their convolutions are computed."""
    k = jax.random.PRNGKey(0)
    maps = jax.random.uniform(k, (6, 40, 40, 2))
    obs = TrackerObs(vis=jax.random.normal(k, (6, 5)), local_map=maps, pred=jax.random.normal(k, (6, 10, 25)))
    lax_net = TrackerNet(TrackerNetConfig(conv_impl="lax"))
    params = lax_net.init(k, obs)
    a = lax_net.apply(params, obs)
    b = TrackerNet(TrackerNetConfig(conv_impl="im2col")).apply(params, obs)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5)
    hist, mask = jax.random.normal(k, (6, 10, 2)), jax.random.uniform(k, (6, 10)) > 0.3
    lax_mdn = MDNRNN(PredictorConfig(conv_impl="lax"))
    p = lax_mdn.init(k, maps, hist, mask)
    g1 = lax_mdn.apply(p, maps, hist, mask)
    g2 = MDNRNN(PredictorConfig(conv_impl="im2col")).apply(p, maps, hist, mask)
    for x, y in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5)


def test_one_map_encoder_serves_policy_and_predictor():
    """E_map (predictor) and E'_map (policy) are the same module: the predictor's centred
    occupancy is the policy's encoder fed 2p - 1, parameters shared for the check."""
    from rspt_jax.layers import MapEncoder, SeqEncoder
    from rspt_jax.predict import mdn
    from rspt_jax.rl import networks

    assert not any(isinstance(v, type) and issubclass(v, nn.Module) and v.__name__ in ("MapEncoder", "TrajEncoder")
                   and v.__module__ != "rspt_jax.layers" for m in (networks, mdn) for v in vars(m).values())
    assert networks.SeqEncoder is SeqEncoder and mdn.MapEncoder is MapEncoder
    x = jax.random.uniform(jax.random.PRNGKey(0), (3, 12, 12, 2))
    centred, plain = MapEncoder((4, 8), 16, centre_occupancy=True), MapEncoder((4, 8), 16)
    params = plain.init(jax.random.PRNGKey(1), x)
    x2 = jnp.concatenate([2.0 * x[..., :1] - 1.0, x[..., 1:]], -1)
    np.testing.assert_allclose(np.asarray(centred.apply(params, x)), np.asarray(plain.apply(params, x2)), atol=1e-6)
    assert not np.allclose(np.asarray(centred.apply(params, x)), np.asarray(plain.apply(params, x)), atol=1e-3)
