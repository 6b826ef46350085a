"""The authors' networks (dense skips, unit-norm init, data-dependent biases, full pretraining),
the plain MLP beside them, and which of the two an old config dict means."""

import numpy as np
import pytest
import torch

from ppocma import Agent, Config, preset
from ppocma.config import LEGACY_DEFAULTS
from ppocma.didactic import didactic_agent
from ppocma.policy import GaussianPolicy, SkipMLP, make_network
from ppocma.problems import QuadraticEnv


def test_skip_mlp_concatenates_every_layer_and_has_unit_norm_rows():
    torch.manual_seed(0)
    net = SkipMLP(3, 2, width=8, depth=2, activation="lrelu")
    assert [lin.in_features for lin in net.hidden] == [3, 11] and net.out.in_features == 19
    for lin in (*net.hidden, net.out):
        np.testing.assert_allclose(torch.linalg.vector_norm(lin.weight.detach(), dim=1).numpy(), 1.0, rtol=1e-6)
        assert torch.all(lin.bias == 0)
    x = torch.randn(5, 3)
    h1 = torch.cat([x, net.act(net.hidden[0](x))], dim=1)
    h2 = torch.cat([h1, net.act(net.hidden[1](h1))], dim=1)
    torch.testing.assert_close(net(x), net.out(h2))  # the input passes through to the output layer


def test_data_init_maps_the_batch_mean_to_zero_pre_activation():
    torch.manual_seed(1)
    net = SkipMLP(4, 3, width=16, depth=2, activation="lrelu")
    x = 3.0 + 2.0 * torch.randn(256, 4)
    net.data_init(x)
    h = x
    for lin in net.hidden:
        pre = lin(h)
        torch.testing.assert_close(pre.mean(dim=0), torch.zeros(16), atol=1e-4, rtol=0)
        h = torch.cat([h, net.act(pre)], dim=1)
    torch.testing.assert_close(net(x).mean(dim=0), torch.zeros(3), atol=1e-4, rtol=0)


def test_the_default_network_is_the_authors_and_pretrains_every_step():
    assert Config().network == "authors" and Config().obs_scaler == "authors"
    agent = didactic_agent("ppo-cma-m", seed=0)
    assert isinstance(agent.policy.mean_net, SkipMLP) and isinstance(agent.critic, SkipMLP)
    assert agent.pretrain_steps_taken == agent.config.pretrain_steps - 1  # batch 0 only sets the biases
    plain = didactic_agent("ppo-cma-m", seed=0, network="plain")
    assert isinstance(plain.policy.mean_net, torch.nn.Sequential) and plain.pretrain_steps_taken < 10


@pytest.mark.slow  # pretrains seeds 5 and 6
def test_memoised_pretraining_equals_a_fresh_one():
    """Two agents with one seed share the pretrained weights; a different seed does not."""
    from ppocma import policy

    a = didactic_agent("ppo", seed=5)
    policy._PRETRAINED.clear()
    b = didactic_agent("ppo", seed=5)  # pretrained afresh
    for k, v in a.policy.state_dict().items():
        assert torch.equal(v, b.policy.state_dict()[k]), k
    c = didactic_agent("ppo", seed=6)
    assert not torch.equal(c.policy.joint_net.out.weight, a.policy.joint_net.out.weight)


def test_critic_biases_are_set_from_its_first_minibatch():
    agent = didactic_agent("ppo-cma-m", seed=0, iteration_budget=32, minibatch_steps=3)
    assert not agent._critic_initialized
    before = agent.critic.out.bias.clone()
    agent.iterate()
    assert agent._critic_initialized and not torch.equal(before, agent.critic.out.bias)


def test_a_config_dict_from_before_the_network_field_means_the_plain_networks():
    old = {k: v for k, v in preset("ppo").to_dict().items() if k not in LEGACY_DEFAULTS}
    c = Config.from_dict(old)
    assert (c.network, c.obs_scaler) == ("plain", "paper")
    assert Config.from_dict(preset("ppo").to_dict()).network == "authors"


@pytest.mark.parametrize("field, value", [("network", "dense"), ("obs_scaler", "rms")])
def test_unknown_network_or_scaler_is_refused(field, value):
    with pytest.raises(ValueError, match=f"Config.{field} = '{value}' is invalid: must be one of"):
        preset("ppo-cma-m", **{field: value})
    with pytest.raises(ValueError, match="authors, plain"):
        make_network("dense", 1, 1, 4, 1, "lrelu")


def test_checkpoint_round_trip_keeps_the_scaler_form_and_critic_init():
    env = QuadraticEnv()
    cfg = preset("ppo-cma-m", iteration_budget=16, minibatch_steps=2, pretrain_steps=3)
    a = Agent(env, cfg, seed=0)
    a.iterate()
    state = a.state_dict()
    b = Agent(QuadraticEnv(), cfg, seed=0)
    b.load_state_dict(state)
    assert b._critic_initialized and b.scaler.mode == "authors"
    np.testing.assert_array_equal(a.scaler.sq_mean, b.scaler.sq_mean)
    assert a.iterate()["mean_return"] == b.iterate()["mean_return"]
