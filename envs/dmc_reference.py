"""dm_control reference rollouts of URLB's walker/quadruped tasks, for parity tests and measurements (CPU, numpy).

Suite tasks use `suite.load`; URLB's custom tasks (walker_flip, quadruped_stand/jump) have the same physics, reset
and observation as a suite task of their domain (SPEC §1.3-1.4), so they load that task and compute their reward
from the dm_control physics with URLB's formulas. Actions are URLB's: [-1, 1], rescaled to the ctrlrange.
"""
import numpy as np
from dm_control import suite
from dm_control.utils import rewards

_SUITE_TASK = {"walker_flip": "walker_stand", "quadruped_stand": "quadruped_walk", "quadruped_jump": "quadruped_walk"}


def _upright(physics):
    return rewards.tolerance(physics.torso_upright(), bounds=(1.0, float("inf")), sigmoid="linear", margin=2.0,
                             value_at_margin=0)


def _walker_flip(physics):
    standing = rewards.tolerance(physics.torso_height(), bounds=(1.2, float("inf")), margin=0.6)
    upright = (1 + physics.torso_upright()) / 2
    stand = (3 * standing + upright) / 4
    angmom = physics.named.data.subtree_angmom["torso"][1]
    move = rewards.tolerance(angmom, bounds=(5.0, float("inf")), margin=5.0, value_at_margin=0, sigmoid="linear")
    return stand * (5 * move + 1) / 6


def _quadruped_jump(physics):
    com_z = physics.named.data.sensordata["center_of_mass"][2]
    jump = rewards.tolerance(com_z, bounds=(1.0, float("inf")), margin=1.0, value_at_margin=0.5, sigmoid="linear")
    return _upright(physics) * jump


_CUSTOM_REWARD = {"walker_flip": _walker_flip, "quadruped_stand": _upright, "quadruped_jump": _quadruped_jump}


class Reference:
    """One dm_control env of a URLB task; `reset()` -> (qpos, qvel, act, obs), `step(a)` -> (obs, reward)."""

    def __init__(self, task: str, seed: int):
        self.task = task
        domain, name = _SUITE_TASK.get(task, task).split("_", 1)
        self.env = suite.load(domain, name, task_kwargs={"random": seed},
                              environment_kwargs={"flat_observation": True})
        spec = self.env.action_spec()
        self.low, self.high = spec.minimum, spec.maximum

    @property
    def physics(self):
        return self.env.physics

    def _reward(self, timestep):
        fn = _CUSTOM_REWARD.get(self.task)
        return float(fn(self.physics)) if fn else float(timestep.reward)

    def reset(self):
        ts = self.env.reset()
        d = self.physics.data
        return d.qpos.copy(), d.qvel.copy(), d.act.copy(), ts.observation["observations"].astype(np.float32)

    def reward_now(self):
        """The task reward of the current physics state (as after a step)."""
        fn = _CUSTOM_REWARD.get(self.task)
        return float(fn(self.physics)) if fn else float(self.env.task.get_reward(self.physics))

    def step(self, action):
        ctrl = self.low + (self.high - self.low) * (np.clip(action, -1, 1) + 1) / 2
        ts = self.env.step(ctrl)
        return ts.observation["observations"].astype(np.float32), self._reward(ts)


def rollout(task: str, seed: int, actions: np.ndarray):
    """dm_control's reset state, its reward, and the obs [T+1, D] / rewards [T] under actions [T, A]."""
    ref = Reference(task, seed)
    qpos, qvel, act, obs0 = ref.reset()
    reward0 = ref.reward_now()
    obs, rews = [obs0], []
    for a in actions:
        o, r = ref.step(a)
        obs.append(o)
        rews.append(r)
    return (qpos, qvel, act), reward0, np.stack(obs), np.asarray(rews, np.float32)
