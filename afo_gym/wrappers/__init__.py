"""The adaptive fuzzy observer in front of any Gymnasium env (the observer-only path).

:class:`AdaptiveFuzzyObserver` wraps a single env, :class:`AdaptiveFuzzyObserverVector` a
vector env; both give the agent only the observer's estimates.  :class:`FiniteDifference` is
the hand-written baseline.  Importing this package registers ``AFO-Pendulum-v0``,
``AFO-MountainCarContinuous-v0`` and ``AFO-InvertedPendulum-v0`` (:mod:`afo_gym.wrappers.tasks`).

    held.py               the held-measurement plant (the core's observer-only path)
    core.py               ObserverBank: the simulator and the compiled control period
    design.py             settings, Angle, the front end (obs → estimate) over the bank
    single.py, vector.py  the Gymnasium wrappers
    finite_difference.py  the finite-difference baseline
    tasks.py              the three registered tasks
"""

from afo_gym.wrappers import tasks
from afo_gym.wrappers.design import Angle, UnexpectedKeywordError
from afo_gym.wrappers.finite_difference import FiniteDifference
from afo_gym.wrappers.single import AdaptiveFuzzyObserver
from afo_gym.wrappers.vector import AdaptiveFuzzyObserverVector

__all__ = ["AdaptiveFuzzyObserver", "AdaptiveFuzzyObserverVector", "Angle", "FiniteDifference",
           "UnexpectedKeywordError", "tasks"]
