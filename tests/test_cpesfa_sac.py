"""CPeSFASAC: smoke runs, exact identities, task switching, save/load and a small learning test."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.sac.policies import Actor, SACPolicy
from toy_envs import LineEnv

from sb3_cpesfa import CPeSFAPolicy, CPeSFASAC, PhiReplayBuffer, TaskScheduleCallback, apply_task
from sb3_cpesfa.common.sf_losses import sf_loss_metric, sf_td_loss
from sb3_cpesfa.common.utils import frozen
from sb3_cpesfa.cpesfa_sac.cpesfa_sac import squashed_gaussian

TINY = {"net_arch": [16], "repr_dim": 4, "encoder_arch": [8]}


def tiny_model(env: object = None, **kwargs: object) -> CPeSFASAC:
    kwargs.setdefault("policy_kwargs", TINY)
    kwargs.setdefault("learning_starts", 50)
    kwargs.setdefault("seed", 0)
    return CPeSFASAC("MlpPolicy", env if env is not None else LineEnv(), **kwargs)  # type: ignore[arg-type]


def test_is_an_sb3_sac_with_sacs_actor() -> None:
    model = tiny_model()
    assert isinstance(model, SAC)
    assert isinstance(model.policy, CPeSFAPolicy) and isinstance(model.policy, SACPolicy)
    assert type(model.actor) is Actor
    assert CPeSFASAC.policy_aliases["MlpPolicy"] is CPeSFAPolicy
    assert model.phi_dim == 2
    np.testing.assert_array_equal(model.task, [1.0, 0.0])


def test_the_defaults_are_the_recommended_settings() -> None:
    model = CPeSFASAC("MlpPolicy", gym.make("cpesfa/Reacher-v0"))
    assert model.learning_rate == 3e-4 and model.batch_size == 256  # the shipped Reacher settings
    assert model.policy.net_arch == {"pi": [64, 64], "qf": [256, 256]}
    assert model.policy.repr_dim == 16 and model.policy.encoder_arch == [32, 32]
    assert model.sf_loss == "both" and not model.actor_chi_grad


@pytest.mark.parametrize("sf_loss", ["vector", "scalar", "both"])
@pytest.mark.parametrize("n_critics", [1, 2, 3])
def test_smoke_losses_and_heads(sf_loss: str, n_critics: int) -> None:
    model = tiny_model(sf_loss=sf_loss, policy_kwargs={**TINY, "n_critics": n_critics})
    model.learn(150)
    psi = model.successor_features(np.zeros((3, 1)), np.zeros((3, 1)))
    assert psi.shape == (3, n_critics, 3) and np.all(np.isfinite(psi))


@pytest.mark.parametrize("ent_coef", ["auto", "auto_0.5", 0.05])
@pytest.mark.parametrize("n_envs", [1, 2])
def test_smoke_entropy_modes_and_envs(ent_coef: object, n_envs: int) -> None:
    env = make_vec_env(LineEnv, n_envs=n_envs, seed=0)
    model = tiny_model(env, ent_coef=ent_coef, actor_chi_grad=n_envs == 2)
    model.learn(200)
    assert model.num_timesteps == 200
    assert model.replay_buffer.pos * n_envs == 200


def test_sf_sac_variant_has_no_policy_representation() -> None:
    model = tiny_model(policy_kwargs={"net_arch": [16], "repr_dim": 0})
    assert model.critic.encoder is None and model.critic.represent(model._actor_layers) is None
    model.learn(120)


def test_sac_relabel_is_plain_sac_on_the_phi_buffer() -> None:
    env = make_vec_env(LineEnv, n_envs=1, seed=0)
    model = SAC("MlpPolicy", env, replay_buffer_class=PhiReplayBuffer, replay_buffer_kwargs={"phi_dim": 2})
    model.learn(60)
    apply_task(model, [0.0, 1.0])
    assert env.get_attr("task")[0].tolist() == [0.0, 1.0]
    samples = model.replay_buffer.sample(16)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], samples.phis.numpy()[:, 1], atol=1e-6)


def sampled_batch(model: CPeSFASAC):
    model.learn(120)
    return model.replay_buffer.sample(32)


def test_vector_target_dotted_with_w_bar_is_sacs_soft_target() -> None:
    model = tiny_model(policy_kwargs={**TINY, "n_critics": 2})
    model.set_task([0.7, -0.3])
    data = sampled_batch(model)
    alpha = th.tensor(0.2)
    w_bar = th.tensor([0.7, -0.3, 1.0])
    th.manual_seed(3)
    y = model.sf_target(data, alpha) @ w_bar
    th.manual_seed(3)
    with th.no_grad():
        next_actions, next_log_prob = model.actor.action_log_prob(data.next_observations)
        chi = model.critic_target.represent(model._actor_layers)
        next_q = model.critic_target(data.next_observations, next_actions, chi) @ w_bar  # (batch, n_critics)
        soft = next_q.min(dim=1, keepdim=True).values - alpha * next_log_prob.reshape(-1, 1)
        expected = data.rewards + (1 - data.dones) * model.gamma * soft
    th.testing.assert_close(y, expected[:, 0], rtol=1e-5, atol=1e-5)
    # and the rewards in the sample are the relabelled phi @ w
    th.testing.assert_close(data.rewards[:, 0], data.phis @ w_bar[:2])


def test_the_phi_buffer_keeps_the_range_of_phi_seen() -> None:
    model = tiny_model()
    model.learn(120)
    buffer = model.replay_buffer
    stored = buffer.phis[: buffer.pos, 0]
    low, high = buffer.phi_range()
    np.testing.assert_array_equal(low, stored.min(axis=0))
    np.testing.assert_array_equal(high, stored.max(axis=0))
    del buffer.phi_low, buffer.phi_high  # a buffer saved before the range was kept
    np.testing.assert_array_equal(buffer.phi_range()[1], stored.max(axis=0))


def test_clip_psi_targets_bounds_an_overshooting_critic_and_nothing_else() -> None:
    assert tiny_model().clip_psi_targets  # the late-collapse fix is on by default
    model = tiny_model(gamma=0.9)
    data = sampled_batch(model)
    low, high = model.replay_buffer.phi_range()
    alpha = th.tensor(0.2)
    th.manual_seed(3)
    inside = model.sf_target(data, alpha)  # the young critic's targets are far inside the range
    model.clip_psi_targets = False
    th.manual_seed(3)
    assert th.equal(inside, model.sf_target(data, alpha))
    with th.no_grad():  # a critic that overshoots every return: ψ' of +-1000 per component
        for head in model.critic_target.psi_networks:
            last = list(head.children())[-1]
            last.weight.zero_()
            last.bias.copy_(th.tensor([1000.0, -1000.0, 1000.0]))
    th.manual_seed(3)
    raw = model.sf_target(data, alpha)
    model.clip_psi_targets = True
    th.manual_seed(3)
    clipped = model.sf_target(data, alpha)
    assert raw[:, 0].min() > 10 * high[0] / (1 - 0.9)  # unclipped: far past any return
    expected_high = th.tensor(np.maximum(high, high / (1 - 0.9)))
    expected_low = th.tensor(np.minimum(low, low / (1 - 0.9)))
    th.testing.assert_close(clipped[:, 0], expected_high[0].expand(len(raw)))
    th.testing.assert_close(clipped[:, 1], th.maximum(raw[:, 1], expected_low[1]))
    assert th.equal(clipped[:, 2], raw[:, 2])  # the entropy part is left alone


def test_clip_psi_targets_trains_and_saves_the_option(tmp_path) -> None:
    model = tiny_model(library_size=2)
    schedule = TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], 150)  # the library's targets clipped too
    model.learn(schedule.total_timesteps, callback=schedule)
    assert all(bool(p.isfinite().all()) for p in model.policy.parameters())
    model.save(tmp_path / "m.zip")
    assert CPeSFASAC.load(tmp_path / "m.zip").clip_psi_targets
    tiny_model(clip_psi_targets=False).save(tmp_path / "off.zip")
    assert not CPeSFASAC.load(tmp_path / "off.zip").clip_psi_targets


def test_q_is_affine_in_w_for_every_head() -> None:
    model = tiny_model(policy_kwargs={**TINY, "n_critics": 3})
    model.learn(100)
    obs, act = np.random.uniform(-1, 1, (5, 1)), np.random.uniform(-1, 1, (5, 1))
    w1, w2, lam = np.array([1.0, -2.0]), np.array([0.3, 0.5]), 0.3
    q1, q2 = model.q_values(obs, act, w1), model.q_values(obs, act, w2)
    q_mix = model.q_values(obs, act, lam * w1 + (1 - lam) * w2)
    assert q_mix.shape == (5, 3)
    np.testing.assert_allclose(q_mix, lam * q1 + (1 - lam) * q2, rtol=1e-5, atol=1e-5)
    psi = model.successor_features(obs, act)
    np.testing.assert_allclose(model.q_values(obs, act), psi @ np.append(model.task, 1.0), rtol=1e-6)


def test_chi_as_a_bias_equals_one_first_layer_on_the_concatenated_input() -> None:
    model = tiny_model(policy_kwargs={**TINY, "n_critics": 2})
    data = sampled_batch(model)
    chi = model.critic.represent(model._actor_layers)
    psi = model.critic(data.observations, data.actions, chi)
    x = th.cat([data.observations, data.actions, chi.expand(len(data.actions), -1)], dim=1)
    expected = []
    for head, chi_layer in zip(model.critic.psi_networks, model.critic.chi_layers, strict=True):
        first = th.nn.Linear(x.shape[1], head[0].out_features)  # one layer over [obs, action, χ]
        with th.no_grad():
            first.weight.copy_(th.cat([head[0].weight, chi_layer.weight], dim=1))
            first.bias.copy_(head[0].bias)
        expected.append(head[1:](first(x)))
    assert psi.shape == (len(x), 2, model.phi_dim + 1)
    assert th.allclose(psi, th.stack(expected, dim=1), atol=1e-6)
    # The encoder in the target step and the online step may share the actor's rows.
    rows = model.critic.actor_rows(model._actor_layers)
    assert th.equal(model.critic.represent(model._actor_layers, rows=rows), chi)


def test_critic_step_trains_the_encoder_and_leaves_the_actor_alone() -> None:
    model = tiny_model()
    data = sampled_batch(model)
    encoder_before = [p.detach().clone() for p in model.critic.encoder.parameters()]
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    model.actor.optimizer.zero_grad()
    target = model.sf_target(data, th.tensor(0.1))
    psi = model.critic(data.observations, data.actions, model.critic.represent(model._actor_layers))
    loss = model.sf_critic_loss(psi, target)
    model.critic.optimizer.zero_grad()
    loss.backward()
    model.critic.optimizer.step()
    assert any(
        not th.equal(a, b) for a, b in zip(encoder_before, model.critic.encoder.parameters(), strict=True)
    )
    assert all(th.equal(a, b) for a, b in zip(actor_before, model.actor.parameters(), strict=True))
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.actor.parameters())


def test_sf_losses_are_their_definitions() -> None:
    psi, target, w = th.randn(16, 3, 4), th.randn(16, 4), th.tensor([0.5, -1.0, 2.0, 1.0])
    error = psi - target.unsqueeze(1)  # (batch, heads, dim)
    vector = 0.5 * error.pow(2).sum(dim=(1, 2)).mean()  # per component, summed over heads
    scalar = 0.5 * (error @ w).pow(2).sum(dim=1).mean()  # the paper's eq. 10: (ψᵀw - yᵀw)²
    expected = {"vector": vector, "scalar": scalar, "both": vector + scalar}
    for name, value in expected.items():
        th.testing.assert_close(sf_td_loss(psi, target, sf_loss_metric(name, w)), value)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sf_loss"):
        sf_loss_metric("huber", w)  # type: ignore[arg-type]
    model = tiny_model(sf_loss="scalar")  # the model's loss follows its sf_loss and task
    model.set_task([0.5, -1.0])
    psi, target = psi[:, :, :3], target[:, :3]
    w_bar = th.tensor([0.5, -1.0, 1.0])
    scalar_loss = sf_td_loss(psi, target, th.outer(w_bar, w_bar))
    th.testing.assert_close(model.sf_critic_loss(psi, target), scalar_loss)
    model.sf_loss = "vector"
    th.testing.assert_close(model.sf_critic_loss(psi, target), sf_td_loss(psi, target, th.eye(3)))


def test_target_encoder_is_a_polyak_average() -> None:
    model = tiny_model(tau=0.5)
    model.learn(60)  # learning_starts=50: ten gradient steps
    online = th.cat([p.flatten() for p in model.critic.encoder.parameters()])
    target = th.cat([p.flatten() for p in model.critic_target.encoder.parameters()])
    assert not th.equal(online, target)
    # one more polyak step moves the target half way towards the online encoder
    before = target.clone()
    from sb3_cpesfa.common.utils import polyak_update

    polyak_update(model._critic_params, model._critic_target_params, 0.5)
    after = th.cat([p.flatten() for p in model.critic_target.encoder.parameters()])
    th.testing.assert_close(after, 0.5 * before + 0.5 * online)


class RecordSteps(BaseCallback):
    """Records, per env step, the reward, φ and the tasks of the training and eval envs."""

    def __init__(self, eval_env) -> None:
        super().__init__()
        self.eval_env = eval_env
        self.rows: list[tuple[int, float, np.ndarray, np.ndarray]] = []

    def _on_step(self) -> bool:
        phi = self.locals["infos"][0]["phi"]
        self.rows.append(
            (
                self.num_timesteps,
                float(self.locals["rewards"][0]),
                phi,
                self.eval_env.get_wrapper_attr("task"),
            )
        )
        return True


def test_task_switch_inside_learn_at_the_exact_step(tmp_path) -> None:
    eval_env = LineEnv()
    tasks = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    schedule = TaskScheduleCallback(
        tasks, 100, eval_env=eval_env, eval_freq=50, n_eval_episodes=1, log_path=tmp_path
    )
    recorder = RecordSteps(eval_env)
    model = tiny_model()
    model.learn(10_000, callback=CallbackList([recorder, schedule]))  # the schedule ends training
    assert model.num_timesteps == 300
    for step, reward, phi, _ in recorder.rows:
        w = tasks[(step - 1) // 100]  # steps 1..100 run under task 1, 101..200 under task 2, ...
        assert reward == pytest.approx(float(phi @ w), abs=1e-6)
    # the eval env follows the schedule: evaluations at 100 and 200 come before the switch
    eval_tasks = {step: task for step, _, _, task in recorder.rows}
    assert eval_tasks[99].tolist() == [1.0, 0.0] and eval_tasks[101].tolist() == [0.0, 1.0]
    data = np.load(tmp_path / "evaluations.npz")
    assert data["timesteps"].tolist() == [50, 100, 150, 200, 250, 300]
    assert data["tasks"].tolist() == [0, 0, 1, 1, 2, 2]
    np.testing.assert_array_equal(data["task_weights"], tasks[data["tasks"]])
    assert data["results"].shape == (6, 1) and data["ep_lengths"].tolist() == [[20]] * 6
    np.testing.assert_array_equal(model.task, tasks[2])
    assert model.task_schedule == {"tasks": tasks.tolist(), "steps_per_task": 100, "start": 0}


@pytest.mark.parametrize("bad", [[1.0], [1.0, np.inf], ["a", 1.0], None])
def test_set_task_rejects_bad_weights(bad: object) -> None:
    model = tiny_model()
    with pytest.raises(ValueError, match=r"\(2,\)"):
        model.set_task(bad)
    np.testing.assert_array_equal(model.task, [1.0, 0.0])


def test_set_task_updates_every_training_env() -> None:
    env = make_vec_env(LineEnv, n_envs=2)
    model = tiny_model(env)
    model.set_task([0.2, 0.8])
    assert [t.tolist() for t in env.get_attr("task")] == [[0.2, 0.8]] * 2
    assert model.replay_buffer.task.tolist() == pytest.approx([0.2, 0.8])


def test_bad_configuration_errors() -> None:
    with pytest.raises(ValueError, match="sf_loss"):
        tiny_model(sf_loss="l1")
    with pytest.raises(ValueError, match="clip_psi_targets must be True or False"):
        tiny_model(clip_psi_targets="yes")
    with pytest.raises(ValueError, match="n_steps must be a positive int"):
        tiny_model(n_steps=0)
    with pytest.raises(ValueError, match="phi_dim"):
        CPeSFASAC("MlpPolicy", gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="repr_dim"):
        tiny_model(policy_kwargs={"repr_dim": -1})
    with pytest.raises(ValueError, match="expected shape"):
        tiny_model().q_values(np.zeros((2, 1)), np.zeros((3, 1)))


def test_save_load_round_trip(tmp_path) -> None:
    model = tiny_model()
    schedule = TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], 100)
    model.learn(150, callback=schedule)  # stops inside task 2
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")

    loaded = CPeSFASAC.load(tmp_path / "model.zip", env=LineEnv())
    obs = np.random.uniform(-1, 1, (8, 1)).astype(np.float32)
    act = np.random.uniform(-1, 1, (8, 1)).astype(np.float32)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    np.testing.assert_array_equal(loaded.q_values(obs, act), model.q_values(obs, act))
    for name in ("critic", "critic_target"):
        a, b = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert all(th.equal(a[k], b[k]) for k in a)  # encoder, ψ heads, target encoder
    for opt in ("actor", "critic"):
        a = getattr(model, opt).optimizer.state_dict()["state"]
        b = getattr(loaded, opt).optimizer.state_dict()["state"]
        assert all(th.equal(a[i]["exp_avg"], b[i]["exp_avg"]) for i in a)
    assert th.equal(model.log_ent_coef, loaded.log_ent_coef)
    np.testing.assert_array_equal(loaded.task, [0.0, 1.0])
    assert loaded.get_env().get_attr("task")[0].tolist() == [0.0, 1.0]
    assert loaded.task_schedule == model.task_schedule and loaded.num_timesteps == 150

    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(loaded.replay_buffer.phis, model.replay_buffer.phis)
    # the schedule continues where it stopped: 50 more steps finish task 2
    resumed = TaskScheduleCallback([[1.0, 0.0], [0.0, 1.0]], 100)
    loaded.learn(1_000, callback=resumed, reset_num_timesteps=False)
    assert loaded.num_timesteps == 200 and resumed.task_index == 1


def _tiny_model() -> CPeSFASAC:
    return CPeSFASAC(
        "MlpPolicy", LineEnv(), learning_starts=5, buffer_size=200, policy_kwargs={"net_arch": [8]}
    )


def test_a_schedule_after_learn_reset_the_step_count_starts_from_its_first_task() -> None:
    model = _tiny_model()
    tasks = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
    model.learn(20)
    model.learn(60, callback=TaskScheduleCallback(tasks, 20), reset_num_timesteps=False)  # starts at 20
    again = TaskScheduleCallback(tasks, 20)
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(again.task_index)
            return True

    model.learn(60, callback=CallbackList([Record(), again]))  # SB3's default: the count starts at 0
    assert model.task_schedule["start"] == 0
    assert seen == [0] * 20 + [1] * 20 + [2] * 20


def test_a_finished_schedule_is_refused() -> None:
    model = _tiny_model()
    tasks = [[1.0, 0.0], [0.0, 1.0]]
    model.learn(40, callback=TaskScheduleCallback(tasks, 20))
    with pytest.raises(ValueError, match=r"The model has finished this schedule .*nothing is left to train"):
        model.learn(1_000, callback=TaskScheduleCallback(tasks, 20), reset_num_timesteps=False)
    assert model.num_timesteps == 40 and len(model.policy_library) == 2


def test_an_eval_env_without_tasks_is_refused() -> None:
    schedule = TaskScheduleCallback([[1.0, 0.0]], 20, eval_env=gym.make("Pendulum-v1"), eval_freq=10)
    with pytest.raises(ValueError, match="eval_env is not an SF task env"):
        _tiny_model().learn(20, callback=schedule)


def test_learns_a_tiny_sf_task_clearly_above_random() -> None:
    task = [0.0, 1.0]  # go to the target at -0.8
    model = CPeSFASAC(
        "MlpPolicy",
        LineEnv(task=task),
        gamma=0.9,
        learning_starts=100,
        seed=1,
        policy_kwargs={"net_arch": [32, 32], "repr_dim": 4},
    )
    model.learn(1_500)
    learned, _ = evaluate_policy(model, Monitor(LineEnv(task=task)), n_eval_episodes=5, deterministic=True)
    probe = LineEnv(task=task)
    probe.action_space.seed(0)
    random_returns = []
    for seed in range(20):
        probe.reset(seed=seed)
        random_returns.append(sum(probe.step(probe.action_space.sample())[1] for _ in range(LineEnv.horizon)))
    random_return = float(np.mean(random_returns))
    # The optimum is about 19 (at -0.8 after 3 steps); random actions stay near the start (~0.2 * 20).
    assert learned > random_return + 8.0, (learned, random_return)


def test_one_actor_pass_draws_what_two_passes_draw() -> None:
    model = tiny_model()
    data = sampled_batch(model)  # 32 one-dimensional actions: torch draws normals 16 at a time
    batch = len(data.observations)
    th.manual_seed(5)
    noise = model._policy_noise(2 * batch)
    both = th.cat([data.observations, data.next_observations])
    actions, log_prob = squashed_gaussian(model.actor, both, noise)
    th.manual_seed(5)
    expected_actions, expected_log_prob = model.actor.action_log_prob(data.observations)
    expected_next = model.actor.action_log_prob(data.next_observations)
    th.testing.assert_close(actions[:batch], expected_actions)
    th.testing.assert_close(log_prob[:batch], expected_log_prob)
    th.testing.assert_close(actions[batch:], expected_next[0])
    th.testing.assert_close(log_prob[batch:], expected_next[1])


def test_frozen_parameters_pass_gradients_on_and_get_none() -> None:
    net = th.nn.Sequential(th.nn.Linear(3, 4), th.nn.ReLU(), th.nn.Linear(4, 1))
    x = th.randn(5, 3, requires_grad=True)
    net(x).sum().backward()
    expected = x.grad.clone()
    x.grad, params = None, list(net.parameters())
    for p in params:
        p.grad = None
    with frozen(params):
        assert not any(p.requires_grad for p in params)
        net(x).sum().backward()
    th.testing.assert_close(x.grad, expected)  # the gradient through the frozen network is the same
    assert all(p.grad is None for p in params) and all(p.requires_grad for p in params)
    with pytest.raises(RuntimeError), frozen(params):
        raise RuntimeError("restored on errors too")
    assert all(p.requires_grad for p in params)


@pytest.mark.parametrize("actor_chi_grad", [False, True])
def test_gradient_step_leaves_the_critics_parameters_trainable(actor_chi_grad: bool) -> None:
    model = tiny_model(actor_chi_grad=actor_chi_grad)
    model.learn(120)
    # The actor update froze what the critic's optimizer trains; it is trainable again afterwards.
    assert list(model._critic_trained.values()) == list(model.critic.optimizer.param_groups[0]["params"])
    assert all(p.requires_grad for p in model.critic.parameters())
    assert all(p.grad is not None for p in model.actor.parameters())
