"""The Gaussian policy: mean and log-variance networks with soft clipping (paper appendix).

The policy is N(mu(s), diag(c(s))) with ``c = exp(v)``.  Both outputs are soft-clipped by a
sigmoid (appendix):

    mu = a_min + (a_max - a_min) * sigmoid(x_mu)
    v  = v_min + (v_max - v_min) * sigmoid(x_v),   v_max = 2 log(a_max - a_min),  v_min = 2 log(std_min)

With ``separate=True`` (PPO-CMA's rank-mu, Sec. 5) mean and log-variance come from two networks
that are trained in separate passes; otherwise one network outputs both (PG, PPO, and the
"no rank-mu" ablation).

Two kinds of network (``Config.network``):

* ``"authors"`` (the default): the network the paper's results came from, read from the authors'
  ``MLP.py``.  The paper's appendix says "fully connected", but their ``mlp()`` never passes its
  ``useSkips`` argument on, so every hidden layer has a *dense skip*: it outputs
  ``concat([x, act(x W^T + b)])`` and the next layer sees the input and every earlier layer.
  Weight rows are drawn from N(0, 1) and normalised to unit norm, and a data-dependent pass sets
  each bias to ``-mean(x) W^T`` over an init batch, so that the batch's mean input maps to zero
  pre-activation (:class:`SkipMLP`).  The policy is then pretrained for all of its steps.
* ``"plain"``: a fully connected MLP with PyTorch's default initialisation, the output layer's
  weights scaled by 0.01 and its bias set to the initial distribution (:meth:`GaussianPolicy.
  init_output_bias`), pretrained only until its loss is below a tolerance (often 0 steps).  This is
  what the project used before; every run logged without a ``network`` field used it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

_ACTIVATIONS = {
    "lrelu": lambda: nn.LeakyReLU(0.1),
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
}


NETWORKS = ("authors", "plain")


def mlp(n_in: int, n_out: int, width: int, depth: int, activation: str) -> nn.Sequential:
    """Fully connected network with ``depth`` hidden layers of ``width`` units and a linear output."""
    layers: list[nn.Module] = []
    d = n_in
    for _ in range(depth):
        layers += [nn.Linear(d, width), _ACTIVATIONS[activation]()]
        d = width
    layers.append(nn.Linear(d, n_out))
    return nn.Sequential(*layers)


class SkipMLP(nn.Module):
    """The authors' network (their ``MLP.py``): dense skips, unit-norm rows, data-dependent biases.

    Hidden layer l maps its input x (the network input and every earlier layer's output) to
    ``concat([x, act(x W_l^T + b_l)])``, so its width grows by ``width`` per layer; the output
    layer is linear, without a skip.  Each weight row starts as N(0, 1) normalised to unit norm
    (so unit-variance inputs give unit-variance pre-activations), biases start at zero, and
    :meth:`data_init` sets them from a batch.  Draws from torch's global RNG, like ``nn.Linear``.
    """

    def __init__(self, n_in: int, n_out: int, width: int, depth: int, activation: str):
        super().__init__()
        self.hidden = nn.ModuleList()
        d = n_in
        for _ in range(depth):
            self.hidden.append(nn.Linear(d, width))
            d += width
        self.out = nn.Linear(d, n_out)
        self.act = _ACTIVATIONS[activation]()
        with torch.no_grad():
            for lin in (*self.hidden, self.out):
                w = torch.randn(lin.weight.shape)
                lin.weight.copy_(w / torch.linalg.vector_norm(w, dim=1, keepdim=True))
                lin.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the layers' own forward functions, called directly: the same kernels without the
        # per-call module machinery, which is a good part of a step's cost on these small networks
        act = self.act.forward
        for lin in self.hidden:
            x = torch.cat([x, act(F.linear(x, lin.weight, lin.bias))], dim=1)
        return F.linear(x, self.out.weight, self.out.bias)

    @torch.no_grad()
    def data_init(self, x: torch.Tensor) -> None:
        """Set every bias to ``-mean(x) W^T`` over the batch ``x``, layer by layer (authors' code), so
        the batch's mean maps to zero pre-activation in every layer and to zero output."""
        for lin in self.hidden:
            lin.bias.copy_(-(x.mean(dim=0) @ lin.weight.T))
            x = torch.cat([x, self.act(lin(x))], dim=1)
        self.out.bias.copy_(-(x.mean(dim=0) @ self.out.weight.T))


def make_network(kind: str, n_in: int, n_out: int, width: int, depth: int, activation: str) -> nn.Module:
    """A network of ``Config.network`` kind: the authors' :class:`SkipMLP` or the plain :func:`mlp`."""
    if kind == "authors":
        return SkipMLP(n_in, n_out, width, depth, activation)
    if kind == "plain":
        return mlp(n_in, n_out, width, depth, activation)
    raise ValueError(f"unknown network kind {kind!r}; allowed: {', '.join(NETWORKS)}")


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p) - np.log1p(-p)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian policy with soft-clipped mean and log-variance.

    Parameters
    ----------
    obs_dim, act_dim:
        Sizes of the (scaled) observation and of the action.
    low, high:
        Action limits a_min, a_max (finite).
    separate:
        Two networks (mean, log-variance) if True, one joint network otherwise.
    width, depth, activation:
        Architecture of every network (appendix: 128, 2, leaky ReLU).
    std_min:
        Lower std limit (appendix: 0.01).
    network:
        ``"authors"`` (dense skips, unit-norm init) or ``"plain"`` (fully connected); see the module
        docstring.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        separate: bool,
        width: int = 128,
        depth: int = 2,
        activation: str = "lrelu",
        std_min: float = 0.01,
        network: str = "authors",
    ):
        super().__init__()
        self.obs_dim, self.act_dim, self.separate, self.network = obs_dim, act_dim, separate, network
        self.register_buffer("a_min", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("a_range", torch.as_tensor(high - low, dtype=torch.float32))
        v_min = 2.0 * math.log(std_min)
        v_max = 2.0 * np.log(high - low)
        self.register_buffer("v_min", torch.full((act_dim,), v_min, dtype=torch.float32))
        self.register_buffer("v_range", torch.as_tensor(v_max - v_min, dtype=torch.float32))
        if separate:
            self.mean_net = make_network(network, obs_dim, act_dim, width, depth, activation)
            self.logvar_net = make_network(network, obs_dim, act_dim, width, depth, activation)
        else:
            self.joint_net = make_network(network, obs_dim, 2 * act_dim, width, depth, activation)

    def networks(self) -> list[nn.Module]:
        return [self.mean_net, self.logvar_net] if self.separate else [self.joint_net]

    def data_init(self, states: torch.Tensor) -> None:
        """The authors' data-dependent bias initialisation on a batch of states (no-op for plain)."""
        for net in self.networks():
            if isinstance(net, SkipMLP):
                net.data_init(states)

    # -- parameter groups: what each training phase updates --------------------------------------
    def mean_parameters(self) -> list[nn.Parameter]:
        return list(self.mean_net.parameters()) if self.separate else list(self.joint_net.parameters())

    def var_parameters(self) -> list[nn.Parameter]:
        return list(self.logvar_net.parameters()) if self.separate else list(self.joint_net.parameters())

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean mu(s) and log-variance v(s), both soft-clipped; shapes (B, act_dim)."""
        if self.separate:
            x_mu, x_v = self.mean_net.forward(obs), self.logvar_net.forward(obs)
        else:
            out = self.joint_net.forward(obs)
            x_mu, x_v = out[:, : self.act_dim], out[:, self.act_dim :]
        mu = self.a_min + self.a_range * torch.sigmoid(x_mu)
        logvar = self.v_min + self.v_range * torch.sigmoid(x_v)
        return mu, logvar

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Only the mean (skips the variance network when they are separate)."""
        if self.separate:
            return self.a_min + self.a_range * torch.sigmoid(self.mean_net.forward(obs))
        return self.forward(obs)[0]

    def logvar(self, obs: torch.Tensor) -> torch.Tensor:
        """Only the log-variance (skips the mean network when they are separate)."""
        if self.separate:
            return self.v_min + self.v_range * torch.sigmoid(self.logvar_net.forward(obs))
        return self.forward(obs)[1]

    def init_output_bias(self, mean: np.ndarray, std: np.ndarray, gain: float = 0.01) -> None:
        """Start close to N(mean, std^2) for every state: small output weights, bias = logit(target).

        Used by the ``"plain"`` network only.  :func:`pretrain` then fits the network in the supervised manner of the appendix until its
        loss is below tolerance; from this start that often takes no step at all (the didactic
        runs: 0 of 2000), which keeps a slider re-run cheap.
        """
        t_mu = _logit((mean - self.a_min.numpy()) / self.a_range.numpy())
        t_v = _logit((2.0 * np.log(std) - self.v_min.numpy()) / self.v_range.numpy())
        with torch.no_grad():
            if self.separate:
                for net, target in ((self.mean_net, t_mu), (self.logvar_net, t_v)):
                    net[-1].weight.mul_(gain)
                    net[-1].bias.copy_(torch.as_tensor(target, dtype=torch.float32))
            else:
                self.joint_net[-1].weight.mul_(gain)
                self.joint_net[-1].bias.copy_(torch.as_tensor(np.concatenate([t_mu, t_v]), dtype=torch.float32))


FORWARD_CHUNK = 4096
"""Rows per piece of :func:`forward_in_chunks` (a power of two: the pieces start where the CPU kernels' row
blocks start).  4096 rows of the authors' Humanoid network hold about 10 MB of activations."""


def chunk_bounds(rows: int, chunk: int | None = None) -> list[tuple[int, int]]:
    """Row ranges ``[a, b)`` of :func:`forward_in_chunks`: starts at multiples of ``chunk`` (default
    :data:`FORWARD_CHUNK`), and the remainder joined to the piece before it, so that no piece but a
    lone one is shorter than ``chunk``."""
    chunk = FORWARD_CHUNK if chunk is None else int(chunk)
    starts = list(range(0, rows, chunk)) or [0]
    if len(starts) > 1 and rows - starts[-1] < chunk:
        starts.pop()
    return list(zip(starts, starts[1:] + [rows]))


@torch.no_grad()
def forward_in_chunks(fn, rows: int, make_input, chunk: int | None = None):
    """``fn`` over ``rows`` input rows, one piece of :func:`chunk_bounds` at a time, without grad.

    ``make_input(a, b)`` gives the input rows ``[a, b)``; ``fn`` returns a tensor or a tuple of
    tensors with one row per input row.  The result equals ``fn`` of the whole batch bit for bit on
    this machine's float32 CPU kernels (MKL), which give a row the same bits in a piece as in the
    whole batch as long as the pieces start at multiples of the row block and none is very short
    (under 16 rows some products take another path): ``tests/test_workers.py`` (pieces of 64
    rows) and ``benchmarks/memory.py --check`` (Humanoid's shapes) check it.  What it saves is
    the activations of the whole batch: for the authors' network on 288,000 Humanoid rows (N 32000,
    H 9), 1.3 GiB of concatenated layers at once.
    """
    out = None
    for a, b in chunk_bounds(rows, chunk):
        part = fn(make_input(a, b))
        single = isinstance(part, torch.Tensor)
        parts = (part,) if single else tuple(part)
        if out is None:
            if b == rows:  # one piece: the whole batch itself
                return part
            out = tuple(torch.empty((rows, *t.shape[1:]), dtype=t.dtype) for t in parts)
        for dst, src in zip(out, parts):
            dst[a:b] = src
    return out[0] if single else out


def gaussian_log_prob(actions: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """log pi(a | s) of a diagonal Gaussian, without the constant -D/2 log(2 pi); shape (B,)."""
    return -0.5 * torch.sum((actions - mu) ** 2 * torch.exp(-logvar) + logvar, dim=-1)


def pretrain(
    policy: GaussianPolicy,
    mean: np.ndarray,
    std: np.ndarray,
    steps: int,
    batch: int,
    lr: float,
    rng: np.random.Generator,
    tol: float | None = 1e-6,
) -> int:
    """Supervised pretraining towards N(mean, std^2) on random N(0, 1) states (appendix).

    Loss: mean squared error of the mean and of the std (the authors' code).  With ``tol=None``
    (the authors' networks) it runs as the authors' ``Policy.init`` does: the first batch only
    sets the data-dependent biases (:meth:`GaussianPolicy.data_init`), and every one of the other
    ``steps - 1`` batches takes an Adam step.  With a ``tol`` (the plain network) it stops early
    once the loss is below ``tol`` times the squared action range.  Returns the Adam steps taken.
    """
    params = list(policy.parameters())
    opt = torch.optim.Adam(params, lr=lr, fused=True)
    t_mu = torch.as_tensor(mean, dtype=torch.float32)
    t_std = torch.as_tensor(std, dtype=torch.float32)
    scale = float(torch.mean(policy.a_range**2))
    taken = 0
    for step in range(steps):
        states = torch.as_tensor(rng.standard_normal((batch, policy.obs_dim)), dtype=torch.float32)
        if tol is None and step == 0:
            policy.data_init(states)
            continue
        mu, logvar = policy(states)
        loss = torch.mean((mu - t_mu) ** 2) + torch.mean((torch.exp(0.5 * logvar) - t_std) ** 2)
        if tol is not None and loss.detach().item() < tol * scale:
            return taken
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        taken += 1
    return taken


def pretrain_initial(policy: GaussianPolicy, config, seed: int, mean: np.ndarray, std: np.ndarray,
                     rng: np.random.Generator) -> int:
    """Pretrain a freshly built policy to N(mean, std^2) as ``config`` (a :class:`~ppocma.config.Config`)
    asks (appendix); returns the Adam steps taken.

    The authors' networks take all of their 2000 batches, from a stream of their own, so that the
    result depends only on the seed and is computed once per machine (:func:`pretrained`); the plain
    networks start at the target distribution (:meth:`GaussianPolicy.init_output_bias`) and take
    steps from ``rng`` only while their loss is above tolerance.
    """
    c = config
    if c.network == "authors":
        key = (seed, policy.obs_dim, policy.act_dim, tuple(policy.a_min.tolist()), tuple(policy.a_range.tolist()),
               c.separate_networks, c.hidden_width, c.hidden_layers, c.activation, c.std_min, c.network)
        return pretrained(policy, key, mean, std, c.pretrain_steps, c.pretrain_batch, c.learning_rate,
                          rng_seed=(seed + 1) * 1_000_003 + 3)
    policy.init_output_bias(mean, std)
    return pretrain(policy, mean, std, c.pretrain_steps, c.pretrain_batch, c.learning_rate, rng)


_PRETRAINED: dict[tuple, tuple[dict, int]] = {}
_PRETRAINED_MAX = 32

CACHE_ENV = "PPOCMA_CACHE"
"""The environment variable that names the folder of the on-disk cache of pretrained networks;
``off`` (or ``0``, ``no``, ``false``, ``none``) turns the cache off."""
_CACHE_OFF = ("off", "0", "no", "false", "none")
_CACHE_FORMAT = 1


def cache_dir() -> Path | None:
    """The folder of pretrained networks cached on disk, or None when the cache is off.

    ``$PPOCMA_CACHE`` if set, else ``$XDG_CACHE_HOME/ppocma``, else ``~/.cache/ppocma``, each with
    a ``pretrained`` subfolder.  The book build, the tests (which point ``PPOCMA_CACHE`` at a
    folder of their own) and the command line share it, so pretraining is paid once per machine.
    """
    value = os.environ.get(CACHE_ENV, "").strip()
    if value.lower() in _CACHE_OFF:
        return None
    base = Path(value) if value else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ppocma"
    return base.expanduser() / "pretrained"


def _tensor_digest(state: dict[str, torch.Tensor], prefix: str = "") -> str:
    h = hashlib.sha256(prefix.encode())
    for name in sorted(state):
        t = state[name].detach().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def _cache_key(policy: GaussianPolicy, key: tuple, mean, std, steps: int, batch: int, lr: float,
               rng_seed: int) -> str:
    """Everything that determines a pretrained network, as a JSON string: the architecture and seed
    (``key``, and a digest of the freshly initialised weights themselves), the initial mean and std,
    the pretraining's steps, batch, learning rate and RNG seed, the machine's floating-point kernels
    (:func:`ppocma.utils.numerics.fingerprint`), the versions of torch and NumPy, and a digest of this
    module's source (the code that computes them: pretraining calls nothing else of ppocma's, so a
    digest of this file stands for its version too).  The observation statistics do not enter:
    the pretraining states are N(0, 1) draws in the scaled space, and only the observation dimension
    (in ``key``) shapes them."""
    from .utils.numerics import fingerprint

    parts = {"format": _CACHE_FORMAT, "key": list(key), "mean": np.asarray(mean, dtype=np.float64).tolist(),
             "std": np.asarray(std, dtype=np.float64).tolist(), "steps": int(steps), "batch": int(batch),
             "lr": float(lr), "rng_seed": int(rng_seed), "initial": _tensor_digest(policy.state_dict()),
             "numerics": fingerprint(), "torch": str(torch.__version__),
             "numpy": np.__version__, "code": hashlib.sha256(Path(__file__).read_bytes()).hexdigest()}
    return json.dumps(parts, sort_keys=True, default=float)


def _read_cached(path: Path, key: str, policy: GaussianPolicy) -> int | None:
    """Load a verified cache entry into ``policy`` and return its steps taken; None (``policy``
    untouched) when the entry is missing, unreadable, damaged or of another key."""
    try:
        entry = torch.load(path, weights_only=True)
        state, taken = entry["state"], int(entry["taken"])
        own = policy.state_dict()
        if (entry["key"] != key or set(state) != set(own) or entry["sha256"] != _tensor_digest(state, key + str(taken))
                or any(state[k].dtype != v.dtype or state[k].shape != v.shape for k, v in own.items())):
            return None
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001  (a damaged file can fail in many ways; it is recomputed, never trusted)
        return None
    policy.load_state_dict(state)
    return taken


def _write_cached(path: Path, key: str, policy: GaussianPolicy, taken: int) -> None:
    """Write a cache entry atomically; a cache that cannot be written is skipped, not an error."""
    from .utils.fileio import atomic_path

    state = {k: v.detach().clone() for k, v in policy.state_dict().items()}
    entry = {"key": key, "state": state, "taken": int(taken), "sha256": _tensor_digest(state, key + str(taken))}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            torch.save(entry, tmp)
    except OSError:
        pass


def pretrained(policy: GaussianPolicy, key: tuple, mean: np.ndarray, std: np.ndarray, steps: int, batch: int,
               lr: float, rng_seed: int) -> int:
    """:func:`pretrain` to completion (``tol=None``) with its own RNG, computed once per machine.

    Pretraining is a pure function of the freshly initialised weights (fixed by ``key``, which
    must name the seed and everything that shapes the network) and of its inputs, so a second agent
    with the same key loads the first one's result instead of taking the same 2000 steps again:
    from memory in the same process, and from the on-disk cache (:func:`cache_dir`) in another.
    An entry there is keyed by everything that determines it (:func:`_cache_key`), written
    atomically, and checked on reading (its key, its tensors' names, shapes and dtypes, and a
    SHA-256 of its bytes); a missing, damaged or mismatched entry is recomputed and replaced.  A
    loaded entry is the fresh computation's weights bit for bit (tests/test_pretrain_cache.py).
    """
    full_key = (key, tuple(np.asarray(mean, dtype=np.float64)), tuple(np.asarray(std, dtype=np.float64)),
                steps, batch, float(lr), rng_seed)
    hit = _PRETRAINED.get(full_key)
    if hit is not None:
        policy.load_state_dict(hit[0])
        return hit[1]
    folder = cache_dir()
    taken = None
    if folder is not None:
        disk_key = _cache_key(policy, key, mean, std, steps, batch, lr, rng_seed)
        path = folder / f"{hashlib.sha256(disk_key.encode()).hexdigest()[:32]}.pt"
        taken = _read_cached(path, disk_key, policy)
    if taken is None:
        taken = pretrain(policy, mean, std, steps, batch, lr, np.random.default_rng(rng_seed), tol=None)
        if folder is not None:
            _write_cached(path, disk_key, policy, taken)
    if len(_PRETRAINED) >= _PRETRAINED_MAX:
        _PRETRAINED.pop(next(iter(_PRETRAINED)))
    _PRETRAINED[full_key] = ({k: v.clone() for k, v in policy.state_dict().items()}, taken)
    return taken
