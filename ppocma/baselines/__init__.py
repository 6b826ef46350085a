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


CLEANRL_PPO_V4_1M = {"Humanoid": 716, "Hopper": 2383, "Walker2d": 2288, "HalfCheetah": 1443, "InvertedPendulum": 963}
"""Outside references, not runs of ours: CleanRL's published continuous-action PPO (``ppo_continuous_action.py``)
on the MuJoCo v4 tasks at 1M steps, by task name."""

CLEANRL_PPO_HUMANOID_V5_1M = 699
"""Outside reference: the same CleanRL PPO measured on Humanoid-v5 at 1M steps on a machine like this
project's (2 cores, no GPU), outside this project."""


RL_ZOO3_PPO_V3_1M = {"Hopper": 2410, "Walker2d": 3479, "HalfCheetah": 5819, "Ant": 1327, "Swimmer": 282}
"""Outside references, not runs of ours: rl-zoo3's ``benchmark.md``, its PPO agents trained for 1M steps at
the tuned settings that ``sb3-ppo`` uses, on the v3 tasks, as the mean return of deterministic evaluation
episodes.  One trained agent per task (the file says so: "not a quantitative benchmark")."""


def method_options(method: str) -> frozenset[str]:
    """The ``ppocma train`` hyperparameter options a baseline method takes (without importing it)."""
    if method not in OPTIONS:
        raise ValueError(f"unknown baseline method {method!r}; allowed: {', '.join(OPTIONS)}")
    return frozenset(OPTIONS[method])


__all__ = ["CLEANRL_PPO_HUMANOID_V5_1M", "CLEANRL_PPO_V4_1M", "METHODS", "OPTIONS", "RL_ZOO3_PPO_V3_1M", "SB3_PPO",
           "method_options"]
