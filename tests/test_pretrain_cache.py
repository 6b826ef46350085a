"""Pretraining paid once per machine (issue 29): the on-disk cache of the authors' pretrained
networks equals a fresh computation bit for bit and is never trusted when damaged; a loaded
checkpoint is not pretrained first; an agent runs torch on one thread unless asked otherwise."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ppocma import Agent, policy
from ppocma.config import preset
from ppocma.didactic import didactic_agent
from ppocma.problems import QuadraticEnv


def _weights(agent):
    return {k: v.clone() for k, v in agent.policy.state_dict().items()}


def _same(a, b) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache folder of this test's own, and an empty in-process memo."""
    monkeypatch.setenv(policy.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(policy, "_PRETRAINED", {})
    return tmp_path / "cache" / "pretrained"


def _no_pretraining(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("pretrained again")

    monkeypatch.setattr(policy, "pretrain", refuse)


def test_the_cache_location_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(policy.CACHE_ENV, str(tmp_path / "x"))
    assert policy.cache_dir() == tmp_path / "x" / "pretrained"
    for off in ("off", "OFF", "0", "none"):
        monkeypatch.setenv(policy.CACHE_ENV, off)
        assert policy.cache_dir() is None
    monkeypatch.delenv(policy.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert policy.cache_dir() == tmp_path / "xdg" / "ppocma" / "pretrained"


@pytest.mark.slow  # three pretrainings of two networks
def test_a_cached_network_is_the_fresh_computation_bit_for_bit(cache, monkeypatch):
    monkeypatch.setenv(policy.CACHE_ENV, "off")
    fresh = _weights(didactic_agent("ppo-cma-m", seed=7, record=False))
    policy._PRETRAINED.clear()
    monkeypatch.setenv(policy.CACHE_ENV, str(cache.parent))
    first = didactic_agent("ppo-cma-m", seed=7, record=False)  # computes and writes the entry
    assert len(list(cache.glob("*.pt"))) == 1 and _same(_weights(first), fresh)
    policy._PRETRAINED.clear()  # as in another process
    _no_pretraining(monkeypatch)
    second = didactic_agent("ppo-cma-m", seed=7, record=False)  # reads it
    assert _same(_weights(second), fresh)
    assert second.pretrain_steps_taken == first.pretrain_steps_taken == second.config.pretrain_steps - 1
    with pytest.raises(AssertionError, match="pretrained again"):  # another seed is another entry
        didactic_agent("ppo-cma-m", seed=8, record=False)


@pytest.mark.slow  # two pretrainings per case
@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip", "other key"])
def test_a_damaged_or_mismatched_entry_is_recomputed_and_replaced(cache, damage):
    fresh = _weights(didactic_agent("ppo", seed=3, record=False))
    (path,) = cache.glob("*.pt")
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a checkpoint")
    else:
        entry = torch.load(path, weights_only=True)
        if damage == "flip":  # one weight changed, the checksum left as it was
            name = next(k for k, v in entry["state"].items() if v.is_floating_point() and v.numel() > 1)
            entry["state"][name].view(-1)[0] += 1.0
        else:  # an entry of other settings stored under this name
            entry["key"] = entry["key"].replace('"numerics": "', '"numerics": "x')
        torch.save(entry, path)
    policy._PRETRAINED.clear()
    again = didactic_agent("ppo", seed=3, record=False)
    assert _same(_weights(again), fresh)
    assert path.read_bytes() != b"not a checkpoint" and len(path.read_bytes()) > 1000
    entry = torch.load(path, weights_only=True)  # replaced by a good entry, which now loads
    assert all(torch.equal(entry["state"][k], v) for k, v in fresh.items())


def test_an_unwritable_cache_is_skipped(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(policy.CACHE_ENV, str(blocker))  # a folder under a file cannot be made
    monkeypatch.setattr(policy, "_PRETRAINED", {})
    agent = didactic_agent("pg", seed=1, record=False)
    assert agent.pretrain_steps_taken == agent.config.pretrain_steps - 1


def test_loading_a_checkpoint_does_not_pretrain_and_gives_the_same_weights(tmp_path, monkeypatch):
    from ppocma.runs import load_agent, train_run, training_config

    config = training_config("ppo-cma-m", iteration_budget=200, minibatch_steps=3, hidden_width=16,
                             pretrain_steps=50)
    out = tmp_path / "run"
    train_run(out, env_id="InvertedPendulum-v5", config=config, seed=2, steps=400, progress=False)
    monkeypatch.setattr(policy, "_PRETRAINED", {})
    monkeypatch.setenv(policy.CACHE_ENV, "off")
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    _no_pretraining(monkeypatch)
    agent = load_agent(out)
    assert agent.pretrain_steps_taken == 0
    for name, net in (("policy", agent.policy), ("critic", agent.critic)):
        for k, v in net.state_dict().items():
            assert torch.equal(v, ck["agent"][name][k]), (name, k)
    monkeypatch.undo()
    pretrained_then_loaded = Agent("InvertedPendulum-v5", config, seed=2)  # what load_agent did before
    pretrained_then_loaded.load_state_dict(ck["agent"])
    assert _same(_weights(agent), _weights(pretrained_then_loaded))


def test_an_agent_runs_torch_on_one_thread_unless_asked():
    before = torch.get_num_threads()
    cfg = preset("ppo", iteration_budget=16, minibatch_steps=2, pretrain_steps=3)
    try:
        torch.set_num_threads(2)
        Agent(QuadraticEnv(), cfg)
        assert torch.get_num_threads() == 1
        Agent(QuadraticEnv(), cfg, threads=2)
        assert torch.get_num_threads() == 2
        Agent(QuadraticEnv(), cfg, threads=None)
        assert torch.get_num_threads() == 2
        with pytest.raises(ValueError, match="threads must be"):
            Agent(QuadraticEnv(), cfg, threads=0)
    finally:
        torch.set_num_threads(before)
    assert np.isfinite(before)
