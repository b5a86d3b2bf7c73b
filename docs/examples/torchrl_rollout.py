"""afo-gym in torchrl: the single env by id, and the native vector env wrapped.

    python docs/examples/torchrl_rollout.py

``GymEnv("afo_gym:AFO-HalfCar-v0")`` builds the env by id (torchrl probes optional keywords
such as ``frameskip``; the env refuses them with a ``TypeError`` in Python's words, which
torchrl understands).  ``default_info_dict_reader()`` copies every ``info`` entry into the
tensordict: reset and step give the same keys, as numpy values, so torchrl infers their specs.
The native vector env is wrapped with ``GymWrapper``; ``autoreset_mode="DISABLED"`` is
torchrl's preferred mode (it resets finished elements itself through ``reset_mask``).
"""

from __future__ import annotations

import gymnasium as gym
from tensordict import TensorDictBase
from torchrl.envs import GymEnv, GymWrapper
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.utils import check_env_specs

import afo_gym  # noqa: F401  (registers the ids for gym.make_vec below)


def single(steps: int = 50) -> TensorDictBase:
    """A rollout of the single env, every ``info`` entry included."""
    env = GymEnv("afo_gym:AFO-HalfCar-v0")
    env.set_info_dict_reader(default_info_dict_reader())
    check_env_specs(env)
    env.set_seed(0)
    return env.rollout(steps)


def vector(num_envs: int = 4, steps: int = 30, max_episode_steps: int = 10,
           autoreset_mode: str = "DISABLED") -> TensorDictBase:
    """A rollout of the native vector env (episodes of ``max_episode_steps``, reset by torchrl
    or, with ``"SAME_STEP"``, by the env)."""
    venv = gym.make_vec("AFO-HalfCar-v0", num_envs=num_envs, autoreset_mode=autoreset_mode,
                        max_episode_steps=max_episode_steps)
    env = GymWrapper(venv)
    env.set_info_dict_reader(default_info_dict_reader())
    check_env_specs(env)
    env.set_seed(0)
    return env.rollout(steps, break_when_any_done=False)


if __name__ == "__main__":
    td = single()
    print(td)
    print("theta_norm after 50 steps:", float(td["next", "theta_norm"][-1]))
    td = vector()
    print(td.shape, "episodes ended:", int(td["next", "done"].sum()))
