"""Quadruped: dm_control suite quadruped walk/run and URLB's custom stand/jump (SPEC §1.4).

Model: dm_control's `quadruped.make_model(floor_size=10)` for every task. URLB's run uses floor size 100, but a
plane is infinite for collision, so the physics and every observation are identical; only a rendered image
would differ. URLB's custom quadruped.xml compiles to the same model (SPEC §1.1).

Reset (`_find_non_contacting_height`): dm_control raises z from 0 in 0.01 steps, with every hinge at 0, until
`ncon == 0`. With the hinges at their defaults the robot is one rigid body, so its self-contacts do not depend
on z, and there are none (checked: ncon = 0 at z = 2). The search therefore only depends on the lowest point of
the 19 body geoms (all of them collide with the floor in dm_control's full contact set), which is analytic for
spheres, capsules, cylinders and the ellipsoid: the first z of dm_control's float64 sequence 0, 0.01, 0.02, ...
at which every geom clears the plane. This is exact for the full contact set whatever contacts a physics
setting prunes, costs no collision call, and has no data-dependent loop under vmap. tests/ check it against
dm_control's z for the same orientations.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from dm_control.suite import common
from dm_control.suite import quadruped as dmc_quadruped
from mujoco import mjx

from envs import physics_settings
from envs.base import DomainSpec
from envs.rewards import tolerance

TASKS = ("stand", "walk", "run", "jump")
_WALK_SPEED = 0.5
_RUN_SPEED = 5.0
_JUMP_HEIGHT = 1.0
_FLOOR_SIZE = 10  # 20 s x walk speed; run's 100 changes nothing but rendering
N_SUBSTEPS = 4  # control 0.02 s / physics 0.005 s
EPISODE_FRAMES = 1000
_TOES = ("toe_front_left", "toe_front_right", "toe_back_right", "toe_back_left")
_HEIGHT_STEP = 0.01
_MAX_HEIGHT_STEPS = 1000  # 10 m; the robot's largest extent from its root is < 1 m


def load_mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(dmc_quadruped.make_model(floor_size=_FLOOR_SIZE), common.ASSETS)


FLOOR_GEOMS = ("toes_torso", "body")  # which geoms touch the floor when contacts are pruned


def prune_contacts(mj_model: mujoco.MjModel, floor_geoms: str = "toes_torso") -> mujoco.MjModel:
    """Contacts with the floor only, no self-collisions; dm_control has 159 pairs, all 19 body geoms included.

    "toes_torso": only the four toes and the torso touch the floor (Playground PR #122): 5 pairs. The thighs,
    shins and feet then pass through the floor (scripts/quadruped_contact_check.py measures how often).
    "body": every body geom touches the floor: 19 pairs.
    """
    if floor_geoms not in FLOOR_GEOMS:
        raise ValueError(f"unknown floor_geoms {floor_geoms!r}; valid: {FLOOR_GEOMS}")
    names = {mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(mj_model.ngeom)}
    assert {"floor", "torso", *_TOES} <= names
    for g in range(mj_model.ngeom):
        name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_GEOM, g)
        touches = name != "floor" if floor_geoms == "body" else name in ("torso", *_TOES)
        mj_model.geom_contype[g] = 1 if touches else 0
        mj_model.geom_conaffinity[g] = 1 if name == "floor" else 0
    return mj_model


def contact_depths(qpos: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """How deep geoms overlap in each state of qpos [..., nq], under dm_control's full contact set (m, >= 0).

    Returns, per body geom name, its depth below the floor, and the deepest overlap of two body geoms (a
    self-collision). A diagnostic for pruned contact sets (numpy, MuJoCo's own collision; slow: ~50 us a state).
    """
    model = load_mj_model()
    data = mujoco.MjData(model)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    flat = np.asarray(qpos, np.float64).reshape(-1, model.nq)
    depth = {n: np.zeros(len(flat)) for n in names if n != "floor"}
    self_depth = np.zeros(len(flat))
    for i, q in enumerate(flat):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            if c.dist >= 0:
                continue
            if floor in (c.geom1, c.geom2):
                other = names[c.geom2 if c.geom1 == floor else c.geom1]
                depth[other][i] = max(depth[other][i], -c.dist)
            else:
                self_depth[i] = max(self_depth[i], -c.dist)
    shape = np.shape(qpos)[:-1]
    return {n: d.reshape(shape) for n, d in depth.items()}, self_depth.reshape(shape)


def _height_table() -> np.ndarray:
    """dm_control's z attempts, accumulated in float64 exactly as `z_pos += 0.01` does."""
    z, out = 0.0, []
    for _ in range(_MAX_HEIGHT_STEPS):
        out.append(z)
        z += _HEIGHT_STEP
    return np.asarray(out)


def _body_geoms_in_root_frame(mj_model: mujoco.MjModel):
    """Type, size and pose relative to the root of every non-floor geom with hinges at 0."""
    data = mujoco.MjData(mj_model)
    data.qpos[:] = mj_model.qpos0
    data.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(mj_model, data)
    body = np.asarray(mj_model.geom_bodyid) > 0
    return (np.asarray(mj_model.geom_type)[body], np.asarray(mj_model.geom_size)[body],
            data.geom_xpos[body].copy(), data.geom_xmat[body].reshape(-1, 3, 3).copy())


def quat_to_mat(q, xp=jnp):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def make_height_fn(mj_model: mujoco.MjModel, xp=jnp):
    """orientation quaternion (unit) -> dm_control's `_find_non_contacting_height` z (xp = jnp or np)."""
    gtype, size, pos, mat = _body_geoms_in_root_frame(mj_model)
    table = _height_table()
    sphere = gtype == mujoco.mjtGeom.mjGEOM_SPHERE
    capsule = gtype == mujoco.mjtGeom.mjGEOM_CAPSULE
    cylinder = gtype == mujoco.mjtGeom.mjGEOM_CYLINDER
    ellipsoid = gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID
    assert np.all(sphere | capsule | cylinder | ellipsoid)
    radius, half = size[:, 0], size[:, 1]

    def height(quat):
        rot = quat_to_mat(quat, xp)
        center_z = pos @ rot[2]  # world z of each geom centre at root z = 0
        rz = xp.einsum("j,gjk->gk", rot[2], mat)  # world z row of each geom's frame
        axis_z = xp.abs(rz[:, 2])
        extent = xp.where(sphere, radius, 0.0)
        extent = extent + xp.where(capsule, axis_z * half + radius, 0.0)
        extent = extent + xp.where(
            cylinder, axis_z * half + radius * xp.sqrt(xp.maximum(1.0 - axis_z ** 2, 0.0)), 0.0)
        extent = extent + xp.where(ellipsoid, xp.sqrt(xp.sum((rz * size) ** 2, axis=-1)), 0.0)
        lowest = xp.min(center_z - extent)  # contacts at z while z + lowest <= 0 (margin 0)
        k = xp.searchsorted(xp.asarray(table, dtype=lowest.dtype), -lowest, side="right")
        return xp.asarray(table, dtype=lowest.dtype)[k]

    return height


def _sensor_index(mj_model, *types) -> np.ndarray:
    """sensordata indices of the sensors of these types, in model order (dm_control's `_get_sensor_names`)."""
    idx = []
    for i in range(mj_model.nsensor):
        if int(mj_model.sensor_type[i]) in {int(t) for t in types}:
            adr = int(mj_model.sensor_adr[i])
            idx.extend(range(adr, adr + int(mj_model.sensor_dim[i])))
    return np.asarray(idx, np.int32)


def build(settings: str = physics_settings.DEFAULT) -> tuple[DomainSpec, mjx.Model]:
    return build_from_options(physics_settings.options("quadruped", settings), settings)


def build_from_options(opts: physics_settings.Options, settings: str = "custom"):
    """The quadruped with explicit physics options (used to measure candidate settings)."""
    mj_model = physics_settings.apply_options(load_mj_model(), opts)
    full_model = load_mj_model()  # the reset's height search always uses dm_control's full contact set
    if opts.prune_contacts:
        prune_contacts(mj_model, opts.floor_geoms)
    torso = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    st = mujoco.mjtSensor
    imu = jnp.asarray(_sensor_index(mj_model, st.mjSENS_GYRO, st.mjSENS_ACCELEROMETER))
    force_torque = jnp.asarray(_sensor_index(mj_model, st.mjSENS_FORCE, st.mjSENS_TORQUE))
    velocimeter = jnp.asarray(_sensor_index(mj_model, st.mjSENS_VELOCIMETER))
    com = jnp.asarray(_sensor_index(mj_model, st.mjSENS_SUBTREECOM))
    hinge = np.nonzero(np.asarray(mj_model.jnt_type) == mujoco.mjtJoint.mjJNT_HINGE)[0]
    hinge_qpos = jnp.asarray(mj_model.jnt_qposadr[hinge])
    hinge_qvel = jnp.asarray(mj_model.jnt_dofadr[hinge])
    qpos0 = jnp.asarray(mj_model.qpos0, jnp.float32)
    height = make_height_fn(full_model, jnp)

    def init_physics(key, task_id):
        del task_id
        quat = jax.random.normal(key, (4,))
        quat = quat / jnp.linalg.norm(quat)
        qpos = qpos0.at[:3].set(jnp.stack([0.0, 0.0, height(quat)])).at[3:7].set(quat)
        return qpos, jnp.zeros(mj_model.nv), jnp.zeros(mj_model.na)

    def observe(m, d):
        return jnp.concatenate([
            d.qpos[hinge_qpos], d.qvel[hinge_qvel], d.act,  # egocentric_state 44
            d.sensordata[velocimeter],  # torso_velocity 3
            d.xmat[torso, 2, 2:3],  # torso_upright 1
            d.sensordata[imu],  # accelerometer, gyro 6
            jnp.arcsinh(d.sensordata[force_torque]),  # 4 forces then 4 torques 24
        ])  # [78]

    def upright(d):
        return tolerance(d.xmat[torso, 2, 2], (1.0, float("inf")), margin=2.0, sigmoid="linear",
                         value_at_margin=0.0)

    def move_reward(speed):
        def reward(m, d):
            move = tolerance(d.sensordata[velocimeter][0], (speed, float("inf")), margin=speed,
                             value_at_margin=0.5, sigmoid="linear")
            return upright(d) * move
        return reward

    def jump_reward(m, d):
        jump = tolerance(d.sensordata[com][2], (_JUMP_HEIGHT, float("inf")), margin=_JUMP_HEIGHT,
                         value_at_margin=0.5, sigmoid="linear")
        return upright(d) * jump

    ctrl = np.asarray(mj_model.actuator_ctrlrange)
    spec = DomainSpec(
        domain="quadruped",
        tasks=TASKS,
        mj_model=mj_model,
        n_substeps=N_SUBSTEPS,
        episode_frames=EPISODE_FRAMES,
        ctrl_low=ctrl[:, 0].copy(),
        ctrl_high=ctrl[:, 1].copy(),
        init_physics=init_physics,
        observe=observe,
        rewards=(lambda m, d: upright(d), move_reward(_WALK_SPEED), move_reward(_RUN_SPEED), jump_reward),
        settings=settings,
        notes="floor size 10 for all tasks (URLB run: 100; identical physics)",
    )
    return spec, mjx.put_model(mj_model, device=jax.local_devices()[0])  # this process's device (multi-host)
