"""Which floating-point kernels a machine runs: a fingerprint for provenance and for bit-exact tests.

A training run is bit-for-bit repeatable on one machine (same seed, same thread count), but not
from one CPU to another: MKL, oneDNN and PyTorch's own vectorised kernels pick their code path by
the CPU (AVX-512 or AVX2, Intel or AMD), and each path sums in its own order.  The last bits
differ, and an RL run amplifies them: on the 2-D quadratic two machines' PG runs part within a few
iterations, and an InvertedPendulum episode ends at another step by iteration 4.

``fingerprint()`` runs a small fixed probe of the operations training uses (a network's forward
and backward pass, an Adam step, NumPy's matmul and transcendental functions) on one thread and
hashes the bytes of its results.  Two machines with the same fingerprint ran the probe's kernels
identically, so a bit-exact record made on one can be checked on the other; different
fingerprints mean such a record can only be compared statistically.  ``machine()`` in
:mod:`ppocma.runs` writes it, with the CPU's model and PyTorch's CPU capability, into each run's
``run.json``.
"""

from __future__ import annotations

import functools
import hashlib
import platform
from pathlib import Path

import numpy as np

__all__ = ["cpu_model", "fingerprint"]


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor string elsewhere."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:  # pragma: no cover - not Linux
        pass
    return platform.processor() or "unknown"


@functools.lru_cache(maxsize=1)
def fingerprint() -> str:
    """A 12-hex-digit hash of a fixed float32/float64 probe run on one torch thread (see the module
    docstring).  Cached: the kernels do not change within a process."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]):  # building the layers draws from the global RNG: leave it be
            out = _probe(torch)
    finally:
        torch.set_num_threads(threads)
    h = hashlib.sha256()
    for arr in out:
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:12]


def _probe(torch) -> list[np.ndarray]:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(512, 17, generator=g)
    net = torch.nn.Sequential(torch.nn.Linear(17, 128), torch.nn.Tanh(), torch.nn.Linear(128, 128),
                              torch.nn.ELU(), torch.nn.Linear(128, 6))
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    y = net(x)
    loss = (torch.exp(-0.5 * y ** 2) * torch.log1p(y.abs())).mean() + torch.logsumexp(y, 1).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    out = [y.detach().numpy(), loss.detach().numpy(), *(p.detach().numpy() for p in net.parameters())]
    # NumPy's part stays below OpenBLAS's threading threshold (m * n * k < 262144), so that its thread
    # count, which follows the cores and OMP_NUM_THREADS, does not change the sums
    rng = np.random.default_rng(0)  # a generator of its own: NumPy's global state is left alone too
    a, b = rng.standard_normal((40, 30)), rng.standard_normal((30, 20))
    z = a @ b
    return out + [z, np.exp(z / 30), np.log1p(np.abs(z)), np.tanh(z.astype(np.float32)), np.linalg.cholesky(a.T @ a)]
