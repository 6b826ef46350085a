"""Outside baselines run through ``ppocma train`` with the same run directories as our methods.

Each baseline lives in its own module and is imported only when its method is asked for
(``ppocma train --method sb3-ppo``), so ``import ppocma`` never imports the outside library.
This package itself imports nothing.
"""

SB3_PPO = "sb3-ppo"
"""Stable-Baselines3's PPO with rl-zoo3's tuned settings (:mod:`ppocma.baselines.sb3`)."""

METHODS = (SB3_PPO,)
"""The methods ``ppocma train`` hands to a baseline module instead of :class:`ppocma.Agent`."""

__all__ = ["METHODS", "SB3_PPO"]
