"""Robot policies, all behind one interface (`Policy`) and one registry (`make_policy`)."""

from scr_mj.policies import scripted  # noqa: F401  (registers orca, linear)
from scr_mj.policies.base import Policy, make_policy, needs_weights, policy_names, register

__all__ = ["Policy", "make_policy", "needs_weights", "policy_names", "register"]
