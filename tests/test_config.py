"""Config validation and presets: every invalid field raises a ValueError that names it."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppocma import ABLATIONS, METHODS, PRESETS, Config, preset


def test_presets_switches():
    assert preset("pg").advantages == "none" and not preset("pg").separate_networks
    assert preset("pg-pos").advantages == "clip"
    assert preset("ppo").ppo_clip and preset("ppo").history_len == 1
    assert preset("ppo-cma").advantages == "clip" and preset("ppo-cma").separate_networks
    assert preset("ppo-cma-m").advantages == "mirror" and preset("ppo-cma-m").history_len == 5
    assert preset("ablation-no-mirror-no-history").history_len == 1
    assert not preset("ablation-no-mirror-no-history-no-rankmu").separate_networks
    assert set(METHODS) | set(ABLATIONS) <= set(PRESETS)
    assert all(preset(n).name == n for n in PRESETS)


def test_preset_overrides_and_replace():
    c = preset("ppo", clip_eps=0.1, iteration_budget=128)
    assert c.clip_eps == 0.1 and c.iteration_budget == 128
    assert c.replace(minibatch_steps=7).minibatch_steps == 7
    assert Config.from_dict(c.to_dict()) == c


def test_unknown_preset_suggests_close_names():
    with pytest.raises(ValueError, match=r"unknown preset 'ppo-cmaa'.*'ppo-cma'"):
        preset("ppo-cmaa")
    with pytest.raises(ValueError, match="did you mean 'history_len'"):
        preset("ppo-cma", history_lenn=3)
    with pytest.raises(ValueError, match="no field 'histroy_len'"):
        Config().replace(histroy_len=3)


@pytest.mark.parametrize(
    "field, value, pattern",
    [
        ("history_len", 0, r"history_len = 0 .*integer >= 1"),
        ("minibatch_steps", 0, r"minibatch_steps = 0 .*integer >= 1"),
        ("iteration_budget", -5, r"iteration_budget = -5"),
        ("minibatch_size", 2.5, r"minibatch_size = 2.5"),
        ("hidden_width", 0, r"hidden_width"),
        ("hidden_layers", True, r"hidden_layers = True"),
        ("action_repeat", 0, r"action_repeat"),
        ("pretrain_steps", -1, r"pretrain_steps"),
        ("pretrain_batch", 0, r"pretrain_batch"),
        ("learning_rate", math.nan, r"learning_rate = nan .*finite number > 0"),
        ("learning_rate", math.inf, r"learning_rate = inf"),
        ("learning_rate", 0.0, r"learning_rate = 0.0"),
        ("gamma", 1.5, r"gamma = 1.5 .*\[0, 1\]"),
        ("gae_lambda", -0.1, r"gae_lambda"),
        ("entropy_weight", -1.0, r"entropy_weight"),
        ("std_min", 0.0, r"std_min"),
        ("critic_time_scale", -1.0, r"critic_time_scale"),
        ("advantages", "negate", r"advantages = 'negate' .*none, clip, mirror"),
        ("activation", "gelu", r"activation = 'gelu' .*lrelu"),
        ("separate_networks", 1, r"separate_networks = 1 .*True or False"),
        ("obs_scaling", "yes", r"obs_scaling"),
        ("initial_mean", (math.nan, 0.0), r"initial_mean .*finite"),
        ("initial_std", -0.3, r"initial_std = -0.3"),
        ("initial_std", (0.2, 0.0), r"initial_std .*> 0"),
        ("name", "", r"name"),
    ],
)
def test_invalid_field_names_field_and_value(field, value, pattern):
    with pytest.raises(ValueError, match=pattern):
        preset("ppo-cma-m", **{field: value})


def test_invalid_combinations():
    with pytest.raises(ValueError, match=r"clip_eps = 0.0 .*\(0, 1\) when ppo_clip"):
        preset("ppo", clip_eps=0.0)
    with pytest.raises(ValueError, match="clip_eps = -0.2"):
        preset("ppo", clip_eps=-0.2)
    preset("ppo-cma", clip_eps=0.0)  # epsilon is unused without clipping
    with pytest.raises(ValueError, match="mirroring needs separate_networks=True"):
        preset("pg", advantages="mirror")
    with pytest.raises(ValueError, match="H > 1 needs separate_networks"):
        preset("ppo", history_len=5)
    with pytest.raises(ValueError, match="without the evolution path heuristic, so H = 1 by definition"):
        preset("ablation-no-mirror-no-history", history_len=9)  # what paper_settings once made it
    assert [preset(m).keeps_history for m in ("ppo", "pg-pos", "ablation-no-mirror-no-history-no-rankmu",
                                              "ablation-no-mirror-no-history", "ablation-no-mirror", "ppo-cma",
                                              "ppo-cma-m")] == [False, False, False, False, True, True, True]
    with pytest.raises(ValueError, match="ppo_clip .*joint network"):
        preset("ppo-cma", ppo_clip=True, advantages="none")
    for mode in ("clip", "mirror"):
        with pytest.raises(ValueError, match=f"center_advantages = True.*signed advantages only.*{mode}"):
            preset("ppo-cma-m", advantages=mode, center_advantages=True)
    with pytest.raises(ValueError, match="center_advantages = 1 .*True or False"):
        preset("ppo", center_advantages=1)
    assert preset("ppo", center_advantages=True).center_advantages


@settings(max_examples=60, deadline=None)
@given(st.integers(max_value=0))
def test_any_nonpositive_history_len_rejected(h):
    with pytest.raises(ValueError, match=f"history_len = {h}"):
        preset("ppo-cma-m", history_len=h)


@settings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not (math.isfinite(x) and x > 0)))
def test_any_bad_learning_rate_rejected(lr):
    with pytest.raises(ValueError, match="learning_rate"):
        preset("ppo", learning_rate=lr)


@settings(max_examples=60, deadline=None)
@given(st.floats(min_value=1e-6, max_value=0.999), st.integers(1, 512), st.integers(1, 64))
def test_valid_values_accepted(eps, n, h):
    c = preset("ppo-cma-m", iteration_budget=n, history_len=h, clip_eps=eps)
    assert (c.iteration_budget, c.history_len) == (n, h)
    assert preset("ppo", clip_eps=eps).clip_eps == eps


def test_config_is_frozen():
    with pytest.raises(Exception):
        Config().history_len = 3
