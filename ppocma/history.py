"""The history of H iterations that PPO-CMA's variance network trains on (paper Sec. 5.1, Alg. 2 line 9).

Keeping the last H iterations' samples, and drawing the variance minibatches from all of them
instead of only the latest, is how PPO-CMA approximates CMA-ES's evolution path: when the mean
moves in a consistent direction, the variance is elongated along it.  :class:`History` is the
H-iteration buffer, :class:`HistoryItem` one lean stored iteration, :class:`HistoryView` the H
iterations as the variance phase reads them.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch

__all__ = ["History", "HistoryItem", "HistoryView"]


class HistoryItem:
    """One stored iteration of the variance network's history (Sec. 5.1), lean.

    Only the rows with positive weight are kept (float32, the networks' precision): the others
    add exactly zero to the variance loss of Eq. 3 and to its gradient.  ``size`` is the
    iteration's full number of rows and ``kept`` a mask over them, so that the minibatch draws
    (a random stored iteration, then a random row of its full size: the authors' sampling) are the
    same draws as with every row stored; a draw that lands on a dropped row reads a zero-weight row.
    With an entropy bonus (``Config.entropy_weight > 0``) every row is kept, since the bonus sees
    the log-variance of every drawn row whatever its weight.
    """

    __slots__ = ("obs", "actions", "weights", "kept")

    def __init__(self, obs: np.ndarray, actions: np.ndarray, weights: np.ndarray, kept: np.ndarray):
        self.obs, self.actions, self.weights = obs, actions, weights  # raw states, actions, A > 0
        self.kept = kept  # (size,) bool

    @classmethod
    def from_iteration(cls, obs: np.ndarray, actions: np.ndarray, weights: np.ndarray,
                       keep_all: bool = False) -> "HistoryItem":
        w = np.maximum(weights, 0.0).astype(np.float32)
        kept = np.ones(w.shape[0], dtype=bool) if keep_all else w > 0
        return cls(obs[kept].astype(np.float32), actions[kept].astype(np.float32), w[kept], kept)

    @property
    def size(self) -> int:
        return int(self.kept.shape[0])

    def __len__(self) -> int:
        return int(self.weights.shape[0])


class HistoryView:
    """The last H iterations as the variance phase reads them, straight from the lean items.

    Rows are numbered as in the concatenation of the H iterations' full rows, oldest first (the
    layout the minibatch draws index), with each dropped row (zero weight) a zero state, action
    and weight.  :meth:`rows` builds only the rows asked for, scaled with today's k in float64 and
    then rounded to float32 (what ``Agent._scaled`` computes), so the variance phase holds no copy
    of the history: the mean held fixed is evaluated once over every row, a piece at a time
    (:func:`~ppocma.policy.forward_in_chunks`), and each minibatch gathers its 512 rows.  Where an
    earlier version kept the scaled history as persistent tensors (474 MiB at Humanoid's N 32000,
    H 9) and evaluated the mean over all of it at once (1.3 GiB of activations), this holds the
    mean's (rows, D) output only.
    """

    def __init__(self, items: list[HistoryItem], scale: np.ndarray | None, obs_dim: int, act_dim: int):
        self.items, self.scale = items, scale
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.sizes = np.array([x.size for x in items], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.total = int(self.sizes.sum())
        # per item: its full row -> its kept row, or -1 for a dropped row
        self._pos = [np.where(x.kept, np.cumsum(x.kept) - 1, -1) for x in items]

    def draw(self, rng: np.random.Generator, m: int) -> np.ndarray:
        """M full-row indices, the authors' way: a random stored iteration, then a random row of it."""
        which = rng.integers(0, self.sizes.size, size=m)
        return self.offsets[which] + (rng.random(m) * self.sizes[which]).astype(np.int64)

    def rows(self, index: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Scaled states, actions and weights (float32 tensors) of the full rows ``index``."""
        index = np.asarray(index, dtype=np.int64)
        obs = np.zeros((index.size, self.obs_dim), dtype=np.float32)
        act = np.zeros((index.size, self.act_dim), dtype=np.float32)
        adv = np.zeros(index.size, dtype=np.float32)
        which = np.searchsorted(self.offsets, index, side="right") - 1
        for j, x in enumerate(self.items):
            sel = np.flatnonzero(which == j)
            if sel.size == 0:
                continue
            pos = self._pos[j][index[sel] - self.offsets[j]]
            sel, pos = sel[pos >= 0], pos[pos >= 0]
            o = x.obs[pos].astype(np.float64)
            if self.scale is not None:
                o = o * self.scale
            obs[sel] = o.astype(np.float32)
            act[sel] = x.actions[pos]
            adv[sel] = x.weights[pos]
        return torch.from_numpy(obs), torch.from_numpy(act), torch.from_numpy(adv)

    def range(self, a: int, b: int) -> torch.Tensor:
        """The scaled states of the full rows ``[a, b)``."""
        return self.rows(np.arange(a, b))[0]


class History(deque):
    """The last H iterations (``Config.history_len``), oldest first: a deque of :class:`HistoryItem`."""

    def __init__(self, history_len: int):
        super().__init__(maxlen=int(history_len))

    def add(self, obs: np.ndarray, actions: np.ndarray, weights: np.ndarray, keep_all: bool = False) -> None:
        """Store this iteration's raw states, actions and advantage weights (the oldest drops out)."""
        self.append(HistoryItem.from_iteration(obs, actions, weights, keep_all=keep_all))

    def view(self, scale: np.ndarray | None, obs_dim: int, act_dim: int) -> HistoryView:
        """The stored iterations, states scaled with ``scale`` (today's k, whatever k was when they
        were collected)."""
        return HistoryView(list(self), scale, obs_dim, act_dim)

    def state(self) -> list[dict[str, torch.Tensor]]:
        """Each stored iteration once, lean, as tensors: views, not copies (an item is never modified
        in place; copies would add Humanoid's 200 MB of history to the peak while a checkpoint is written)."""
        return [{"obs": torch.from_numpy(x.obs), "actions": torch.from_numpy(x.actions),
                 "weights": torch.from_numpy(x.weights), "kept": torch.from_numpy(x.kept)} for x in self]

    def load(self, items: list[Any], keep_all: bool = False) -> None:
        """Replace the contents with :meth:`state` output (checkpoint format 2), or with format 1's
        lists of every row of an iteration (obs, actions, weights), converted exactly."""
        self.clear()
        for item in items:
            if isinstance(item, dict):  # format 2: lean
                self.append(HistoryItem(item["obs"].numpy(), item["actions"].numpy(),
                                        item["weights"].numpy(), item["kept"].numpy().astype(bool)))
            else:  # format 1: every row of the iteration
                o, a, w = (x.numpy() for x in item)
                self.append(HistoryItem.from_iteration(o, a, w, keep_all=keep_all))
