"""ProtoRL, SMM, DIAYN and APS against independent numpy ports of the SPEC §5.5-5.8 formulas."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.aps import solve_task
from agents.base import make_method
from agents.proto import sinkhorn_knopp
from urlb_jax.types import Batch

B, D, A = 32, 6, 2
SMALL = {
    "proto": {"pred_dim": 8, "proj_dim": 16, "num_protos": 16, "queue_size": 64},
    "smm": {"hidden_dim": 32, "vae_hidden_dim": 16, "code_dim": 8},
    "diayn": {"hidden_dim": 32},
    "aps": {"hidden_dim": 32},
}
TOL = {"rtol": 1e-4, "atol": 1e-5}


def make_batch(method, seed=0, b=B):
    rng = np.random.default_rng(seed)
    keys = jax.random.split(jax.random.key(seed), b)
    skill = jax.vmap(method.sample_skill)(keys) if method.skill_dim else jnp.zeros((b, 0))
    def f(*s):
        return jnp.asarray(rng.normal(size=s), jnp.float32)
    return Batch(obs=f(b, D), action=f(b, A), reward=f(b), discount=jnp.ones(b), next_obs=f(b, D),
                 skill=skill)


# ---- numpy references --------------------------------------------------------------------------------------


def np_(x):
    return np.asarray(x, np.float64)


def np_dense(p, x):
    return x @ np_(p["kernel"]) + (np_(p["bias"]) if "bias" in p else 0.0)


def np_mlp(p, x):
    n = len(p)
    for i in range(n):
        x = np_dense(p[f"Dense_{i}"], x)
        if i < n - 1:
            x = np.maximum(x, 0.0)
    return x


def np_normalize(x, axis=-1):
    return x / np.maximum(np.linalg.norm(x, axis=axis, keepdims=True), 1e-12)


def np_log_softmax(x, axis=-1):
    m = x.max(axis=axis, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(axis=axis, keepdims=True))


def np_sinkhorn(scores, iters=3):
    q = np.exp(scores - scores.max()).T  # [K, B]
    q /= q.sum()
    k, b = q.shape
    for _ in range(iters):
        q *= (1.0 / k / q.sum(axis=1))[:, None]
        q *= (1.0 / b / q.sum(axis=0))[None, :]
    q /= q.sum(axis=0, keepdims=True)
    return q.T


def np_pbe(rep, k=12, clip=1e-4):
    """URLB PBE with avg + rms from the initial RMS (M 0, S 1, n 1e-4); self included."""
    dist = np.linalg.norm(rep[:, None] - rep[None], axis=-1)
    knn = np.sort(dist, axis=1)[:, :k].reshape(-1, 1)
    n, b = 1e-4, knn.shape[0]
    mean = 0.0 + (knn.mean() - 0.0) * b / (n + b)
    x = np.maximum(knn / mean - clip, 0.0).reshape(-1, k).mean(axis=1)
    return np.log(1.0 + x)


def ce(logits, labels):
    return -np_log_softmax(logits)[np.arange(len(labels)), labels]


# ---- ProtoRL ----------------------------------------------------------------------------------------------


def test_sinkhorn_matches_numpy():
    scores = np.random.default_rng(1).normal(size=(B, 16)) * 5.0
    q = np.asarray(sinkhorn_knopp(jnp.asarray(scores, jnp.float32)))
    np.testing.assert_allclose(q, np_sinkhorn(scores), **TOL)
    np.testing.assert_allclose(q.sum(axis=1), 1.0, rtol=1e-5)


@pytest.mark.parametrize("fix, tau_fix", [(True, False), (False, False), (True, True)])
def test_proto_loss_queue_and_reward(fix, tau_fix):
    cfg = SMALL["proto"]
    m = make_method("proto", D, A, queue_ptr_fix=fix, candidate_softmax_tau=tau_fix, **cfg)
    s0 = m.init(jax.random.key(0))
    batch = make_batch(m)
    obs, nobs = np_(batch.obs), np_(batch.next_obs)

    # loss on the pre-update params, with the prototype rows normalised first
    p = jax.tree.map(np_, s0.params)
    c = np_normalize(p["protos"], axis=1)
    s = np_normalize(np_mlp(p["projector"], np_dense(p["predictor"], obs)))
    t = np_normalize(np_dense(jax.tree.map(np_, s0.predictor_target), nobs))
    loss = -np.mean(np.sum(np_sinkhorn(t @ c.T / 0.1) * np_log_softmax(s @ c.T / 0.1), axis=1))
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(1))
    np.testing.assert_allclose(metrics["repr_loss"], loss, **TOL)
    tgt = 0.05 * np_(s1.params["predictor"]["kernel"]) + 0.95 * np_(s0.params["predictor"]["kernel"])
    np.testing.assert_allclose(s1.predictor_target["kernel"], tgt, **TOL)

    reward = jax.jit(m.reward)
    queue, ptr, state = np.zeros((cfg["queue_size"], cfg["pred_dim"])), 0, s1
    k_protos = cfg["num_protos"]
    for i in range(5):
        key = jax.random.key(10 + i)
        p = jax.tree.map(np_, state.params)
        c = np_normalize(p["protos"], axis=1)
        z = np_normalize(np_dense(p["predictor"], nobs))
        scores = (z @ c.T).T  # [K, B], softmax over the batch, no temperature (URLB quirk) ...
        if tau_fix:
            scores = scores / 0.1  # ... or the loss's temperature
        cand = np.asarray(jax.random.categorical(key, jnp.asarray(scores, jnp.float32), axis=1))
        queue[ptr:ptr + k_protos] = z[cand]
        if fix:
            ptr = (ptr + k_protos) % cfg["queue_size"]
        r_np = np.sort(np.linalg.norm(z[:, None] - queue[None], axis=-1), axis=1)[:, 2]

        state, r = reward(state, batch, key)
        np.testing.assert_allclose(state.queue, queue, **TOL)
        assert int(state.queue_ptr) == ptr
        np.testing.assert_allclose(r, r_np, **TOL)
        np.testing.assert_allclose(np.linalg.norm(state.params["protos"], axis=1), 1.0, rtol=1e-5)
    assert ptr == (16 if fix else 0)  # 5 writes of 16 into 64 slots wrap to 16
    if not fix:
        assert np.all(np.asarray(state.queue)[k_protos:] == 0.0)


# ---- SMM --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("paper_sign", [False, True])
def test_smm_terms(paper_sign):
    cfg = SMALL["smm"]
    m = make_method("smm", D, A, paper_disc_sign=paper_sign, **cfg)
    s0 = m.init(jax.random.key(0))
    batch = make_batch(m)
    key = jax.random.key(3)
    s1, metrics = jax.jit(m.update)(s0, batch, key)
    _, r = jax.jit(m.reward)(s1, batch, jax.random.key(99))

    obs, z = np_(batch.obs), np_(batch.skill)
    x = np.concatenate([obs, z], axis=1)
    v = jax.tree.map(np_, s0.vae)
    eps = np_(jax.random.normal(key, (B, cfg["code_dim"])))
    h = np.maximum(np_mlp(v["enc"], x), 0.0)
    mu, logvar = np_dense(v["enc_mu"], h), np_dense(v["enc_logvar"], h)
    x_hat = np_mlp(v["dec"], eps * np.exp(0.5 * logvar) + mu)
    kle = np.mean(-0.5 * np.sum(1 + logvar - mu**2 - np.exp(logvar), axis=1))
    err = (x - x_hat) ** 2
    h_s_z = err.sum(axis=1)
    h_z_s = ce(np_mlp(jax.tree.map(np_, s0.disc), obs), z.argmax(axis=1))
    np.testing.assert_allclose(metrics["loss_vae"], 0.5 * kle + err.mean(), **TOL)
    np.testing.assert_allclose(metrics["loss_pred"], h_z_s.mean(), **TOL)
    sign = -1.0 if paper_sign else 1.0
    np.testing.assert_allclose(r, h_s_z + np.log(4) + sign * h_z_s, **TOL)


# ---- DIAYN ------------------------------------------------------------------------------------------------


def test_diayn_loss_and_reward():
    m = make_method("diayn", D, A, **SMALL["diayn"])
    s0 = m.init(jax.random.key(0))
    batch = make_batch(m)
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(1))
    _, r = jax.jit(m.reward)(s1, batch, jax.random.key(2))
    nobs, z = np_(batch.next_obs), np.asarray(batch.skill).argmax(axis=1)
    np.testing.assert_allclose(metrics["diayn_loss"], ce(np_mlp(jax.tree.map(np_, s0.params), nobs), z).mean(),
                               **TOL)
    logq = -ce(np_mlp(jax.tree.map(np_, s1.params), nobs), z)  # after the update
    np.testing.assert_allclose(r, logq - np.log(1 / 16), **TOL)


# ---- APS --------------------------------------------------------------------------------------------------


def test_aps_loss_and_reward():
    m = make_method("aps", D, A, **SMALL["aps"])
    s0 = m.init(jax.random.key(0))
    batch = make_batch(m)
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(1))
    s2, r = jax.jit(m.reward)(s1, batch, jax.random.key(2))
    nobs, w = np_(batch.next_obs), np_(batch.skill)
    loss = -np.mean(np.sum(w * np_normalize(np_mlp(jax.tree.map(np_, s0.params), nobs)), axis=1))
    np.testing.assert_allclose(metrics["aps_loss"], loss, **TOL)
    rep = np_mlp(jax.tree.map(np_, s1.params), nobs)
    r_np = np_pbe(rep) + np.sum(w * rep / np.linalg.norm(rep, axis=1, keepdims=True), axis=1)
    np.testing.assert_allclose(r, r_np, **TOL)
    assert float(s2.rms.count) == pytest.approx(1e-4 + B * 12)


@pytest.mark.parametrize("reversed_lstsq", [True, False])
def test_aps_regress_skill(reversed_lstsq):
    m = make_method("aps", D, A, reversed_lstsq=reversed_lstsq, **SMALL["aps"])
    s0 = m.init(jax.random.key(0))
    rng = np.random.default_rng(5)
    obs, r = rng.normal(size=(64, D)), rng.normal(size=64)
    w = jax.jit(m.regress_skill)(s0, jnp.asarray(obs, jnp.float32), jnp.asarray(r, jnp.float32),
                                 jax.random.key(0))
    phi = np_normalize(np_mlp(jax.tree.map(np_, s0.params), obs))
    if reversed_lstsq:  # URLB: torch.linalg.lstsq(r, phi) solves r w ~ phi
        w_np = np.linalg.lstsq(r[:, None], phi, rcond=None)[0][0]
    else:
        w_np = np.linalg.lstsq(phi, r, rcond=None)[0]
    np.testing.assert_allclose(w, w_np / np.linalg.norm(w_np), rtol=1e-3, atol=1e-4)
    assert w.shape == (10,)
    # all-zero rewards give w = 0, not NaN
    assert np.all(np.isfinite(solve_task(jnp.asarray(phi, jnp.float32), jnp.zeros(64), reversed_lstsq)))


@pytest.mark.parametrize("transfer", [False, True])
def test_aps_finetune_state(transfer):
    m = make_method("aps", D, A, transfer_sf=transfer, **SMALL["aps"])
    pre, fresh = m.init(jax.random.key(0)), m.init(jax.random.key(1))
    assert m.finetune_state(pre, fresh) is (pre if transfer else fresh)


# ---- shared contract --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["proto", "smm", "diayn", "aps"])
def test_jit_vmap_shapes_finite(name):
    m = make_method(name, D, A, **SMALL[name])
    batch = make_batch(m)
    keys = jax.random.split(jax.random.key(0), 2)

    def step(key, batch):  # one pipeline step: init, aux update, intrinsic reward
        k_init, k_upd, k_rew = jax.random.split(key, 3)
        mstate, metrics = m.update(m.init(k_init), batch, k_upd)
        return m.reward(mstate, batch, k_rew)[1], metrics

    r, metrics = jax.jit(jax.vmap(step, in_axes=(0, None)))(keys, batch)
    assert r.shape == (2, B)
    assert np.all(np.isfinite(r))
    assert not np.allclose(r[0], r[1])  # the seeds differ
    for v in metrics.values():
        assert v.shape == (2,) and np.all(np.isfinite(v))


@pytest.mark.parametrize("name,dim,every,ft_every", [("proto", 0, 0, 0), ("smm", 4, 0, 0),
                                                     ("diayn", 16, 50, 50), ("aps", 10, 5, 5)])
def test_skills(name, dim, every, ft_every):
    m = make_method(name, D, A, **SMALL[name])
    assert (m.skill_dim, m.skill_every, m.finetune_skill_every) == (dim, every, ft_every)
    assert m.critic_dim == (10 if name == "aps" else 1)
    assert m.transfer_full_critic == (name == "proto")
    assert (m.regress_skill is not None) == (name == "aps")
    z = np.asarray(jax.vmap(m.sample_skill)(jax.random.split(jax.random.key(0), 400)))
    assert z.shape == (400, dim)
    if name in ("smm", "diayn"):
        assert np.all(z.sum(axis=1) == 1.0) and np.all((z == 0.0) | (z == 1.0))
        assert len(np.unique(z.argmax(axis=1))) == dim
    elif name == "aps":
        np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)


@pytest.mark.parametrize("name", ["proto", "smm", "diayn", "aps"])
def test_unknown_hparam(name):
    with pytest.raises(ValueError, match="valid"):
        make_method(name, D, A, not_a_param=1)


def test_every_method_declares_its_hyperparameters():
    # method_hparam_names is what lets `--preset smoke-pixels --method none` drop ICM's hidden_dim (urlb_jax.cli)
    from agents.base import METHODS, method_hparam_names

    for name in sorted(METHODS):
        assert method_hparam_names(name) is not None, name
    assert method_hparam_names("none") == ()
    assert "hidden_dim" in method_hparam_names("icm") and "hidden_dim" not in method_hparam_names("proto")
    with pytest.raises(ValueError, match="'none'; it takes no hyperparameters"):
        make_method("none", D, A, hidden_dim=32)
