"""Walker (planar biped): dm_control suite walker stand/walk/run and URLB's custom flip.

Ports dm_control/suite/walker.py and url_benchmark/custom_dmc_tasks/walker.py (SPEC §1.3). The MJCF is the
suite's (URLB's custom walker.xml compiles to the same MjModel); the only change for MJX is an added
`subtreeangmom` sensor on the torso, which MJX needs to expose `subtree_angmom` (flip's reward). Sensors do not
change the physics.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from dm_control.suite import walker as dmc_walker
from mujoco import mjx

from envs import physics_settings
from envs.base import DomainSpec
from envs.rewards import tolerance

TASKS = ("stand", "walk", "run", "flip")
_STAND_HEIGHT = 1.2
_WALK_SPEED = 1.0
_RUN_SPEED = 8.0
_SPIN_SPEED = 5.0
N_SUBSTEPS = 10  # control 0.025 s / physics 0.0025 s
EPISODE_FRAMES = 1000


def load_mj_model() -> mujoco.MjModel:
    """dm_control's walker MjModel plus a torso subtreeangmom sensor (read by flip's reward)."""
    xml, assets = dmc_walker.get_model_and_assets()
    xml = xml.decode().replace(
        '<subtreelinvel name="torso_subtreelinvel" body="torso"/>',
        '<subtreelinvel name="torso_subtreelinvel" body="torso"/>\n'
        '    <subtreeangmom name="torso_subtreeangmom" body="torso"/>',
    )
    return mujoco.MjModel.from_xml_string(xml, assets)


def _sensor_slice(mj_model, name):
    i = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    adr, dim = int(mj_model.sensor_adr[i]), int(mj_model.sensor_dim[i])
    return slice(adr, adr + dim)


def build(settings: str = physics_settings.DEFAULT) -> tuple[DomainSpec, mjx.Model]:
    return build_from_options(physics_settings.options("walker", settings), settings)


def build_from_options(opts: physics_settings.Options, settings: str = "custom"):
    """The walker with explicit physics options (used to measure candidate settings)."""
    mj_model = physics_settings.apply_options(load_mj_model(), opts)
    torso = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    linvel = _sensor_slice(mj_model, "torso_subtreelinvel")
    angmom = _sensor_slice(mj_model, "torso_subtreeangmom")

    # Joints in order: rootz (slide), rootx (slide), rooty (hinge, unlimited), 6 limited hinges.
    jnt_type = np.asarray(mj_model.jnt_type)
    hinge = jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    limited = np.asarray(mj_model.jnt_limited, bool) & hinge
    low = np.where(limited, mj_model.jnt_range[:, 0], -np.pi).astype(np.float32)
    high = np.where(limited, mj_model.jnt_range[:, 1], np.pi).astype(np.float32)
    qpos0 = np.asarray(mj_model.qpos0, np.float32)

    def init_physics(key, task_id):
        # randomize_limited_and_rotational_joints: hinges ~ U(range) or U(-pi, pi); slides stay at 0.
        del task_id
        u = jax.random.uniform(key, (mj_model.njnt,), minval=low, maxval=high)
        qpos = jnp.where(jnp.asarray(hinge), u, qpos0)
        return qpos, jnp.zeros(mj_model.nv), jnp.zeros(mj_model.na)

    def observe(m, d):
        orientations = d.xmat[1:, 0, jnp.array([0, 2])].ravel()  # [7 bodies x (xx, xz)]
        height = d.xpos[torso, 2:3]
        return jnp.concatenate([orientations, height, d.qvel])  # [24]

    def stand_reward(d):
        standing = tolerance(d.xpos[torso, 2], (_STAND_HEIGHT, float("inf")), margin=_STAND_HEIGHT / 2)
        upright = (1.0 + d.xmat[torso, 2, 2]) / 2.0
        return (3.0 * standing + upright) / 4.0

    def move_reward(speed):
        def reward(m, d):
            move = tolerance(
                d.sensordata[linvel][0], (speed, float("inf")), margin=speed / 2,
                value_at_margin=0.5, sigmoid="linear",
            )
            return stand_reward(d) * (5.0 * move + 1.0) / 6.0
        return reward

    def flip_reward(m, d):
        # URLB custom walker.py: forward=True, move_speed unused; angular momentum y of the torso subtree.
        move = tolerance(
            d.sensordata[angmom][1], (_SPIN_SPEED, float("inf")), margin=_SPIN_SPEED,
            value_at_margin=0.0, sigmoid="linear",
        )
        return stand_reward(d) * (5.0 * move + 1.0) / 6.0

    spec = DomainSpec(
        domain="walker",
        tasks=TASKS,
        mj_model=mj_model,
        n_substeps=N_SUBSTEPS,
        episode_frames=EPISODE_FRAMES,
        ctrl_low=mj_model.actuator_ctrlrange[:, 0].copy(),
        ctrl_high=mj_model.actuator_ctrlrange[:, 1].copy(),
        init_physics=init_physics,
        observe=observe,
        rewards=(lambda m, d: stand_reward(d), move_reward(_WALK_SPEED), move_reward(_RUN_SPEED),
                 flip_reward),
        settings=settings,
    )
    return spec, mjx.put_model(mj_model, device=jax.local_devices()[0])  # this process's device (multi-host)
