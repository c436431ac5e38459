"""CPeSFA-Discrete (paper §5): discrete-action SAC with the successor-feature critic, and its policies."""

from sb3_cpesfa.cpesfa_discrete.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_discrete.policies import (
    CPeSFADiscretePolicy,
    DiscreteActor,
    DiscreteSFCritic,
    MlpPolicy,
)

__all__ = ["CPeSFADiscretePolicy", "CPeSFADiscreteSAC", "DiscreteActor", "DiscreteSFCritic", "MlpPolicy"]
