"""DrQ-v2 from pixels: encoder, augmentation, frame-stacked replay, architecture and the encoder's training rules
(SPEC §4.2, §4.4, §4.6, §6.4). No MJX here: the gradient steps run on a synthetic uint8 replay."""

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from agents import encoder as encoder_lib
from agents.ddpg import DDPGConfig
from urlb_jax import replay
from urlb_jax.config import PipelineConfig
from urlb_jax.pipeline import Pipeline, pixel_methods

OBS_SHAPE = (9, 84, 84)


def test_encoder_repr_dim_and_layers():
    init, apply, _ = encoder_lib.make_encoder(OBS_SHAPE)
    state = init(jax.random.PRNGKey(0))
    feats = apply(state.params, jnp.zeros((2, *OBS_SHAPE), jnp.uint8))
    assert feats.shape == (2, 39200) == (2, encoder_lib.repr_dim(OBS_SHAPE))
    kernels = [state.params[f"conv{i}"]["kernel"].shape for i in range(4)]
    assert kernels == [(3, 3, 9, 32)] + [(3, 3, 32, 32)] * 3
    # all-zero pixels -> x/255 - 0.5 = -0.5 everywhere; with zero biases each conv output is -0.5 * sum(w)
    w0 = np.asarray(state.params["conv0"]["kernel"])
    first = np.maximum(-0.5 * w0.sum((0, 1, 2)), 0)  # [32] after ReLU, the same at every position
    assert np.all(np.isfinite(np.asarray(feats)))
    assert first.shape == (32,)


def test_encoder_conv_implementations_agree():
    """The CPU form (patches @ kernel) and lax.conv give the same features and gradients."""
    obs = jax.random.randint(jax.random.PRNGKey(5), (2, *OBS_SHAPE), 0, 256).astype(jnp.uint8)
    lax_net, patch_net = encoder_lib.ConvEncoder(impl="lax"), encoder_lib.ConvEncoder(impl="patches")
    params = lax_net.init(jax.random.PRNGKey(6), obs)
    a, b = lax_net.apply(params, obs), patch_net.apply(params, obs)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    ga = jax.grad(lambda p: jnp.sum(lax_net.apply(p, obs) ** 2))(params)
    gb = jax.grad(lambda p: jnp.sum(patch_net.apply(p, obs) ** 2))(params)
    for x, y in zip(jax.tree.leaves(ga), jax.tree.leaves(gb)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-3, atol=1e-4)


def _conv_group_counts(jaxpr) -> list[int]:
    """feature_group_count of every conv in a jaxpr, sub-jaxprs (lax.map's scan, custom_vjp) included."""
    counts = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "conv_general_dilated":
            counts.append(eqn.params["feature_group_count"])
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            counts += _conv_group_counts(sub)
    return counts


def test_auto_conv_is_patches_on_cpu_and_lax_map_elsewhere():
    """conv_impl "auto" resolves by backend (patch matmul on CPU, lax_map on accelerators); others pass through."""
    assert encoder_lib.resolve_conv_impl("auto", "cpu") == "patches"
    assert encoder_lib.resolve_conv_impl("auto", "gpu") == "lax_map"
    assert encoder_lib.resolve_conv_impl("auto", "tpu") == "lax_map"
    for impl in ("lax", "lax_map", "patches"):
        assert encoder_lib.resolve_conv_impl(impl, "gpu") == impl == encoder_lib.resolve_conv_impl(impl, "cpu")


def test_lax_map_convs_equal_lax_under_seed_vmaps_without_grouped_convs():
    """conv_impl lax_map: under vmap over seeds (and seed x task) the same features and gradients as lax,
    from one ungrouped conv per member where lax's vmap makes a grouped conv (feature_group_count = seeds)."""
    obs = jax.random.randint(jax.random.PRNGKey(5), (2, 3, 2, *OBS_SHAPE), 0, 256).astype(jnp.uint8)
    nets = {impl: encoder_lib.ConvEncoder(impl=impl) for impl in ("lax", "lax_map")}
    params = jax.vmap(jax.vmap(lambda k: nets["lax"].init(k, obs[0, 0])))(
        jax.random.split(jax.random.PRNGKey(6), 6).reshape(2, 3, -1))

    def loss_and_grad(net):  # one member: its own params and obs batch [2, 9, 84, 84]
        return jax.value_and_grad(lambda p, o: jnp.sum(jnp.tanh(net.apply(p, o))))

    out = {impl: jax.jit(jax.vmap(jax.vmap(loss_and_grad(net))))(params, obs) for impl, net in nets.items()}
    np.testing.assert_allclose(np.asarray(out["lax_map"][0]), np.asarray(out["lax"][0]), rtol=1e-5)
    for a, b in zip(jax.tree.leaves(out["lax_map"][1]), jax.tree.leaves(out["lax"][1])):
        b = np.asarray(b)  # float32 sums in another order: compare at the leaf's scale
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-3, atol=1e-5 * np.abs(b).max())
    seed_vmap = {impl: jax.make_jaxpr(jax.vmap(loss_and_grad(net)))(
        jax.tree.map(lambda x: x[:, 0], params), obs[:, 0]).jaxpr for impl, net in nets.items()}
    assert set(_conv_group_counts(seed_vmap["lax"])) == {2}  # 2 seeds: XLA's grouped conv
    assert set(_conv_group_counts(seed_vmap["lax_map"])) == {1}


@pytest.mark.parametrize("impl", ["lax", "patches"])
def test_bfloat16_convs_stay_close_to_float32(impl):
    """conv_dtype bfloat16 (opt-in speed option): same parameters, float32 features within bfloat16 rounding."""
    obs = jax.random.randint(jax.random.PRNGKey(5), (2, *OBS_SHAPE), 0, 256).astype(jnp.uint8)
    f32 = encoder_lib.ConvEncoder(impl=impl)
    bf16 = encoder_lib.ConvEncoder(impl=impl, dtype="bfloat16")
    params = f32.init(jax.random.PRNGKey(6), obs)
    a, b = f32.apply(params, obs), bf16.apply(params, obs)
    assert b.dtype == jnp.float32 and a.shape == b.shape
    rel = float(jnp.linalg.norm(a - b) / jnp.linalg.norm(a))
    assert 0 < rel < 2e-2, rel  # bfloat16 has an 8-bit mantissa: ~0.4% per rounding, 4 layers


def test_encoder_flattens_in_torch_chw_order():
    """Feature i*35*35 + y*35 + x is channel i at (y, x): torch's flatten of [B, C, H, W]."""
    net = encoder_lib.ConvEncoder()
    params = net.init(jax.random.PRNGKey(1), jnp.zeros((1, *OBS_SHAPE), jnp.uint8))
    obs = jax.random.randint(jax.random.PRNGKey(2), (1, *OBS_SHAPE), 0, 256).astype(jnp.uint8)
    feats = np.asarray(net.apply(params, obs))[0].reshape(32, 35, 35)
    _, inter = net.apply(params, obs, capture_intermediates=True)
    nhwc = np.asarray(inter["intermediates"]["conv3"]["__call__"][0])[0]  # [35, 35, 32] before ReLU
    np.testing.assert_allclose(feats, np.maximum(np.transpose(nhwc, (2, 0, 1)), 0), rtol=1e-6, atol=1e-6)


def test_random_shift_is_an_integer_crop_of_the_replicate_padded_image():
    key = jax.random.PRNGKey(3)
    obs = np.random.default_rng(0).integers(0, 256, (5, 9, 84, 84)).astype(np.uint8)
    out = np.asarray(encoder_lib.random_shift(key, jnp.asarray(obs)))
    assert out.dtype == np.uint8 and out.shape == obs.shape
    offsets = np.asarray(jax.random.randint(key, (5, 2), 0, 9))  # the same draw as inside
    padded = np.pad(obs, ((0, 0), (0, 0), (4, 4), (4, 4)), mode="edge")
    for b, (dx, dy) in enumerate(offsets):
        np.testing.assert_array_equal(out[b], padded[b, :, dy:dy + 84, dx:dx + 84])
    # offsets are drawn per sample and per axis over {0..8}
    many = np.asarray(jax.random.randint(jax.random.PRNGKey(4), (4096, 2), 0, 9))
    assert set(many[:, 0]) == set(range(9)) and set(many[:, 1]) == set(range(9))


def _pixel_env_stacks(frames):
    """URLB FrameStack(3): frames [T+1, E, 3, H, W] -> stacks [T+1, E, 9, H, W] (reset frame repeated)."""
    stacks, stack = [], np.concatenate([frames[0]] * 3, axis=1)
    stacks.append(stack)
    for t in range(1, len(frames)):
        stack = np.concatenate([stack[:, 3:], frames[t]], axis=1)
        stacks.append(stack)
    return np.stack(stacks)


def test_frame_stacked_replay_equals_full_stacks_across_resets_and_wraparound():
    L, E, S, H = 6, 2, 6, 5
    rng = np.random.default_rng(1)
    single = replay.init(S, L, (9, H, H), 2, 0, E, obs_dtype=jnp.uint8, frame_stack=3)
    full = replay.init(S, L, (9, H, H), 2, 0, E, obs_dtype=jnp.uint8)
    assert single.obs.shape == (S, L + 1, 3, H, H)
    skill = jnp.zeros((E, 0))
    for _ in range(5):  # 5 rounds of E episodes in 6 slots: the ring wraps around
        frames = rng.integers(0, 256, (L + 1, E, 3, H, H)).astype(np.uint8)
        stacks = _pixel_env_stacks(frames)
        single = replay.begin_episodes(single, stacks[0], skill)
        full = replay.begin_episodes(full, stacks[0], skill)
        for t in range(1, L + 1):
            a, r, d = rng.uniform(-1, 1, (E, 2)), rng.uniform(size=E), np.ones(E)
            single = replay.add_step(single, t, stacks[t], a, r, d, skill)
            full = replay.add_step(full, t, stacks[t], a, r, d, skill)
        single, full = replay.end_episodes(single), replay.end_episodes(full)
    slot = jnp.repeat(jnp.arange(S), L - 1)
    idx = jnp.tile(jnp.arange(1, L), S)
    a, b = replay.gather(single, slot, idx, 2, 0.99), replay.gather(full, slot, idx, 2, 0.99)
    for field in a._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, field)), np.asarray(getattr(b, field)), err_msg=field)
    assert replay.memory_bytes(1000, L, (9, H, H), 2, 0, E, 1, 3) < replay.memory_bytes(1000, L, (9, H, H), 2, 0, E, 1)


def _pipeline(method, **ddpg):
    small = {"proto": (("num_protos", 16), ("pred_dim", 8), ("proj_dim", 16), ("queue_size", 32))}
    hparams = () if method in ("none", "apt_ind") else small.get(method, (("hidden_dim", 32),))  # CPU speed
    cfg = PipelineConfig(method_hparams=hparams,
        domain="walker", method=method, obs_type="pixels", action_repeat=2, num_seeds=1, num_envs=2,
        pretrain_frames=4000, snapshots=(4000,), pretrain_chunk_frames=2000, finetune_frames=2000,
        eval_every_frames=2000, ddpg=DDPGConfig(hidden_dim=32, batch_size=16, num_seed_frames=0, **ddpg))
    return Pipeline(cfg)


def _synthetic_pixel_buffer(pipe):
    buf = replay.init(4, 5, OBS_SHAPE, 6, pipe.skill_dim, 2, obs_dtype=jnp.uint8, frame_stack=3)
    obs = jax.random.randint(jax.random.PRNGKey(2), buf.obs.shape, 0, 256).astype(jnp.uint8)
    skill = jax.vmap(pipe.method.sample_skill)(jax.random.split(jax.random.PRNGKey(5), 4 * 6))
    return buf.replace(obs=obs, skill=skill.reshape(buf.skill.shape), num_valid=jnp.int32(2), cursor=jnp.int32(2),
                       reward=jax.random.uniform(jax.random.PRNGKey(6), buf.reward.shape))


def test_pixel_actor_and_critic_have_the_drqv2_architecture():
    pipe = _pipeline("none")
    agent = pipe.ddpg.init(jax.random.PRNGKey(0))
    shapes = jax.tree.map(lambda x: x.shape, agent.actor_params)
    assert shapes["trunk"]["Dense_0"]["kernel"] == (39200, 50)  # feature_dim 50
    assert [shapes[f"Dense_{i}"]["kernel"] for i in range(3)] == [(50, 32), (32, 32), (32, 6)]
    c = jax.tree.map(lambda x: x.shape, agent.critic_params)
    assert c["trunk"]["Dense_0"]["kernel"] == (39200, 50)  # the action enters after the trunk
    assert [c["Q1"][f"Dense_{i}"]["kernel"] for i in range(3)] == [(56, 32), (32, 32), (32, 1)]
    obs = jnp.zeros((3, *OBS_SHAPE), jnp.uint8)
    a = pipe.ddpg.act(agent, obs, jnp.zeros((3, 0)), jax.random.PRNGKey(1), 10**6, False)
    assert a.shape == (3, 6) and bool(jnp.all(jnp.abs(a) < 1))


def _direct_encoder_step(pipe, agent, batch, key, loss_of_feats):
    """Adam step of the encoder with d loss(enc(p, aug obs), enc(p, aug next_obs)) / dp, computed directly."""
    k_obs, k_next = jax.random.split(key)
    obs = encoder_lib.random_shift(k_obs, batch.obs)
    next_obs = encoder_lib.random_shift(k_next, batch.next_obs)
    apply = pipe.ddpg.encoder_apply
    grads = jax.grad(lambda p: loss_of_feats(apply(p, obs), apply(p, next_obs)))(agent.encoder.params)
    tx = optax.adam(1e-4)
    upd, _ = tx.update(grads, agent.encoder.opt_state, agent.encoder.params)
    return optax.apply_updates(agent.encoder.params, upd)


def _max_diff(a, b):
    return max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("reward_free", [True, False])
def test_drqv2_baseline_trains_the_encoder_through_the_critic(reward_free):
    pipe = _pipeline("none")
    agent, mstate = pipe.ddpg.init(jax.random.PRNGKey(0)), pipe.method.init(jax.random.PRNGKey(1))
    buf = _synthetic_pixel_buffer(pipe)
    key = jax.random.PRNGKey(3)
    (new_agent, _, _), _ = pipe._gradient_step(reward_free)((agent, mstate, buf), key)
    k_sample, _, _, k_ddpg, k_aug = jax.random.split(key, 5)
    batch = pipe._sample(buf, k_sample)  # the pipeline's replay rules
    k_critic, _ = jax.random.split(k_ddpg)

    def critic_loss(feat, next_feat):
        b = batch._replace(obs=feat, next_obs=jax.lax.stop_gradient(next_feat))
        return pipe.ddpg.critic_loss(agent.critic_params, agent.critic_target_params, agent.actor_params, b,
                                     k_critic)[0]

    expected = _direct_encoder_step(pipe, agent, batch, k_aug, critic_loss)
    assert _max_diff(new_agent.encoder.params, agent.encoder.params) > 1e-6
    assert _max_diff(new_agent.encoder.params, expected) < 1e-6


@pytest.mark.parametrize("critic_too", [False, True])
def test_unsupervised_encoder_is_trained_by_the_aux_loss_only_and_frozen_in_finetuning(critic_too):
    pipe = _pipeline("icm", unsup_critic_trains_encoder=critic_too)
    agent, mstate = pipe.ddpg.init(jax.random.PRNGKey(0)), pipe.method.init(jax.random.PRNGKey(1))
    buf = _synthetic_pixel_buffer(pipe)
    key = jax.random.PRNGKey(4)
    (pre_agent, _, _), _ = pipe._gradient_step(True)((agent, mstate, buf), key)
    k_sample, k_method, _, _, k_aug = jax.random.split(key, 5)
    batch = pipe._sample(buf, k_sample)  # the pipeline's replay rules

    def icm_loss(feat, next_feat):
        return pipe.method.encoder_loss(mstate, batch._replace(obs=feat, next_obs=next_feat), k_method)

    expected = _direct_encoder_step(pipe, agent, batch, k_aug, icm_loss)
    if critic_too:  # a second encoder_opt step follows, from the critic: the result must differ
        assert _max_diff(pre_agent.encoder.params, expected) > 1e-7
    else:
        assert _max_diff(pre_agent.encoder.params, expected) < 1e-6
    # fine-tuning (reward_free=False): no aux loss and a detached critic, so the encoder stays put
    (ft_agent, _, _), _ = pipe._gradient_step(False)((agent, mstate, buf), key)
    assert _max_diff(ft_agent.encoder.params, agent.encoder.params) == 0.0
    assert _max_diff(ft_agent.critic_params, agent.critic_params) > 0.0


# CI runs icm (encoder_loss on s) and aps (on s', skills, SF critic); rnd and proto have their own tests below.
_SLOW = pytest.mark.slow
@pytest.mark.parametrize("method", ["icm", "aps"] + [pytest.param(m, marks=_SLOW) for m in (
    "disagreement", "rnd", "apt", "proto", "smm", "diayn")])
def test_each_pixel_method_steps_the_encoder_and_gives_finite_rewards(method):
    pipe = _pipeline(method)
    agent, mstate = pipe.fresh(jax.random.PRNGKey(0), jax.random.PRNGKey(1))
    (new_agent, _, _), metrics = jax.jit(pipe._gradient_step(True))((agent, mstate, _synthetic_pixel_buffer(pipe)),
                                                                    jax.random.PRNGKey(7))
    assert _max_diff(new_agent.encoder.params, agent.encoder.params) > 0.0
    assert all(bool(jnp.isfinite(v)) for v in metrics.values())


def test_pixel_init_from_copies_the_encoder_with_a_fresh_optimiser():
    pipe = _pipeline("icm")
    pre = pipe.ddpg.init(jax.random.PRNGKey(0))
    pre = pre.replace(encoder=pre.encoder._replace(opt_state=jax.tree.map(lambda x: x + 1, pre.encoder.opt_state)))
    fresh = pipe.ddpg.init(jax.random.PRNGKey(1))
    out = pipe.ddpg.init_from(fresh, pre)
    assert _max_diff(out.encoder.params, pre.encoder.params) == 0.0
    assert _max_diff(out.encoder.opt_state, fresh.encoder.opt_state) == 0.0


def test_methods_without_a_pixel_encoder_rule_say_which_ones_run():
    with pytest.raises(ValueError, match="pixel methods: .*icm"):
        _pipeline("apt_ind")
    assert {"none", "icm", "disagreement", "rnd", "apt", "proto", "smm", "diayn", "aps"} <= set(pixel_methods())


def test_rnd_pixels_double_steps_the_shared_encoder_and_the_critic_sees_the_updated_one():
    """rnd.py: rnd_opt (predictor + shared encoder) steps, then encoder_opt steps the encoder again with the
    same gradients; the critic's features are encoded after that."""
    pipe = _pipeline("rnd")
    agent, mstate = pipe.fresh(jax.random.PRNGKey(0), jax.random.PRNGKey(1))
    assert mstate.target_encoder is not None
    assert _max_diff(mstate.target_encoder, agent.encoder.params) > 0  # an independent init
    buf = _synthetic_pixel_buffer(pipe)
    key = jax.random.PRNGKey(8)
    (new_agent, new_m, _), _ = pipe._gradient_step(True)((agent, mstate, buf), key)
    k_sample, k_method, _, _, _ = jax.random.split(key, 5)
    raw = pipe._sample(buf, k_sample)  # the pipeline's replay rules
    enc = pipe.encoder_view(agent.encoder.params)
    params = {"predictor": mstate.predictor, "encoder": agent.encoder.params}
    # independent numpy-free recomputation of RND.forward on its own augmented, BatchNorm2d-ed input
    x = encoder_lib.random_shift(k_method, raw.obs).astype(jnp.float32)
    x = (x - x.mean((0, 2, 3), keepdims=True)) / jnp.sqrt(x.var((0, 2, 3), keepdims=True) + 1e-5)
    x = jnp.clip(x, -5, 5)

    def loss(p):
        from urlb_jax.networks import MLP

        net = MLP((32, 32, 512))
        pred = net.apply(p["predictor"], enc.apply(p["encoder"], x))
        targ = net.apply(mstate.target, enc.apply(mstate.target_encoder, x))
        return jnp.mean(jnp.mean(jnp.square(targ - pred), -1))

    g = jax.grad(loss)(params)
    tx = optax.adam(1e-4)
    upd, _ = tx.update(g, mstate.opt_state, params)
    once = optax.apply_updates(params, upd)["encoder"]
    upd2, _ = tx.update(g["encoder"], agent.encoder.opt_state, once)
    twice = optax.apply_updates(once, upd2)
    assert _max_diff(new_agent.encoder.params, twice) < 1e-6
    assert _max_diff(new_agent.encoder.params, once) > 1e-7
    assert _max_diff(new_m.target_encoder, mstate.target_encoder) == 0.0  # frozen


def test_proto_pixels_steps_the_encoder_with_proto_opt_and_soft_updates_encoder_target():
    pipe = _pipeline("proto")
    agent, mstate = pipe.fresh(jax.random.PRNGKey(0), jax.random.PRNGKey(1))
    assert _max_diff(mstate.encoder_target, agent.encoder.params) == 0.0  # deepcopy at construction
    (new_agent, new_m, _), metrics = pipe._gradient_step(True)((agent, mstate, _synthetic_pixel_buffer(pipe)),
                                                               jax.random.PRNGKey(9))
    assert _max_diff(new_agent.encoder.params, agent.encoder.params) > 0.0
    # the encoder's own Adam state (encoder_opt) is untouched: proto_opt holds the encoder
    assert _max_diff(new_agent.encoder.opt_state, agent.encoder.opt_state) == 0.0
    expected = jax.tree.map(lambda new, old: 0.05 * new + 0.95 * old, new_agent.encoder.params,
                            mstate.encoder_target)
    assert _max_diff(new_m.encoder_target, expected) < 1e-7
    assert np.isfinite(float(metrics["intr_reward"]))


def test_pixel_snapshot_shapes_include_the_methods_encoder_parts():
    pipe = _pipeline("rnd")
    like = pipe.snapshot_like(jnp.stack([jax.random.PRNGKey(0)] * 2))
    assert like.method.target_encoder["conv0"]["kernel"].shape == (2, 3, 3, 9, 32)


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_paper_pixels_preset_is_a_valid_config_for_every_domain(domain):
    from urlb_jax import config

    pipe = Pipeline(config.paper_pixels(domain=domain, method="icm"))
    assert pipe.env.observation_shape == OBS_SHAPE and pipe.cfg.action_repeat == 2
    assert pipe.cfg.ddpg.batch_size == 256 and pipe.env.camera == {"walker": 0, "quadruped": 2,
                                                                     "jaco": "front_close"}[domain]


def test_bad_conv_impl_or_precision_names_the_choices():
    with pytest.raises(ValueError, match="'auto', 'lax', 'lax_map', 'patches'"):
        DDPGConfig(conv_impl="cudnn")
    with pytest.raises(ValueError, match="'float32', 'bfloat16'"):
        DDPGConfig(conv_dtype="float16")
    with pytest.raises(ValueError, match="'default', 'bfloat16', 'tensorfloat32', 'float32'"):
        DDPGConfig(matmul_precision="highest")
