"""The robot-policy interface and the policy registry.

A policy maps the task's observation (and, for planners, the environment, whose task offers a
one-step look-ahead) to a robot velocity. Every policy the CLI and the evaluation runner know
is registered here by name; later policies (cadrl, lstm_rl, sarl, scr, ib) join the same way.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import numpy as np


class Policy(abc.ABC):
    """A robot policy: ``reset`` at the start of each episode, then ``act`` every step.

    Attributes:
        name: the registry name.
        weights_path: the weights file the policy was loaded from, if any.
    """

    name: str = "policy"
    weights_path: str | None = None

    def reset(self, env) -> None:  # noqa: B027 (optional hook, deliberately not abstract)
        """Called after each ``env.reset()``; policies with episode state clear it here."""

    @abc.abstractmethod
    def act(self, observation, env) -> np.ndarray:
        """Returns the robot velocity (2,) in m/s for the observation of the current step.

        Args:
            observation: the task's observation dict (``robot``, ``humans``, ``human_mask``...).
            env: the `control.Environment`; planners use ``env.task.lookahead(env.physics, v)``.
        """

    def config(self) -> dict:
        """The policy's settings, recorded in result files."""
        return {"name": self.name}


_REGISTRY: dict[str, Callable[..., Policy]] = {}


def register(name: str):
    """Class or factory decorator that registers a policy under `name`."""

    def decorator(factory):
        if name in _REGISTRY:
            raise ValueError(f"policy {name!r} is registered twice")
        _REGISTRY[name] = factory
        return factory

    return decorator


def policy_names() -> tuple[str, ...]:
    """Names of all registered policies."""
    return tuple(sorted(_REGISTRY))


def needs_weights(name: str) -> bool:
    """Whether the policy named `name` is learned (loads a weights file)."""
    return bool(getattr(_get(name), "learned", False))


def _get(name: str):
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; available: {', '.join(policy_names())}")
    return _REGISTRY[name]


def make_policy(name: str, weights: str | None = None, **kwargs) -> Policy:
    """Builds the registered policy `name`.

    Args:
        name: a name in `policy_names()`.
        weights: a weights file, for learned policies.
        **kwargs: policy settings.

    Raises:
        ValueError: on an unknown name, or weights given to a policy that takes none.
    """
    factory = _get(name)
    if getattr(factory, "learned", False):
        return factory(weights=weights, **kwargs)
    if weights is not None:
        raise ValueError(f"policy {name!r} is not learned and takes no weights (got {weights!r})")
    return factory(**kwargs)
