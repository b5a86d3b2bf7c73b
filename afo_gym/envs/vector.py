"""The native vector env: N episodes in one :class:`EpisodeBatch` (one compiled call per step).

One generic class serves every task: ``AFOVectorEnv(HalfCarEnv, num_envs=N, **kwargs)``
takes a single env class and its keyword arguments;
``gym.make_vec("AFO-HalfCar-v0", num_envs=N)`` builds it (the registered vector entry point,
:func:`afo_gym.envs.registration.register_env`).  Element i seeded with ``seed + i`` equals a
single env seeded with ``seed + i`` (same actions → bit-identical trajectories).

Autoreset follows Gymnasium (``autoreset_mode``, an attribute and ``metadata`` entry):
``NEXT_STEP`` by default (the step after an episode ends resets that element, ignores its
action and returns reward 0, and that element's observation and ``info`` are those of its
reset), ``SAME_STEP`` (the final observation and info go into
``info["final_obs"]``/``info["final_info"]``, masked by ``info["_final_obs"]``: one array
over the batch, zeros where no episode ended, where ``SyncVectorEnv`` gives an object array
with None there; the returned ones are the new episode's;
the SB3 adapter and torchrl's ``GymWrapper`` use it) or ``DISABLED`` (no autoreset: the
caller resets finished elements with ``reset(options={"reset_mask": mask})``, torchrl's
preferred mode).  Episodes are truncated after ``max_episode_steps``.

The rest of Gymnasium's vector API: ``render()`` gives a tuple of one frame per element
(``render_mode="rgb_array"``) or shows the first four side by side (``"human"``);
``call(name, ...)``, ``get_attr(name)`` and ``set_attr(name, values)`` work as for a
``SyncVectorEnv`` on the attributes of this env, which its elements share (``"render"``,
``"np_random"`` and ``"np_random_seed"`` give one value per element, ``"observation_space"``
and ``"action_space"`` an element's space: :data:`PER_ELEMENT_ATTRS`); ``set_attr`` takes
one value or the same value for every element.  ``metadata["render_fps"]`` is 1/``control_period``.

What cannot be changed from here: ``gym.make_vec(id, ..., vector_kwargs={...})`` raises in
Gymnasium itself ("Custom vector environment can be passed arguments only through
kwargs"), before this class is called, whenever the vector entry point is used (the default
for these ids).  Give the same settings as keywords, ``gym.make_vec(id, num_envs=N,
autoreset_mode=AutoresetMode.SAME_STEP)`` (``autoreset_mode``, ``render_mode``,
``max_episode_steps`` and ``copy`` are taken), or ask for Gymnasium's own vector env of
single envs with ``vectorization_mode="sync"`` (or ``"async"``), which takes
``vector_kwargs``.

Errors: stepping before ``reset`` raises ``RuntimeError``; a bad action, seed,
``reset_mask`` or ``options`` raises ``ValueError`` before anything changes (a rejected step
does not consume a pending autoreset).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from afo_gym._checks import check_bool, check_int
from afo_gym.envs.base import AFOEnv, check_options, render_fps
from afo_gym.envs.batch import EpisodeBatch, TaskAccess, settings_from_kwargs
from afo_gym.envs.rendering import HumanViewer

#: Elements shown side by side by ``render_mode="human"``.
HUMAN_TILES = 4
#: The attributes ``call``/``get_attr`` give one value per element of (an element's space,
#: generator and seed); every other attribute is the env's, shared by its elements.
PER_ELEMENT_ATTRS = ("observation_space", "action_space", "np_random", "np_random_seed")


def autoreset_mode_of(value: AutoresetMode | str) -> AutoresetMode:
    """An :class:`AutoresetMode` from itself, its value ("NextStep") or its name
    ("NEXT_STEP", any case); else ValueError."""
    if isinstance(value, AutoresetMode):
        return value
    if isinstance(value, str):
        for mode in AutoresetMode:
            if value in (mode.value, mode.name) or value.upper() == mode.name:
                return mode
    raise ValueError(f"autoreset_mode must be one of {[m.name for m in AutoresetMode]}, got "
                     f"{value!r}")


class AFOVectorEnv(TaskAccess, VectorEnv):
    """A Gymnasium VectorEnv of ``num_envs`` episodes of the single env class ``env_cls``
    (same keyword arguments), integrated by one batched core."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, env_cls: type[AFOEnv], num_envs: int = 1,
                 max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, copy: bool = True, **kwargs: Any) -> None:
        if not (isinstance(env_cls, type) and issubclass(env_cls, AFOEnv)):
            raise ValueError(f"env_cls must be an AFOEnv subclass, got {env_cls!r}")
        num_envs = check_int("num_envs", num_envs, 1)
        if max_episode_steps is not None:
            max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        mode = autoreset_mode_of(autoreset_mode)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        check_bool("copy", copy)  # observations are fresh arrays every call: always a copy
        self.settings = settings_from_kwargs(env_cls.settings_cls, kwargs, "AFOVectorEnv")
        self.env_cls = env_cls
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode,
                         "render_fps": render_fps(self.settings.control_period)}
        self.render_mode = render_mode
        self.num_envs = num_envs
        self.task = env_cls.task_cls(self.settings)
        self.max_episode_steps = max_episode_steps
        self._batch = EpisodeBatch(self.task, self.num_envs,
                                   self.settings.horizon or max_episode_steps)
        high = self.task.obs_high.astype(np.float32)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        n_u = self.task.plant.n_inputs
        self.single_action_space = spaces.Box(-1.0, 1.0, (n_u,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = np.zeros(self.num_envs, bool)
        self._mask_keys = [f"_{name}" for name in self._batch.info_names]  # info's masks
        self._viewer: HumanViewer | None = None

    @property
    def simulator(self):
        return self._batch.sim

    @property
    def info_names(self) -> list[str]:
        """The keys of a step's ``info`` (besides the masks and the autoreset's entries)."""
        return self._batch.info_names

    # -- reset and step ---------------------------------------------------------------------

    def _seeds(self, seed: Any) -> list[int | None] | None:
        """``seed`` as one seed per element (None: keep the generators); else ValueError."""
        n = self.num_envs
        if seed is None:
            return None
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            first = check_int("seed", seed, 0)
            return [first + i for i in range(n)]
        if isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, str) \
                and len(seed) == n:
            return [None if s is None else check_int(f"seed[{i}]", s, 0)
                    for i, s in enumerate(seed)]
        raise ValueError(f"seed must be None, an int >= 0 or a list of {n} ints >= 0 (or None), "
                         f"got {seed!r}")

    def _reset_mask(self, options: Any) -> np.ndarray | None:
        """The validated ``options["reset_mask"]`` (None: every element)."""
        mask = check_options(options, ("reset_mask",)).get("reset_mask")
        if mask is None:
            return None
        m = np.asarray(mask)
        if m.dtype != bool or m.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a boolean array of shape "
                             f"({self.num_envs},), got {mask!r}")
        return m.copy()

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        """New episodes for every element, or those of ``options["reset_mask"]`` (a seed list
        seeds those only); ``info`` has a step's keys (the reward terms 0) and their masks.
        Everything is checked before anything changes."""
        seeds = self._seeds(seed)
        mask = self._reset_mask(options)
        batch = self._batch
        if seeds is not None:
            for i, s in enumerate(seeds):
                if mask is None or mask[i]:
                    batch.seed(i, s)
            self._np_random, self._np_random_seed = batch.rngs[0], seeds[0]
        batch.reset(mask)
        obs, table = batch.evaluate()
        self._needs_reset = np.zeros(self.num_envs, bool) if mask is None else \
            self._needs_reset & ~mask
        valid = np.ones(self.num_envs, bool) if mask is None else mask
        info = batch.info(table)
        info.update(dict.fromkeys(self._mask_keys, valid))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, actions: np.ndarray):
        """One control period of every element (autoreset: module docstring)."""
        batch = self._batch
        if not batch.started.all():
            raise RuntimeError("call reset() before step() (every element must have been "
                               "reset)")
        actions = batch.check_action(actions)  # before an autoreset, which it must not consume
        mode = self.autoreset_mode
        starting = self._needs_reset
        any_start = bool(starting.any())
        if any_start:  # NEXT_STEP: these elements reset now instead of stepping
            batch.reset(starting)
            obs, reward, terminated, table = batch.step(actions, active=~starting)
            self._fresh_rows(starting, obs, table)  # their obs and info: the reset's
        else:
            obs, reward, terminated, table = batch.step(actions)
        info = batch.info(table)
        truncated = np.zeros(self.num_envs, bool)
        if self.max_episode_steps is not None:
            truncated = (batch.steps >= self.max_episode_steps) & ~terminated
        if any_start:
            reward = np.where(starting, 0.0, reward)
            terminated &= ~starting
            truncated &= ~starting
        else:
            reward = reward.copy()  # (a column of the table that info's arrays view)
        done = terminated | truncated
        info.update(dict.fromkeys(self._mask_keys, np.ones(self.num_envs, bool)))
        self._needs_reset = np.zeros(self.num_envs, bool)
        if mode == AutoresetMode.SAME_STEP and done.any():
            final = batch.info(table.copy())  # (info's arrays are views of the table)
            info["final_obs"] = np.where(done[:, None], obs, 0.0).astype(np.float32)
            info["_final_obs"] = done
            info["final_info"] = {**final, **dict.fromkeys(self._mask_keys, done)}
            info["_final_info"] = done
            batch.reset(done)
            self._fresh_rows(done, obs, table)  # the returned obs and info: the new episodes'
            info.update(batch.info(table))
        elif mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = done
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _fresh_rows(self, mask: np.ndarray, obs: np.ndarray, table: np.ndarray) -> None:
        """Overwrite the rows ``mask`` of a step's ``obs`` and ``table`` with those of the
        elements' current (just reset) state, as :meth:`reset` returns them."""
        obs_new, fresh = self._batch.evaluate()
        obs[mask] = obs_new[mask]
        table[mask] = fresh[mask]

    # -- rendering and the rest of the vector API ------------------------------------------

    def render(self) -> tuple[np.ndarray | None, ...] | None:
        """One frame per element (``render_mode="rgb_array"``; None each before ``reset``),
        or a window of the first :data:`HUMAN_TILES` side by side (``"human"``, returns
        None)."""
        if self.render_mode is None:
            return None
        if not self._batch.started.all():
            return (None,) * self.num_envs if self.render_mode == "rgb_array" else None
        if self.render_mode == "rgb_array":
            return tuple(self.task.render_frame(self._batch.sim, i)
                         for i in range(self.num_envs))
        tiles = [self.task.render_frame(self._batch.sim, i)
                 for i in range(min(self.num_envs, HUMAN_TILES))]
        if self._viewer is None:
            self._viewer = HumanViewer(fps=self.metadata["render_fps"],
                                       title=f"{self.env_cls.__name__} × {self.num_envs}")
        self._viewer.show(np.concatenate(tiles, axis=1))
        return None

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """As ``SyncVectorEnv.call``: one result per element.  ``"render"`` renders every
        element, ``"np_random"`` and ``"np_random_seed"`` give each element's generator and
        seed; any other attribute is this env's (its elements share it): a method is called
        once, its result repeated."""
        n = self.num_envs
        if name == "render":
            if self.render_mode == "rgb_array" and self._batch.started.all():
                return tuple(self.task.render_frame(self._batch.sim, i) for i in range(n))
            return (None,) * n
        if name in PER_ELEMENT_ATTRS:
            if name == "np_random":
                return tuple(self._batch.rngs)
            if name == "np_random_seed":
                return tuple(self._batch.seeds)
            return (getattr(self, f"single_{name}"),) * n  # an element's, as a single env's
        if not isinstance(name, str) or not hasattr(self, name):
            raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")
        value = getattr(self, name)
        if callable(value):
            value = value(*args, **kwargs)
        return (value,) * n

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """As ``SyncVectorEnv.get_attr``: ``call(name)``."""
        return self.call(name)

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """As ``SyncVectorEnv.set_attr``, for an attribute the elements share: one value, or
        a list of ``num_envs`` equal values; different values per element raise
        ValueError."""
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise ValueError(f"set_attr({name!r}): give one value or {self.num_envs}, got "
                                 f"{len(values)}")
            first = values[0]
            if any(v is not first and not _same(v, first) for v in values[1:]):
                raise ValueError(f"set_attr({name!r}): the elements of {type(self).__name__} "
                                 f"share their attributes; got different values per element")
            values = first
        self.set_shared_attr(name, values)

    def set_shared_attr(self, name: str, value: Any) -> None:
        """Set an attribute the elements share, checked as the constructor checks it:
        ``autoreset_mode`` (a mode or its name), ``render_mode``; those of
        :data:`FIXED_ATTRS` are fixed when the env is made (the batch, its spaces and its
        episodes are built for them): another value raises."""
        if name == "autoreset_mode":
            value = autoreset_mode_of(value)
            self.metadata = {**self.metadata, "autoreset_mode": value}
        elif name == "render_mode" and value not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {value!r}")
        elif name in FIXED_ATTRS and not _same(value, getattr(self, name)):
            raise ValueError(f"{name} is fixed when the env is made (the batch, its spaces and "
                             f"its episodes are built for {getattr(self, name)!r}); make a new "
                             f"env")
        setattr(self, name, value)

    def close_extras(self, **kwargs: Any) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


#: What ``set_attr`` may not change (the constructor's arguments and what is built from them).
FIXED_ATTRS = ("num_envs", "max_episode_steps", "settings", "env_cls", "task",
               "single_observation_space", "single_action_space", "observation_space",
               "action_space")


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(np.all(a == b))
    except Exception:  # noqa: BLE001  (incomparable values are different)
        return False
