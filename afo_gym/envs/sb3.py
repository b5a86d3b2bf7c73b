"""A Stable-Baselines3 ``VecEnv`` over the native vector envs (SB3 takes no Gymnasium VectorEnv).

SB3 resets finished episodes in the same step; the adapter runs the vector env with
Gymnasium's ``SAME_STEP`` autoreset, which has exactly that meaning.  As in SB3's
``DummyVecEnv``, at a done step ``infos[i]`` is the final step's info (the ``info_keys``)
with ``"terminal_observation"``, and the new episode's reset info goes to
``reset_infos[i]``; every ``infos[i]`` has ``"TimeLimit.truncated"``.  Like SB3's
``Monitor``, the adapter records each finished episode's return, length and wall time in
``infos[i]["episode"]`` (``{"r", "l", "t"}``), so SB3's ``ep_info_buffer``
(``rollout/ep_rew_mean``) fills without a ``VecMonitor`` (one on top overwrites the entry
with the same numbers).  ``seed`` and ``set_options`` act at the next ``reset`` only, as in
SB3 (``seed(None)`` draws a seed).  Stepping before ``reset`` raises ``RuntimeError``; a bad
action raises ``ValueError`` and changes nothing.

The elements of the batched env share their attributes and methods, so SB3's per-env calls
work where they have a per-element meaning: ``get_attr`` returns values without calling
anything (a method comes back as a callable of that element, ``get_attr(name)[i](...)`` being
``env_method(name, ..., indices=i)[0]``; ``observation_space``/``action_space`` are the
element's, ``np_random``/``np_random_seed`` each element's generator/seed);
``env_method("reset", indices=...)``
resets those elements only (one ``(obs, info)`` each; their episode statistics restart)
and ``env_method("render", ...)`` gives their frames.  Any other method, and ``set_attr``,
act on every element at once: for ``indices`` that are not every element they raise
``NotImplementedError`` (a method called for every element runs once, its result given for
each), as does ``env_method("step")`` (use ``step``).
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from afo_gym._checks import check_int
from afo_gym.envs.base import check_options
from afo_gym.envs.vector import PER_ELEMENT_ATTRS, AFOVectorEnv, _same

#: Per-step ``info`` entries copied into SB3's per-env info dicts by default.
DEFAULT_INFO_KEYS = ("theta_norm", "observer_diverged")


class ElementMethod:
    """A method of one element, as ``get_attr`` returns it: calling it is
    ``venv.env_method(name, ..., indices=index)[0]``."""

    def __init__(self, venv: SB3VecEnv, name: str, index: int) -> None:
        self.venv, self.name, self.index = venv, name, index

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.venv.env_method(self.name, *args, indices=[self.index], **kwargs)[0]

    def __repr__(self) -> str:
        return f"<method {self.name!r} of element {self.index} of {type(self.venv).__name__}>"


class SB3VecEnv(VecEnv):
    """SB3 view of an :class:`AFOVectorEnv` (built here from an id, or given; ``num_envs``
    defaults to 1 for an id and to the given env's, which it must equal)."""

    def __init__(self, env: str | AFOVectorEnv, num_envs: int | None = None,
                 seed: int | None = None, info_keys: Iterable[str] = DEFAULT_INFO_KEYS,
                 **env_kwargs: Any) -> None:
        if seed is not None:
            seed = check_int("seed", seed, 0)
        if isinstance(env, str):
            env = gym.make_vec(env, num_envs=1 if num_envs is None else num_envs,
                               vectorization_mode="vector_entry_point",
                               autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        elif env_kwargs:
            raise ValueError("env_kwargs are only accepted together with an env id")
        if not isinstance(env, AFOVectorEnv):
            raise ValueError(f"env must be an AFOVectorEnv or an afo_gym env id, got {env!r}")
        if num_envs is not None and check_int("num_envs", num_envs, 1) != env.num_envs:
            raise ValueError(f"num_envs={num_envs} differs from the given env's num_envs="
                             f"{env.num_envs} (leave num_envs out when giving an env)")
        if env.metadata["autoreset_mode"] != AutoresetMode.SAME_STEP:
            raise ValueError("the vector env must use autoreset_mode=SAME_STEP")
        self.venv = env
        self.info_keys = check_info_keys(info_keys, env.info_names)
        self._actions: tuple[Any] | None = None  # (actions,) of step_async, pending
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        if seed is not None:
            self.seed(seed)
        self.render_mode = env.render_mode
        self.metadata = {**self.metadata, "render_fps": env.metadata["render_fps"]}
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, np.int64)
        self._t_start = time.time()
        self._started = np.zeros(self.num_envs, bool)

    # -- reset and step ---------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        """New episodes for every element, with the seeds and options set for this reset
        (then forgotten); ``reset_infos`` gets each element's reset info."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds, options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        self._started[:] = True
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = self._infos(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = (actions,)  # checked by the vector env in step_wait

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started.all():
            raise RuntimeError("call reset() before step()")
        if self._actions is None:
            raise RuntimeError("call step_async(actions) before step_wait()")
        (actions,), self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        self._returns += reward
        self._lengths += 1
        infos = self._infos(info)
        if dones.any():
            elapsed = round(time.time() - self._t_start, 6)
            final = self._infos(info["final_info"])
            for i in np.flatnonzero(dones):
                self.reset_infos[i] = infos[i]  # the new episode's
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["episode"] = {"r": round(float(self._returns[i]), 6),
                                       "l": int(self._lengths[i]), "t": elapsed}
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
        for i, limit in enumerate(truncated & ~terminated):
            infos[i]["TimeLimit.truncated"] = bool(limit)
        return obs, reward.astype(np.float32), dones, infos

    def _infos(self, info: dict[str, Any], keys: Iterable[str] | None = None
               ) -> list[dict[str, Any]]:
        """Each element's entries ``keys`` (default ``info_keys``) of a vector ``info``; the
        vectors are copied (the vector env's are views of a table the next step rewrites)."""
        cols = [(k, info[k].copy() if info[k].ndim > 1 else info[k])
                for k in (self.info_keys if keys is None else keys)]
        return [{k: col[i] for k, col in cols} for i in range(self.num_envs)]

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """As SB3's: element i gets ``seed + i`` at the next reset (None: a random seed)."""
        return super().seed(None if seed is None else check_int("seed", seed, 0))

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """As SB3's: ``options`` for the next reset only.  The elements reset in one call, so
        a list must hold the same options for each; an unknown key raises at that reset."""
        n = self.num_envs
        each = [options] * n if options is None or isinstance(options, dict) else options
        if not isinstance(each, (list, tuple)) or len(each) != n or \
                any(o is not None and not isinstance(o, dict) for o in each):
            raise ValueError(f"options must be None, a dict or a list of {n} dicts, got "
                             f"{options!r}")
        each = [o or {} for o in each]
        if any(o.keys() != each[0].keys() or not all(_same(o[k], each[0][k]) for k in o)
               for o in each[1:]):
            raise NotImplementedError("set_options: the elements of the batched env reset in "
                                      "one call and take the same options; got different "
                                      "options per element")
        _refuse_reset_mask(each[0], "reset() resets every element; reset some with "
                                    "env_method('reset', indices=...)")
        super().set_options(each[0])

    # -- SB3's per-env calls ----------------------------------------------------------------

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Each target element's attribute, without calling it (a method comes back as an
        :class:`ElementMethod`); AttributeError if there is none."""
        idx = self._indices(indices)
        if attr_name in PER_ELEMENT_ATTRS:
            values = self.venv.call(attr_name)
            return [values[i] for i in idx]
        value = getattr(self.venv, attr_name)
        if inspect.ismethod(value):
            return [ElementMethod(self, attr_name, i) for i in idx]
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute of every element (which they share) to ``value``; other
        ``indices`` raise NotImplementedError."""
        idx = self._indices(indices)
        if idx:
            self._require_all("set_attr", attr_name, idx)
            if attr_name == "autoreset_mode":
                raise ValueError("set_attr('autoreset_mode'): the SB3 adapter runs the vector "
                                 "env with SAME_STEP autoreset, which SB3's VecEnv means")
            self.venv.set_shared_attr(attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """One result per target element: ``"reset"`` resets those elements only,
        ``"render"`` gives their frames; another method is the elements' shared one, called
        once for every element (other ``indices`` raise NotImplementedError), never
        ``"step"``."""
        idx = self._indices(indices)
        if not idx:
            return []
        if method_name == "reset":
            return self._reset_elements(idx, *method_args, **method_kwargs)
        if method_name == "render" and self.render_mode != "human":
            return self._frames(idx, *method_args, **method_kwargs)
        if method_name == "step":
            raise NotImplementedError("env_method('step'): the elements of the batched env "
                                      "step together; use step()")
        method = getattr(self.venv, method_name)
        if not callable(method):
            raise TypeError(f"env_method({method_name!r}): {method_name!r} is not a method")
        self._require_all("env_method", method_name, idx)
        result = method(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _reset_elements(self, idx: list[int], *, seed: int | None = None,
                        options: dict | None = None) -> list[tuple[np.ndarray, dict]]:
        """``reset(seed=..., options=...)`` of the elements ``idx``: one ``(obs, info)``
        each, as a single env's (every element gets the same ``seed``, as in SB3)."""
        if len(set(idx)) != len(idx):
            raise ValueError(f"env_method('reset'): indices must not repeat, got {idx}")
        options = check_options(options)
        _refuse_reset_mask(options, "give indices")
        mask = np.zeros(self.num_envs, bool)
        mask[idx] = True
        seeds = None if seed is None else [seed if m else None for m in mask]
        obs, info = self.venv.reset(seed=seeds, options={**options, "reset_mask": mask})
        self._started |= mask
        self._returns[mask] = 0.0
        self._lengths[mask] = 0
        infos = self._infos(info, [k for k in info if not k.startswith("_")])
        return [(obs[i].copy(), infos[i]) for i in idx]

    def _frames(self, idx: list[int], *args: Any, **kwargs: Any) -> list[np.ndarray | None]:
        if args or kwargs:
            raise TypeError("render() takes no arguments")
        frames = self.venv.call("render")
        return [frames[i] for i in idx]

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        """``indices`` (None: every element; an int; ints) as a list of elements; IndexError
        for one out of range."""
        n, out = self.num_envs, []
        for i in self._get_indices(indices):
            i = check_int("indices", i)
            if not -n <= i < n:
                raise IndexError(f"indices: element {i} out of range for {n} envs")
            out.append(i % n)
        return out

    def _require_all(self, what: str, name: str, idx: list[int]) -> None:
        """NotImplementedError unless ``idx`` is every element."""
        if set(idx) != set(range(self.num_envs)):
            raise NotImplementedError(
                f"{what}({name!r}, indices={idx}): the elements of the batched env share "
                f"{name!r}, so it can only be used for every element (indices=None)")

    # -- the rest ---------------------------------------------------------------------------

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return self._frames(list(range(self.num_envs)))


def _refuse_reset_mask(options: dict, hint: str) -> None:
    """ValueError for an element's ``options`` holding ``reset_mask`` (the vector env's)."""
    if "reset_mask" in options:
        raise ValueError(f"options: 'reset_mask' is the vector env's, not an element's ({hint})")


def check_info_keys(info_keys: Any, valid: Iterable[str]) -> tuple[str, ...]:
    """``info_keys`` as a tuple of names among ``valid``; else ValueError naming it."""
    valid = list(valid)
    if isinstance(info_keys, (str, bytes)) or not isinstance(info_keys, Iterable):
        hint = f" (one key: ({info_keys!r},))" if isinstance(info_keys, str) else ""
        raise ValueError(f"info_keys must be a list or tuple of info keys{hint}, got "
                         f"{info_keys!r}")
    keys = tuple(info_keys)
    bad = [k for k in keys if not isinstance(k, str) or k not in valid]
    if bad:
        raise ValueError(f"info_keys: unknown key(s) {', '.join(map(repr, bad))}; valid: "
                         f"{valid}")
    return keys
