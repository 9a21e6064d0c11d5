"""Jaco reach: URLB's composer task `MTReach` (url_benchmark custom_dmc_tasks/jaco.py), in MJX.

Three parts (SPEC §1.5, docs/ENVIRONMENTS.md § Jaco):
- `make_dm_control_env(task, seed)`: the dm_control reference, assembled as URLB does (Standard arena,
  JacoArm at ARM_OFFSET, JacoHand with the pinch site as TCP, a Duplo 2x4 brick as the free target,
  10 s / 0.04 s = 250 control steps with dm_control 1.0.52). Used by the tests and by the bank script.
- `mjx_model_from_dm_control(mj_model)`: the explicit, minimal changes MJX-JAX needs.
- `build(settings)`: the DomainSpec. The reset samples a bank of dm_control reset states
  (envs/assets/jaco_init_bank.npz, made by scripts/make_jaco_bank.py), because dm_control's reset needs IK,
  rejection sampling and physics settling on the CPU.
"""
from __future__ import annotations

import collections
import copy
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs import physics_settings
from envs.base import DomainSpec, acc_sensordata
from envs.rewards import tolerance

TASKS = ("reach_top_left", "reach_top_right", "reach_bottom_left", "reach_bottom_right")
# Duplo placement per task: a degenerate PropPlacer box (x, y, z) (url_benchmark custom_dmc_tasks/jaco.py).
_PROP_Z_OFFSET = 0.001
TARGETS = {
    "reach_top_left": (-0.09, 0.09, _PROP_Z_OFFSET),
    "reach_top_right": (0.09, 0.09, _PROP_Z_OFFSET),
    "reach_bottom_left": (-0.09, -0.09, _PROP_Z_OFFSET),
    "reach_bottom_right": (0.09, -0.09, _PROP_Z_OFFSET),
}
TCP_BOX = ((-0.1, -0.1, 0.2), (0.1, 0.1, 0.4))  # _DUPLO_WORKSPACE.tcp_bbox
_TARGET_RADIUS = 0.05
_TIME_LIMIT = 10.0
CONTROL_TIMESTEP = 0.04
PHYSICS_TIMESTEP = 0.002
N_SUBSTEPS = 20
EPISODE_FRAMES = 250  # dm_control >= Oct 2024 resets the time after the prop settles (SPEC §0.3)
OBS_DIM = 55
# Convex hulls of the robot meshes limited to 32 vertices for MJX (MJX's SAT cost grows with the hull size;
# with dm_control's 130-230-vertex hulls XLA:CPU needs > 7 min to compile a control step). docs/ENVIRONMENTS.md § Jaco.
MAXHULLVERT = 32
BANK_PATH = os.path.join(os.path.dirname(__file__), "assets", "jaco_init_bank.npz")

# Names in the compiled composer model (attachment prefixes included).
ARM_JOINTS = tuple(f"jaco_arm/joint_{i}" for i in range(1, 7))
FINGER_JOINTS = tuple(f"jaco_arm/jaco_hand/finger_{i}" for i in range(1, 4))
PINCH_SITE = "jaco_arm/jaco_hand/pinchsite"
DUPLO_BODY = "duplo2x4/"
DUPLO_SENSORS = ("angular_velocity", "linear_velocity", "orientation", "position")  # composer's obs order
# qpos layout of the compiled model: 6 arm hinges, 3 fingers, then the Duplo's free joint (pos 3 + quat 4).
QPOS_ARM, QPOS_FINGERS, QPOS_DUPLO_POS, QPOS_DUPLO = slice(0, 6), slice(6, 9), slice(9, 12), slice(9, 16)


# ---------------------------------------------------------------------------------------------------------
# dm_control reference (the URLB task as composer builds it)
# ---------------------------------------------------------------------------------------------------------
def make_dm_control_env(task: str, seed=None):
    """URLB's jaco env: `cdmc.make_jaco(task, 'states', seed)` = composer.Environment(MTReach(...))."""
    from dm_control import composer
    from dm_control.composer import initializers
    from dm_control.composer.variation import distributions
    from dm_control.entities import props
    from dm_control.manipulation.shared import (arenas, cameras, constants, observations, robots,
                                                workspaces)
    from dm_control.utils import rewards as dm_rewards

    obs_settings = observations.PERFECT_FEATURES
    target = TARGETS[task]

    class MTReach(composer.Task):
        def __init__(self):
            self._arena = arenas.Standard()
            self._arm = robots.make_arm(obs_settings=obs_settings)
            self._hand = robots.make_hand(obs_settings=obs_settings)
            self._arm.attach(self._hand)
            self._arena.attach_offset(self._arm, offset=robots.ARM_OFFSET)
            self.control_timestep = constants.CONTROL_TIMESTEP
            self._tcp_initializer = initializers.ToolCenterPointInitializer(
                self._hand, self._arm, position=distributions.Uniform(*TCP_BOX),
                quaternion=workspaces.DOWN_QUATERNION)
            self._task_observables = cameras.add_camera_observables(
                self._arena, obs_settings, cameras.FRONT_CLOSE)
            self._prop = props.Duplo(observable_options=observations.make_options(
                obs_settings, observations.FREEPROP_OBSERVABLES))
            workspaces.add_target_site(body=self._prop.mjcf_model.worldbody, radius=_TARGET_RADIUS,
                                       visible=False, rgba=constants.RED, name="target_site")
            self._target = self._arena.add_free_entity(self._prop)
            self._prop_placer = initializers.PropPlacer(
                props=[self._prop], position=distributions.Uniform(target, target),
                quaternion=workspaces.uniform_z_rotation, settle_physics=True)
            worldbody = self._arena.mjcf_model.worldbody
            workspaces.add_bbox_site(body=worldbody, lower=TCP_BOX[0], upper=TCP_BOX[1],
                                     rgba=constants.GREEN, name="tcp_spawn_area")
            workspaces.add_bbox_site(body=worldbody, lower=(-0.1, -0.1, _PROP_Z_OFFSET),
                                     upper=(0.1, 0.1, _PROP_Z_OFFSET), rgba=constants.BLUE,
                                     name="target_spawn_area")

        @property
        def root_entity(self):
            return self._arena

        @property
        def task_observables(self):
            return self._task_observables

        def get_reward(self, physics):
            hand_pos = physics.bind(self._hand.tool_center_point).xpos
            target_pos = physics.bind(self._target).xpos
            return dm_rewards.tolerance(np.linalg.norm(hand_pos - target_pos),
                                        bounds=(0, _TARGET_RADIUS), margin=_TARGET_RADIUS)

        def initialize_episode(self, physics, random_state):
            self._hand.set_grasp(physics, close_factors=random_state.uniform())
            self._tcp_initializer(physics, random_state)
            self._prop_placer(physics, random_state)

    return composer.Environment(MTReach(), time_limit=_TIME_LIMIT, random_state=seed)


def flat_observation(observation: collections.OrderedDict) -> np.ndarray:
    """url_benchmark dmc.py FlattenJacoObservationWrapper + ObservationDTypeWrapper (states)."""
    return np.concatenate([np.ravel(v) for v in observation.values()]).astype(np.float32)


# ---------------------------------------------------------------------------------------------------------
# MJX model
# ---------------------------------------------------------------------------------------------------------
def ring_geoms(mj_model: mujoco.MjModel) -> list[int]:
    """The arm's/hand's cylinder geoms (the 6 mass-0 'ring' collision cylinders)."""
    rings = []
    for g in range(mj_model.ngeom):
        body_name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_BODY, mj_model.geom_bodyid[g]) or ""
        if (mj_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
                and body_name.startswith("jaco_arm/")
                and (mj_model.geom_contype[g] or mj_model.geom_conaffinity[g])):
            rings.append(g)
    return rings


DUPLO_CONTACTS = ("robot", "hand")


def mjx_model_from_dm_control(mj_model: mujoco.MjModel, *, cone: str = "elliptic",
                              self_collision: bool = False, duplo_contacts: str = "robot") -> mujoco.MjModel:
    """A copy of dm_control's compiled model with the explicit changes MJX-JAX needs (measured effects:
    docs/ENVIRONMENTS.md § Jaco).

    1. The 6 arm/hand ring cylinders get contype = conaffinity = 0: MJX-JAX has no cylinder-mesh collision
       (`put_model` raises). They have mass 0, so only their contacts disappear.
    2. noslip_iterations = 0: MJX has no noslip solver (it would ignore the option; made explicit here).
    3. self_collision=False (default) drops the arm/hand mesh-mesh pairs among themselves (~500-vertex
       hulls; with them XLA:CPU takes > 6 min to compile one control step). The robot keeps its contacts with
       the floor and the Duplo; the Duplo keeps its contacts with the floor (base box and stud cylinders).
    4. cone: "elliptic" (dm_control's; works in MJX-JAX because the model keeps contacts) or "pyramidal".
    5. duplo_contacts (with self_collision=False): "robot" keeps every robot mesh against the Duplo's base box
       (14 box-mesh pairs); "hand" keeps only the hand's and fingers' (8 pairs, 4 distinct meshes instead of 9:
       MJX runs one SAT function per distinct mesh). In 200 sampled contact states the arm links never touched
       the brick, and the one-step errors of the two are identical (scripts/jaco_contact_parity.py).
    The mesh hulls are limited separately, at compile time: `load_dm_control_model(maxhullvert=MAXHULLVERT)`.
    """
    m = copy.deepcopy(mj_model)
    for g in ring_geoms(m):
        m.geom_contype[g] = 0
        m.geom_conaffinity[g] = 0
    m.opt.noslip_iterations = 0
    if cone == "pyramidal":
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    elif cone != "elliptic":
        raise ValueError(f"cone must be 'pyramidal' or 'elliptic', got {cone!r}")
    if duplo_contacts not in DUPLO_CONTACTS:
        raise ValueError(f"duplo_contacts must be one of {DUPLO_CONTACTS}, got {duplo_contacts!r}")
    if not self_collision:
        # Collide iff (contype1 & conaffinity2) | (contype2 & conaffinity1). Floor 1/1; robot 2/1 (floor, not
        # itself), the hand and fingers 2|16 / 1; Duplo base box 4/(1|2) (floor, robot) or 4/(1|16) (floor,
        # hand); Duplo studs 8/1 (floor only, as before).
        duplo_affinity = 1 | (2 if duplo_contacts == "robot" else 16)
        for g in range(m.ngeom):
            if not (m.geom_contype[g] or m.geom_conaffinity[g]):
                continue
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or ""
            if body.startswith("jaco_arm/jaco_hand/"):
                m.geom_contype[g], m.geom_conaffinity[g] = 2 | 16, 1
            elif body.startswith("jaco_arm/"):
                m.geom_contype[g], m.geom_conaffinity[g] = 2, 1
            elif body == DUPLO_BODY and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_conaffinity[g]:
                m.geom_contype[g], m.geom_conaffinity[g] = 4, duplo_affinity
            elif body == DUPLO_BODY and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER and m.geom_conaffinity[g]:
                m.geom_contype[g], m.geom_conaffinity[g] = 8, 1
    return m


def collision_pairs(m: mujoco.MjModel) -> list[tuple[int, int]]:
    """Geom pairs that can collide under the contype/conaffinity/exclude/parent filters (as MJX counts)."""
    excl = {(int(b >> 16), int(b & 0xFFFF)) for b in m.exclude_signature}
    pairs = []
    for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            if b1 == b2 or not ((m.geom_contype[g1] & m.geom_conaffinity[g2])
                                or (m.geom_contype[g2] & m.geom_conaffinity[g1])):
                continue
            w1, w2 = m.body_weldid[b1], m.body_weldid[b2]
            if w1 == w2:
                continue
            p1, p2 = m.body_weldid[m.body_parentid[w1]], m.body_weldid[m.body_parentid[w2]]
            if (p1 == w2 or p2 == w1) and not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT):
                if w1 != 0 and w2 != 0:
                    continue
            if (min(b1, b2), max(b1, b2)) in {(min(a, b), max(a, b)) for a, b in excl}:
                continue
            pairs.append((g1, g2))
    return pairs


# ---------------------------------------------------------------------------------------------------------
# Observation, reward, reset
# ---------------------------------------------------------------------------------------------------------
def _id(m, obj, name):
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        raise KeyError(f"{name!r} not in the jaco model")
    return i


def _sensor_slice(m, name):
    i = _id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
    return slice(int(m.sensor_adr[i]), int(m.sensor_adr[i] + m.sensor_dim[i]))


def symlog1p(x):
    """The ftt corruptor of dm_control manipulation observations: sign(x) log(1 + |x|)."""
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def make_observe_and_reward(mj_model: mujoco.MjModel):
    """(observe(m, d) -> [55], reward(m, d) -> []) for data whose position/velocity stage is current."""
    arm_j = [_id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINTS]
    fin_j = [_id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINTS]
    arm_q = jnp.asarray(mj_model.jnt_qposadr[arm_j])
    arm_v = jnp.asarray(mj_model.jnt_dofadr[arm_j])
    fin_q = jnp.asarray(mj_model.jnt_qposadr[fin_j])
    fin_v = jnp.asarray(mj_model.jnt_dofadr[fin_j])
    # Torque sensors: 3 axes in the site frame (the sites sit in the joint's body frame, unrotated);
    # dm_control projects them onto the joint's local axis (physics.bind(joints).axis).
    torque_idx = np.concatenate([np.arange(_sensor_slice(mj_model, f"{n}_torque").start,
                                           _sensor_slice(mj_model, f"{n}_torque").stop)
                                 for n in ARM_JOINTS])
    torque_idx = jnp.asarray(torque_idx)
    axes = jnp.asarray(mj_model.jnt_axis[arm_j], jnp.float32)  # [6, 3]
    site_quat = np.asarray([mj_model.site_quat[mj_model.sensor_objid[
        _id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_torque")]] for n in ARM_JOINTS])
    assert np.allclose(site_quat, [1, 0, 0, 0]), "torque sites are expected unrotated"
    duplo_idx = jnp.asarray(np.concatenate([
        np.arange(_sensor_slice(mj_model, f"{DUPLO_BODY}{n}").start,
                  _sensor_slice(mj_model, f"{DUPLO_BODY}{n}").stop) for n in DUPLO_SENSORS]))
    pinch = _id(mj_model, mujoco.mjtObj.mjOBJ_SITE, PINCH_SITE)
    duplo = _id(mj_model, mujoco.mjtObj.mjOBJ_BODY, DUPLO_BODY)

    def observe(m, d):
        q = d.qpos[arm_q]
        torque = jnp.sum(d.sensordata[torque_idx].reshape(6, 3) * axes, axis=-1)
        return jnp.concatenate([
            jnp.stack([jnp.sin(q), jnp.cos(q)], axis=-1).ravel(),  # jaco_arm/joints_pos [6 x (sin, cos)]
            symlog1p(torque),  # jaco_arm/joints_torque
            d.qvel[arm_v],  # jaco_arm/joints_vel
            d.qpos[fin_q],  # jaco_hand/joints_pos
            d.qvel[fin_v],  # jaco_hand/joints_vel
            d.site_xpos[pinch],  # jaco_hand/pinch_site_pos
            d.site_xmat[pinch].ravel(),  # jaco_hand/pinch_site_rmat
            d.sensordata[duplo_idx],  # duplo2x4/{angular_velocity, linear_velocity, orientation, position}
        ])

    def reward(m, d):
        # MTReach.get_reward: pinch site to the Duplo's attachment-frame body (its bottom centre).
        dist = jnp.linalg.norm(d.site_xpos[pinch] - d.xpos[duplo])
        return tolerance(dist, bounds=(0.0, _TARGET_RADIUS), margin=_TARGET_RADIUS)

    return observe, reward


def ctrl_from_action(mj_model: mujoco.MjModel, action: np.ndarray) -> np.ndarray:
    """URLB's action scaling for MuJoCo C rollouts: [-1, 1] -> the actuators' ctrlrange (as Env.scale_action)."""
    low, high = mj_model.actuator_ctrlrange[:, 0], mj_model.actuator_ctrlrange[:, 1]
    return low + (high - low) * (action + 1) / 2


def load_bank(path: str = BANK_PATH) -> dict[str, np.ndarray]:
    """The dm_control reset states: qpos [4, N, 16], qvel [4, N, 15], act [4, N, 0] (task order TASKS)."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} missing; run `python scripts/make_jaco_bank.py`")
    with np.load(path) as f:
        bank = {k: f[k] for k in f.files}
    if tuple(str(t) for t in bank["tasks"]) != TASKS:
        raise ValueError(f"bank tasks {bank['tasks']} != {TASKS}")
    return bank


def bank_starts(bank: dict[str, np.ndarray], per_task: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first per_task states of every task, task-major -> qpos [4 n, 16], qvel [4 n, 15], task ids [4 n]."""
    if not 1 <= per_task <= bank["qpos"].shape[1]:
        raise ValueError(f"per_task {per_task}: the bank has 1..{bank['qpos'].shape[1]} states per task")
    qpos = bank["qpos"][:, :per_task].reshape(-1, bank["qpos"].shape[-1])
    qvel = bank["qvel"][:, :per_task].reshape(-1, bank["qvel"].shape[-1])
    return qpos, qvel, np.repeat(np.arange(len(TASKS)), per_task)


def jit_bank_rollout(env, qpos: np.ndarray, qvel: np.ndarray, task_ids: np.ndarray):
    """Batched reset-from-state and step of `env`, jit-compiled at the starts' batch B -> (reset_fn, step_fn, s).

    reset_fn(qpos [B, nq], qvel [B, nv], task_ids [B]) -> states; step_fn(states, actions [B, nu]). Compiled here,
    at B (another batch size would compile again); s is the compile's wall seconds.
    """
    reset_fn = jax.jit(jax.vmap(lambda q, v, t: env.reset_from(q, v, task_id=t)))
    step_fn = jax.jit(jax.vmap(env.step))
    t0 = time.time()
    states = reset_fn(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), jnp.asarray(task_ids))
    jax.block_until_ready(step_fn(states, jnp.zeros((len(qpos), env.action_size))))
    return reset_fn, step_fn, time.time() - t0


def load_dm_control_model(maxhullvert: int | None = None, box_proxies: bool = False) -> mujoco.MjModel:
    """dm_control's compiled MjModel of the task (identical for the 4 tasks: only the reset differs).

    maxhullvert: if set, the MJCF is recompiled (MjSpec) with every mesh's convex hull limited to this many
    vertices (dm_control's hulls have 35-230); everything else compiles identically.
    box_proxies: also recompile with `add_box_proxies` (the robot collides through boxes, not meshes).
    """
    env = make_dm_control_env(TASKS[0], seed=0)
    env.reset()
    if maxhullvert is None and not box_proxies:
        return env.physics.model.ptr
    root = env.task.root_entity.mjcf_model
    spec = mujoco.MjSpec.from_string(root.to_xml_string(), assets=root.get_assets())
    for mesh in spec.meshes:
        if maxhullvert is not None:
            mesh.maxhullvert = maxhullvert
    if box_proxies:
        add_box_proxies(spec, spec.compile())
    return spec.compile()


def oriented_bounding_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Principal-axis bounding box of points [N, 3] -> (centre [3], axes [3, 3] as columns, half sizes [3])."""
    mean = points.mean(0)
    _, _, vt = np.linalg.svd(points - mean, full_matrices=False)
    axes = vt.T.copy()
    if np.linalg.det(axes) < 0:  # a rotation, not a reflection
        axes[:, 2] *= -1
    local = (points - mean) @ axes
    lo, hi = local.min(0), local.max(0)
    return mean + axes @ ((lo + hi) / 2), axes, (hi - lo) / 2


def robot_collision_meshes(m: mujoco.MjModel) -> list[int]:
    """The robot's mesh geoms that collide (arm links, hand, fingers)."""
    body = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or ""  # noqa: E731
    return [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
            and body(g).startswith("jaco_arm/") and (m.geom_contype[g] or m.geom_conaffinity[g])]


def _solmix_of(compiled: mujoco.MjModel, g: int) -> dict:
    """The geom's solmix as a keyword for `add_geom`, or nothing: MuJoCo 4.1 removed solmix from models and specs."""
    return {"solmix": float(compiled.geom_solmix[g])} if hasattr(compiled, "geom_solmix") else {}


def add_box_proxies(spec: mujoco.MjSpec, compiled: mujoco.MjModel) -> None:
    """Collision proxies for MJX speed: each robot collision mesh gets an invisible (group 3), massless box
    that bounds its vertices along their principal axes, with the mesh's contact properties; the mesh keeps
    drawing but stops colliding.

    Why: MJX-JAX runs one convex-convex (SAT) function per distinct mesh and pair type, 17 groups for the robot's
    meshes against the floor and the Duplo, and they dominate the step (jaco 46 ms per control step at B=1 and
    129 ms at B=16 on an H200; docs/BENCHMARKS.md). All boxes share two functions (box-plane, box-box).
    What it changes: the contact geometry (a box is a superset of the mesh, so contacts start up to the
    box-hull gap early); measured in docs/ENVIRONMENTS.md ("Jaco in contact"): rejected, kept to rerun that
    measurement."""
    for g in robot_collision_meshes(compiled):
        mesh = compiled.geom_dataid[g]
        start, count = compiled.mesh_vertadr[mesh], compiled.mesh_vertnum[mesh]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, compiled.geom_quat[g])
        verts = compiled.geom_pos[g] + compiled.mesh_vert[start:start + count] @ rot.reshape(3, 3).T  # body frame
        centre, axes, half = oriented_bounding_box(verts)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, axes.flatten())
        name = mujoco.mj_id2name(compiled, mujoco.mjtObj.mjOBJ_GEOM, g)
        spec.body(mujoco.mj_id2name(compiled, mujoco.mjtObj.mjOBJ_BODY, compiled.geom_bodyid[g])).add_geom(
            name=f"{name}_proxy", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=centre, quat=quat, group=3,
            rgba=[0, 0, 0, 0], density=0, mass=0, meshname="", material="",  # not the class's (fingers' mesh)
            contype=int(compiled.geom_contype[g]), conaffinity=int(compiled.geom_conaffinity[g]),
            condim=int(compiled.geom_condim[g]), priority=int(compiled.geom_priority[g]),
            friction=compiled.geom_friction[g], solref=compiled.geom_solref[g], solimp=compiled.geom_solimp[g],
            margin=float(compiled.geom_margin[g]), gap=float(compiled.geom_gap[g]), **_solmix_of(compiled, g))
        spec.geom(name).contype = 0
        spec.geom(name).conaffinity = 0


def build(settings: str = physics_settings.DEFAULT) -> tuple[DomainSpec, mjx.Model]:
    return build_from_options(physics_settings.options("jaco", settings), settings)


def build_from_options(opts: physics_settings.Options, settings: str = "custom"):
    """Jaco with explicit physics options (used to measure candidate settings)."""
    mj_model = load_dm_control_model(maxhullvert=MAXHULLVERT, box_proxies=opts.box_proxies)
    mj_model = physics_settings.apply_options(
        mjx_model_from_dm_control(mj_model, duplo_contacts=opts.duplo_contacts), opts)
    observe, reward = make_observe_and_reward(mj_model)
    bank = load_bank()
    bank_qpos = jnp.asarray(bank["qpos"], jnp.float32)  # [4, N, nq]
    bank_qvel = jnp.asarray(bank["qvel"], jnp.float32)
    bank_act = jnp.asarray(bank["act"], jnp.float32)
    n_bank = bank_qpos.shape[1]
    # The bank states' acceleration-stage sensors (the arm's joint torques; the Duplo's force sensor too, not
    # observed), by MuJoCo in float64 under this model's own options: Env.reset then skips mj_forward and its
    # constraint solve (with the lighter position/velocity stage, the lowered reset went from 36,037 to 11,338
    # StableHLO ops, scripts/hlo_size.py; the fine-tune block holds a reset and a step).
    bank_acc = jnp.asarray(acc_sensordata(mj_model, bank["qpos"], bank["qvel"], bank["act"]), jnp.float32)

    def bank_index(key):
        return jax.random.randint(key, (), 0, n_bank)

    def init_physics(key, task_id):
        # A uniform draw from dm_control's (IK + rejection + settle) reset states of this task.
        i = bank_index(key)
        return bank_qpos[task_id, i], bank_qvel[task_id, i], bank_act[task_id, i]

    def init_acc_sensors(key, task_id):  # of the same draw as init_physics(key, task_id)
        return bank_acc[task_id, bank_index(key)]

    spec = DomainSpec(
        domain="jaco",
        tasks=TASKS,
        mj_model=mj_model,
        n_substeps=N_SUBSTEPS,
        episode_frames=EPISODE_FRAMES,
        ctrl_low=mj_model.actuator_ctrlrange[:, 0].copy(),
        ctrl_high=mj_model.actuator_ctrlrange[:, 1].copy(),
        init_physics=init_physics,
        init_acc_sensors=init_acc_sensors,
        observe=observe,
        rewards=(reward,) * len(TASKS),
        settings=settings,
        notes="MJX model changes vs dm_control: see mjx_model_from_dm_control and docs/ENVIRONMENTS.md § Jaco",
    )
    return spec, mjx.put_model(mj_model, device=jax.local_devices()[0])  # this process's device (multi-host)


def render_model_and_kinematics(qpos_batch) -> tuple[mujoco.MjModel, mjx.Data]:
    """The jaco MJX model (as mujoco.MjModel) and stacked mjx.Data [N] of the given qpos [N, nq], with the
    kinematics by MuJoCo on the CPU (mj_forward + put_data): for rendering without compiling jaco's MJX
    physics (minutes on CPU). Used by the renderer's test and its reference-image script."""
    mj_model = mjx_model_from_dm_control(load_dm_control_model(maxhullvert=MAXHULLVERT))
    datas = []
    for qpos in qpos_batch:
        d = mujoco.MjData(mj_model)
        d.qpos[:] = qpos
        mujoco.mj_forward(mj_model, d)
        datas.append(mjx.put_data(mj_model, d))
    return mj_model, jax.tree.map(lambda *x: jnp.stack(x), *datas)
