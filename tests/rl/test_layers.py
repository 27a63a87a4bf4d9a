"""The map CNNs' stride-2 convolution (rspt_jax/layers.py): every implementation against a
float64 NumPy convolution, the Pallas one's gradients against the ``lax`` convolution's (its
kernels interpreted on the CPU) and its lowering to Triton, and the parameters of
``flax.linen.Conv``."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.layers import ConvConfig, MapEncoder, StridedConv
from rspt_jax.pallas_conv import conv3x3s2_pallas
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


@pytest.mark.parametrize("impl", ["lax", "im2col", "s2d", "tapsum", "pallas"])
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


def _lax_conv(x, kernel):
    return jax.lax.conv_general_dilated(x, kernel, (2, 2), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"),
                                        precision=jax.lax.Precision.HIGHEST)


def _assert_close(a, ref, tol):
    """Equal within ``tol`` relative to the element and to the largest magnitude of ``ref``."""
    ref = np.asarray(ref)
    np.testing.assert_allclose(np.asarray(a), ref, rtol=tol, atol=tol * float(np.max(np.abs(ref))))


# (shape, features, blocking): the map CNN's three layers (40, 20, 10) and odd / uneven sizes
# (5 x 5, 9 x 6); block_elems 32768 puts 4 maps in a block (batch 3 padded to 4); at 5 x 5,
# block_elems 512 and dk_steps 2 make blocks of 2 maps and the kernel cotangent 2 programs of 2
# blocks each (batch 7 padded to 8); 10 x 10 x 32 -> 32 splits the kernel cotangent's shifts
# over two programs
_GRAD_CASES = [((3, 40, 40, 2), 16, {}), ((3, 20, 20, 16), 32, {"block_elems": 32768}),
               ((2, 10, 10, 32), 32, {}), ((7, 5, 5, 3), 7, {"block_elems": 512, "dk_steps": 2}),
               ((2, 9, 6, 1), 7, {})]


@pytest.mark.parametrize("shape,features,blocking", _GRAD_CASES)
def test_pallas_conv_gradients_equal_the_lax_convolutions(shape, features, blocking):
    """The custom VJP (two Pallas kernels) gives the input and kernel gradients of a scalar loss
    of the ``lax`` convolution (float32, exact products) within 2e-5 of the largest element."""
    rng = np.random.default_rng(sum(shape))
    x = jnp.asarray(rng.normal(size=shape), jnp.float32)
    kernel = jnp.asarray(rng.normal(size=(3, 3, shape[-1], features)), jnp.float32)
    ct = jnp.asarray(rng.normal(size=(shape[0], -(-shape[1] // 2), -(-shape[2] // 2), features)), jnp.float32)

    def loss(conv):
        return lambda x, k: jnp.sum(jnp.tanh(conv(x, k)) * ct)

    y, grads = jax.jit(jax.value_and_grad(loss(lambda x, k: conv3x3s2_pallas(x, k, **blocking)), (0, 1)))(x, kernel)
    y_ref, grads_ref = jax.value_and_grad(loss(_lax_conv), (0, 1))(x, kernel)
    _assert_close(y, y_ref, 2e-5)
    for g, g_ref in zip(grads, grads_ref):
        assert g.shape == g_ref.shape
        _assert_close(g, g_ref, 2e-5)


def test_pallas_conv_computes_only_the_cotangents_asked_for():
    """With one argument differentiated (the map CNN's first layer: the kernel, not the map)
    the backward skips the other kernel, and the gradient is the same."""
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.normal(size=(2, 10, 10, 4)), jnp.float32)
    kernel = jnp.asarray(rng.normal(size=(3, 3, 4, 16)), jnp.float32)
    loss = lambda x, k: jnp.sum(conv3x3s2_pallas(x, k) ** 2)
    ref_x, ref_k = jax.grad(lambda x, k: jnp.sum(_lax_conv(x, k) ** 2), (0, 1))(x, kernel)
    for argnum, ref, other in ((0, ref_x, "conv3x3s2_dk"), (1, ref_k, "conv3x3s2_dx")):
        grad = jax.jit(jax.grad(loss, argnum))
        _assert_close(grad(x, kernel), ref, 2e-5)
        assert other not in str(grad.trace(x, kernel).jaxpr)


def test_pallas_conv_under_vmap_over_seeds():
    """Vmapped over a leading seed axis (as rspt_jax/runs/seeds.py runs several seeds), each
    seed's value and gradients are its own (the batched kernels get one more grid axis)."""
    rng = np.random.default_rng(2)
    x = jnp.asarray(rng.normal(size=(2, 3, 10, 10, 32)), jnp.float32)
    kernel = jnp.asarray(rng.normal(size=(2, 3, 3, 32, 32)), jnp.float32)

    def per_seed(conv):
        return jax.vmap(jax.value_and_grad(lambda x, k: jnp.sum(jnp.tanh(conv(x, k))), (0, 1)))

    got, ref = jax.jit(per_seed(conv3x3s2_pallas))(x, kernel), per_seed(_lax_conv)(x, kernel)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref)):
        _assert_close(a, b, 2e-5)


def test_map_encoder_with_pallas_convs_equals_the_lax_one():
    """E_map (40 x 40 x 2 -> 20 x 20 x 16 -> 10 x 10 x 32 -> 5 x 5 x 32 -> 128) with
    ``ConvConfig(impl="pallas")`` and the default's parameters: the same features and parameter
    gradients (float rounding)."""
    maps = jax.random.uniform(jax.random.PRNGKey(0), (3, 40, 40, 2))
    lax_enc, pallas_enc = MapEncoder(), MapEncoder(conv=ConvConfig("pallas"))
    params = jax.jit(lax_enc.init)(jax.random.PRNGKey(1), maps)
    ct = jax.random.normal(jax.random.PRNGKey(2), (3, 128))

    def features_and_grads(enc):
        y, vjp = jax.vjp(lambda p: enc.apply(p, maps), params)
        return y, vjp(ct)[0]

    run = jax.jit(features_and_grads, static_argnums=0)
    (y, g), (y_ref, g_ref) = run(pallas_enc), run(lax_enc)
    np.testing.assert_allclose(np.asarray(y), np.asarray(y_ref), rtol=1e-4, atol=1e-5)
    assert float(jnp.mean(y_ref > 0)) > 0.2  # ReLU features, most not zero
    for a, b in zip(jax.tree_util.tree_leaves(g), jax.tree_util.tree_leaves(g_ref)):
        _assert_close(a, b, 1e-4)


def test_pallas_conv_lowers_to_triton_for_a_gpu():
    """The three layers' forward and backward kernels lower to Triton IR (``jax.export`` for
    CUDA on the CPU: Pallas's Triton lowering, without compiling it to PTX), with no
    convolution left for cuDNN."""
    from jax import export

    conv = lambda x, k: conv3x3s2_pallas(x, k, interpret=False)

    def loss(x, k0, k1, k2):
        for k in (k0, k1, k2):
            x = jax.nn.relu(conv(x, k))
        return jnp.sum(x ** 2)

    args = (jnp.ones((3, 40, 40, 2)), jnp.ones((3, 3, 2, 16)), jnp.ones((3, 3, 16, 32)), jnp.ones((3, 3, 32, 32)))
    exported = export.export(jax.jit(jax.value_and_grad(loss, (1, 2, 3))), platforms=["cuda"],
                             disabled_checks=[export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")])(*args)
    text = exported.mlir_module()
    names = [line.split('name = "')[1].split('"')[0] for line in text.splitlines() if "xla.gpu.triton" in line]
    # 3 forward, 3 kernel cotangents, 2 input cotangents (none for the map)
    assert sorted(names) == sorted(["conv3x3s2_fwd"] * 3 + ["conv3x3s2_dk"] * 3 + ["conv3x3s2_dx"] * 2)
    assert "stablehlo.convolution" not in text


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
    (float rounding) whichever way their convolutions are computed: the networks a run with
    ``--conv.impl im2col`` builds (one value, reaching every map CNN) against the default's."""
    from rspt_jax.rl.config import TrainConfig

    run = TrainConfig(conv=ConvConfig("im2col"))
    assert run.tracker_net.conv == run.target_net.conv == run.predictor.conv == ConvConfig("im2col")
    k = jax.random.PRNGKey(0)
    maps = jax.random.uniform(k, (6, 40, 40, 2))
    obs = TrackerObs(vis=jax.random.normal(k, (6, 5)), local_map=maps, pred=jax.random.normal(k, (6, 10, 25)))
    lax_net = TrackerNet(TrackerNetConfig())
    params = lax_net.init(k, obs)
    a = lax_net.apply(params, obs)
    b = TrackerNet(run.tracker_net).apply(params, obs)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5)
    hist, mask = jax.random.normal(k, (6, 10, 2)), jax.random.uniform(k, (6, 10)) > 0.3
    lax_mdn = MDNRNN(PredictorConfig())
    p = lax_mdn.init(k, maps, hist, mask)
    g1 = lax_mdn.apply(p, maps, hist, mask)
    g2 = MDNRNN(run.predictor).apply(p, maps, hist, mask)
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
