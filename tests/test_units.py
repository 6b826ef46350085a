"""The pieces of the update against hand-computed cases: psi and mirroring, GAE, returns-to-go,
PPO's clip, and the rank-mu phases freezing the other network."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ppocma.agent import Agent
from ppocma.didactic import didactic_agent
from ppocma.losses import mirror, ppo_clip_loss
from ppocma.rollouts import Batch


def test_psi_and_mirroring_by_hand():
    # a = (1, 0) about mu = (0, 0) with variances (1, 4): psi = (exp(-0.5 * 1/1) + exp(0)) / 2
    actions = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, -2.0]])
    mu = np.zeros((3, 2))
    var = np.array([[1.0, 4.0]] * 3)
    adv = np.array([-2.0, 1.0, -1.0])
    index, mirrored, weights = mirror(actions, mu, var, adv)
    assert index.tolist() == [0, 2]  # only negative advantages are mirrored
    np.testing.assert_allclose(mirrored, [[-1.0, 0.0], [0.0, 2.0]])
    psi0 = (np.exp(-0.5) + 1.0) / 2
    psi2 = (1.0 + np.exp(-0.5 * 4.0 / 4.0)) / 2
    np.testing.assert_allclose(weights, [2.0 * psi0, 1.0 * psi2])
    # at the mean psi is 1, and far away it tends to 0 (the mirror is not trusted)
    _, _, w = mirror(np.array([[0.0, 0.0], [50.0, 50.0]]), np.zeros((2, 2)), np.ones((2, 2)), np.array([-1.0, -1.0]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-12)


def _batch(rewards, terminated, episode_end):
    n = len(rewards)
    z = np.zeros((n, 1))
    return Batch(obs=z, actions=z, rewards=np.asarray(rewards, float), next_obs=z,
                 terminated=np.asarray(terminated), episode_end=np.asarray(episode_end), time=np.zeros(n),
                 episode_returns=np.zeros(0), episode_lengths=np.zeros(0), sim_steps=n)


# an episode of two steps that terminates, then one of one step that is truncated
BATCH = _batch([1.0, 2.0, 3.0], [False, True, False], [False, True, True])
HALF = SimpleNamespace(config=SimpleNamespace(gamma=0.5, gae_lambda=0.5))


def test_gae_by_hand():
    v, v_next = np.array([0.5, 1.0, 2.0]), np.array([1.0, 9.0, 4.0])
    # delta_0 = 1 + 0.5 * 1 - 0.5 = 1; delta_1 = 2 - 1 = 1 (terminal: no bootstrap, the 9 is ignored);
    # delta_2 = 3 + 0.5 * 4 - 2 = 3 (truncated: bootstrapped); A_0 = delta_0 + 0.25 delta_1
    adv = Agent._gae(HALF, BATCH, v, v_next)
    np.testing.assert_allclose(adv, [1.25, 1.0, 3.0])


def test_returns_to_go_by_hand():
    # within each episode: G_1 = 2, G_0 = 1 + 0.5 * 2; the next episode starts afresh
    np.testing.assert_allclose(Agent._returns_to_go(HALF, BATCH), [2.0, 2.0, 3.0])


def _clip_grad(ratio: float, adv: float, eps: float = 0.2):
    """Gradient of PPO's clipped loss for one 1-D sample whose ratio to the old policy is ``ratio``."""
    a = torch.tensor([[0.0]])
    logp_old = torch.tensor([np.log(1.0 / ratio)])
    mu = torch.tensor([[0.0]], requires_grad=True)
    logvar = torch.tensor([[0.0]], requires_grad=True)
    # log pi(a = mu) = -0.5 log c = 0 with c = 1, so r = exp(0 - logp_old) = ratio
    loss = ppo_clip_loss(a, mu, logvar, torch.tensor([adv]), logp_old.float(), eps)
    loss.backward()
    return float(mu.grad.abs().sum() + logvar.grad.abs().sum())


@pytest.mark.parametrize("ratio,adv", [(1.3, 1.0), (1.2001, 1.0), (0.7, -1.0), (0.7999, -1.0)])
def test_ppo_clip_has_zero_gradient_outside_the_interval(ratio, adv):
    assert _clip_grad(ratio, adv) == 0.0


@pytest.mark.parametrize("ratio,adv", [(1.0, 1.0), (1.1, -1.0), (0.7, 1.0), (1.3, -1.0)])
def test_ppo_clip_keeps_the_gradient_inside_or_on_the_pessimistic_side(ratio, adv):
    # inside [1 - eps, 1 + eps], and outside where min() picks the unclipped term, it pulls
    assert _clip_grad(ratio, adv) > 0.0


def test_rank_mu_phases_freeze_the_other_network():
    """The variance phase leaves the mean network bit-identical, and the mean phase the variance
    network; each phase does change its own network."""
    agent = didactic_agent("ppo-cma-m", seed=0, record=False)
    pol = agent.policy
    mean_p, var_p = pol.mean_parameters(), pol.var_parameters()
    assert not {id(p) for p in mean_p} & {id(p) for p in var_p}
    saved, changed, problems = {}, {"mean": 0, "var": 0}, []

    phases = {id(agent.opt_var): ("var", mean_p, var_p), id(agent.opt_mean): ("mean", var_p, mean_p)}
    step = agent._step  # every minibatch step goes through it (it may call the fused Adam kernel directly)

    def checked_step(opt, loss):
        if id(opt) not in phases:
            return step(opt, loss)
        name, frozen, own = phases[id(opt)]
        before_frozen, before_own = [p.detach().clone() for p in frozen], [p.detach().clone() for p in own]
        out = step(opt, loss)
        if not all(torch.equal(p, b) for p, b in zip(frozen, before_frozen)):
            problems.append(f"a {name} step changed the other network")
        changed[name] += any(not torch.equal(p, b) for p, b in zip(own, before_own))
        return out

    agent._step = checked_step
    snap_mean = [p.detach().clone() for p in mean_p]
    agent.iterate()
    assert problems == []
    assert changed["mean"] > 50 and changed["var"] > 50, changed
    assert not all(torch.equal(p, b) for p, b in zip(mean_p, snap_mean))
