"""Outside baselines run through ``ppocma train`` with the same run directories as our methods.

Each baseline lives in its own module and is imported only when its method is asked for
(``ppocma train --method sb3-ppo``), so ``import ppocma`` never imports the outside library.
This package itself imports nothing.
"""

SB3_PPO = "sb3-ppo"
"""Stable-Baselines3's PPO with rl-zoo3's tuned settings (:mod:`ppocma.baselines.sb3`)."""

METHODS = (SB3_PPO,)
"""The methods ``ppocma train`` hands to a baseline module instead of :class:`ppocma.Agent`."""

OPTIONS: dict[str, dict[str, str]] = {
    SB3_PPO: {"N": "n_steps", "minibatch": "batch_size", "eps": "clip_range", "lr": "learning_rate",
              "entropy": "ent_coef", "gamma": "gamma", "gae_lambda": "gae_lambda"},
}
"""Per baseline, the ``ppocma train`` options (by argparse dest) it takes and the setting each sets
(for sb3-ppo an SB3 PPO argument; --N is steps per iteration over all envs, ``n_steps * n_envs``).
It refuses every other hyperparameter option of ``ppocma train``."""


def method_options(method: str) -> frozenset[str]:
    """The ``ppocma train`` hyperparameter options a baseline method takes (without importing it)."""
    if method not in OPTIONS:
        raise ValueError(f"unknown baseline method {method!r}; allowed: {', '.join(OPTIONS)}")
    return frozenset(OPTIONS[method])


__all__ = ["METHODS", "OPTIONS", "SB3_PPO", "method_options"]
