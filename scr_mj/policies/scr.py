"""SCR: the SARL value policy (with occupancy maps) plus the humans' empowerment networks.

SCR acts exactly like SARL (SPEC 4: the mutual information reaches behaviour only through the
value network it shaped during training). The empowerment networks travel with the policy, so
a checkpoint holds all four networks and renderers can show each human's estimate.
"""

from __future__ import annotations

import numpy as np

from scr_mj import empowerment
from scr_mj.policies.value import ValueConfig, ValuePolicy


class ScrPolicy(ValuePolicy):
    """A `ValuePolicy` with `EmpowermentNetworks` attached (`self.empowerment`)."""

    def __init__(self, name: str, config: ValueConfig, net=None, seed: int = 0,
                 empowerment_config: empowerment.EmpowermentConfig | None = None,
                 empowerment_nets: empowerment.EmpowermentNetworks | None = None):
        if not config.with_om:
            raise ValueError("SCR's value network needs the occupancy maps (with_om=True)")
        super().__init__(name, config, net=net, seed=seed)
        self.empowerment = empowerment_nets or empowerment.EmpowermentNetworks(
            empowerment_config or empowerment.EmpowermentConfig())

    def act(self, observation, env) -> np.ndarray:
        self._last_observation = observation
        return super().act(observation, env)

    def human_empowerment(self, observation) -> np.ndarray:
        """(H,) each human's empowerment estimate in the observed state (NaN if absent)."""
        return empowerment.per_human_empowerment(
            self.empowerment, observation["robot"], observation["humans"],
            observation["human_mask"])

    def overlay(self, env):
        """Rendering hook: each human's empowerment estimate as a label and a halo."""
        from scr_mj import rendering

        obs = getattr(self, "_last_observation", None)
        if obs is None:
            return None
        return rendering.overlays_from_values(self.human_empowerment(obs), obs["human_mask"],
                                              fmt="E {:.2f}")

    def checkpoint(self) -> dict:
        data = super().checkpoint()
        data["empowerment"] = {"config": self.empowerment.config.to_dict(),
                               "state_dict": self.empowerment.state_dict()}
        return data

    def load_empowerment(self, data: dict, source: str) -> None:
        try:
            config = empowerment.EmpowermentConfig.from_dict(data["config"])
            nets = empowerment.EmpowermentNetworks(config)
            nets.load_state_dict(data["state_dict"])
        except (KeyError, TypeError, RuntimeError, ValueError) as error:
            raise ValueError(f"{source}: bad empowerment networks: {error}") from None
        self.empowerment = nets

    def config(self) -> dict:
        return {**super().config(), "empowerment": self.empowerment.config.to_dict()}

