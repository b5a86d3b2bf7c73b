"""The adaptive fuzzy observer in front of a Gymnasium env: the agent sees only estimates."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from afo_gym.envs.batch import check_actions
from afo_gym.wrappers.design import Front, settings_from_kwargs

__all__ = ["AdaptiveFuzzyObserver"]


class AdaptiveFuzzyObserver(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Runs the unified adaptive fuzzy observer (eq. 10, 40) on what ``env`` measures.

    The observer's state is a stack of integrator chains (eq. 1–3), one per measured
    quantity, whose first state is that quantity: a mechanical system with its positions
    measured and its velocities (and higher derivatives) estimated.  After every step of the
    wrapped env the observer is integrated over the env's control period with the new
    measurement and the applied action (clipped to the action space) held constant — a
    sampled-data observer, whose estimate at the end of a period has seen the measurement
    that ends it — by the compiled core, with ``substeps`` fixed steps of ``dt``.

    Args:
        env: a Gymnasium env with 1-D Box observation and action spaces.
        measure: the measured quantities, one per chain: entries of the observation — an
            index, or :class:`~afo_gym.wrappers.Angle` (cos, sin) for an angle held as its
            cosine and sine — or a batched function ``obs (n, d) -> y (n, p)``.
        orders: the chain order of each measured quantity (one int for all; default 2).
        unwrap: which measurements are angles in radians to continue across ±π (one bool
            or p; an ``Angle`` always is).
        state: where the wrapped env's true state sits in its observation, in the
            observer's coordinates (chain by chain): entries as for ``measure``, or a
            batched function ``(obs, y) -> x (n, n_states)`` (y: the unwrapped
            measurements); for ``info``, and for ``observation="wrapped"``.  None: no truth.
        observation: what the agent sees: ``"estimate"`` (x̂, within ±``divergence_bound``),
            ``"wrapped"`` (the wrapped layout, with every ``state`` entry replaced by its
            estimate — cos/sin of it for an :class:`Angle` — and the other entries passed
            through; the wrapped bounds, infinite ones cut to ±``divergence_bound``) or a
            batched function ``x_hat (n, n_states) -> (n, d')``.
        observation_space: the function's Box (default: the wrapped env's); values are
            clipped to it.
        eta_index: the fuzzy inputs η̂, distinct indices into [x̂, u] (default: all,
            eq. 12).
        universes: (lo, hi) of each fuzzy input, or None for the default: the bounds of the
            wrapped observation (measured or ``state`` indices) or action space there.
        memberships: triangles per fuzzy input (>= 2), uniform on its universe (one int or
            one per input; default 3): 2^p active rules of the Π m_j.
        control_period: time between two env steps (default: ``env.unwrapped.dt``).
        dt, method: the integration step (default: the period refined to
            :meth:`~afo_gym.observer.ObserverConfig.stable_step` for ``method``) and the
            method (:data:`afo_gym.integrators.METHODS`: "rk4", "euler", "imex").
        kappa, k, mu, k_o, eps0, p, c1, c2, sigma, adaptation, theta0, divergence_bound:
            the observer's design (:class:`~afo_gym.observer.ObserverConfig`; κ by id
            "T1.5" or alias "sliding-arctan"); None keeps its defaults.

    ``info`` adds ``measurement`` (y, unwrapped), ``theta_norm`` (‖θ‖), ``observer_diverged``
    and, with ``state``, ``state`` and ``estimation_error`` (x̂ − x) to the wrapped env's
    entries (these names win a clash).  An observer that leaves ``divergence_bound`` is
    frozen at its last finite estimate and flagged until the next reset; the episode goes
    on (the wrapped task decides when it ends).  Bad settings raise ValueError naming them;
    an unknown keyword raises :class:`~afo_gym.wrappers.UnexpectedKeywordError` (a
    TypeError and a ValueError).  Sizes are bounded as in the envs: at most
    :data:`~afo_gym.envs.batch.MAX_SUBSTEPS` integration steps per control period and
    :data:`~afo_gym.envs.batch.MAX_BATCH_BYTES` for θ (beyond: a ValueError saying what to
    change); ``eta_index`` must not repeat an input.  An action is checked as the native
    envs check it, before it reaches ``env``: real numbers (no bool, complex, str), the
    action space's shape exactly (no scalar for shape (1,), no batch of one), finite; else
    ValueError, and nothing changes.
    """

    def __init__(self, env: gym.Env, measure: Any, **settings: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, measure=measure, **settings)
        gym.Wrapper.__init__(self, env)
        self.settings = settings_from_kwargs(type(self).__name__, {"measure": measure,
                                                                    **settings})
        self.front = Front(self.settings, env.observation_space, env.action_space, 1,
                           getattr(env.unwrapped, "dt", None))
        self.observation_space = self.front.observation_space
        self._action_shape = env.action_space.shape
        self._started = False

    @property
    def observer(self):
        """The :class:`~afo_gym.observer.ObserverConfig` in use."""
        return self.front.config

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        agent, table = self.front.reset(self.front.observations(obs))
        self._started = True
        info.update(self.front.info(table, 0))
        return agent[0], info

    def step(self, action: Any):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = check_actions("action", action, self._action_shape)  # (1, m)
        obs, reward, terminated, truncated, info = self.env.step(action)
        agent, table = self.front.step(self.front.observations(obs), a)
        info.update(self.front.info(table, 0))
        return agent[0], reward, terminated, truncated, info
