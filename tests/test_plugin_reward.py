"""A user-written intrinsic reward (agents/example_novelty.py) plugs into the pipeline unchanged."""
import jax
import jax.numpy as jnp
import numpy as np

import agents.example_novelty  # noqa: F401  (registers "novelty")
from agents.base import make_method
from urlb_jax import config
from urlb_jax.pipeline import Pipeline, seed_keys
from urlb_jax.types import Batch


def test_novelty_reward_matches_its_formula():
    m = make_method("novelty", 3, 2, scale=2.0)
    x = jax.random.normal(jax.random.PRNGKey(0), (16, 3))
    batch = Batch(x, jnp.zeros((16, 2)), jnp.zeros(16), jnp.ones(16), x + 1.0, jnp.zeros((16, 0)))
    state, r = m.reward(m.init(jax.random.PRNGKey(1)), batch, jax.random.PRNGKey(2))
    nxt = np.asarray(batch.next_obs, np.float64)
    n0, b = 1e-4, 16
    mean = nxt.mean(0) * b / (n0 + b)
    var = (n0 + nxt.var(0, ddof=1) * b + nxt.mean(0) ** 2 * n0 * b / (n0 + b)) / (n0 + b)
    want = 2.0 * np.log1p(np.linalg.norm((nxt - mean) / np.sqrt(var + 1e-8), axis=-1))
    np.testing.assert_allclose(np.asarray(r), want, rtol=1e-4)


def test_novelty_traces_through_the_whole_pipeline():
    cfg = config.smoke(method="novelty", num_seeds=2)
    pipe = Pipeline(cfg)
    ls = jax.eval_shape(jax.vmap(pipe.init_pretrain), seed_keys(cfg))
    out, metrics = jax.eval_shape(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), ls, jnp.int32(0))
    assert metrics["intr_reward"].shape == (2,)
    assert jax.tree.structure(out) == jax.tree.structure(ls)
