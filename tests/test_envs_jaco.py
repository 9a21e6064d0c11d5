"""Jaco reach (envs/jaco.py) against URLB's dm_control composer task (SPEC §1.5, docs/ENVIRONMENTS_JACO.md).

CPU; tests/conftest.py sets XLA_FLAGS=--xla_cpu_use_fusion_emitters=false (jaco's depth-12 chain) where jaxlib knows it.
Every jitted function is built once (module fixtures) and vmapped over all starts.
"""
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs
from envs import jaco

SEEDS = (0, 1)  # per task -> 8 dm_control episodes
N_STEPS = 20


# The default CI run checks parity under "fast" (the default settings, the ones users train with); dm_control's
# own solver settings ("dmc": Newton 100/50, tol 1e-8, all 36 contact pairs) compile ~1.8x longer on CPU (4-7 min
# here), so they run with -m slow, as in tests/test_envs_locomotion.py.
@pytest.fixture(scope="module", params=[pytest.param("dmc", marks=pytest.mark.slow), "fast"])
def env(request):
    return envs.make("jaco_reach_top_left", settings=request.param)


@pytest.fixture(scope="module")
def reference():
    """dm_control resets and 20 random-action steps for 4 tasks x SEEDS: starts, actions, obs, rewards."""
    rng = np.random.default_rng(0)
    out = dict(qpos=[], qvel=[], task_id=[], obs0=[], rew0=[], actions=[], obs=[], rew=[])
    for k, task in enumerate(jaco.TASKS):
        for seed in SEEDS:
            dm_env = jaco.make_dm_control_env(task, seed=seed)
            ts = dm_env.reset()
            physics = dm_env.physics
            spec = dm_env.action_spec()
            out["qpos"].append(physics.data.qpos.copy())
            out["qvel"].append(physics.data.qvel.copy())
            out["task_id"].append(k)
            out["obs0"].append(jaco.flat_observation(ts.observation))
            out["rew0"].append(dm_env.task.get_reward(physics))
            actions = rng.uniform(-1, 1, (N_STEPS, spec.shape[0])).astype(np.float32)
            obs, rew = [], []
            for a in actions:  # url_benchmark dmc.py: action_scale.Wrapper then ActionDType
                ctrl = spec.minimum + (spec.maximum - spec.minimum) * (a.astype(np.float64) + 1) / 2
                ts = dm_env.step(ctrl)
                obs.append(jaco.flat_observation(ts.observation))
                rew.append(ts.reward)
            out["actions"].append(actions)
            out["obs"].append(obs)
            out["rew"].append(rew)
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def run_fn(env):
    """jit(vmap(reset_from -> 20 steps)); compiled once, used for the dm_control and the bank starts."""
    def run(qpos, qvel, task_id, actions):
        state = env.reset_from(qpos, qvel, task_id=task_id)

        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.reward)

        _, (obs, rew) = jax.lax.scan(body, state, actions)
        return state.obs, state.reward, obs, rew

    return jax.jit(jax.vmap(run))


@pytest.fixture(scope="module")
def rollout(run_fn, reference):
    out = run_fn(jnp.asarray(reference["qpos"], jnp.float32), jnp.asarray(reference["qvel"], jnp.float32),
                 jnp.asarray(reference["task_id"], jnp.int32), jnp.asarray(reference["actions"]))
    return [np.asarray(x) for x in out]


# Observation blocks (composer order) for error reports.
BLOCKS = {"arm_pos": slice(0, 12), "arm_torque": slice(12, 18), "arm_vel": slice(18, 24),
          "finger_pos": slice(24, 27), "finger_vel": slice(27, 30), "pinch_pos": slice(30, 33),
          "pinch_rmat": slice(33, 42), "duplo_angvel": slice(42, 45), "duplo_linvel": slice(45, 48),
          "duplo_quat": slice(48, 52), "duplo_pos": slice(52, 55)}


def test_model_changes_are_explicit():
    m0 = jaco.load_dm_control_model()
    m = jaco.mjx_model_from_dm_control(m0)
    assert len(jaco.collision_pairs(m0)) == 185  # SPEC §1.5
    assert len(jaco.collision_pairs(m)) == 36  # 13 mesh-plane, 1 box-plane, 8 cyl-plane, 14 box-mesh
    assert len(jaco.ring_geoms(m0)) == 6 and not jaco.ring_geoms(m)
    assert m.opt.noslip_iterations == 0 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    # Nothing else changed: masses, inertias, joints, actuators are the dm_control model's.
    for name in ("body_mass", "body_inertia", "dof_armature", "dof_frictionloss", "actuator_gainprm",
                 "jnt_range", "geom_size", "geom_friction"):
        np.testing.assert_array_equal(getattr(m, name), getattr(m0, name), err_msg=name)


def _body(m, g):
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or ""


def test_hand_only_duplo_contacts_drop_the_arm_link_pairs():
    m0 = jaco.load_dm_control_model(jaco.MAXHULLVERT)
    full = set(jaco.collision_pairs(jaco.mjx_model_from_dm_control(m0)))
    hand = set(jaco.collision_pairs(jaco.mjx_model_from_dm_control(m0, duplo_contacts="hand")))
    dropped = full - hand
    assert hand < full and len(dropped) == 6  # base and links 1-5 against the Duplo base box
    for pair in dropped:
        bodies = sorted(_body(m0, g) for g in pair)
        assert bodies[0] == jaco.DUPLO_BODY and not bodies[1].startswith("jaco_arm/jaco_hand/"), bodies
    with pytest.raises(ValueError, match="robot"):
        jaco.mjx_model_from_dm_control(m0, duplo_contacts="arm")
    # "fast" (the default) uses the hand-only set; "dmc" keeps every pair.
    assert len(jaco.collision_pairs(jaco.build("fast")[0].mj_model)) == 30
    assert len(jaco.collision_pairs(jaco.build("dmc")[0].mj_model)) == 36


def test_box_proxies_bound_the_meshes_and_change_nothing_else():
    m0 = jaco.load_dm_control_model(jaco.MAXHULLVERT)
    m = jaco.load_dm_control_model(jaco.MAXHULLVERT, box_proxies=True)
    for name in ("body_mass", "body_inertia", "body_ipos", "qpos0", "dof_armature", "actuator_gainprm"):
        np.testing.assert_array_equal(getattr(m, name), getattr(m0, name), err_msg=name)
    meshes = jaco.robot_collision_meshes(m0)
    assert not jaco.robot_collision_meshes(m)  # the meshes only draw now
    for g in meshes:
        name = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_GEOM, g)
        p = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_proxy")
        assert m.geom_type[p] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_group[p] == 3
        assert m.geom_bodyid[p] == m0.geom_bodyid[g] and m.geom_contype[p] == m0.geom_contype[g]
        # Every mesh vertex, in the body frame, lies inside its box.
        mesh = m0.geom_dataid[g]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m0.geom_quat[g])
        verts = m0.geom_pos[g] + m0.mesh_vert[m0.mesh_vertadr[mesh]:][:m0.mesh_vertnum[mesh]] @ rot.reshape(3, 3).T
        box_rot = np.zeros(9)
        mujoco.mju_quat2Mat(box_rot, m.geom_quat[p])
        local = (verts - m.geom_pos[p]) @ box_rot.reshape(3, 3)
        assert np.all(np.abs(local) <= m.geom_size[p] + 1e-6)


def test_reset_matches_dm_control(env, reference, rollout):
    obs0, rew0, _, _ = rollout
    assert obs0.shape == (8, jaco.OBS_DIM)
    print(f"{env.spec.settings} reset: max |obs error| per block",
          {k: float(np.abs(obs0[:, s] - reference["obs0"][:, s]).max()) for k, s in BLOCKS.items()})
    torque = BLOCKS["arm_torque"]
    rest = np.r_[0:torque.start, torque.stop:jaco.OBS_DIM]
    np.testing.assert_allclose(obs0[:, rest], reference["obs0"][:, rest], atol=2e-4, rtol=1e-4)
    # Torques at rest are frictionloss/limit constraint forces: float32 Newton from a cold start vs
    # dm_control's float64 warm-started solve; ~1e-3 N m apart (symlog1p of values up to ~3 N m).
    np.testing.assert_allclose(obs0[:, torque], reference["obs0"][:, torque], atol=2e-3)
    np.testing.assert_allclose(rew0, reference["rew0"], atol=1e-5)


# Max abs observation error over 20 steps per block. dmc: float32 Newton against dm_control's float64 solve.
# fast (4/8 Newton iterations, no eulerdamp) measured within the same bounds on these starts (2026-12-17, CPU:
# finger_pos 1.5e-3, finger_vel 9.5e-3, arm_torque 3.3e-3, arm_vel 3.3e-4), so one table serves both.
STEP_TOLERANCE = {"arm_pos": 2e-3, "arm_torque": 0.15, "arm_vel": 2e-2, "finger_pos": 5e-3, "finger_vel": 0.3,
                  "pinch_pos": 2e-3, "pinch_rmat": 5e-3, "duplo_angvel": 1e-2, "duplo_linvel": 1e-2,
                  "duplo_quat": 1e-3, "duplo_pos": 1e-3}


def test_steps_match_dm_control(env, reference, rollout):
    _, _, obs, rew = rollout
    err = np.abs(obs - reference["obs"])  # [8, 20, 55]
    report = {k: float(err[..., s].max()) for k, s in BLOCKS.items()}
    print(f"{env.spec.settings} max |obs error| over 20 steps:", report,
          "reward:", float(np.abs(rew - reference["rew"]).max()))
    for k, t in STEP_TOLERANCE.items():
        assert report[k] < t, (k, report[k])
    np.testing.assert_allclose(rew, reference["rew"], atol=5e-3)


def test_bank_matches_reset_distribution():
    bank = jaco.load_bank()
    m = jaco.load_dm_control_model()
    d = mujoco.MjData(m)
    pinch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, jaco.PINCH_SITE)
    duplo = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, jaco.DUPLO_BODY)
    lo, hi = np.asarray(jaco.TCP_BOX[0]), np.asarray(jaco.TCP_BOX[1])
    assert bank["qpos"].shape[:2] == bank["qvel"].shape[:2] and bank["qpos"].shape[0] == 4
    for k, task in enumerate(jaco.TASKS):
        tcp, target, yaw = [], [], []
        for q, v in zip(bank["qpos"][k], bank["qvel"][k]):
            d.qpos[:], d.qvel[:] = q, v
            mujoco.mj_forward(m, d)
            tcp.append(d.site_xpos[pinch].copy())
            target.append(d.xpos[duplo].copy())
            w, x, y, z = d.xquat[duplo]
            yaw.append(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
            # Pinch site pointing down (DOWN_QUATERNION): its z axis is -world z.
            np.testing.assert_allclose(d.site_xmat[pinch].reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-2)
        tcp, target, yaw = map(np.asarray, (tcp, target, yaw))
        assert np.all(tcp >= lo - 1e-3) and np.all(tcp <= hi + 1e-3), task
        assert np.ptp(tcp[:, 2]) > 0.1 and np.ptp(tcp[:, 0]) > 0.1  # spread over the box
        np.testing.assert_allclose(target[:, :2], np.broadcast_to(jaco.TARGETS[task][:2], target[:, :2].shape),
                                   atol=2e-3)
        assert np.all(np.abs(target[:, 2]) < 2e-3)  # settled on the floor
        assert yaw.min() < -2.5 and yaw.max() > 2.5  # uniform yaw
        fingers = bank["qpos"][k][:, 6:9]
        assert np.all((fingers >= 0.15 - 1e-6) & (fingers <= 1.35 + 1e-6))
        np.testing.assert_allclose(fingers, fingers[:, :1].repeat(3, 1), atol=1e-6)  # one closure for all 3
        np.testing.assert_array_equal(bank["qvel"][k][:, :9], 0)  # arm and hand frozen while settling


def test_batched_reset_and_step(env, run_fn, reference):
    n = len(reference["task_id"])  # 8 = 4 tasks x 2 (the shape run_fn was compiled for)
    task_ids = jnp.asarray(np.arange(n) % 4, jnp.int32)
    keys = jax.random.split(jax.random.key(1), n)
    # env.reset = a bank draw + the position/velocity stage, with the draw's acceleration-stage sensors (the
    # joint torques) precomputed by MuJoCo (DomainSpec.init_acc_sensors): no collision or solver to compile.
    # run_fn's reset_from (mj_forward) on the same states must give the same observation.
    state = jax.jit(jax.vmap(env.reset))(keys, task_ids)
    assert state.obs.shape == (n, jaco.OBS_DIM) and env.action_size == 9
    assert env.episode_length == 250
    k_init = jax.vmap(lambda k: jax.random.split(k)[1])(keys)  # the key Env.reset draws its state with
    qpos, qvel, _ = jax.jit(jax.vmap(env.spec.init_physics))(k_init, task_ids)
    np.testing.assert_allclose(state.data.qpos, qpos, atol=1e-6)  # (kinematics normalises the Duplo's quaternion)
    np.testing.assert_array_equal(state.data.qvel, qvel)
    bank = jaco.load_bank()
    for i in range(n):  # each draw is a bank entry of its own task
        assert np.any(np.all(bank["qpos"][i % 4] == np.asarray(qpos[i]), axis=1))
    np.testing.assert_array_equal(state.data.qacc_warmstart, 0)  # the next step's solver starts cold either way
    actions = jax.random.uniform(jax.random.key(2), (n, N_STEPS, 9), minval=-1, maxval=1)
    obs0, rew0, obs, rew = map(np.asarray, run_fn(qpos, qvel, task_ids, actions))
    torque = BLOCKS["arm_torque"]
    rest = np.r_[0:torque.start, torque.stop:jaco.OBS_DIM]
    np.testing.assert_allclose(np.asarray(state.obs)[:, rest], obs0[:, rest], atol=1e-5)
    np.testing.assert_allclose(np.asarray(state.obs)[:, torque], obs0[:, torque], atol=1e-4)  # float64 C vs MJX
    assert np.all(np.isfinite(obs)) and np.all((rew >= 0) & (rew <= 1)) and np.all((rew0 >= 0) & (rew0 <= 1))


def test_reward_near_the_target(env):
    """Random resets give reward ~0 (TCP >= 0.2 m above the brick); check the formula where it is not 0."""
    dm_env = jaco.make_dm_control_env(jaco.TASKS[2], seed=3)
    dm_env.reset()
    physics = dm_env.physics
    pinch = physics.named.data.site_xpos[jaco.PINCH_SITE].copy()
    duplo_qpos = slice(9, 12)  # the Duplo free joint's position
    for dz in (0.0, 0.03, 0.06, 0.08, 0.12):
        physics.data.qpos[duplo_qpos] = pinch - np.array([0.0, 0.0, dz])
        physics.forward()
        data = mujoco.mjx.put_data(env.mj_model, physics.data.ptr)
        reward = float(env._reward(data, jnp.asarray(2, jnp.int32)))
        np.testing.assert_allclose(reward, dm_env.task.get_reward(physics), atol=1e-5, rtol=1e-4)


def _load_script(name: str):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "scripts" / f"{name}.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_model_change_table_away_from_contact():
    """scripts/jaco_model_changes.py (MuJoCo C only), 1 reset per task, 10 control steps: dropping the ring
    cylinders changes nothing away from contact (they are massless), each later change stays within the
    tolerances docs/ENVIRONMENTS.md reports, and the hand-only Duplo contacts equal the full pairs there."""
    script = _load_script("jaco_model_changes")
    rows = list(script.errors(script.cumulative_models(), script.starts(1), steps=10, seed=0).values())
    assert len(rows) == 8
    assert all(rows[i][c] == 0 for i in (0, 1) for c in ("arm qpos", "finger qpos", "Duplo qpos", "qvel"))
    for r in rows[2:6]:  # noslip off .. pyramidal: ~5e-5 rad of frictionloss drift
        assert 0 < r["arm qpos"] < 1e-3 and r["finger qpos"] < 1e-3 and r["pinch pos"] < 1e-3
    for r in rows[6:]:  # fast solver settings
        assert r["arm qpos"] < 1e-2 and r["finger qpos"] < 2e-2 and r["pinch pos"] < 1e-2
    assert {k: v for k, v in rows[6].items() if k != "ms"} == {k: v for k, v in rows[7].items() if k != "ms"}


def test_mjx_model_in_contact_is_closer_to_dm_control_than_no_contacts():
    """scripts/jaco_contact_parity.py on a few episodes (MuJoCo C only): from states where the robot touches the
    floor or the brick, one control step of the MJX model (in C) lands nearer dm_control's than a model without the
    robot's contacts, and the hand-only Duplo contacts change nothing there."""
    script = _load_script("jaco_contact_parity")
    ref = jaco.load_dm_control_model()
    states = [s[:3] for s in script.contact_states(ref, episodes=12, hold=25, max_states=60, seed=0)]
    assert len(states) >= 20
    ref_next = np.stack([script.one_step(ref, *s)[0] for s in states])
    models = script.candidate_models()
    err = {name: np.abs(np.stack([script.one_step(m, *s)[0] for s in states]) - ref_next)[:, :6].max(-1).mean()
           for name, m in models.items()}
    names = list(models)  # mesh, hand-only, box proxies, contacts off
    assert err[names[0]] < 0.7 * err[names[3]], err
    assert err[names[1]] == err[names[0]], err


@pytest.mark.slow  # compiles its own batched step (~80 s) and runs 250 closed-loop steps on the host: ~3 min
def test_scripted_reach_scores_alike_in_mjx_and_dm_control():
    """scripts/jaco_scripted_reach.py from one bank start per task: a closed-loop reach that ends with the fingers at
    the brick (aim 1.5 cm above its bottom centre), where the contact changes act. In both simulators every task is
    reached, and the MJX env's episode return is dm_control's (each simulator runs the controller on its own state)."""
    script = _load_script("jaco_scripted_reach")
    env = envs.make("jaco_reach_top_left")  # the default settings ("fast")
    bank = jaco.load_bank()
    qpos, qvel, task_ids = bank["qpos"][:, 0], bank["qvel"][:, 0], np.arange(len(jaco.TASKS))
    ctl = script.Controller(aim_height=0.015)
    dm_ret, dm_dist, _ = map(np.asarray, zip(*[script.dm_control_episode(task, q, v, ctl)
                                             for task, q, v in zip(jaco.TASKS, qpos, qvel)]))
    reset_fn, step_fn, _ = jaco.jit_bank_rollout(env, qpos, qvel, task_ids)  # the scripts' compiled pair
    mjx_ret, mjx_dist, _ = script.mjx_episodes(env, qpos, qvel, task_ids, ctl, step_fn, reset_fn)
    # Returns of 250 steps: reward ~1 from the step the pinch site is within 5 cm, so > 150 is there within 4 s.
    assert np.all(dm_ret > 150) and np.all(dm_dist < 0.05), (dm_ret, dm_dist)
    assert np.all(mjx_dist < 0.05), mjx_dist
    np.testing.assert_allclose(mjx_ret, dm_ret, atol=2.0)


def test_scripted_reach_names_the_valid_start_counts(monkeypatch):
    script = _load_script("jaco_scripted_reach")
    monkeypatch.setattr(sys, "argv", ["jaco_scripted_reach.py", "--starts", "0"])
    with pytest.raises(SystemExit, match=r"--starts must be in 1\.\.256"):
        script.main()


def test_scripted_push_moves_the_brick_less_without_noslip():
    """scripts/jaco_scripted_reach.py --no-mjx --model-changes, 2 starts per task, fingers against the brick (MuJoCo C
    only): dm_control's noslip makes the hand carry the brick further; MJX has no noslip, so the MJX model pushes it
    less (docs/ENVIRONMENTS.md, "A scripted reach"), while the 32-vertex hulls alone barely change the push."""
    script = _load_script("jaco_scripted_reach")
    qpos, qvel, _ = jaco.bank_starts(jaco.load_bank(), 2)
    ctl = script.Controller(aim_height=0.015)
    models = script.model_change_models()
    brick0 = np.stack([ctl.kinematics(q)[2] for q in qpos])
    names = ("dm_control model", "(alone) noslip_iterations 5 -> 0", "(alone) maxhullvert 32 on all meshes")
    ends = {name: np.stack([script.c_episode(models[name], q, v, ctl) for q, v in zip(qpos, qvel)]) for name in names}
    pushed = {name: float(np.linalg.norm(end - brick0, axis=-1).mean()) for name, end in ends.items()}
    ref, no_noslip, hulls = pushed.values()
    assert ref > 0.01 and no_noslip < 0.6 * ref, pushed
    assert abs(hulls - ref) < 0.3 * ref, pushed


def test_noise_exploration_names_the_valid_policies(monkeypatch):
    script = _load_script("jaco_noise_exploration")
    with pytest.raises(ValueError, match="valid: gauss, uniform, actor"):
        script.noise_actions("pink", 0.2, n=1, steps=2, nu=9, seed=0)
    monkeypatch.setattr(sys, "argv", ["jaco_noise_exploration.py", "--policy", "gauss", "pink"])
    with pytest.raises(SystemExit, match="unknown --policy pink; valid: gauss, uniform, actor"):
        script.main()
    monkeypatch.setattr(sys, "argv", ["jaco_noise_exploration.py", "--starts", "1"])
    with pytest.raises(SystemExit, match=r"--starts must be in 2\.\.256"):
        script.main()


def test_noise_actions_are_urlb_acting_noise():
    """gauss: N(0, std) clipped to [-1, 1] (DDPG's acting noise around a zero actor); uniform: the seed frames'."""
    script = _load_script("jaco_noise_exploration")
    g = script.noise_actions("gauss", 0.2, n=64, steps=250, nu=9, seed=0)
    u = script.noise_actions("uniform", 0.2, n=64, steps=250, nu=9, seed=0)
    assert g.shape == u.shape == (64, 250, 9)
    assert np.abs(g).max() <= 1.0 and abs(g.std() - 0.2) < 0.005 and abs(g.mean()) < 0.005
    assert np.abs(u).max() <= 1.0 and abs(u.std() - 1 / np.sqrt(3)) < 0.01
    np.testing.assert_array_equal(g, script.noise_actions("gauss", 0.2, n=64, steps=250, nu=9, seed=0))
    # actor: the same draws, unclipped, to be added to the actor's mean before the clip
    a = script.noise_actions("actor", 0.2, n=64, steps=250, nu=9, seed=0)
    np.testing.assert_array_equal(np.clip(a, -1, 1), g)


@pytest.mark.slow  # compiles its own batched step (~85 s) and runs 2 x 250 steps of B = 8 on the host: ~4 min
def test_noise_exploration_is_alike_in_mjx_and_dm_control():
    """scripts/jaco_noise_exploration.py, 2 bank starts per task: under DDPG's acting noise around a zero actor the
    two simulators run the same episodes (away from contact); under the actor at its random init plus that noise
    the hand comes as near the brick in MJX as in dm_control."""
    script = _load_script("jaco_noise_exploration")
    env = envs.make("jaco_reach_top_left")  # the default settings ("fast")
    qpos, qvel, task_ids = jaco.bank_starts(jaco.load_bank(), 2)
    reset_fn, step_fn, _ = jaco.jit_bank_rollout(env, qpos, qvel, task_ids)  # the script's compiled pair
    dist = script.Distance()
    results = {policy: script.run_policy(policy, 0.2, 0, env, step_fn, reset_fn, qpos, qvel, task_ids, dist)[0]
               for policy in ("gauss", "actor")}  # each [B, 3]: return, nearest distance m, steps within 10 cm
    dm, mx = results["gauss"]
    np.testing.assert_allclose(mx[:, 1], dm[:, 1], atol=1e-3)  # the same episodes: nearest distance within 1 mm
    np.testing.assert_allclose(mx[:, 0], dm[:, 0], atol=0.05)
    dm, mx = results["actor"]
    assert abs(mx[:, 1].mean() - dm[:, 1].mean()) < 0.02, (dm[:, 1], mx[:, 1])


def test_bank_starts_are_task_major_and_name_the_valid_counts():
    bank = jaco.load_bank()
    qpos, qvel, task_ids = jaco.bank_starts(bank, 3)
    assert qpos.shape == (12, 16) and qvel.shape == (12, 15)
    np.testing.assert_array_equal(task_ids, np.repeat(np.arange(4), 3))
    np.testing.assert_array_equal(qpos[4], bank["qpos"][1, 1])  # task 1, its second state
    with pytest.raises(ValueError, match=r"1\.\.256 states per task"):
        jaco.bank_starts(bank, 0)
