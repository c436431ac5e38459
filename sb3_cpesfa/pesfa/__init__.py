"""PeSFA (Li et al. 2022) with a surface policy representation, the paper's value-based baseline."""

from sb3_cpesfa.pesfa.pesfa import PeSFA
from sb3_cpesfa.pesfa.policies import MlpPolicy, PeSFANetwork, PeSFAPolicy

__all__ = ["MlpPolicy", "PeSFA", "PeSFANetwork", "PeSFAPolicy"]
