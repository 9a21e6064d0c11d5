"""Knowledge-based methods (ICM, Disagreement, RND, APT(ICM), APT(Ind)) against numpy ports of SPEC §5.1-5.4.

Each method's loss (before its Adam step) and intrinsic reward (after it) are recomputed in float64 numpy from the
parameters that the jax code holds, with the formulas written out again here.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.base import METHODS, make_method
from agents.pbe import pbe_reward
from urlb_jax.running_stats import rms_init, rms_update
from urlb_jax.types import Batch

B, D, A, H, REP = 32, 6, 3, 32, 16
SMALL = {
    "icm": {"hidden_dim": H},
    "disagreement": {"hidden_dim": H},
    "rnd": {"hidden_dim": H, "rnd_rep_dim": REP},
    "apt": {"hidden_dim": H, "icm_rep_dim": REP},
    "apt_ind": {},
}
RTOL, ATOL = 2e-4, 2e-5


def make_batch(seed: int, outlier: bool = False) -> Batch:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(B, D)).astype(np.float32)
    if outlier:  # BatchNorm puts this row at ~sqrt(B - 1) > 5, so RND's clamp acts
        obs[0, 0] = 100.0
    action = np.tanh(rng.normal(size=(B, A))).astype(np.float32)
    next_obs = (obs + 0.3 * rng.normal(size=(B, D))).astype(np.float32)
    return Batch(
        jnp.asarray(obs),
        jnp.asarray(action),
        jnp.zeros(B),
        jnp.ones(B),
        jnp.asarray(next_obs),
        jnp.zeros((B, 0)),
    )


def to_np(tree):
    return jax.tree.map(lambda x: np.asarray(x, np.float64), tree)


def np_batch(batch):
    return (
        np.asarray(batch.obs, np.float64),
        np.asarray(batch.action, np.float64),
        np.asarray(batch.next_obs, np.float64),
    )


# ---- numpy references -------------------------------------------------------------------------------------------


def mlp_np(p, x):
    """Dense_0 .. Dense_n with ReLU between (flax MLP naming)."""
    n = len(p)
    for i in range(n):
        x = x @ p[f"Dense_{i}"]["kernel"] + p[f"Dense_{i}"]["bias"]
        if i < n - 1:
            x = np.maximum(x, 0.0)
    return x


def norm_np(x):
    return np.sqrt(np.sum(x**2, axis=-1))


def icm_errors_np(p, obs, action, next_obs):
    fwd = norm_np(next_obs - mlp_np(p["forward_net"], np.concatenate([obs, action], -1)))
    bwd = norm_np(action - np.tanh(mlp_np(p["backward_net"], np.concatenate([obs, next_obs], -1))))
    return fwd, bwd


def rms_np(stats, x):
    """SPEC §5.3 RMS over axis 0; stats = (M, S, n)."""
    m, s, n = stats
    b = x.shape[0]
    delta = x.mean(0) - m
    m_new = m + delta * b / (n + b)
    s_new = (s * n + x.var(0, ddof=1) * b + delta**2 * n * b / (n + b)) / (n + b)
    return m_new, s_new, n + b


def pbe_np(stats, rep, k, avg, use_rms, clip, include_self=True):
    """SPEC §5.4 PBE by brute force: per-row sorted distances, self included (or not)."""
    b = rep.shape[0]
    knn = np.zeros((b, k))
    for i in range(b):
        d = [np.sqrt(np.sum((rep[i] - rep[j]) ** 2)) for j in range(b) if include_self or j != i]
        knn[i] = np.sort(d)[:k]
    x = knn.reshape(-1, 1) if avg else knn[:, -1:]
    if use_rms:
        stats = rms_np(stats, x)
        x = x / stats[0]
    if clip >= 0.0:
        x = np.maximum(x - clip, 0.0)
    if avg:
        x = x.reshape(b, k).mean(1, keepdims=True)
    return stats, np.log(1.0 + x)[:, 0]


def rms_init_np():
    return np.zeros(1), np.ones(1), 1e-4


def check_rms(rms, stats):
    np.testing.assert_allclose(rms.mean, stats[0], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(rms.var, stats[1], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(rms.count, stats[2], rtol=1e-6)


# ---- per-method formulas ----------------------------------------------------------------------------------------


def test_icm_matches_numpy():
    m = make_method("icm", D, A, hidden_dim=H, icm_scale=0.5)
    batch = make_batch(0)
    obs, act, nobs = np_batch(batch)
    s0 = m.init(jax.random.key(1))
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(2))
    fwd, bwd = icm_errors_np(to_np(s0.params)["params"], obs, act, nobs)
    np.testing.assert_allclose(metrics["icm_loss"], fwd.mean() + bwd.mean(), rtol=RTOL)
    _, r = jax.jit(m.reward)(s1, batch, jax.random.key(3))
    fwd1, _ = icm_errors_np(to_np(s1.params)["params"], obs, act, nobs)  # after the update
    np.testing.assert_allclose(r, np.log(1.0 + 0.5 * fwd1), rtol=RTOL, atol=ATOL)
    assert not np.allclose(fwd1, fwd)


def test_icm_paper_architecture_has_two_hidden_layers():
    m = make_method("icm", D, A, hidden_dim=H, paper_architecture=True)
    p = m.init(jax.random.key(0)).params["params"]
    assert set(p["forward_net"]) == {"Dense_0", "Dense_1", "Dense_2"}
    assert p["forward_net"]["Dense_2"]["kernel"].shape == (H, D)


def disagreement_preds_np(p, obs, action):
    x = np.concatenate([obs, action], -1)
    n_models = p["Dense_0"]["kernel"].shape[0]
    return np.stack(
        [mlp_np(jax.tree.map(lambda a, i=i: a[i], p), x) for i in range(n_models)]
    )  # [M, B, D]


def test_disagreement_matches_numpy():
    m = make_method("disagreement", D, A, hidden_dim=H)
    batch = make_batch(0)
    obs, act, nobs = np_batch(batch)
    s0 = m.init(jax.random.key(1))
    p0 = to_np(s0.params)["params"]
    # PyTorch default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases, independent per model.
    assert p0["Dense_0"]["kernel"].shape == (5, D + A, H)
    for name, fan_in in (("Dense_0", D + A), ("Dense_1", H)):
        for leaf in ("kernel", "bias"):
            assert np.abs(p0[name][leaf]).max() <= 1.0 / np.sqrt(fan_in) + 1e-7
    assert np.abs(p0["Dense_0"]["bias"]).max() > 0.3 / np.sqrt(D + A)
    assert not np.allclose(p0["Dense_0"]["kernel"][0], p0["Dense_0"]["kernel"][1])
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(2))
    loss = norm_np(nobs[None] - disagreement_preds_np(p0, obs, act)).mean()
    np.testing.assert_allclose(metrics["disagreement_loss"], loss, rtol=RTOL)
    _, r = jax.jit(m.reward)(s1, batch, jax.random.key(3))
    preds = disagreement_preds_np(to_np(s1.params)["params"], obs, act)
    np.testing.assert_allclose(r, preds.var(0, ddof=1).mean(-1), rtol=RTOL, atol=ATOL)


def rnd_error_np(pred, targ, obs):
    x = (obs - obs.mean(0)) / np.sqrt(obs.var(0) + 1e-5)
    x = np.clip(x, -5.0, 5.0)
    return np.mean((mlp_np(targ, x) - mlp_np(pred, x)) ** 2, axis=-1)


def test_rnd_matches_numpy_over_updates():
    m = make_method("rnd", D, A, hidden_dim=H, rnd_rep_dim=REP, rnd_scale=2.0)
    state = m.init(jax.random.key(1))
    targ = to_np(state.target)["params"]
    assert not np.allclose(
        targ["Dense_0"]["kernel"], to_np(state.predictor)["params"]["Dense_0"]["kernel"]
    )
    update, reward = jax.jit(m.update), jax.jit(m.reward)
    stats = rms_init_np()
    for i in range(3):
        batch = make_batch(10 + i, outlier=True)
        obs, _, _ = np_batch(batch)
        pred0 = to_np(state.predictor)["params"]
        state, metrics = update(state, batch, jax.random.key(i))
        np.testing.assert_allclose(
            metrics["rnd_loss"], rnd_error_np(pred0, targ, obs).mean(), rtol=RTOL
        )
        state, r = reward(state, batch, jax.random.key(i))
        e = rnd_error_np(to_np(state.predictor)["params"], targ, obs)
        stats = rms_np(stats, e[:, None])
        check_rms(state.rms, stats)
        np.testing.assert_allclose(r, 2.0 * e / (np.sqrt(stats[1][0]) + 1e-8), rtol=RTOL, atol=ATOL)
    np.testing.assert_array_equal(
        to_np(state.target)["params"]["Dense_2"]["kernel"], targ["Dense_2"]["kernel"]
    )


def apt_trunk_np(p, x):
    h = x @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
    ln = p["LayerNorm_0"]
    h = (h - h.mean(-1, keepdims=True)) / np.sqrt(h.var(-1, keepdims=True) + 1e-5) * ln[
        "scale"
    ] + ln["bias"]
    return np.tanh(h)


def test_apt_matches_numpy():
    m = make_method("apt", D, A, hidden_dim=H, icm_rep_dim=REP)
    batch = make_batch(0)
    obs, act, nobs = np_batch(batch)
    s0 = m.init(jax.random.key(1))
    s1, metrics = jax.jit(m.update)(s0, batch, jax.random.key(2))
    p0 = to_np(s0.icm.params)["params"]
    rep, next_rep = apt_trunk_np(p0["trunk"], obs), apt_trunk_np(p0["trunk"], nobs)
    fwd, bwd = icm_errors_np(p0, rep, act, next_rep)  # losses in trunk space
    np.testing.assert_allclose(metrics["icm_loss"], fwd.mean() + bwd.mean(), rtol=RTOL)
    s2, r = jax.jit(m.reward)(s1, batch, jax.random.key(3))
    rep1 = apt_trunk_np(to_np(s1.icm.params)["params"]["trunk"], obs)  # trunk(s) after the update
    stats, r_np = pbe_np(rms_init_np(), rep1, k=12, avg=True, use_rms=False, clip=0.0)
    np.testing.assert_allclose(r, r_np, rtol=RTOL, atol=ATOL)
    check_rms(s2.rms, stats)  # knn_rms False: untouched


def test_apt_ind_matches_numpy_over_calls():
    m = make_method("apt_ind", D, A)
    state = m.init(jax.random.key(0))
    reward = jax.jit(m.reward)
    stats = rms_init_np()
    for i in range(3):
        batch = make_batch(20 + i)
        state, metrics = m.update(state, batch, jax.random.key(i))
        assert metrics == {}
        state, r = reward(state, batch, jax.random.key(i))
        stats, r_np = pbe_np(
            stats, np_batch(batch)[2], k=12, avg=True, use_rms=True, clip=1e-4
        )  # rep = next_obs
        np.testing.assert_allclose(r, r_np, rtol=RTOL, atol=ATOL)
        check_rms(state, stats)


# ---- running stats and PBE --------------------------------------------------------------------------------------


def test_rms_formula_over_updates():
    rng = np.random.default_rng(0)
    rms, stats = rms_init((2,)), (np.zeros(2), np.ones(2), 1e-4)
    xs = []
    for b in (5, 17, 3, 40):
        x = rng.normal(3.0, 2.0, size=(b, 2))
        xs.append(x)
        rms = rms_update(rms, jnp.asarray(x, jnp.float32))
        stats = rms_np(stats, x)
        check_rms(rms, stats)
    np.testing.assert_allclose(
        rms.mean, np.concatenate(xs).mean(0), rtol=1e-4
    )  # the 1e-4 prior is negligible


@pytest.mark.parametrize("knn_avg", [True, False])
@pytest.mark.parametrize("knn_rms", [True, False])
@pytest.mark.parametrize("knn_clip", [-1.0, 0.0, 0.5])
@pytest.mark.parametrize("include_self", [True, False])
def test_pbe_matches_brute_force(knn_avg, knn_rms, knn_clip, include_self):
    rng = np.random.default_rng(0)
    k = 5
    fn = jax.jit(lambda rms, rep: pbe_reward(rms, rep, k, knn_avg, knn_rms, knn_clip, include_self))
    rms, stats = rms_init((1,)), rms_init_np()
    for _ in range(2):  # the second call sees the running mean of the first
        rep = rng.normal(size=(20, 4)).astype(np.float32)
        rms, r = fn(rms, jnp.asarray(rep))
        stats, r_np = pbe_np(
            stats, rep.astype(np.float64), k, knn_avg, knn_rms, knn_clip, include_self
        )
        np.testing.assert_allclose(r, r_np, rtol=RTOL, atol=ATOL)
        check_rms(rms, stats)


# ---- generic properties -----------------------------------------------------------------------------------------

LOSS_KEY = {
    "icm": "icm_loss",
    "disagreement": "disagreement_loss",
    "rnd": "rnd_loss",
    "apt": "icm_loss",
}


@pytest.mark.parametrize("name", sorted(LOSS_KEY))
def test_update_reduces_loss(name):
    m = make_method(name, D, A, **SMALL[name], lr=1e-3)
    batch = make_batch(0)
    update = jax.jit(m.update)
    state = m.init(jax.random.key(0))
    losses = []
    for i in range(20):
        state, metrics = update(state, batch, jax.random.key(i))
        losses.append(float(metrics[LOSS_KEY[name]]))
    assert losses[1] < losses[0] and losses[-1] < 0.95 * losses[0], losses


@pytest.mark.parametrize("name", sorted(SMALL))
def test_jit_vmap_two_seeds(name):
    m = make_method(name, D, A, **SMALL[name])
    batch = make_batch(0)
    keys = jax.random.split(jax.random.key(0), 2)

    @jax.jit
    def run(keys):
        state = jax.vmap(m.init)(keys)
        state, metrics = jax.vmap(m.update, in_axes=(0, None, 0))(state, batch, keys)
        state, r = jax.vmap(m.reward, in_axes=(0, None, 0))(state, batch, keys)
        return state, metrics, r

    _state, metrics, r = run(keys)
    assert r.shape == (2, B) and r.dtype == jnp.float32
    assert np.all(np.isfinite(r))
    assert all(np.all(np.isfinite(v)) and v.shape == (2,) for v in metrics.values())
    if name != "apt_ind":  # two seeds, two different inits
        assert not np.allclose(r[0], r[1])
    _, _, r_again = run(keys)
    np.testing.assert_array_equal(r, r_again)


def test_make_method_and_unknown_hparams():
    m = make_method("icm", D, A, hidden_dim=H)
    assert m.name == "icm" and m.skill_dim == 0
    for name in SMALL:
        assert name in METHODS
        with pytest.raises(ValueError, match="valid"):
            make_method(name, D, A, not_a_param=1)
    with pytest.raises(ValueError, match="icm_scale"):
        make_method("icm", D, A, icm_sclae=1.0)
