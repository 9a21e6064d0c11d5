"""agents.ddpg against a direct numpy computation of SPEC §4.2-4.5 (url_benchmark ddpg.py)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.ddpg import DDPGConfig, make_ddpg
from urlb_jax import distributions as dist
from urlb_jax.types import Batch

D, A, B, H = 5, 3, 16, 32
CFG = DDPGConfig(hidden_dim=H, batch_size=B)


# ---- numpy reference of the networks ----
def np_dense(p, x):
    return x @ np.asarray(p["kernel"], np.float64) + np.asarray(p["bias"], np.float64)


def np_trunk(p, x):
    h = np_dense(p["Dense_0"], x)
    mu, var = h.mean(-1, keepdims=True), h.var(-1, keepdims=True)
    h = (h - mu) / np.sqrt(var + 1e-5) * np.asarray(p["LayerNorm_0"]["scale"]) + np.asarray(
        p["LayerNorm_0"]["bias"]
    )
    return np.tanh(h)


def np_actor(p, x):
    h = np_trunk(p["trunk"], x)
    h = np.maximum(np_dense(p["Dense_0"], h), 0)
    return np.tanh(np_dense(p["Dense_1"], h))


def np_critic(p, x, a, skill=None):
    h = np_trunk(p["trunk"], np.concatenate([x, a], -1))
    qs = [
        np_dense(p[k]["Dense_1"], np.maximum(np_dense(p[k]["Dense_0"], h), 0)) for k in ("Q1", "Q2")
    ]
    if skill is None:
        return [q[:, 0] for q in qs]
    return [(q * skill).sum(-1) for q in qs]  # APS CriticSF: einsum('bi,bi->b', task, q)


def np_sample(mu, std, eps, clip):
    return np.clip(mu + np.clip(std * eps, -clip, clip), -1 + 1e-6, 1 - 1e-6)


# ---- fixtures ----
def _perturb(params, key):
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(
        tree, [x + 0.3 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    )


def _setup(skill_dim=0, critic_dim=1, cfg=CFG, seed=0):
    ddpg = make_ddpg(cfg, D, A, skill_dim, critic_dim)
    state = ddpg.init(jax.random.key(seed))
    k = jax.random.split(jax.random.key(seed + 100), 8)
    state = state.replace(
        actor_params=_perturb(state.actor_params, k[0]),
        critic_params=_perturb(state.critic_params, k[1]),
        critic_target_params=_perturb(state.critic_target_params, k[2]),
    )
    skill = jax.random.normal(k[3], (B, skill_dim))
    batch = Batch(
        obs=jax.random.normal(k[4], (B, D)),
        action=jax.random.uniform(k[5], (B, A), minval=-1, maxval=1),
        reward=jax.random.uniform(k[6], (B,)),
        discount=jnp.full((B,), 0.99**3).at[:3].set(0.0),
        next_obs=jax.random.normal(k[7], (B, D)),
        skill=skill,
    )
    return ddpg, state, batch


def _np(t):
    return jax.tree.map(lambda x: np.asarray(x, np.float64), t)


# ---- losses ----
@pytest.mark.parametrize("skill_dim,critic_dim", [(0, 1), (4, 1), (4, 4)])  # plain, DIAYN-like, APS
def test_critic_loss_matches_numpy(skill_dim, critic_dim):
    ddpg, state, batch = _setup(skill_dim, critic_dim)
    eps = 3.0 * jax.random.normal(
        jax.random.key(7), (B, A)
    )  # large: exercises the noise clip and the clamp
    loss, m = ddpg.critic_loss(
        state.critic_params,
        state.critic_target_params,
        state.actor_params,
        batch,
        jax.random.key(0),
        eps=eps,
    )
    b, p, tp, ap = (
        _np(batch),
        _np(state.critic_params),
        _np(state.critic_target_params),
        _np(state.actor_params),
    )
    sk = b.skill if critic_dim > 1 else None
    x, nx = np.concatenate([b.obs, b.skill], -1), np.concatenate([b.next_obs, b.skill], -1)
    na = np_sample(np_actor(ap, nx), 0.2, np.asarray(eps, np.float64), 0.3)
    y = b.reward + b.discount * np.minimum(*np_critic(tp, nx, na, sk))
    q1, q2 = np_critic(p, x, b.action, sk)
    want = np.mean((q1 - y) ** 2) + np.mean((q2 - y) ** 2)
    np.testing.assert_allclose(float(loss), want, rtol=2e-4)
    np.testing.assert_allclose(float(m["critic_target_q"]), y.mean(), rtol=2e-4, atol=1e-5)


@pytest.mark.parametrize("skill_dim,critic_dim", [(0, 1), (4, 4)])
def test_actor_loss_matches_numpy(skill_dim, critic_dim):
    ddpg, state, batch = _setup(skill_dim, critic_dim)
    eps = 3.0 * jax.random.normal(jax.random.key(8), (B, A))
    loss, _ = ddpg.actor_loss(
        state.actor_params, state.critic_params, batch, jax.random.key(0), eps=eps
    )
    b, p, ap = _np(batch), _np(state.critic_params), _np(state.actor_params)
    x = np.concatenate([b.obs, b.skill], -1)
    a = np_sample(np_actor(ap, x), 0.2, np.asarray(eps, np.float64), 0.3)
    want = -np.mean(np.minimum(*np_critic(p, x, a, b.skill if critic_dim > 1 else None)))
    np.testing.assert_allclose(float(loss), want, rtol=2e-4, atol=1e-6)


def test_straight_through_clamp():
    x = jnp.array([-2.0, -0.5, 0.0, 0.7, 3.0])
    np.testing.assert_allclose(dist.straight_through_clamp(x), np.clip(x, -1 + 1e-6, 1 - 1e-6))
    np.testing.assert_array_equal(
        jax.grad(lambda v: dist.straight_through_clamp(v).sum())(x), np.ones(5)
    )
    # the gradient flows through a clamped action: torch's x - x.detach() + clamp(x).detach()
    mu = jnp.array([[0.99, -0.99]])
    g = jax.grad(
        lambda m: dist.truncated_normal_sample(m, 0.2, clip=0.3, eps=jnp.array([[5.0, -5.0]])).sum()
    )(mu)
    np.testing.assert_array_equal(g, np.ones((1, 2)))


def test_schedule():
    assert float(dist.make_schedule(0.2)(5)) == pytest.approx(0.2)
    lin = dist.make_schedule("linear(1.0,0.1,100)")
    assert float(lin(0)) == pytest.approx(1.0) and float(lin(50)) == pytest.approx(0.55)
    assert float(lin(1000)) == pytest.approx(0.1)
    sl = dist.make_schedule("step_linear(1.0,0.5,10,0.1,10)")
    assert float(sl(10)) == pytest.approx(0.5) and float(sl(15)) == pytest.approx(0.3)
    with pytest.raises(NotImplementedError):
        dist.make_schedule("cosine(1,2)")


# ---- update ----
def test_update_order_and_target():
    ddpg, state, batch = _setup(4, 1)
    key = jax.random.key(3)
    new, metrics = jax.jit(ddpg.update)(state, batch, key)
    # expected: critic Adam step, actor step against the *updated* critic, soft target update
    import optax

    tx = optax.adam(CFG.lr)
    k_c, k_a = jax.random.split(key)
    gc = jax.grad(
        lambda p: ddpg.critic_loss(p, state.critic_target_params, state.actor_params, batch, k_c)[0]
    )(state.critic_params)
    u, _ = tx.update(gc, state.critic_opt_state, state.critic_params)
    critic = optax.apply_updates(state.critic_params, u)
    ga = jax.grad(lambda p: ddpg.actor_loss(p, critic, batch, k_a)[0])(state.actor_params)
    u, _ = tx.update(ga, state.actor_opt_state, state.actor_params)
    actor = optax.apply_updates(state.actor_params, u)
    def close(a, b):
        return jax.tree.map(
            lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6), a, b
        )
    close(new.critic_params, critic)
    close(new.actor_params, actor)
    close(
        new.critic_target_params,
        jax.tree.map(lambda c, t: 0.01 * c + 0.99 * t, critic, state.critic_target_params),
    )
    assert int(new.num_updates) == 1
    assert {"critic_loss", "actor_loss", "critic_q1", "critic_target_q", "batch_reward"} <= set(
        metrics
    )


def test_update_vmapped_over_seeds_and_deterministic():
    ddpg, _, batch = _setup()
    keys = jax.random.split(jax.random.key(11), 2)
    states = jax.vmap(ddpg.init)(keys)
    batches = jax.tree.map(lambda x: jnp.stack([x, x[::-1]]), batch)
    upd = jax.jit(jax.vmap(ddpg.update))
    out, m = upd(states, batches, keys)
    out2, _ = upd(states, batches, keys)
    jax.tree.map(np.testing.assert_array_equal, out, out2)  # same key twice: identical
    update = jax.jit(ddpg.update)
    for s in range(2):

        def pick(t, s=s):
            return jax.tree.map(lambda x: x[s], t)

        alone, m_alone = update(pick(states), pick(batches), keys[s])
        jax.tree.map(
            lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6), pick(out), alone
        )
        np.testing.assert_allclose(m["critic_loss"][s], m_alone["critic_loss"], rtol=1e-5)


# ---- init_from ----
@pytest.mark.parametrize(
    "full,sync,init_critic",
    [(False, False, True), (True, False, True), (False, True, True), (False, False, False)],
)
def test_init_from(full, sync, init_critic):
    cfg = dataclasses.replace(CFG, sync_target_on_init=sync, init_critic=init_critic)
    ddpg = make_ddpg(cfg, D, A)
    pre, _ = ddpg.update(
        ddpg.init(jax.random.key(1)), _setup()[2], jax.random.key(2)
    )  # non-trivial opt state
    fresh = ddpg.init(jax.random.key(3))
    out = ddpg.init_from(fresh, pre, transfer_full_critic=full)
    def same(a, b):
        return jax.tree.map(np.testing.assert_array_equal, a, b)
    same(out.actor_params, pre.actor_params)
    if not init_critic:
        same(out.critic_params, fresh.critic_params)
    elif full:
        same(out.critic_params, pre.critic_params)
    else:
        same(out.critic_params["trunk"], pre.critic_params["trunk"])
        same(
            {k: out.critic_params[k] for k in ("Q1", "Q2")},
            {k: fresh.critic_params[k] for k in ("Q1", "Q2")},
        )
    same(out.critic_target_params, out.critic_params if sync else fresh.critic_target_params)
    same(out.actor_opt_state, fresh.actor_opt_state)
    same(out.critic_opt_state, fresh.critic_opt_state)


# ---- act ----
def test_act():
    ddpg, state, batch = _setup(4, 1)
    n = 4096
    obs = jnp.tile(batch.obs[:1], (n, 1))
    skill = jnp.tile(batch.skill[:1], (n, 1))
    mu = ddpg.act(state, obs, skill, jax.random.key(0), 10**6, eval_mode=True)
    want = np_actor(_np(state.actor_params), np.concatenate(_np([obs, skill]), -1))
    np.testing.assert_allclose(mu, want, rtol=1e-4, atol=1e-5)
    act = jax.jit(ddpg.act, static_argnames="eval_mode")
    a = np.asarray(act(state, obs, skill, jax.random.key(1), CFG.num_expl_steps, eval_mode=False))
    assert np.all(np.abs(a) <= 1 - 1e-6)
    inner = (
        np.abs(mu[0]) < 0.3
    )  # dims far from the bounds: unclipped noise with stddev 0.2 around mu
    np.testing.assert_allclose((a - mu).std(0)[inner], 0.2, rtol=0.1)
    np.testing.assert_allclose((a - mu).mean(0)[inner], 0.0, atol=0.02)
    assert (np.abs(a - mu) > 0.3).mean() > 0.05  # no noise clip when acting
    r = np.asarray(
        act(state, obs, skill, jax.random.key(1), CFG.num_expl_steps - 1, eval_mode=False)
    )
    assert np.all(np.abs(r) <= 1) and abs(r.mean()) < 0.05
    np.testing.assert_allclose(r.var(0), 1 / 3, rtol=0.1)  # U(-1, 1), independent of the policy


# ---- learning sanity ----
def test_learns_bandit():
    """Discount 0: Q must fit r(a) = -|a - 0.5|^2 and the actor must move mu to 0.5."""
    cfg = dataclasses.replace(CFG, hidden_dim=64, lr=3e-3, batch_size=128)
    ddpg = make_ddpg(cfg, 2, 2)
    state = ddpg.init(jax.random.key(0))

    def step(carry, _):
        state, key = carry
        key, k_obs, k_act, k_upd = jax.random.split(key, 4)
        obs = jax.random.normal(k_obs, (128, 2))
        action = jax.random.uniform(k_act, (128, 2), minval=-1, maxval=1)
        reward = -jnp.sum((action - 0.5) ** 2, -1)
        batch = Batch(obs, action, reward, jnp.zeros(128), obs, jnp.zeros((128, 0)))
        state, m = ddpg.update(state, batch, k_upd)
        return (state, key), m["critic_loss"]

    # 800 updates: at 400 the actor's tail outliers sat 0.156 from 0.5 on an AMD EPYC (0.058 at 800), a
    # margin that depends on the CPU's matmul rounding.
    (state, _), losses = jax.jit(lambda s: jax.lax.scan(step, (s, jax.random.key(1)), length=800))(
        state
    )
    assert float(losses[-20:].mean()) < 0.1 * float(losses[:20].mean())
    obs = jax.random.normal(jax.random.key(2), (64, 2))
    mu = ddpg.act(state, obs, jnp.zeros((64, 0)), jax.random.key(0), 0, eval_mode=True)
    np.testing.assert_allclose(np.asarray(mu), 0.5, atol=0.15)


# ---- TF32 emulation (matmul_precision "tf32-emulated": what the GPU's default precision does, on CPU) ----
def test_round_to_tf32_keeps_10_mantissa_bits_ties_to_even():
    from urlb_jax.networks import round_to_tf32

    ulp = 2.0**-10  # TF32's spacing just above 1.0
    x = np.array([1.0, 1 + ulp, 1 + 0.5 * ulp, 1 + 1.5 * ulp, 1 + 0.75 * ulp, -3.0 - 0.25 * ulp], np.float32)
    np.testing.assert_array_equal(np.asarray(round_to_tf32(jnp.asarray(x))),
                                  np.array([1.0, 1 + ulp, 1.0, 1 + 2 * ulp, 1 + ulp, -3.0], np.float32))
    r = np.asarray(round_to_tf32(jax.random.normal(jax.random.key(0), (4096,))))
    assert (r.view(np.uint32) & 0x1FFF == 0).all()  # the 13 low mantissa bits are gone
    v = np.asarray(jax.random.normal(jax.random.key(0), (4096,)))
    rel = np.abs(r - v) / np.abs(v)
    assert rel.max() <= 2.0**-11 * (1 + 1e-6) and rel.mean() > 2.0**-14  # half an ulp at most, and it rounds


def test_tf32_emulated_dense_rounds_forward_and_backward_operands():
    from urlb_jax.networks import round_to_tf32, tf32_emulated_dot_general

    k = jax.random.split(jax.random.key(1), 3)
    x, w, g = (jax.random.normal(k[0], (8, 64)), jax.random.normal(k[1], (64, 16)),
               jax.random.normal(k[2], (8, 16)))
    dn = (((1,), (0,)), ((), ()))
    y, vjp = jax.vjp(lambda a, b: tf32_emulated_dot_general(a, b, dn), x, w)
    r64 = lambda t: np.asarray(round_to_tf32(t), np.float64)  # noqa: E731
    np.testing.assert_allclose(y, r64(x) @ r64(w), rtol=1e-5, atol=1e-5)
    dx, dw = vjp(g)
    np.testing.assert_allclose(dx, r64(g) @ r64(w).T, rtol=1e-5, atol=1e-5)  # the GPU's backward GEMMs
    np.testing.assert_allclose(dw, r64(x).T @ r64(g), rtol=1e-5, atol=1e-5)
    exact = np.asarray(x, np.float64) @ np.asarray(w, np.float64)
    assert np.abs(np.asarray(y) - exact).max() > 1e-4  # not float32's answer (errors ~1e-6 here)


def test_tf32_emulated_ddpg_has_the_same_params_and_nearly_the_same_update():
    ddpg, state, batch = _setup()
    tf32 = make_ddpg(dataclasses.replace(CFG, matmul_precision="tf32-emulated"), D, A)
    assert jax.tree.structure(tf32.init(jax.random.key(0))) == jax.tree.structure(state)
    key = jax.random.key(3)
    new, m = jax.jit(ddpg.update)(state, batch, key)
    new_tf32, m_tf32 = jax.jit(tf32.update)(state, batch, key)
    np.testing.assert_allclose(m_tf32["critic_loss"], m["critic_loss"], rtol=2e-2)
    assert m_tf32["critic_loss"] != m["critic_loss"]  # the rounding reaches the losses
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, atol=1e-3), new_tf32.critic_params,
                 new.critic_params)
