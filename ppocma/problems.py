"""Problems: the paper's stateless quadratic as a Gymnasium environment, and ES test functions.

The didactic problem of the paper (Sec. 4) turns policy optimisation into black-box optimisation:
gamma = 0 and T = 1, so an episode is one action, and the reward does not depend on the state,
``r(a) = -||a - a*||^2`` (the paper's case has the optimum ``a* = 0``).  The policy still has
networks, so the environment emits a constant dummy observation (one zero).

The test functions (sphere, ellipsoid, Rosenbrock, Rastrigin) are the usual CMA-ES benchmarks and
are *minimised*, like pycma's.  Each takes an array of shape ``(..., D)`` and returns ``(...)``.
"""

from __future__ import annotations

from typing import Callable, Sequence

import gymnasium as gym
import numpy as np

QUADRATIC_ENV_ID = "ppocma/Quadratic-v0"


class QuadraticEnv(gym.Env):
    """Stateless quadratic with one-step episodes: ``r(a) = -(a - a*)^T A (a - a*)`` (paper Sec. 4).

    The paper's case is ``A = I`` (``r(a) = -||a - a*||^2``).  ``condition`` and ``rotation`` make
    it ill-conditioned and rotated: ``A = R diag(lambda) R^T`` with eigenvalues ``lambda_i`` spaced
    geometrically from 1 (first axis, the valley floor) to ``condition`` (last axis), and ``R`` a
    rotation by ``rotation`` degrees in the plane of the first two axes.  A diagonal Gaussian policy
    can stretch along the axes but not tilt, so a rotated valley is what it cannot follow.

    Parameters
    ----------
    dim:
        Action dimension D (the paper's figures use 2).
    optimum:
        Location of the maximum of the reward; defaults to the origin.  It must lie inside the
        action box, or the mean could never reach it.
    low, high:
        Action limits, a scalar or one value per dimension.  The paper's demo uses [-2, 2].
    condition:
        Condition number of ``A`` (largest over smallest eigenvalue), at least 1; 1 by default.
    rotation:
        Angle in degrees of the rotation of the first two axes (needs D >= 2); 0 by default.

    Every ``step`` ends the episode (``terminated=True``).  The observation is a constant
    dummy state of one zero, as in the authors' didactic example.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        dim: int = 2,
        optimum: Sequence[float] | float | None = None,
        low: Sequence[float] | float = -2.0,
        high: Sequence[float] | float = 2.0,
        condition: float = 1.0,
        rotation: float = 0.0,
    ):
        if int(dim) != dim or dim < 1:
            raise ValueError(f"QuadraticEnv: dim must be a positive integer, got {dim!r}")
        self.dim = int(dim)
        low_arr = np.broadcast_to(np.asarray(low, dtype=np.float64), (self.dim,)).copy()
        high_arr = np.broadcast_to(np.asarray(high, dtype=np.float64), (self.dim,)).copy()
        if not np.all(np.isfinite(low_arr)) or not np.all(np.isfinite(high_arr)):
            raise ValueError("QuadraticEnv: action limits must be finite")
        if not np.all(low_arr < high_arr):
            raise ValueError(f"QuadraticEnv: need low < high in every dimension, got {low_arr} and {high_arr}")
        opt = np.zeros(self.dim) if optimum is None else np.asarray(optimum, dtype=np.float64)
        opt = np.broadcast_to(opt, (self.dim,)).copy() if opt.ndim == 0 else opt
        if opt.shape != (self.dim,):
            raise ValueError(f"QuadraticEnv: optimum must have {self.dim} coordinates, got {opt.shape[0]}")
        if not np.all(np.isfinite(opt)):
            raise ValueError(f"QuadraticEnv: optimum must be finite, got {opt}")
        if np.any(opt < low_arr) or np.any(opt > high_arr):
            bad = int(np.flatnonzero((opt < low_arr) | (opt > high_arr))[0])
            raise ValueError(
                f"QuadraticEnv: optimum {opt.tolist()} lies outside the action box [{low_arr.tolist()}, "
                f"{high_arr.tolist()}] (coordinate {bad + 1} is {opt[bad]:g}, allowed {low_arr[bad]:g} to "
                f"{high_arr[bad]:g}); a policy clipped to the box could never reach it"
            )
        condition, rotation = float(condition), float(rotation)
        if not np.isfinite(condition) or condition < 1.0:
            raise ValueError(f"QuadraticEnv: condition must be a finite number >= 1, got {condition!r}")
        if not np.isfinite(rotation):
            raise ValueError(f"QuadraticEnv: rotation must be a finite angle in degrees, got {rotation!r}")
        if rotation != 0.0 and self.dim < 2:
            raise ValueError("QuadraticEnv: rotation needs dim >= 2 (it turns the first two axes)")
        self.optimum = opt
        self.condition, self.rotation = condition, rotation
        eig = condition ** (np.arange(self.dim) / (self.dim - 1)) if self.dim > 1 else np.ones(1)
        rot = np.eye(self.dim)
        if self.dim >= 2:
            t = np.deg2rad(rotation)
            rot[:2, :2] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
        self.hessian = rot @ np.diag(eig) @ rot.T
        """The matrix ``A`` of ``r(a) = -(a - a*)^T A (a - a*)`` (half the reward's negative Hessian)."""
        self.action_space = gym.spaces.Box(low_arr, high_arr, dtype=np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)

    def objective(self, actions: np.ndarray) -> np.ndarray:
        """Reward of actions of shape (..., D): ``-(a - a*)^T A (a - a*)``."""
        d = np.asarray(actions, dtype=np.float64) - self.optimum
        if self.condition == 1.0:  # A = I exactly, whatever the rotation: the paper's sum of squares
            return -np.sum(d ** 2, axis=-1)
        return -np.einsum("...i,ij,...j->...", d, self.hessian, d)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return np.zeros(1), {}

    def step(self, action):
        reward = float(self.objective(action))
        return np.zeros(1), reward, True, False, {}


def register_quadratic() -> None:
    """Register :class:`QuadraticEnv` with Gymnasium under ``QUADRATIC_ENV_ID`` (idempotent)."""
    if QUADRATIC_ENV_ID not in gym.registry:
        gym.register(id=QUADRATIC_ENV_ID, entry_point=QuadraticEnv, max_episode_steps=1)


register_quadratic()


# --- Test functions for CMA-ES and EMNA (minimised) -------------------------------------------

def sphere(x: np.ndarray) -> np.ndarray:
    """f(x) = sum_i x_i^2."""
    x = np.asarray(x, dtype=np.float64)
    return np.sum(x * x, axis=-1)


def ellipsoid(x: np.ndarray, condition: float = 1e6) -> np.ndarray:
    """f(x) = sum_i condition^((i-1)/(D-1)) x_i^2, condition number 1e6 by default."""
    x = np.asarray(x, dtype=np.float64)
    d = x.shape[-1]
    scales = condition ** (np.arange(d) / (d - 1)) if d > 1 else np.ones(1)
    return np.sum(scales * x * x, axis=-1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    """f(x) = sum_i 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2; minimum 0 at x = 1."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] < 2:
        raise ValueError("rosenbrock needs dimension >= 2")
    a, b = x[..., :-1], x[..., 1:]
    return np.sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2, axis=-1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    """f(x) = 10 D + sum_i x_i^2 - 10 cos(2 pi x_i); minimum 0 at x = 0, many local minima."""
    x = np.asarray(x, dtype=np.float64)
    return 10.0 * x.shape[-1] + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x), axis=-1)


TEST_FUNCTIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sphere": sphere,
    "ellipsoid": ellipsoid,
    "rosenbrock": rosenbrock,
    "rastrigin": rastrigin,
}


def get_test_function(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """Look up a test function by name; an unknown name lists the known ones."""
    try:
        return TEST_FUNCTIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown test function {name!r}; choose one of {', '.join(sorted(TEST_FUNCTIONS))}"
        ) from None
