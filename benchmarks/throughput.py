"""Benchmark: training env-steps/s against raw env-steps/s of the same collection engine (Humanoid-v5).

Goal (issue 6): training throughput / raw throughput >= 0.7.  For scale, CleanRL's PPO ran at about
600 steps/s on Humanoid-v5 on this machine.

In one run this measures

1. **raw** simulator steps/s with uniformly random actions (``action_space.sample()``), action
   repeat 2, episodes run to completion, for three collection engines:

   * ``single`` -- :class:`ppocma.rollouts.Collector` on one env in this process (what training uses);
   * ``sync-2`` -- gymnasium's ``SyncVectorEnv`` of 2 envs, one batched action per step;
   * ``async-2`` -- gymnasium's ``AsyncVectorEnv`` of 2 envs (one worker process each);

   and, for the vector engines, the same loop with the policy's forward pass batched over the 2
   envs (:class:`ppocma.rollouts.NumpyPolicy`), to see whether batching helps;
2. **training** steps/s of ``Agent.iterate()`` at the paper's Humanoid settings (PPO-CMA-m,
   N = 32000, minibatch 512, H = 9, K = 100, action repeat 2), split into collection and update time,
   plus the cost of writing the checkpoint after each iteration (what ``ppocma train`` adds);
3. **SB3** (``--method sb3-ppo``, issue 13): training steps/s of Stable-Baselines3's PPO's own
   ``learn()`` with rl-zoo3's settings for the env (Humanoid: one env, 512 steps a rollout, 5 epochs
   of minibatch 256, VecNormalize; :mod:`ppocma.baselines.sb3`), the speed a user would otherwise get,
   and through ``ppocma train``'s run directory (a row per window, checkpoints at most every 5 s);
4. **W workers against one** (issue 14): two agents at the same settings, one collecting in this
   process (W = 1) and one with ``workers=W`` (default 2), their iterations interleaved so that both
   see the same load; training steps/s of each, without the first iteration (which samples the
   initial Gaussian and, for W > 1, starts the workers), and the ratio (goal >= 1.6 with 2 free
   cores; the load average is printed, since the machine is shared);
5. the ratios.  Raw steps/s are measured before and after training and averaged, since the 2 cores
   are shared.  Random actions make the humanoid fall at once, so its episodes are short and its
   contacts differ from a learning policy's; the simulator time inside training (``env.step`` timed
   in place) is printed as well, as a second baseline that has the policy's own states.

    python benchmarks/throughput.py                    # about 2 minutes
    python benchmarks/throughput.py --iterations 1 --N 8000 --raw-steps 8000   # a quick look
    python benchmarks/throughput.py --no-vector --torch-policy   # the baseline without NumpyPolicy
    python benchmarks/throughput.py --no-vector --iterations 2 --sb3-steps 20480   # ours beside SB3
    python benchmarks/throughput.py --workers-only --iterations 3 --env Hopper-v5 --N 8000   # W = 2 vs 1 only

The policy is only used from the second iteration on (the first samples the initial Gaussian
directly), so use --iterations 2 or more to see its cost.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, uninstalled
from ppocma import Agent  # noqa: E402
from ppocma.rollouts import Collector, NumpyPolicy  # noqa: E402
from ppocma.runs import save_checkpoint, training_config  # noqa: E402

ACTION_REPEAT = 2


def raw_single(env_id: str, steps: int, seed: int) -> tuple[float, float]:
    """Simulator steps/s (wall clock, and per CPU second of this process) of the training collector
    with uniformly random actions."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    collector = Collector(env, ACTION_REPEAT, seed=seed)
    start, cpu = time.perf_counter(), time.process_time()
    batch = collector.collect(lambda obs: env.action_space.sample()[None], steps)
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu
    env.close()
    return batch.sim_steps / seconds, batch.sim_steps / cpu_seconds


def raw_vector(env_id: str, mode: str, steps: int, seed: int, policy: NumpyPolicy | None = None) -> float:
    """Simulator steps/s of a 2-env gymnasium vector env; actions random, or from ``policy`` batched."""
    fns = [lambda: gym.make(env_id)] * 2
    cls = gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv
    venv = cls(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    venv.action_space.seed(seed)
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = venv.single_action_space.low, venv.single_action_space.high
    done_steps = 0
    start = time.perf_counter()
    while done_steps < steps:
        if policy is None:
            action = venv.action_space.sample()
        else:
            mu, std = policy.mean_std(obs)
            action = np.clip(mu + std * rng.standard_normal(mu.shape), low, high)
        for _ in range(ACTION_REPEAT):
            obs, _, _, _, _ = venv.step(action)  # an env that ended is reset inside this step (SAME_STEP)
            done_steps += venv.num_envs
    seconds = time.perf_counter() - start
    venv.close()
    return done_steps / seconds


class StepTimer(gym.Wrapper):
    """Times ``env.step`` in place (the simulator's share of a training iteration)."""

    def __init__(self, env):
        super().__init__(env)
        self.seconds, self.calls = 0.0, 0

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return out


def training(env_id: str, n: int, iterations: int, seed: int, raw_steps: int, torch_policy: bool = False) -> dict:
    """Steps/s of Agent.iterate() at the paper's Humanoid settings, split into its parts, with a raw
    measurement of the same engine before each iteration and after the last (interleaved, since
    the cores are shared)."""
    config = training_config("ppo-cma-m", iteration_budget=n, minibatch_size=512, history_len=9)
    env = StepTimer(gym.make(env_id))
    agent = Agent(env, config, seed=seed)
    t = dict(steps=0, wall=0.0, cpu=0.0, update_wall=0.0, update_cpu=0.0, ckpt=0.0, raw=[])
    orig_update = agent._update

    def timed_update(batch):
        start, cpu = time.perf_counter(), time.process_time()
        out = orig_update(batch)
        t["update_wall"] += time.perf_counter() - start
        t["update_cpu"] += time.process_time() - cpu
        return out

    agent._update = timed_update
    if torch_policy:  # the baseline: sample through the PyTorch networks, as before NumpyPolicy
        numpy_sample = agent._sample

        def torch_sample(obs):
            if agent.iteration == 0:
                return numpy_sample(obs)
            mu, std = agent.mean_std(obs)
            return mu + std * agent.noise_rng.standard_normal(mu.shape)

        agent._sample = torch_sample
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(iterations):
            t["raw"].append(raw_single(env_id, raw_steps, seed + k))
            start, cpu = time.perf_counter(), time.process_time()
            s = agent.iterate()
            t["wall"] += time.perf_counter() - start
            t["cpu"] += time.process_time() - cpu
            t["steps"] += s["sim_steps"]
            start = time.perf_counter()
            save_checkpoint(agent, tmp, {"wall_time": 0.0})
            t["ckpt"] += time.perf_counter() - start
            t["ckpt_mb"] = (Path(tmp) / "checkpoint.pt").stat().st_size / 1e6
            print(f"  iteration {s['iteration']}: {s['sim_steps']} steps, mean return {s['mean_return']:.1f}",
                  flush=True)
    t["raw"].append(raw_single(env_id, raw_steps, seed + iterations))
    t.update(env_s=env.seconds, env_calls=env.calls, decisions=t["steps"] / ACTION_REPEAT)
    return t


def training_sb3(env_id: str, steps: int, seed: int) -> dict:
    """Steps/s of SB3's PPO with rl-zoo3's settings: its own ``learn()``, then ``ppocma train``'s
    adapter (run directory, a row per window, checkpoints) for as many steps."""
    from ppocma.baselines import sb3

    settings, source = sb3.hyperparameters(env_id)
    model = sb3.build(env_id, settings, seed)
    start, cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    t = dict(settings=settings, source=source, steps=model.num_timesteps, wall=time.perf_counter() - start,
             cpu=time.process_time() - cpu)
    with tempfile.TemporaryDirectory() as tmp:
        start, cpu = time.perf_counter(), time.process_time()
        run = sb3.train_run(Path(tmp) / "run", env_id=env_id, seed=seed, steps=steps, progress=False)
        t.update(run_steps=run.num_timesteps, run_wall=time.perf_counter() - start, run_cpu=time.process_time() - cpu)
    return t


def workers_vs_one(env_id: str, n: int, iterations: int, seed: int, workers: int) -> dict:
    """Training steps/s of W = 1 and W = ``workers`` at the Humanoid settings, iterations interleaved;
    the first iteration of each is not timed."""
    config = training_config("ppo-cma-m", iteration_budget=n, minibatch_size=512, history_len=9)
    agents = {1: Agent(env_id, config, seed=seed), workers: Agent(env_id, config, seed=seed, workers=workers)}
    t = {w: dict(steps=0, wall=0.0, update=0.0) for w in agents}
    load = [os.getloadavg()[0]]
    try:
        for k in range(iterations + 1):
            for w, agent in agents.items():
                start = time.perf_counter()
                s = agent.iterate()
                if k > 0:
                    t[w]["steps"] += s["sim_steps"]
                    t[w]["wall"] += time.perf_counter() - start
            load.append(os.getloadavg()[0])
            print(f"  iteration {k + 1}: load average {load[-1]:.1f}", flush=True)
    finally:
        for agent in agents.values():
            agent.close()
    return {"sps": {w: v["steps"] / v["wall"] for w, v in t.items()}, "load": load}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Humanoid-v5")
    parser.add_argument("--N", type=int, default=32000, help="N: simulator steps per training iteration")
    parser.add_argument("--iterations", type=int, default=2, help="training iterations to time")
    parser.add_argument("--raw-steps", type=int, default=20000, help="simulator steps per raw measurement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-vector", action="store_true", help="skip the vector-env engines")
    parser.add_argument("--torch-policy", action="store_true",
                        help="collect with the PyTorch policy instead of its NumPy copy (the baseline)")
    parser.add_argument("--sb3-steps", type=int, default=20480,
                        help="simulator steps of SB3's PPO to time (0: skip; needs the `baselines` extra)")
    parser.add_argument("--workers", type=int, default=2, help="W for the W-against-1 comparison (0: skip it)")
    parser.add_argument("--workers-only", action="store_true", help="only the W-against-1 comparison")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.workers > 1:
        print(f"# W = {args.workers} against W = 1: {args.env}, PPO-CMA-m, N = {args.N}, {args.iterations} timed "
              f"iterations each (interleaved), {os.cpu_count()} cores (shared), load average "
              f"{os.getloadavg()[0]:.1f}", flush=True)
        r = workers_vs_one(args.env, args.N, args.iterations, args.seed, args.workers)
        one, many = r["sps"][1], r["sps"][args.workers]
        print(f"training W = 1: {one:.0f} steps/s; W = {args.workers}: {many:.0f} steps/s; load average "
              f"{min(r['load']):.1f}-{max(r['load']):.1f} on {os.cpu_count()} cores")
        print(f"RATIO W = {args.workers} / W = 1 training steps/s: {many / one:.2f}  (goal >= 1.6 on 2 free cores)",
              flush=True)
    if args.workers_only:
        return 0

    print(f"# {args.env}, action repeat {ACTION_REPEAT}, torch threads {torch.get_num_threads()}, "
          f"{os.cpu_count()} cores (shared)", flush=True)
    vector = {}
    if not args.no_vector:
        probe = Agent(args.env, training_config("ppo-cma-m", iteration_budget=1000), seed=args.seed)
        policy = NumpyPolicy(probe.policy, probe.scaler)
        single = raw_single(args.env, args.raw_steps, args.seed)[0]
        for mode in ("sync", "async"):
            vector[mode] = raw_vector(args.env, mode, args.raw_steps, args.seed)
            vector[mode + "+policy"] = raw_vector(args.env, mode, args.raw_steps, args.seed, policy)
        single = 0.5 * (single + raw_single(args.env, args.raw_steps, args.seed)[0])
        print(f"engines, raw steps/s (wall clock): single env {single:.0f} (random actions); "
              f"sync-2 {vector['sync']:.0f} random / {vector['sync+policy']:.0f} with the policy batched over "
              f"the 2 envs; async-2 {vector['async']:.0f} random / {vector['async+policy']:.0f} with the policy",
              flush=True)

    print(f"training: {args.iterations} iterations of PPO-CMA-m, N = {args.N}, minibatch 512, H = 9, K = 100, "
          f"collecting with the {'PyTorch policy' if args.torch_policy else 'NumPy copy of the policy'}", flush=True)
    t = training(args.env, args.N, args.iterations, args.seed, args.raw_steps, args.torch_policy)
    raw_wall = float(np.mean([r[0] for r in t["raw"]]))
    raw_cpu = float(np.mean([r[1] for r in t["raw"]]))
    train_wall = t["steps"] / t["wall"]
    train_cpu = t["steps"] / t["cpu"]
    train_ckpt = t["steps"] / (t["wall"] + t["ckpt"])
    collect_wall = t["wall"] - t["update_wall"]
    sim_sps = t["env_calls"] / t["env_s"]
    per_decision_us = (collect_wall - t["env_s"]) / t["decisions"] * 1e6
    print(f"raw single env, random actions, interleaved with training: "
          + ", ".join(f"{r[0]:.0f}" for r in t["raw"]) + f" steps/s (mean {raw_wall:.0f}; per CPU second "
          f"{raw_cpu:.0f})")
    print(f"training: {t['steps']} steps; collection {collect_wall:.1f} s (env.step {t['env_s']:.1f} s), "
          f"update {t['update_wall']:.1f} s, checkpoints {t['ckpt']:.1f} s ({t['ckpt_mb']:.0f} MB each)")
    print(f"  policy and bookkeeping per decision, outside env.step: {per_decision_us:.0f} us")
    print(f"  simulator inside training (env.step timed):     {sim_sps:8.0f} steps/s")
    print(f"  training, Agent.iterate():                      {train_wall:8.0f} steps/s "
          f"({train_cpu:.0f} per CPU second)")
    print(f"  training with a checkpoint per iteration:       {train_ckpt:8.0f} steps/s")
    print()
    print(f"RATIO training / raw, random actions, same engine (wall clock): {train_wall / raw_wall:.2f}  (goal >= 0.7)")
    print(f"RATIO the same per CPU second (robust to the shared cores):     {train_cpu / raw_cpu:.2f}")
    print(f"RATIO training+checkpoints / raw (wall clock):                  {train_ckpt / raw_wall:.2f}")
    print(f"RATIO training / simulator time inside training:                {train_wall / sim_sps:.2f}")
    if args.sb3_steps > 0:
        s = training_sb3(args.env, args.sb3_steps, args.seed)
        sb3_wall, sb3_cpu = s["steps"] / s["wall"], s["steps"] / s["cpu"]
        run_wall, run_cpu = s["run_steps"] / s["run_wall"], s["run_steps"] / s["run_cpu"]
        cfg = s["settings"]
        print()
        print(f"sb3-ppo: {s['steps']} steps of Stable-Baselines3 PPO, {s['source']['source']} "
              f"{s['source']['entry'] or ''} (n_steps {cfg['n_steps']} x {cfg['n_envs']} envs, batch "
              f"{cfg['batch_size']}, {cfg['n_epochs']} epochs, VecNormalize {cfg['normalize']})")
        print(f"  SB3 learn():                                    {sb3_wall:8.0f} steps/s ({sb3_cpu:.0f} per CPU second)")
        print(f"  through ppocma train (log, checkpoints):        {run_wall:8.0f} steps/s ({run_cpu:.0f} per CPU second)")
        print(f"RATIO our training / SB3 PPO training (wall clock):             {train_wall / sb3_wall:.2f}")
        print(f"RATIO the same per CPU second:                                  {train_cpu / sb3_cpu:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
