"""CPeSFA-SAC (paper §4.4) and its policies."""

from sb3_cpesfa.cpesfa_sac.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.cpesfa_sac.policies import CPeSFAPolicy, MlpPolicy, SFCritic

__all__ = ["CPeSFAPolicy", "CPeSFASAC", "MlpPolicy", "SFCritic"]
