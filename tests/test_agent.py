"""The agent on any Box-action gymnasium env, and its errors on bad input."""

import io

import gymnasium as gym
import numpy as np
import pytest
import torch

from ppocma import Agent, NonFiniteError, QuadraticEnv, preset
from ppocma.didactic import didactic_agent

FAST = dict(minibatch_steps=5, pretrain_steps=50)


class BadReward(gym.Wrapper):
    """Returns NaN/inf rewards from a given iteration on."""

    def __init__(self, env, bad_from_call: int, values=(np.nan, np.inf, -np.inf)):
        super().__init__(env)
        self.calls, self.bad_from, self.values = 0, bad_from_call, values

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.calls += 1
        if self.calls > self.bad_from and (self.calls % 3 == 0):
            r = self.values[self.calls % len(self.values)]
        return obs, r, term, trunc, info


def params(agent):
    return {k: v.clone() for k, v in agent.policy.state_dict().items()} | {
        "critic." + k: v.clone() for k, v in agent.critic.state_dict().items()}


def test_nan_reward_names_iteration_and_count_and_keeps_parameters():
    env = BadReward(QuadraticEnv(), bad_from_call=64)  # iteration 1 clean, iteration 2 bad
    agent = Agent(env, preset("ppo-cma-m", iteration_budget=64, **FAST), seed=0)
    agent.iterate()
    before = params(agent)
    with pytest.raises(NonFiniteError, match=r"iteration 2: 21 of 64 rewards are NaN or infinite"):
        agent.iterate()
    after = params(agent)
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert agent.iteration == 1


class BadObs(gym.ObservationWrapper):
    def __init__(self, env, at_call):
        super().__init__(env)
        self.calls, self.at = 0, at_call

    def observation(self, obs):
        self.calls += 1
        return np.full_like(obs, np.nan) if self.calls == self.at else obs


def test_nan_observation_names_the_step():
    env = BadObs(gym.make("Pendulum-v1"), at_call=30)
    agent = Agent(env, preset("ppo", iteration_budget=200, **FAST), seed=0)
    with pytest.raises(NonFiniteError, match=r"non-finite observation at simulator step \d+"):
        agent.iterate()


def test_discrete_action_env_is_refused():
    with pytest.raises(ValueError, match="continuous gymnasium.spaces.Box action space.*Discrete"):
        Agent("CartPole-v1", preset("ppo"))


def test_unknown_env_id_suggests_close_ids():
    with pytest.raises(ValueError, match=r"unknown environment id 'Pendulum-v9'.*Pendulum-v1"):
        Agent("Pendulum-v9", preset("ppo"))


def test_initial_mean_of_wrong_dimension():
    with pytest.raises(ValueError, match="initial_mean has 3 values but the action space has 2"):
        Agent(QuadraticEnv(), preset("ppo-cma-m", initial_mean=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="inside the action limits"):
        Agent(QuadraticEnv(), preset("ppo-cma-m", initial_mean=(3.0, 0.0)))


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_pretraining_reaches_the_initial_distribution():
    agent = didactic_agent("ppo-cma-m", seed=0)
    mu, std = agent.mean_std(np.zeros((1, 1)))
    np.testing.assert_allclose(mu[0], [-1, -1], atol=0.02)
    np.testing.assert_allclose(std[0], [0.25, 0.25], atol=0.01)
    # and for random states too: the appendix pretrains on N(0, 1) observations
    mu, std = agent.mean_std(np.random.default_rng(0).standard_normal((100, 1)))
    assert np.abs(mu + 1).max() < 0.05 and np.abs(std - 0.25).max() < 0.02


@pytest.mark.slow
def test_learns_inverted_pendulum():
    """A short run on MuJoCo's InvertedPendulum-v5 clearly improves the return."""
    agent = Agent("InvertedPendulum-v5", preset("ppo-cma-m", iteration_budget=1000, minibatch_size=256), seed=0)
    returns = [agent.iterate()["mean_return"] for _ in range(10)]
    assert returns[0] < 30
    assert max(returns[-3:]) > 10 * returns[0], returns


def test_state_dict_round_trip_with_weights_only(tmp_path):
    cfg = preset("ppo-cma-m", iteration_budget=64, **FAST)
    a = Agent(QuadraticEnv(), cfg, seed=3)
    for _ in range(3):
        a.iterate()
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    b = Agent(QuadraticEnv(), cfg, seed=99)
    b.load_state_dict(state)
    # an agent whose optimisers are built (it has trained) loads the same state into them
    c = Agent(QuadraticEnv(), cfg, seed=5)
    c.iterate()
    c.load_state_dict(state)
    # the restored agents continue exactly like the original (b builds its optimisers only now)
    assert b._optimizers is None
    sa, sb, sc = a.iterate(), b.iterate(), c.iterate()
    assert sa == sb == sc
    with pytest.raises(ValueError, match="different Config"):
        Agent(QuadraticEnv(), cfg.replace(history_len=2), seed=0).load_state_dict(state)
    with pytest.raises(ValueError, match="obs_dim=1, act_dim=2 but this env has obs_dim=1, act_dim=3"):
        Agent(QuadraticEnv(dim=3), cfg, seed=0).load_state_dict(state)
    with pytest.raises(ValueError, match="not a ppocma agent checkpoint"):
        b.load_state_dict({"format": 99})


def test_entropy_bonus_keeps_ppo_variance_up():
    def end_std(w):
        agent = didactic_agent("ppo", seed=0, entropy_weight=w, minibatch_steps=30)
        for _ in range(4):
            s = agent.iterate()
        return s["policy_std"]

    assert end_std(0.5) > end_std(0.0)


LOAD_FRESH = r"""
import sys, torch
from ppocma.runs import load_agent, read_checkpoint
run = sys.argv[1]
agent = load_agent(run)
assert agent._optimizers is None, "loading built the optimisers"
assert "torch._dynamo" not in sys.modules, "loading imported torch._dynamo"
saved = read_checkpoint(run)["agent"]["opt"]
for role, opt in agent.optimizers.items():  # built now, with the checkpoint's state
    got = opt.state_dict()
    assert got["param_groups"] == saved[role]["param_groups"], role
    for i, st in saved[role]["state"].items():
        for k, v in st.items():
            assert torch.equal(got["state"][i][k], v), (role, i, k)
print("ok", sorted(agent.optimizers))
"""


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_loading_a_checkpoint_builds_optimisers_only_when_asked(tmp_path):
    """In a fresh process, loading the shipped Humanoid policy builds no optimiser (whose first
    construction imports torch._dynamo, 1.7 CPU s of a 2 s load); asked for, they hold the checkpoint's state."""
    import subprocess
    import sys
    from pathlib import Path
    run = Path(__file__).parents[1] / "book/results/humanoid/Humanoid-v5-ppo-cma-m-H=9-N=32000-minibatch=512-0"
    out = subprocess.run([sys.executable, "-c", LOAD_FRESH, str(run)], capture_output=True, text=True,
                         env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ok", "['critic',", "'mean',", "'var']"]
