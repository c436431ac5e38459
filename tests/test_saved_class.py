"""Task and env handling common to every algorithm of the package: ``load`` refuses another algorithm's
zip, ``set_env`` gives the model's task to the new env, and SACRelabel's buffer follows the model's
task from the start."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from toy_envs import Corridor, LineEnv

from sb3_cpesfa import PeSFA, SACRelabel
from sb3_cpesfa.cpesfa_discrete import CPeSFADiscreteSAC
from sb3_cpesfa.cpesfa_sac import CPeSFASAC
from sb3_cpesfa.sfdqn import SFDQN
from sb3_cpesfa.sfgpi_sac import SFGPISAC

ALGOS: list[type[BaseAlgorithm]] = [CPeSFASAC, SFGPISAC, SACRelabel, CPeSFADiscreteSAC, SFDQN, PeSFA]
SMALL = {"learning_starts": 10, "buffer_size": 200, "policy_kwargs": {"net_arch": [8]}}


def env_for(algo: type[BaseAlgorithm]) -> LineEnv | Corridor:
    return Corridor() if algo in (CPeSFADiscreteSAC, SFDQN, PeSFA) else LineEnv()


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> dict[type[BaseAlgorithm], Path]:
    folder = tmp_path_factory.mktemp("zips")
    paths = {}
    for algo in ALGOS:
        algo("MlpPolicy", env_for(algo), **SMALL).save(folder / algo.__name__)
        paths[algo] = folder / f"{algo.__name__}.zip"
    return paths


@pytest.mark.parametrize("algo", ALGOS)
def test_load_refuses_a_zip_of_another_algorithm(
    algo: type[BaseAlgorithm], saved: dict[type[BaseAlgorithm], Path]
) -> None:
    assert type(algo.load(saved[algo])) is algo
    for other, path in saved.items():
        if other is not algo:
            message = f"holds a {other.__name__} model .*load it with {other.__name__}.load"
            with pytest.raises(ValueError, match=message):
                algo.load(path)


def test_load_checks_a_file_object_and_a_path_without_its_suffix(
    saved: dict[type[BaseAlgorithm], Path],
) -> None:
    buffer = io.BytesIO(saved[CPeSFASAC].read_bytes())
    with pytest.raises(ValueError, match=r"^The file holds a CPeSFASAC model"):
        SFDQN.load(buffer)
    assert buffer.tell() == 0
    assert type(CPeSFASAC.load(buffer)) is CPeSFASAC
    with pytest.raises(ValueError, match="holds a SFDQN model"):
        CPeSFASAC.load(saved[SFDQN].with_suffix(""))


def test_load_refuses_an_sb3_zip_of_another_policy(tmp_path: Path) -> None:
    SAC("MlpPolicy", "Pendulum-v1", learning_starts=10, buffer_size=100).save(tmp_path / "sac")
    message = r"policy comes from stable_baselines3\.sac\.policies, not one saved by CPeSFASAC"
    with pytest.raises(ValueError, match=message):
        CPeSFASAC.load(tmp_path / "sac.zip")


@pytest.mark.parametrize("algo", ALGOS)
def test_set_env_gives_the_new_env_the_models_task(algo: type[BaseAlgorithm]) -> None:
    model = algo("MlpPolicy", env_for(algo), task=[0.0, 1.0], **SMALL)
    model.set_env(Monitor(env_for(algo)))
    np.testing.assert_array_equal(model.get_env().get_attr("task")[0], [0.0, 1.0])


def test_sac_relabel_samples_rewards_of_its_task_from_the_start(tmp_path: Path) -> None:
    model = SACRelabel("MlpPolicy", LineEnv(), task=[0.5, 2.0], **SMALL)
    model.learn(30)
    sample = model.replay_buffer.sample(8)
    expected = sample.phis.numpy() @ np.array([0.5, 2.0])
    np.testing.assert_allclose(sample.rewards.numpy().ravel(), expected, rtol=1e-6)
    model.set_task([1.0, 0.0])
    np.testing.assert_array_equal(model.replay_buffer.task, [1.0, 0.0])
    np.testing.assert_array_equal(model.get_env().get_attr("task")[0], [1.0, 0.0])
    model.save(tmp_path / "model")
    np.testing.assert_array_equal(SACRelabel.load(tmp_path / "model").task, [1.0, 0.0])
    on_env = SACRelabel.load(tmp_path / "model", env=LineEnv())
    np.testing.assert_array_equal(on_env.get_env().get_attr("task")[0], [1.0, 0.0])


def test_sac_relabel_without_an_env_is_refused_with_what_to_give() -> None:
    with pytest.raises(
        ValueError, match=r"SACRelabel needs an SF task env to build its model: give one \(env=\.\.\.\)"
    ):
        SACRelabel("MlpPolicy", None)


@pytest.mark.parametrize("algo", ALGOS)
def test_a_vec_normalize_that_normalises_rewards_is_refused(algo: type[BaseAlgorithm]) -> None:
    """The φ buffer computes rewards from φ: a normalised reward would be ignored silently."""
    with pytest.raises(ValueError, match=r"VecNormalize\(norm_reward=True\) cannot normalise the rewards"):
        algo("MlpPolicy", VecNormalize(DummyVecEnv([lambda: env_for(algo)])), **SMALL)
    model = algo("MlpPolicy", VecNormalize(DummyVecEnv([lambda: env_for(algo)]), norm_reward=False), **SMALL)
    with pytest.raises(ValueError, match=r"VecNormalize\(norm_reward=True\) cannot normalise the rewards"):
        model.set_env(VecNormalize(DummyVecEnv([lambda: env_for(algo)])))


class _DeafLine(LineEnv):
    """An env whose set_task does nothing after its first task."""

    def set_task(self, w: object) -> None:
        if not hasattr(self, "_task"):
            super().set_task(w)


def test_an_env_whose_set_task_does_not_take_the_task_is_refused() -> None:
    model = CPeSFASAC("MlpPolicy", _DeafLine(), **SMALL)  # its own task: nothing to change
    with pytest.raises(
        ValueError, match=r"env 0 did not take the task its set_task was given: its task is \[1\.0, 0\.0\]"
    ):
        model.set_task([0.0, 1.0])
