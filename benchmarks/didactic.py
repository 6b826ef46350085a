"""CPU seconds of the didactic runs, like for like against a hand-written NumPy floor (issue 29).

For each method, in one process and interleaved, this measures

* the agent's pretraining (building ``didactic_agent(method)`` with the in-process memo and the
  on-disk cache of :func:`ppocma.policy.pretrained` cleared) against a NumPy loop of the same
  Adam steps on the same networks and batch (the authors' skip networks, 1999 steps of 256 states);
* the agent's 20 recorded iterations (``agent.iterate()``, recording on, as the figures use it)
  against a NumPy loop of the same minibatch steps on the same shapes: per iteration K critic steps
  (a skip network 2 -> 1, L1 loss), then K variance and K mean steps (1 -> 2 each, Eq. 3, the mean
  with its mirrored term) or K joint steps (1 -> 4, Eq. 3 or PPO's clipped surrogate), each a
  forward pass, a hand-written backward pass and an Adam update of every parameter, minibatch 64;

and the goal of issue 29: PPO-CMA-m's 20 iterations (6000 minibatch steps) against a NumPy loop of
6000 critic-shaped steps (2 -> 1, width 128, minibatch 64), at most 2.0.  The floors hold no
rollouts, advantages, history, sampling or records: the ratio is what eager torch and the agent's
bookkeeping cost on top of the arithmetic.  Imports and the first optimiser step's one-time
imports are paid before measuring (a tiny warm-up agent).  Times are CPU seconds of this process
(``time.process_time``), which the load of other processes disturbs less than wall time; torch and
NumPy's BLAS on one thread each.

    python benchmarks/didactic.py [--repeats 3] [--iterations 20]
    python benchmarks/didactic.py --busy [--repeats 2]   # the README's example, quiet and beside a busy core

``--busy`` runs the README's Python example in a fresh process (with an empty pretraining cache, as
a first-time user has), once on its own and once beside another CPU-bound process, and prints the
CPU seconds of each and their ratio: with one torch thread (the agent's default) the busy run costs
about what the quiet one does; with torch's default of one thread per core, the idle threads'
spin-waiting made it many times more (issue 29's thread trap).  Against an older commit, run this
file with ``PYTHONPATH`` pointing at a copy of it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # NumPy's side on one thread too
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

CLOCK = time.process_time
METHODS = ("pg", "ppo", "ppo-cma", "ppo-cma-m")
SLOPE = 0.1  # the authors' leaky ReLU


class NumpySkipNet:
    """The authors' skip network (every hidden layer outputs ``concat([x, lrelu(x W^T + b)])``) in
    float32 NumPy, with a hand-written backward pass and Adam."""

    def __init__(self, n_in: int, n_out: int, width: int, depth: int, rng: np.random.Generator, lr: float):
        self.params, d = [], n_in
        for _ in range(depth):
            self.params += [self._rows(rng, width, d), np.zeros(width, np.float32)]
            d += width
        self.params += [self._rows(rng, n_out, d), np.zeros(n_out, np.float32)]
        self.m = [np.zeros_like(p) for p in self.params]
        self.v = [np.zeros_like(p) for p in self.params]
        self.t, self.lr = 0, lr

    @staticmethod
    def _rows(rng, n, d):
        w = rng.standard_normal((n, d)).astype(np.float32)
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    def forward(self, x: np.ndarray) -> np.ndarray:
        self.cache = []
        for k in range(0, len(self.params) - 2, 2):
            w, b = self.params[k], self.params[k + 1]
            z = x @ w.T + b
            self.cache.append((x, z))
            x = np.concatenate([x, np.where(z > 0, z, SLOPE * z)], axis=1)
        self.last = x
        return x @ self.params[-2].T + self.params[-1]

    def backward(self, dout: np.ndarray) -> None:
        grads = [None] * len(self.params)
        grads[-2], grads[-1] = dout.T @ self.last, dout.sum(0)
        dx = dout @ self.params[-2]
        for k in range(len(self.cache) - 1, -1, -1):
            x, z = self.cache[k]
            d_in = x.shape[1]
            dz = dx[:, d_in:] * np.where(z > 0, 1.0, SLOPE).astype(np.float32)
            grads[2 * k], grads[2 * k + 1] = dz.T @ x, dz.sum(0)
            dx = dx[:, :d_in] + dz @ self.params[2 * k]
        self.adam(grads)

    def adam(self, grads, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8) -> None:
        self.t += 1
        c1, c2 = 1 - b1 ** self.t, 1 - b2 ** self.t
        for p, g, m, v in zip(self.params, grads, self.m, self.v):
            m *= b1
            m += (1 - b1) * g
            v *= b2
            v += (1 - b2) * g * g
            p -= (self.lr / c1) * m / (np.sqrt(v / c2) + eps)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


class NumpyPolicyHead:
    """Soft-clipped mean and log-variance (the appendix) on top of a network's outputs."""

    a_min, a_range, v_min, v_range = -2.0, 4.0, 2 * np.log(0.01), 2 * np.log(4.0) - 2 * np.log(0.01)

    def __call__(self, xm, xv):
        sm, sv = _sigmoid(xm), _sigmoid(xv)
        self.sm, self.sv = sm, sv
        return self.a_min + self.a_range * sm, self.v_min + self.v_range * sv

    def back(self, dmu, dlv):
        return dmu * self.a_range * self.sm * (1 - self.sm), dlv * self.v_range * self.sv * (1 - self.sv)


def eq3_grads(a, mu, lv, adv, logp_old=None, eps=0.2):
    """d/dmu and d/dlogvar of Eq. 3's loss -mean(A log pi), or of PPO's clipped surrogate."""
    m = a.shape[0]
    inv = np.exp(-lv)
    w = adv
    if logp_old is not None:
        logp = -0.5 * np.sum((a - mu) ** 2 * inv + lv, axis=1)
        r = np.exp(logp - logp_old)
        w = adv * r * (r * adv <= np.clip(r, 1 - eps, 1 + eps) * adv)
    w = (w / m)[:, None].astype(np.float32)
    return w * (mu - a) * inv, w * 0.5 * (1 - (a - mu) ** 2 * inv)


def floor_iterations(method: str, iterations: int, k: int = 100, m: int = 64, width: int = 128, lr: float = 5e-4,
                     seed: int = 0) -> float:
    """CPU seconds of the NumPy floor of ``iterations`` didactic iterations of ``method``."""
    rng = np.random.default_rng(seed)
    separate = method.startswith("ppo-cma")
    critic = NumpySkipNet(2, 1, width, 2, rng, lr)
    nets = ([NumpySkipNet(1, 2, width, 2, rng, lr), NumpySkipNet(1, 2, width, 2, rng, lr)] if separate
            else [NumpySkipNet(1, 4, width, 2, rng, lr)])
    head = NumpyPolicyHead()
    xc = rng.standard_normal((m, 2)).astype(np.float32)
    xs = np.zeros((m, 1), np.float32)
    a = rng.standard_normal((m, 2)).astype(np.float32)
    adv = rng.random(m).astype(np.float32)
    target = rng.standard_normal(m).astype(np.float32)
    logp_old = (-rng.random(m)).astype(np.float32) if method == "ppo" else None
    t0 = CLOCK()
    for _ in range(iterations):
        for _ in range(k):  # line 6: the critic, L1 loss
            out = critic.forward(xc)
            critic.backward((np.sign(out[:, 0] - target) / m)[:, None].astype(np.float32))
        if separate:
            mean_net, var_net = nets
            mu_fixed = head(mean_net.forward(xs), np.zeros((m, 2), np.float32))[0]
            for _ in range(k):  # line 9: the variance, the mean held fixed
                _, lv = head(np.zeros((m, 2), np.float32), var_net.forward(xs))
                var_net.backward(head.back(np.zeros_like(lv), eq3_grads(a, mu_fixed, lv, adv)[1])[1])
            lv_fixed = lv
            for _ in range(k):  # line 10: the mean, the variance held fixed, with the mirrored term
                mu, _ = head(mean_net.forward(xs), np.zeros((m, 2), np.float32))
                dmu = eq3_grads(a, mu, lv_fixed, adv)[0]
                if method == "ppo-cma-m":
                    dmu = dmu + eq3_grads(2 * mu_fixed - a, mu, lv_fixed, adv)[0]
                mean_net.backward(head.back(dmu, np.zeros_like(dmu))[0])
        else:
            (net,) = nets
            for _ in range(k):  # one joint network: Eq. 3 (PG) or PPO's clipped surrogate
                out = net.forward(xs)
                mu, lv = head(out[:, :2], out[:, 2:])
                dxm, dxv = head.back(*eq3_grads(a, mu, lv, adv, logp_old))
                net.backward(np.concatenate([dxm, dxv], axis=1))
    return CLOCK() - t0


def floor_critic_steps(steps: int, m: int = 64, width: int = 128, lr: float = 5e-4, seed: int = 0) -> float:
    """CPU seconds of ``steps`` critic-shaped NumPy steps (2 -> 1, L1 loss): the goal's yardstick."""
    rng = np.random.default_rng(seed)
    critic = NumpySkipNet(2, 1, width, 2, rng, lr)
    xc = rng.standard_normal((m, 2)).astype(np.float32)
    target = rng.standard_normal(m).astype(np.float32)
    t0 = CLOCK()
    for _ in range(steps):
        out = critic.forward(xc)
        critic.backward((np.sign(out[:, 0] - target) / m)[:, None].astype(np.float32))
    return CLOCK() - t0


def floor_pretraining(method: str, steps: int = 1999, batch: int = 256, width: int = 128, lr: float = 5e-4,
                      seed: int = 0) -> float:
    """CPU seconds of the NumPy floor of the authors' pretraining: ``steps`` Adam steps of the
    mean-squared error of the mean and the std on ``batch`` random N(0, 1) states."""
    rng = np.random.default_rng(seed)
    separate = method.startswith("ppo-cma")
    nets = ([NumpySkipNet(1, 2, width, 2, rng, lr), NumpySkipNet(1, 2, width, 2, rng, lr)] if separate
            else [NumpySkipNet(1, 4, width, 2, rng, lr)])
    head = NumpyPolicyHead()
    t_mu, t_std = np.float32(-1.0), np.float32(0.25)
    t0 = CLOCK()
    for _ in range(steps):
        s = rng.standard_normal((batch, 1)).astype(np.float32)
        outs = [n.forward(s) for n in nets]
        xm, xv = (outs[0], outs[1]) if separate else (outs[0][:, :2], outs[0][:, 2:])
        mu, lv = head(xm, xv)
        std = np.exp(0.5 * lv)
        dmu = 2 * (mu - t_mu) / mu.size
        dlv = 2 * (std - t_std) / std.size * 0.5 * std
        dxm, dxv = head.back(dmu, dlv)
        if separate:
            nets[0].backward(dxm.astype(np.float32))
            nets[1].backward(dxv.astype(np.float32))
        else:
            nets[0].backward(np.concatenate([dxm, dxv], axis=1).astype(np.float32))
    return CLOCK() - t0


def clear_pretraining_caches(folder: str) -> None:
    """Empty the in-process memo and the on-disk cache (a fresh folder) of pretrained networks."""
    from ppocma import policy

    getattr(policy, "_PRETRAINED", {}).clear()
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    os.environ["PPOCMA_CACHE"] = folder


def measure(args) -> None:
    from ppocma.didactic import didactic_agent

    torch.set_num_threads(1)
    cache = tempfile.mkdtemp(prefix="ppocma-bench-cache-")
    try:
        clear_pretraining_caches(cache)
        warm = didactic_agent("ppo-cma-m", record=True, pretrain_steps=3)  # imports, allocators, first steps
        warm.iterate()
        rows = {m: {"pre": [], "pre_floor": [], "it": [], "it_floor": []} for m in METHODS}
        goal_floor = []
        for r in range(args.repeats):
            for method in METHODS:
                clear_pretraining_caches(cache)
                t0 = CLOCK()
                agent = didactic_agent(method, seed=r, record=True)
                rows[method]["pre"].append(CLOCK() - t0)
                rows[method]["pre_floor"].append(floor_pretraining(method, seed=r))
                t0 = CLOCK()
                for _ in range(args.iterations):
                    agent.iterate()
                rows[method]["it"].append(CLOCK() - t0)
                rows[method]["it_floor"].append(floor_iterations(method, args.iterations, seed=r))
            goal_floor.append(floor_critic_steps(3 * 100 * args.iterations, seed=r))
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    med = {m: {k: statistics.median(v) for k, v in d.items()} for m, d in rows.items()}
    print(f"{'method':>10} | {'pretrain s':>10} {'floor s':>8} {'ratio':>6} | {'iterations s':>12} {'floor s':>8} "
          f"{'ratio':>6}")
    for m in METHODS:
        d = med[m]
        print(f"{m:>10} | {d['pre']:10.3f} {d['pre_floor']:8.3f} {d['pre'] / d['pre_floor']:6.2f} | "
              f"{d['it']:12.3f} {d['it_floor']:8.3f} {d['it'] / d['it_floor']:6.2f}")
    g = statistics.median(goal_floor)
    print(f"goal: ppo-cma-m's {args.iterations} iterations {med['ppo-cma-m']['it']:.3f} s / NumPy "
          f"{300 * args.iterations} critic-shaped steps {g:.3f} s = {med['ppo-cma-m']['it'] / g:.2f} (goal <= 2.0)")
    print(f"(median of {args.repeats}, CPU seconds, torch threads {torch.get_num_threads()}, caches cleared "
          "before each agent)")


README_EXAMPLE = """
import ppocma
trace = ppocma.run_didactic("ppo-cma-m", seed=0, iterations=20)
agent = ppocma.Agent("InvertedPendulum-v5", ppocma.preset("ppo-cma-m", iteration_budget=1000, minibatch_size=256))
for _ in range(10):
    agent.iterate()
"""


def _child_cpu(env) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", README_EXAMPLE], env=env, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def busy(args) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                                            "OPENBLAS_NUM_THREADS")}
    quiet, loaded = [], []
    for _ in range(args.repeats):
        for load in (False, True):
            cache = tempfile.mkdtemp(prefix="ppocma-bench-cache-")
            env["PPOCMA_CACHE"] = cache  # empty: a first-time user's
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if load else None
            try:
                (loaded if load else quiet).append(_child_cpu(env))
            finally:
                if spinner is not None:
                    spinner.kill()
                    spinner.wait()
                shutil.rmtree(cache, ignore_errors=True)
    q, b = statistics.median(quiet), statistics.median(loaded)
    print(f"README example: {q:.1f} CPU s on its own, {b:.1f} CPU s beside a CPU-bound process: ratio {b / q:.2f}")
    print(f"(median of {args.repeats}; {os.cpu_count()} cores; a fresh process with an empty pretraining cache "
          "each time; the busy process's own CPU is not counted)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--busy", action="store_true", help="the README example, quiet and beside a busy core")
    args = parser.parse_args()
    busy(args) if args.busy else measure(args)


if __name__ == "__main__":
    main()
