"""sb3-cpesfa: successor features for continuous-action RL, as a Stable-Baselines3 extension.

Importing the package registers its environments with Gymnasium (``cpesfa/Reacher-v0``, ...); an env
of your own is added the same way, with one :class:`EnvRecord` given to :func:`register_env`.
"""

import os
from typing import TYPE_CHECKING, Any

if not os.environ.get("DISPLAY"):
    # Headless machine: render MuJoCo scenes off-screen through EGL unless the user chose a backend.
    os.environ.setdefault("MUJOCO_GL", "egl")

from sb3_cpesfa import envs as envs  # registers the environments
from sb3_cpesfa.common.buffers import NStepPhiReplayBuffer, PhiReplayBuffer, PhiReplayBufferSamples
from sb3_cpesfa.common.callbacks import TaskScheduleCallback
from sb3_cpesfa.common.encoders import OPREncoder
from sb3_cpesfa.common.library import LibraryPolicy
from sb3_cpesfa.common.task_models import apply_task
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFAPolicy, CPeSFASAC
from sb3_cpesfa.env_records import EnvRecord, register_env
from sb3_cpesfa.pesfa import PeSFA
from sb3_cpesfa.sac_relabel import SACRelabel
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC
from sb3_cpesfa.tasks import parse_task_spec, task_table, tasks_from_spec, validate_task

if TYPE_CHECKING:
    from sb3_cpesfa.experiment.shipped import shipped_hyperparameters

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    # The experiment layer (behind shipped_hyperparameters) is imported on first use.
    if name == "shipped_hyperparameters":
        from sb3_cpesfa.experiment.shipped import shipped_hyperparameters

        return shipped_hyperparameters
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "SFDQN",
    "SFGPISAC",
    "CPeSFADiscreteSAC",
    "CPeSFAPolicy",
    "CPeSFASAC",
    "EnvRecord",
    "LibraryPolicy",
    "NStepPhiReplayBuffer",
    "OPREncoder",
    "PeSFA",
    "PhiReplayBuffer",
    "PhiReplayBufferSamples",
    "SACRelabel",
    "TaskScheduleCallback",
    "__version__",
    "apply_task",
    "parse_task_spec",
    "register_env",
    "shipped_hyperparameters",
    "task_table",
    "tasks_from_spec",
    "validate_task",
]
