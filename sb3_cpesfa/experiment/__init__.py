"""The experiment layer behind the ``cpesfa`` CLI, as a library: algorithms and envs by name, zoo configs
and the hyperparameters the package ships (:func:`shipped_hyperparameters`), run folders, training with
task schedules (:class:`TrainOptions`, :func:`run_experiment`), evaluation of saved models; benchmarks
(:mod:`.benchmark`), figures (:mod:`.figures`) and reports (:mod:`.report`) are imported on use.
Its messages name the parameters of its functions; it does not depend on the CLI."""

from sb3_cpesfa.experiment.algos import ALGOS, AlgoSpec, EnvFacts, get_algo, register_algo
from sb3_cpesfa.experiment.build import prepare
from sb3_cpesfa.experiment.config import ResolvedConfig, parse_hyperparams, resolve_config
from sb3_cpesfa.experiment.env_specs import ENV_ALIASES, EnvSpec, env_name, list_envs, resolve_env
from sb3_cpesfa.experiment.errors import ConfigError, TrainingDiverged
from sb3_cpesfa.experiment.evaluate import Evaluation, TaskEvaluation, evaluate_model
from sb3_cpesfa.experiment.options import TrainOptions
from sb3_cpesfa.experiment.prepared import Experiment
from sb3_cpesfa.experiment.results import RunResult, TaskResult
from sb3_cpesfa.experiment.resume import prepare_resume, resume_options
from sb3_cpesfa.experiment.run import run, run_experiment, train
from sb3_cpesfa.experiment.schedule import TaskList, resolve_tasks
from sb3_cpesfa.experiment.shipped import shipped_hyperparameters

__all__ = [
    "ALGOS",
    "ENV_ALIASES",
    "AlgoSpec",
    "ConfigError",
    "EnvFacts",
    "EnvSpec",
    "Evaluation",
    "Experiment",
    "ResolvedConfig",
    "RunResult",
    "TaskEvaluation",
    "TaskList",
    "TaskResult",
    "TrainOptions",
    "TrainingDiverged",
    "env_name",
    "evaluate_model",
    "get_algo",
    "list_envs",
    "parse_hyperparams",
    "prepare",
    "prepare_resume",
    "register_algo",
    "resolve_config",
    "resolve_env",
    "resolve_tasks",
    "resume_options",
    "run",
    "run_experiment",
    "shipped_hyperparameters",
    "train",
]
