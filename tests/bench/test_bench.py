"""Benchmark floors, the predictor stage and the plots, on hand counts; no MJX env compiles."""

import dataclasses
import json
import math
import os
import types

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.bench import bench as B
from rspt_jax.bench import bench_stages as BS
from rspt_jax.bench import floors as BF
from rspt_jax.layers import MapEncoder
from rspt_jax.perception.gridmap import GridMapConfig
from rspt_jax.predict import PredictorConfig
from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.networks import TrackerNet, TrackerNetConfig, TrackerObs

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
KEY = jax.random.PRNGKey(0)


def _flops(module, *inputs):
    params = jax.eval_shape(module.init, KEY, *inputs)
    return BF.forward_flops(module.apply, params, *inputs)


# ----------------------------------------------------------------------------- FLOP counts
def test_dense_flops_per_application():
    assert _flops(nn.Dense(5), jnp.zeros((1, 3))) == 2 * 3 * 5  # 30
    # the same kernel applied to 4 rows of one sample: 4 applications
    assert _flops(nn.Dense(5), jnp.zeros((1, 4, 3))) == 4 * 30
    # bias-free and biased count the same (adds are not matmul work)
    assert _flops(nn.Dense(5, use_bias=False), jnp.zeros((2, 3))) == 2 * 30


def test_conv_flops_per_output_pixel():
    # 8x8 input, stride 2 SAME -> 4x4 output pixels, kernel (3, 3, 2, 4)
    f = _flops(nn.Conv(4, (3, 3), strides=(2, 2), padding="SAME"), jnp.zeros((1, 8, 8, 2)))
    assert f == 2 * 3 * 3 * 2 * 4 * (4 * 4)  # 2304
    # stride 1 SAME: 64 output pixels
    f = _flops(nn.Conv(4, (3, 3), padding="SAME"), jnp.zeros((1, 8, 8, 2)))
    assert f == 2 * 3 * 3 * 2 * 4 * 64


def test_lstm_flops_count_every_step():
    # OptimizedLSTMCell(4) on 3 inputs: input kernels (3, 4x4) + hidden kernels (4, 4x4) per step
    f = _flops(nn.RNN(nn.OptimizedLSTMCell(4)), jnp.zeros((1, 7, 3)))
    assert f == 7 * (2 * 3 * 16 + 2 * 4 * 16)  # 1568


def test_map_encoder_flops_match_param_shapes():
    enc = MapEncoder(conv_features=(4, 8), features=16)
    x = jnp.zeros((1, 12, 12, 2))
    params = jax.eval_shape(enc.init, KEY, x)["params"]
    # from the param shapes: 12 -> 6 -> 3 output cells of the stride-2 convs, dense once
    k0, k1 = params["Conv_0"]["kernel"].shape, params["Conv_1"]["kernel"].shape
    kd = params["Dense_0"]["kernel"].shape
    by_shapes = 2 * math.prod(k0) * 6 * 6 + 2 * math.prod(k1) * 3 * 3 + 2 * kd[0] * kd[1]
    assert by_shapes == 5184 + 5184 + 2304
    assert _flops(enc, x) == by_shapes


def test_tracker_net_flops_by_hand():
    cfg = TrackerNetConfig(conv_features=(4,), map_features=8, rnn_features=4, mlp_features=(16,))
    obs = TrackerObs(vis=jnp.zeros((1, 5)), local_map=jnp.zeros((1, 8, 8, 2)), pred=jnp.zeros((1, 3, 10)))
    conv = 2 * 9 * 2 * 4 * 16          # 8x8 -> 4x4, 4 channels
    dense = 2 * 64 * 8                 # 4*4*4 -> 8
    lstm = 3 * (2 * 10 * 16 + 2 * 4 * 16)  # 3 steps, 10 inputs, hidden 4
    mlp = 2 * (5 + 8 + 4) * 16 + 2 * 16 * 7 + 2 * 16 * 1
    assert _flops(TrackerNet(cfg), obs) == conv + dense + lstm + mlp  # 5472


def test_scan_and_cond_counting():
    w = jnp.zeros((3, 5))

    def scanned(x):
        return jax.lax.scan(lambda c, _: (c @ jnp.zeros((3, 3)), None), x, None, length=6)[0] @ w

    assert BF.forward_flops(scanned, jnp.zeros((1, 3))) == 6 * 2 * 3 * 3 + 30

    def branches(p, x):
        return jax.lax.cond(p, lambda v: v @ w, lambda v: (v @ jnp.zeros((3, 3))) @ w, x)

    assert BF.forward_flops(branches, True, jnp.zeros((1, 3))) == 2 * 3 * 3 + 30


# ----------------------------------------------------------------------------- work models
def test_learning_flops():
    assert BF.ppo_flops_per_step(1000, 4) == 3 * 1000 * 4
    assert BF.predictor_update_flops_per_step(100, 4096, 2048 * 32) == pytest.approx(3 * 100 * 4096 / 65536)


def test_ray_work_from_model_index():
    fake = types.SimpleNamespace(boxes=tuple(range(28)), cylinders=tuple(range(16)))
    assert BF.ray_primitive_count(fake) == 1 + 28 + 16 + 1
    assert BF.ray_ops_per_step(64, 64, 46) == 64 * 64 * 46 * BF.RAY_OPS_PER_TEST
    assert BF.ray_ops_per_step(2, 3, 5, ops_per_test=1) == 30
    from rspt_jax.sim.model import build_model  # the C model only (no MJX)

    _, idx = build_model(num_box_slots=2, num_cylinder_slots=3)
    assert BF.ray_primitive_count(idx) == 1 + (4 + 2) + 3 + 1  # floor, 4 walls + 2 boxes, 3 cyl, target


def test_gridmap_bytes_by_hand():
    g = GridMapConfig(max_range=1.0, free_step_m=0.25, local_cells=2, readout_subsamples=2)
    image = 2 * 3 * 8                 # depth f32 + id i32 per pixel
    hits = 2 * 3 * 16                 # one cell (f32 log-odds + i32 stamp) read + written per pixel
    free = 3 * 4 * 16                 # 3 columns x ceil(1 / 0.25) samples
    readout = 4 * 4 * 8 + 4 * 2 * 4   # 2x2 cells x 2x2 subsamples gathered, 2 f32 channels written
    assert BF.gridmap_bytes_per_step(2, 3, g, channels=2) == image + hits + free + readout == 496


def test_physics_bytes():
    data = {"a": np.zeros(10, np.float32), "b": np.zeros((2, 3), np.int32), "c": None}
    assert BF.tree_nbytes(data) == 40 + 24
    assert BF.physics_bytes_per_step(data, substeps=4) == 2 * 4 * 64


def test_env_stage_work_is_cumulative():
    names = lambda s: [w.name for w in BF.env_stage_work(s, 1, 2, 3, 4, 5)]  # noqa: E731
    assert names("physics") == ["physics"]
    assert names("depth") == names("depth_mjx") == ["physics", "rays"]
    assert names("perception") == ["physics", "rays", "map"]
    assert names("train") == ["physics", "rays", "map", "nets", "learn"]
    w = BF.env_stage_work("policies", 1, 2, 3, 4)
    assert [(x.amount, x.rate) for x in w] == [(1, "mem_bytes_s"), (2, "elementwise_ops_s"),
                                              (3, "mem_bytes_s"), (4, "matmul_f32_flop_s")]
    with pytest.raises(ValueError):
        BF.env_stage_work("nope", 1)


def test_train_stage_work():
    facts = {"physics_bytes": 1, "ray_ops": 2, "grid_bytes": 3}
    nets = {"tracker": 10, "target": 20, "predictor": 30}
    cfg = TrainConfig()  # rspt, adversarial, 4 epochs each, 4096 windows of 2048 x 32
    w = {x.name: x.amount for x in BS.train_stage_work("train", cfg, facts, nets)}
    assert w["nets"] == 60
    assert w["learn"] == pytest.approx(3 * 10 * 4 + 3 * 20 * 4 + 3 * 30 * 4096 / (2048 * 32))
    cfg = dataclasses.replace(cfg, method="vist", predictor=PredictorConfig(kind="kf"))
    w = {x.name: x.amount for x in BS.train_stage_work("train", cfg, facts, nets)}
    assert w["nets"] == 30 and w["learn"] == 3 * 10 * 4 + 3 * 20 * 4
    assert [x.name for x in BS.train_stage_work("policies", cfg, facts, nets)][-1] == "nets"


# ----------------------------------------------------------------------------- floor arithmetic
def test_floor_arithmetic():
    rates = {"mem_bytes_s": 1e9, "elementwise_ops_s": 1e12}
    work = [BF.Work("physics", 1000, "mem_bytes_s"), BF.Work("rays", 2e6, "elementwise_ops_s")]
    assert BF.floor_seconds(work, rates) == pytest.approx(1e-6 + 2e-6)
    assert BF.floor_sps(work, rates) == pytest.approx(1 / 3e-6)
    assert BF.floor_sps(work[:1], rates) == pytest.approx(1e6)
    basis = BF.floor_basis(work, rates)
    assert basis == "physics 1kB@mem 1GB/s + rays 2Mop@elem 1Top/s"
    # a missing rate gives no floor
    assert BF.floor_sps(work + [BF.Work("nets", 1, "matmul_f32_flop_s")], rates) is None
    row = B._finish_row({"sps_median": 1.0, "_work": work}, rates)
    assert "_work" not in row and row["floor_sps"] == pytest.approx(1 / 3e-6) and row["floor_basis"] == basis
    assert "floor_sps" not in B._finish_row({"sps_median": 1.0, "_work": work}, None)


def test_measure_rates_tiny():
    sizes = BF.RateSizes(elementwise_elems=1024, elementwise_links=4, copy_elems=4096, matmul_n=32, bf16=False)
    r = BF.measure_rates(repeats=1, sizes=sizes)
    for k in ("elementwise_ops_s", "mem_bytes_s", "matmul_f32_flop_s"):
        assert np.isfinite(r[k]) and r[k] > 0
    assert r["matmul_bf16_flop_s"] is None and r["rate_sizes"]["matmul_n"] == 32


# ----------------------------------------------------------------------------- predictor stage
TINY = PredictorConfig(map_cells=8, map_channels=(4,), map_features=8, traj_hidden=8, decoder_hidden=8,
                       history_len=3, future_len=3, num_components=2)


def test_predictor_stage_tiny():
    args = BS.BenchArgs(steps=2, repeats=1, predictor_updates=1)
    rates = {"matmul_f32_flop_s": 1e9}
    for mode, batch in (("forward", 4), ("update", 8)):
        row = B._finish_row(BS.time_predictor_stage(TINY, mode, batch, args), rates)
        assert row["unit"] == "samples/s" and row["mode"] == mode and row["batch"] == batch
        assert row["kind"] == "mdn" and row["checksum_finite"]
        for k in ("sps_median", "sps_min", "sps_max", "floor_sps"):
            assert np.isfinite(row[k]) and row[k] > 0
        assert row["num_envs"] == (4 if mode == "forward" else None)
        assert row["floor_basis"].startswith("predictor fwd")
    # the floor's FLOPs are those of the tiny model's forward (x3 for the update)
    from rspt_jax.predict import make_predictor

    p = make_predictor(TINY)
    fwd = BS.predictor_forward_flops(p, jax.eval_shape(p.init, KEY))
    assert row["floor_sps"] == pytest.approx(1e9 / (3 * fwd))
    assert fwd > 2 * 8 * 8  # at least the E_map dense layer


def test_random_prediction_batch_shapes():
    b = BS.random_prediction_batch(TINY, 5, seed=1)
    assert b.map.shape == (5, 8, 8, 2) and b.history.shape == (5, 3, 2) and b.history_mask.shape == (5, 3)
    assert b.future.shape == (5, 3, 2) and b.future_mask.dtype == jnp.bool_
    assert 0 <= float(b.map.min()) and float(b.map.max()) <= 1
    shapes = BS.prediction_batch_shapes(TINY, 5)
    assert jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), shapes) == \
        jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), b)
    p = BS.random_params({"k": jax.ShapeDtypeStruct((400, 3), jnp.float32),
                         "b": jax.ShapeDtypeStruct((3,), jnp.float32)})
    assert float(jnp.abs(p["b"]).max()) == 0 and 0.8 < float(p["k"].std()) * 20 < 1.2


# ----------------------------------------------------------------------------- plots
def _png_ok(path):
    assert os.path.getsize(path) > 1000
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_plot_from_hand_json(tmp_path):
    rows = [
        {"stage": "physics", "num_envs": 16, "depth": None, "max_geom_pairs": 8, "substeps": 4,
         "sps_median": 1e3, "floor_sps": 1e5, "floor_basis": "physics 1kB@mem 1GB/s"},
        {"stage": "physics", "num_envs": 64, "depth": None, "max_geom_pairs": 8, "substeps": 4,
         "sps_median": 3e3, "floor_sps": 1e5},
        {"stage": "depth", "num_envs": 16, "depth": 32, "max_geom_pairs": 8, "substeps": 4, "sps_median": 5e2},
        {"stage": "depth", "num_envs": 64, "error": "RESOURCE_EXHAUSTED"},
        {"stage": "predictor", "kind": "mdn", "mode": "forward", "num_envs": 4, "batch": 4,
         "unit": "samples/s", "sps_median": 2e4, "floor_sps": 1e6},
        {"stage": "predictor", "kind": "mdn", "mode": "update", "num_envs": None, "batch": 4096,
         "unit": "samples/s", "sps_median": 5e3, "floor_sps": 3e5},
    ]
    src = tmp_path / "b.json"
    src.write_text(json.dumps({"header": {"device": "cpu", "platform": "cpu"}, "rows": rows}))
    out = tmp_path / "b.png"
    assert B.main(["--plot-from", str(src), "--plot", str(out)]) == 0
    _png_ok(out)


def test_plot_from_old_docs_json(tmp_path):
    src = os.path.join(ROOT, "docs", "bench", "2026-12-13_h100_env.json")
    out = tmp_path / "env.png"
    assert B.main(["--plot-from", src, "--plot", str(out)]) == 0
    _png_ok(out)


@pytest.mark.parametrize("content", [None, "not json {", json.dumps({"rows": "x"}), json.dumps({"rows": []})])
def test_plot_from_bad_input(tmp_path, capsys, content):
    src = tmp_path / "missing.json"
    if content is not None:
        src.write_text(content)
    assert B.main(["--plot-from", str(src), "--plot", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "--plot-from" in err and ("missing.json" in err or "no rows" in err)
    assert not (tmp_path / "x.png").exists()


def test_plot_flag_errors(tmp_path, capsys):
    src = os.path.join(ROOT, "docs", "bench", "2026-12-13_h100_env.json")
    assert B.main(["--plot-from", src]) == 2
    assert "needs --plot" in capsys.readouterr().err
    assert B.main(["--plot-from", src, "--plot", str(tmp_path / "no" / "dir" / "x.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_set_overrides_reach_the_train_config_and_reject_nonsense():
    from rspt_jax.bench.bench_stages import apply_overrides
    from rspt_jax.rl.config import TrainConfig

    cfg = apply_overrides(TrainConfig(), ["conv.impl=im2col", "env.substeps=2", "adversarial=false",
                                          "env.num_box_slots=24", "tracker_ppo.learning_rate=1e-3"])
    assert (cfg.conv.impl, cfg.env.substeps, cfg.adversarial) == ("im2col", 2, False)
    assert cfg.tracker_net.conv.impl == cfg.target_net.conv.impl == cfg.predictor.conv.impl == "im2col"
    assert (cfg.env.num_box_slots, cfg.tracker_ppo.learning_rate) == (24, 1e-3)
    assert TrainConfig().conv.impl == "lax"  # the default is untouched
    tup = apply_overrides(TrainConfig(), ["env.nav_speed=0.8, 1.5", "env.nav_hide_offset=1,2"])
    assert tup.env.nav_speed == (0.8, 1.5) and tup.env.nav_hide_offset == (1.0, 2.0)
    assert all(isinstance(v, float) for v in tup.env.nav_hide_offset)
    from rspt_jax.runs.config_codec import parse_value
    assert parse_value("1, 2.5", ()) == (1, 2.5) and parse_value("", ()) == ()  # an empty default: any length
    for bad, msg in ((["nope=1"], "no field 'nope'"), (["env.substeps=x"], "expected a number"),
                     (["env"], "KEY=VALUE"), (["adversarial=maybe"], "true or false"),
                     (["env.nav_speed=1"], "2 comma-separated values"), (["env.nav_speed=1,x"], "expected a number")):
        with pytest.raises(ValueError, match=msg):
            apply_overrides(TrainConfig(), bad)
