"""The didactic viewer's training: :class:`Settings`, what one run computes, checked against the
command line's limits, and :class:`TrainingWorker`, which trains the latest requested settings in
one background thread.

Every request gets a new *generation*; a request waits ``debounce`` seconds for a newer one, and a
running training checks its generation between iterations, so a change of parameters cancels the
old run and only the latest setting is computed.  It runs :func:`ppocma.didactic.didactic_agent`
and ``agent.iterate()``; it draws nothing.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from ppocma.config import PRESETS, preset
from ppocma.didactic import didactic_agent, didactic_config
from ppocma.utils import argtypes

from ..threads import one_torch_thread

SIDES = ("A", "B")
"""Panel names: ``A`` is the method, ``B`` the method it is compared with (side-by-side mode)."""
NO_COMPARE = "(none)"
"""The comparison dropdown's entry for one method alone."""


# --- settings -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """What one training run computes; the viewer's GUI is a view of one of these.

    ``N`` (actions per iteration), ``H`` (history length, used only by methods with separate mean
    and variance networks), ``epsilon`` (PPO's clip range), ``K`` (minibatch steps per phase), ``lr``
    (Adam learning rate), ``seed``, ``iterations`` and ``minibatch`` (samples per minibatch), on top
    of the authors' didactic settings (:mod:`ppocma.didactic`).
    """

    method: str = "ppo-cma-m"
    compare: str | None = None
    N: int = 64
    H: int = 5
    epsilon: float = 0.2
    K: int = 100
    lr: float = 5e-4
    seed: int = 0
    iterations: int = 20
    minibatch: int = 64

    def methods(self) -> tuple[str, ...]:
        """The methods of the panels, A first."""
        return (self.method,) if self.compare in (None, "", NO_COMPARE) else (self.method, self.compare)

    def overrides(self, method: str) -> dict[str, Any]:
        """Config fields for ``method`` (H only where the method keeps a history,
        :attr:`ppocma.config.Config.keeps_history`)."""
        return dict(iteration_budget=int(self.N), minibatch_steps=int(self.K), clip_eps=float(self.epsilon),
                    learning_rate=float(self.lr), minibatch_size=int(self.minibatch),
                    history_len=int(self.H) if preset(method).keeps_history else 1)

    def steps(self, method: str) -> int:
        """S: recorded minibatch steps per iteration (K, or 2K with separate networks)."""
        return int(self.K) * (2 if preset(method).separate_networks else 1)

    LIMITS = {
        "N": (1, argtypes.MAX_DIDACTIC_N, "every sample of every iteration is recorded"),
        "H": (1, argtypes.MAX_H, "the history buffer keeps H iterations of samples"),
        "K": (1, argtypes.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step"),
        "seed": (0, argtypes.MAX_SEED, "the range NumPy's and torch's generators take"),
        "iterations": (1, argtypes.MAX_ITERATIONS, "each iteration's records stay in memory"),
        "minibatch": (1, argtypes.MAX_DIDACTIC_N, "at most N samples"),
    }
    """Integer settings: (lowest, highest, why the highest); the command line's limits (:mod:`ppocma.utils.argtypes`)."""
    FLOAT_LIMITS = {"epsilon": (0.0, 1.0), "lr": (0.0, 1.0)}
    """Float settings: open lower and closed upper bound."""

    def validate(self) -> "Settings":
        """Raise ``ValueError`` naming the bad setting and what is allowed; return self.

        Every value is checked against :attr:`LIMITS` and :attr:`FLOAT_LIMITS` before anything is
        allocated, so a GUI message (which a client can send with any value) cannot start a run
        larger than the command line allows.
        """
        for name, (low, high, why) in self.LIMITS.items():
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or int(value) != value or value < low):
                raise ValueError(f"{name} must be an integer {low}..{high}; got {value!r}")
            if value > high:
                raise ValueError(f"{name} = {value:g} is above its limit {high} ({why})")
        for name, (low, high) in self.FLOAT_LIMITS.items():
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or not low < value <= high):
                raise ValueError(f"{name} must be a number > {low:g} and <= {high:g}; got {value!r}")
        for name in ("method", "compare"):
            value = getattr(self, name)
            if name == "compare" and value in (None, "", NO_COMPARE):
                continue
            if value not in PRESETS:
                raise ValueError(f"{name} must be one of {', '.join(PRESETS)}; got {value!r}")
        for name in ("iterations", "seed"):
            value = getattr(self, name)
            low = 1 if name == "iterations" else 0
            if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
        for method in self.methods():
            try:
                didactic_config(method, **self.overrides(method))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"settings {self.describe()} are invalid for {method}: {exc}") from None
        return self

    def describe(self) -> str:
        m = " vs ".join(self.methods())
        return f"{m}, N={self.N}, H={self.H}, epsilon={self.epsilon}, K={self.K}, lr={self.lr:g}, seed={self.seed}"


# --- the training thread ------------------------------------------------------------------------
class TrainingWorker:
    """Trains the latest requested :class:`Settings` in one background thread.

    ``publish(generation, side, entry)`` is called (from the worker thread) after each iteration of
    each panel's agent with the new record; ``status(generation, state, detail)`` with ``state`` in
    ``running``, ``done``, ``cancelled``, ``error``.  A request supersedes any earlier one: a pending
    request is replaced, a running training stops at its next iteration boundary (an iteration of
    the didactic problem takes about 0.2 s), and nothing from an old generation is published.
    """

    def __init__(self, publish: Callable[[int, str, dict], None],
                 status: Callable[[int, str, str], None] | None = None, debounce: float = 0.2):
        if not (isinstance(debounce, (int, float)) and math.isfinite(debounce) and debounce >= 0):
            raise ValueError(f"debounce must be a finite number of seconds >= 0, got {debounce!r}")
        self._publish = publish
        self._status = status or (lambda g, s, d: None)
        self.debounce = float(debounce)
        self._cond = threading.Condition()
        self._generation = 0
        self._pending: Settings | None = None
        self._pending_at = 0.0
        self._active: int | None = None
        self._stopped = False
        self.run_count = 0
        """Training runs started (coalesced requests count once)."""
        self.finished_count = 0
        """Training runs that completed every iteration."""
        self.last_error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="ppocma-viewer-training", daemon=True)
        self._thread.start()

    @property
    def generation(self) -> int:
        """The generation of the latest request."""
        return self._generation

    def is_current(self, generation: int) -> bool:
        return generation == self._generation and not self._stopped

    def request(self, settings: Settings) -> int:
        """Ask for ``settings`` to be trained; returns its generation.  Invalid settings raise
        ``ValueError`` and leave the current training untouched."""
        settings.validate()
        with self._cond:
            if self._stopped:
                raise RuntimeError("the training worker was stopped")
            self._generation += 1
            self._pending = settings
            self._pending_at = time.monotonic()
            self._cond.notify_all()
            return self._generation

    def busy(self) -> bool:
        with self._cond:
            return self._pending is not None or self._active is not None

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until no request is pending or running; False if ``timeout`` passed first."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and self._active is None, timeout)

    def stop(self, timeout: float = 10.0) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _loop(self) -> None:
        one_torch_thread()
        while True:
            with self._cond:
                while not self._stopped and self._pending is None:
                    self._cond.wait()
                # Debounce: only start once no newer request came for `debounce` seconds.
                while not self._stopped:
                    remaining = self._pending_at + self.debounce - time.monotonic()
                    if remaining <= 0:
                        break
                    self._cond.wait(remaining)
                if self._stopped:
                    return
                settings, generation = self._pending, self._generation
                self._pending, self._active = None, generation
                self.run_count += 1
            try:
                self._train(generation, settings)
            except Exception as exc:  # shown in the GUI; the worker lives on
                self.last_error = exc
                self._status(generation, "error", f"{type(exc).__name__}: {exc}")
            finally:
                with self._cond:
                    self._active = None
                    self._cond.notify_all()

    def _train(self, generation: int, s: Settings) -> None:
        self._status(generation, "running", f"0/{s.iterations}")
        agents = {side: didactic_agent(method, seed=int(s.seed), record=True, **s.overrides(method))
                  for side, method in zip(SIDES, s.methods())}
        for it in range(1, int(s.iterations) + 1):
            for side, agent in agents.items():
                if not self.is_current(generation):
                    self._status(generation, "cancelled", f"{it - 1}/{s.iterations}")
                    return
                agent.iterate()
                if not self.is_current(generation):
                    self._status(generation, "cancelled", f"{it - 1}/{s.iterations}")
                    return
                self._publish(generation, side, agent.trace.entries[-1])
            self._status(generation, "running", f"{it}/{s.iterations}")
        self.finished_count += 1
        self._status(generation, "done", f"{s.iterations}/{s.iterations}")
