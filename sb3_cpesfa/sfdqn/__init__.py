"""SF-DQN with GPI (Barreto et al. 2017), the paper's "SFs" baseline, and its policies."""

from sb3_cpesfa.sfdqn.policies import GPISFNetwork, MlpPolicy, SFDQNPolicy
from sb3_cpesfa.sfdqn.sfdqn import SFDQN

__all__ = ["SFDQN", "GPISFNetwork", "MlpPolicy", "SFDQNPolicy"]
