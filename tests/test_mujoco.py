"""The same agent on MuJoCo: rollouts (episodes to completion, action repeat, clipped actions,
episode time), the shrink-only observation scaler, the NumPy copy of the policy used to collect,
and a real training run on InvertedPendulum-v5 to a return of at least 900."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from ppocma import Agent, preset
from ppocma.policy import GaussianPolicy
from ppocma.rollouts import Collector, NumpyPolicy
from ppocma.scaling import ObsScaler
from ppocma.runs import evaluate, paper_settings, training_config

MUJOCO_SUITE = ["InvertedPendulum-v5", "InvertedDoublePendulum-v5", "Reacher-v5", "Hopper-v5", "Walker2d-v5",
                "HalfCheetah-v5", "Ant-v5", "Humanoid-v5"]


class Counting(gym.Wrapper):
    """Records every action the simulator receives; episodes of ``length`` simulator steps."""

    def __init__(self, env, length):
        super().__init__(env)
        self.length, self.t, self.received = length, 0, []

    def reset(self, **kw):
        self.t = 0
        return self.env.reset(**kw)

    def step(self, action):
        self.received.append(np.array(action))
        obs, r, term, trunc, info = self.env.step(action)
        self.t += 1
        return obs, 1.0, False, self.t >= self.length, info


def test_collector_runs_episodes_to_completion_with_action_repeat_and_clipping():
    env = Counting(gym.make("InvertedPendulum-v5"), length=7)
    c = Collector(env, action_repeat=2, seed=0)
    wild = np.array([[10.0]])  # far outside [-3, 3]
    batch = c.collect(lambda obs: wild * (1 if len(env.received) % 4 else -1), n_steps=10)
    # 10 steps asked, episodes of 7 simulator steps run to completion: two episodes, 14 steps
    assert batch.sim_steps == 14 and list(batch.episode_lengths) == [7, 7]
    # action repeat 2: decisions of 2, 2, 2, 1 steps per episode (the last one cut by the episode end)
    assert len(batch) == 8 and len(env.received) == 14
    assert list(batch.rewards) == [2, 2, 2, 1, 2, 2, 2, 1]
    assert list(batch.time) == [0, 1, 2, 3, 0, 1, 2, 3]  # the critic's episode-time input restarts
    assert list(batch.episode_end) == [False, False, False, True] * 2
    assert not batch.terminated.any()
    # the clipped action is what the simulator got, twice, and what is stored
    assert np.all(np.abs(batch.actions) == 3.0)
    received = np.array(env.received)[:, 0]
    assert np.array_equal(received[:6], np.repeat(batch.actions[:3, 0], 2))
    assert list(batch.episode_returns) == [7.0, 7.0]


def test_terminal_states_are_marked_for_gae():
    env = gym.make("Hopper-v5")
    c = Collector(env, action_repeat=2, seed=0)
    batch = c.collect(lambda obs: np.full((1, 3), 1.0), n_steps=200)  # full torque: Hopper falls
    ends = np.flatnonzero(batch.episode_end)
    assert batch.terminated.any() and set(np.flatnonzero(batch.terminated)) <= set(ends)
    assert ends[-1] == len(batch) - 1 and batch.sim_steps >= 200
    assert batch.episode_lengths.sum() == batch.sim_steps


def test_observation_scaler_only_shrinks_paper_form():
    s = ObsScaler(2, mode="paper")
    big = np.array([[10.0, 0.1], [-10.0, -0.1]])
    s.update(big)
    assert np.allclose(s.scale, 1.0 / (np.array([10.0, 0.1]) + 0.001))  # k = 1 / (rho + kappa)
    first = s.scale.copy()
    s.update(big * 0.01)  # smaller observations: rho falls, but k may not grow
    assert np.array_equal(s.scale, first)
    s.update(big * 100)   # larger: k shrinks to the new 1 / (rho + kappa)
    rho = np.sqrt(np.mean(np.concatenate([big, big * 0.01, big * 100]) ** 2, axis=0))  # over all iterations
    assert np.allclose(s.scale, 1.0 / (rho + 0.001)) and np.all(s.scale < first)


def test_observation_scaler_authors_form_never_scales_up():
    """The authors' Scaler: k starts at 1 and takes min(k, 1 / (2 rho + 0.001)), rho^2 the average of
    each update's mean square; so a small variable keeps k = 1 instead of being blown up."""
    s = ObsScaler(2)
    assert s.mode == "authors"
    big = np.array([[10.0, 0.1], [-10.0, -0.1]])
    s.update(big)
    assert np.allclose(s.scale, [1.0 / (2 * 10.0 + 0.001), 1.0])  # 1 / (2 * 0.1 + 0.001) > 1: k stays 1
    first = s.scale.copy()
    s.update(big * 0.01)
    assert np.array_equal(s.scale, first)
    s.update(big * 100)
    rho = np.sqrt(np.mean([10.0**2, 0.1**2, 1000.0**2]))  # iteration-averaged, for the first variable
    assert np.isclose(s.scale[0], 1.0 / (2 * rho + 0.001)) and np.all(s.scale <= 1.0)
    with pytest.raises(ValueError, match="authors, paper"):
        ObsScaler(2, mode="rms")


@pytest.mark.parametrize("network", ["authors", "plain"])
@pytest.mark.parametrize("separate", [True, False])
@pytest.mark.parametrize("activation", ["lrelu", "relu", "tanh", "elu"])
def test_numpy_policy_matches_the_torch_networks(separate, activation, network):
    torch.manual_seed(0)
    low, high = -0.4 * np.ones(17), 0.4 * np.ones(17)
    pol = GaussianPolicy(348, 17, low, high, separate=separate, activation=activation, network=network)
    scaler = ObsScaler(348, mode="paper")  # the paper's form scales inputs up too: a harder test
    rng = np.random.default_rng(0)
    scaler.update(rng.normal(scale=5.0, size=(64, 348)))
    obs = rng.normal(scale=5.0, size=(32, 348))
    with torch.no_grad():
        mu, logvar = pol(torch.as_tensor(scaler(obs), dtype=torch.float32))
    np_mu, np_std = NumpyPolicy(pol, scaler).mean_std(obs)
    assert np.allclose(np_mu, mu.double().numpy(), atol=1e-5)
    assert np.allclose(np_std, torch.exp(0.5 * logvar).double().numpy(), rtol=1e-4)
    assert np.all(np_mu > low) and np.all(np_mu < high)


@pytest.mark.slow  # pretrains the authors' networks for a new env, then trains two iterations
def test_agent_samples_from_its_current_policy():
    """After iteration 1, collected actions come from N(mu(s), std(s)^2) of the updated networks:
    the NumPy copy the agent collects with agrees with its torch policy."""
    agent = Agent("InvertedDoublePendulum-v5",
                  preset("ppo-cma-m", iteration_budget=300, minibatch_steps=10, action_repeat=2), seed=0)
    agent.iterate()
    agent.iterate()  # makes agent._collect_policy from the networks after iteration 1
    copy_then = agent._collect_policy
    agent._collect_policy = NumpyPolicy(agent.policy, agent.scaler)  # what iteration 3 collects with
    obs = agent.collector.reset()[None]
    mu_t, std_t = agent.mean_std(obs)
    mu_n, std_n = agent._collect_policy.mean_std(obs)
    assert np.allclose(mu_t, mu_n, atol=1e-5) and np.allclose(std_t, std_n, rtol=1e-4)
    assert not np.allclose(copy_then.mean_std(obs)[0], mu_n, atol=1e-6)  # the copy is per iteration
    draws = np.array([agent._sample(obs)[0] for _ in range(4000)])
    assert np.allclose(draws.mean(0), mu_t[0], atol=4 * std_t[0].max() / np.sqrt(4000))
    assert np.allclose(draws.std(0), std_t[0], rtol=0.1)


@pytest.mark.parametrize("env_id", MUJOCO_SUITE)
def test_every_suite_env_takes_one_iteration(env_id):
    """Any Box-action gymnasium id works with no code change: one short iteration of each task."""
    cfg = training_config("ppo-cma-m", iteration_budget=100, minibatch_size=32, minibatch_steps=2,
                          pretrain_steps=20)
    agent = Agent(env_id, cfg, seed=0)
    stats = agent.iterate()
    assert stats["sim_steps"] >= 100 and np.isfinite(stats["mean_return"])
    assert agent.scaler.initialized and np.all(agent.scaler.scale <= 1 / 0.001)


def test_episodes_report_length_and_how_far_the_body_moved():
    """``run_episodes``: per episode its return, length and forward distance.  On Hopper-v5 the
    distance is the x position's change, which the forward reward integrates (reward_forward =
    dx/dt, so its sum times dt is the distance); a task without an x position reports NaN."""
    from ppocma.runs import run_episodes

    env = gym.make("Hopper-v5")
    obs, info = env.reset(seed=3)
    x0, forward, n = info["x_position"], 0.0, 0
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 3) for _ in range(1000)]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(actions[n])
        forward += info["reward_forward"] * env.unwrapped.dt
        n += 1
        done = term or trunc
    moved = info["x_position"] - x0
    assert moved == pytest.approx(forward, rel=1e-6)
    it = iter(actions)
    got = run_episodes("Hopper-v5", lambda o: next(it), episodes=1, seed=3)
    assert got["lengths"].tolist() == [n] and got["distance"][0] == pytest.approx(moved)
    flat = run_episodes("InvertedPendulum-v5", lambda o: np.zeros(1), episodes=2)
    assert np.isnan(flat["distance"]).all() and (flat["lengths"] >= 1).all()
    assert ((flat["lengths"] - flat["returns"] >= 0) & (flat["lengths"] - flat["returns"] <= 1)).all()  # 1 per step


def test_paper_settings():
    assert paper_settings("ppo-cma-m") == dict(minibatch_steps=100, action_repeat=2, learning_rate=3e-4,
                                               iteration_budget=8000, minibatch_size=512, history_len=9)
    assert paper_settings("ppo") == dict(minibatch_steps=100, action_repeat=2, learning_rate=3e-4,
                                         iteration_budget=2000, minibatch_size=128, clip_eps=0.005,
                                         center_advantages=True)
    assert "history_len" not in paper_settings("pg")  # one joint network: H must stay 1
    assert "history_len" not in paper_settings("ablation-no-mirror-no-history")  # Table 1's "no evolution path"


def test_table1_versions_train_with_distinct_settings():
    """Each of Table 1's versions, at the paper's control settings, differs from its neighbour in
    exactly the switch it names (before, paper_settings gave the no-history ablation H = 9, so it
    trained the very runs of ablation-no-mirror, bit for bit)."""
    from ppocma.config import ABLATIONS

    configs = [dataclasses.asdict(training_config(m)) for m in ABLATIONS]
    changed = [sorted(k for k in a if k != "name" and a[k] != b[k]) for a, b in zip(configs, configs[1:])]
    assert changed == [["separate_networks"], ["history_len"], ["advantages"]], changed
    assert [c["history_len"] for c in configs] == [1, 1, 9, 9]
    with pytest.raises(ValueError, match="unknown preset"):
        paper_settings("ppo-cmx")


@pytest.mark.slow
def test_uncentred_ppo_variance_runs_away_on_reacher_and_centring_stops_it():
    """Why paper_settings centres PPO's advantages: on Reacher-v5 the L1 critic's advantages have a
    negative mean, the stored actions are clipped, and uncentred PPO's std climbs every iteration
    (to the soft clip's ceiling of 2.0 in about 50); centred, it stays at its initial 1.0."""
    stds = {}
    for center in (False, True):
        agent = Agent("Reacher-v5", training_config("ppo", center_advantages=center), seed=0)
        stds[center] = [agent.iterate()["policy_std"] for _ in range(15)]
    assert stds[False][-1] > 1.3 and stds[False][-1] > stds[False][4] > stds[False][0], stds[False]
    assert max(stds[True]) < 1.05, stds[True]


@pytest.mark.slow
def test_trains_inverted_pendulum_to_900():
    """A real run: PPO-CMA-m reaches a mean episode return of at least 900 on InvertedPendulum-v5,
    and its deterministic policy then balances for the whole 1000-step episode."""
    agent = Agent("InvertedPendulum-v5", preset("ppo-cma-m", iteration_budget=1000, minibatch_size=256), seed=0)
    returns = []
    while agent.iteration < 30 and (not returns or returns[-1] < 900):
        returns.append(agent.iterate()["mean_return"])
    assert returns[-1] >= 900, returns
    assert returns[0] < 30  # it did learn: the initial policy falls at once
    assert evaluate(agent, episodes=3).min() >= 900


@pytest.mark.slow  # trains three Humanoid methods, twice over
def test_humanoid_benchmark_runs_every_method_and_reports_its_milestones(tmp_path, capsys):
    """benchmarks/humanoid.py end to end at a toy budget: each method's run directory is made with
    its own settings, the table has a cell per milestone, and a second call resumes (trains nothing)."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "humanoid.py"
    spec = importlib.util.spec_from_file_location("humanoid_bench", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    # 50 pretraining steps instead of 2000: the authors' pretraining of a Humanoid network is 13 CPU s,
    # and what is checked here is the benchmark's plumbing, not the initial networks
    args = ["--steps", "600", "--N", "300", "--milestones", "300,600,1e9", "--out", str(tmp_path), "--quiet",
            "--pretrain-steps", "50", "--methods", "ppo-cma-m,ppo,ppo-cma-m-8k"]
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    for label, (preset_name, settings) in bench.SETTINGS.items():
        run = json.loads((tmp_path / f"Humanoid-v5-{label}-0" / "run.json").read_text())
        assert run["method"] == preset_name and run["config"]["iteration_budget"] == 300
        assert run["config"]["pretrain_steps"] == 50
        assert all(run["config"][k] == v for k, v in settings.items() if k != "iteration_budget")
        table = out.split("wall time\n", 1)[1]
        line = next(ln for ln in table.splitlines() if ln.split() and ln.split()[0] == label)
        assert line.count("+-") == 2 and "not reached" in line  # 300 and 600 reached, 1e9 not
    assert "goal: PPO-CMA-m ahead of PPO at 600" in out and "no milestone reached" not in out
    assert bench.main([*args[:-1], "ppo-cma-m-8k"]) == 0  # one method alone still has its milestones
    assert "no milestone reached" not in capsys.readouterr().out
    before = (tmp_path / "Humanoid-v5-ppo-0" / "progress.csv").read_text()
    assert bench.main(args) == 0
    assert (tmp_path / "Humanoid-v5-ppo-0" / "progress.csv").read_text() == before
