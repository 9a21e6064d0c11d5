"""envs/elliptic_hessian.py: the Newton Hessian under elliptic cones by blocks equals MJX's dense one.

Jaco is the only URLB domain with elliptic cones (dm_control's manipulation option block); walker and quadruped
are pyramidal and go to MJX's own function.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import solver

import envs
from envs import elliptic_hessian, jaco


@pytest.fixture(scope="module")
def jaco_env():
    return envs.make("jaco_reach_top_left")


@pytest.fixture(scope="module")
def jaco_contact_states(jaco_env):
    """6 MjData where the robot touches the floor or the Duplo in dm_control's model (every 10th of the first
    60 found by MuJoCo C rollouts of held random actions from the bank, scripts/jaco_contact_parity.py), plus
    N(0, 1) rad/s on every dof so that contacts slide: the cones' middle zone, the only place where the cone
    Hessian is non-zero (at rest they stick and it is 0)."""
    from tests.test_envs_jaco import _load_script

    script = _load_script("jaco_contact_parity")
    states = script.contact_states(jaco.load_dm_control_model(), episodes=12, hold=25, max_states=60, seed=0)[::10]
    assert len(states) == 6
    m, rng = jaco_env.mj_model, np.random.default_rng(0)
    datas = []
    for qpos, qvel, ctrl, _ in states:
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel + rng.normal(0.0, 1.0, m.nv), ctrl
        datas.append(d)
    return datas


def _stacked_mjx_data(mj_model, datas):
    return jax.tree.map(lambda *x: jnp.stack(x), *[mjx.put_data(mj_model, d) for d in datas])


def _forward(mjx_model, data, hessian: str):
    """jit(vmap(mjx.forward)) traced with the block Hessian or MJX's dense one; the envs default restored."""
    elliptic_hessian.use(hessian)
    try:  # a new function each call, so each is traced under the gradient installed now
        return jax.jit(lambda d: jax.vmap(mjx.forward, in_axes=(None, 0))(mjx_model, d))(data)
    finally:
        elliptic_hessian.use("blocks")


@pytest.fixture(scope="module")
def jaco_contact_data(jaco_env, jaco_contact_states):
    return _stacked_mjx_data(jaco_env.mj_model, jaco_contact_states)


@pytest.fixture(scope="module")
def forward_by_blocks(jaco_env, jaco_contact_data):
    """jit(vmap(mjx.forward)) of the contact states under the block Hessian (the envs default)."""
    return _forward(jaco_env.mjx_model, jaco_contact_data, "blocks")


def test_envs_installs_the_block_hessian():
    assert elliptic_hessian.installed()
    assert solver._update_gradient is elliptic_hessian.update_gradient


def test_unknown_hessian_names_the_choices():
    with pytest.raises(ValueError, match="blocks.*dense"):
        elliptic_hessian.use("sparse")
    assert elliptic_hessian.installed()


def test_cone_blocks_cover_each_cone_row_once(jaco_env):
    d = mjx.make_data(jaco_env.mjx_model)
    dim, address = np.asarray(d._impl.contact.dim), np.asarray(d._impl.contact.efc_address)
    blocks = elliptic_hessian.cone_blocks(dim, address)
    cones = np.concatenate([c for c, _ in blocks])
    rows = np.concatenate([r.ravel() for _, r in blocks])
    assert sorted(cones) == list(range(int((dim > 1).sum())))  # every cone once
    assert len(set(rows)) == len(rows) == int(dim[dim > 1].sum())  # its condim rows, no row twice
    assert {r.shape[1] for _, r in blocks} == set(np.unique(dim[dim > 1]))


def test_gradient_equals_mjx_dense_for_any_cone_hessian(jaco_env, forward_by_blocks):
    """Random per-cone PSD Hessians and a random active set (inputs MJX's function accepts), one jaco state:
    M / grad by blocks equals MJX's dense construction to float32 rounding."""
    m = jaco_env.mjx_model
    contexts = jax.jit(jax.vmap(lambda d: solver.Context.create(m, d, grad=False)))(forward_by_blocks)
    # at the solution most states have sliding cones (MJX's own h non-zero), so the forward test sees them too
    assert (jnp.abs(contexts.h).max(axis=(1, 2, 3)) > 0).sum() >= 4, jnp.abs(contexts.h).max(axis=(1, 2, 3))
    d = jax.tree.map(lambda x: x[0], forward_by_blocks)
    ctx = jax.tree.map(lambda x: x[0], contexts)
    k_h, k_active, k_ma = jax.random.split(jax.random.key(1), 3)
    a = jax.random.normal(k_h, ctx.h.shape)
    ctx = ctx.replace(h=jnp.einsum("nij,nkj->nik", a, a),
                      active=(jax.random.uniform(k_active, d._impl.efc_D.shape) > 0.5).astype(jnp.float32),
                      Ma=jax.random.normal(k_ma, ctx.Ma.shape))
    dense = jax.jit(lambda c: elliptic_hessian._MJX_UPDATE_GRADIENT(m, d, c))(ctx)
    blocks = jax.jit(lambda c: elliptic_hessian.update_gradient(m, d, c))(ctx)
    np.testing.assert_array_equal(blocks.grad, dense.grad)
    scale = float(jnp.abs(dense.Mgrad).max())
    assert scale > 1.0
    np.testing.assert_allclose(blocks.Mgrad, dense.Mgrad, rtol=0, atol=1e-5 * scale)


@pytest.mark.slow  # float64 compiles: ~2 min on 2 CPU cores
def test_forward_in_contact_is_mjx_dense_up_to_rounding(jaco_env, jaco_contact_states, forward_by_blocks):
    """mjx.forward (collision, constraints, 4 Newton iterations) from sliding contact states. In float64 the
    blocks give MJX's dense result to 1e-9: the same math. In float32 both are off float64 by rounding, which
    the unconverged Newton iterations amplify on the Duplo's dofs (efc_D reaches ~2e7: up to ~0.4% of qacc in
    one state here), and the blocks' error is of the dense one's size."""
    m = jaco_env.mj_model
    with jax.enable_x64(True):
        model64, data64 = mjx.put_model(m), _stacked_mjx_data(m, jaco_contact_states)
        assert model64.opt.iterations == jaco_env.mjx_model.opt.iterations and data64.qpos.dtype == jnp.float64
        exact = {h: np.asarray(_forward(model64, data64, h).qacc) for h in ("blocks", "dense")}
    scale = np.abs(exact["dense"]).max()
    np.testing.assert_allclose(exact["blocks"], exact["dense"], rtol=0, atol=1e-9 * scale)
    dense32 = _forward(jaco_env.mjx_model, _stacked_mjx_data(m, jaco_contact_states), "dense")
    assert float(jnp.abs(dense32._impl.efc_force).max()) > 0  # in contact
    err_blocks = np.abs(np.asarray(forward_by_blocks.qacc) - exact["dense"]).max()
    err_dense = np.abs(np.asarray(dense32.qacc) - exact["dense"]).max()
    print(f"float32 qacc error against float64: blocks {err_blocks:.3g}, dense {err_dense:.3g}, scale {scale:.3g}")
    assert err_blocks < 1e-2 * scale and err_blocks < 3 * err_dense + 1e-6 * scale
