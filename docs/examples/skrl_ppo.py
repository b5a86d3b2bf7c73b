"""afo-gym in skrl: PPO on the native vector env, rendering every element.

    python docs/examples/skrl_ppo.py

skrl's ``wrap_env`` takes the native vector env as any Gymnasium ``VectorEnv``; with
``render_mode="rgb_array"`` its ``render()`` (``call("render")``) gives one frame per element,
and the trainer calls it every ``render_interval`` steps when not ``headless``.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.trainers.torch import SequentialTrainer
from torch import nn

import afo_gym  # noqa: F401  (registers the ids)


class Policy(GaussianMixin, Model):
    """A Gaussian policy on the observer's estimates x̂."""

    def __init__(self, observation_space, action_space, device=None) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space,
                       device=device)
        GaussianMixin.__init__(self, clip_actions=True)
        self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh(),
                                 nn.Linear(32, self.num_actions))
        self.log_std = nn.Parameter(torch.full((self.num_actions,), -1.0))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    """The value function."""

    def __init__(self, observation_space, action_space, device=None) -> None:
        Model.__init__(self, observation_space=observation_space, action_space=action_space,
                       device=device)
        DeterministicMixin.__init__(self)
        self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh(),
                                 nn.Linear(32, 1))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {}


def train(num_envs: int = 4, timesteps: int = 64, rollouts: int = 16, render_interval: int = 16,
          directory: str = "runs/skrl") -> tuple:
    """PPO for ``timesteps`` steps of ``num_envs`` half-cars; returns the frames of the last
    ``env.render()`` (one per element)."""
    venv = gym.make_vec("AFO-HalfCar-v0", num_envs=num_envs, render_mode="rgb_array")
    env = wrap_env(venv, wrapper="gymnasium", verbose=False)
    obs_space, act_space = env.observation_space, env.action_space
    models = {"policy": Policy(obs_space, act_space, env.device),
              "value": Value(obs_space, act_space, env.device)}
    cfg = PPO_CFG(rollouts=rollouts, learning_epochs=1, mini_batches=1)
    cfg.experiment.directory = directory
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    agent = PPO(models=models, memory=RandomMemory(memory_size=rollouts, num_envs=num_envs,
                                                   device=env.device),
                observation_space=obs_space, action_space=act_space, device=env.device,
                cfg=cfg)
    trainer = SequentialTrainer(env=env, agents=agent, cfg={
        "timesteps": timesteps, "headless": False, "render_interval": render_interval,
        "disable_progressbar": True, "close_environment_at_exit": False})
    trainer.train()
    frames = env.render()
    env.close()
    return frames


if __name__ == "__main__":
    frames = train()
    print(f"{len(frames)} frames of shape {frames[0].shape}")
