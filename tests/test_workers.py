"""Issue 14: W collection workers, the lean history, and the bit-identical speed-ups.

* W = 1 reproduces the records and the train log of commit 1985b37 bit for bit (the fixture in
  tests/data/, written by tests/data/make_w1_fixture.py from that commit; one per kind of machine,
  since the last bits depend on the CPU's floating-point kernels: tests/machine_fixtures.py);
* W = 2 is deterministic, and a worker killed mid-iteration gives a clear error, leaves the run at
  its last checkpoint, and ``--resume`` then continues it exactly;
* the incrementally filled history buffer equals the full rebuild of 1985b37, tensor for tensor;
* a format-1 checkpoint (every history row) loads and continues exactly as that code did.
"""

import copy
import os
import signal
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from ppocma import Agent, WorkerError, run_didactic
from ppocma.agent import HistoryItem
from ppocma.cli import main
from ppocma.runs import load_agent, read_checkpoint, read_progress, train_run, training_config, without_times
from ppocma.runs.checkpoint import set_env_rng_state

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import make_w1_fixture as F  # noqa: E402  (the fixture's settings, in one place)
from machine_fixtures import check_any  # noqa: E402

W2 = dict(iteration_budget=500, minibatch_size=128, minibatch_steps=10)


W1_FIXTURE = DATA / "w1_fixture.npz"
W1_HOW = ("`git worktree add /tmp/old1985 1985b37; PYTHONPATH=/tmp/old1985 OMP_NUM_THREADS=1 python "
          "tests/data/make_w1_fixture.py tests/data/w1_fixture.<numerics>.npz`")


def differing(path: Path, new: dict, prefix: str) -> list[str]:
    """The keys under ``prefix`` whose arrays are not bit for bit those of the fixture ``path``."""
    ref = np.load(path)
    keys = [k for k in ref.files if k.startswith(prefix)]
    assert keys and sorted(keys) == sorted(k for k in new if k.startswith(prefix))
    return [k for k in keys if ref[k].shape != new[k].shape or ref[k].tobytes() != new[k].tobytes()]


def test_w1_quadratic_records_are_bit_identical_to_1985b37():
    new = {}
    for method in F.QUADRATIC:
        for key, value in F.entries(run_didactic(method, seed=0, iterations=F.QUADRATIC_ITERATIONS)).items():
            new[f"quadratic/{method}/{key}"] = value
    check_any(W1_FIXTURE, lambda p: differing(p, new, "quadratic/"), W1_HOW)


def test_w1_pendulum_records_and_train_log_are_bit_identical_to_1985b37(tmp_path):
    new = {}
    for method, extra in F.PENDULUM_RUNS.items():
        agent = Agent("InvertedPendulum-v5", training_config(method, **F.PENDULUM, **extra), seed=3, record=True)
        for _ in range(F.PENDULUM_ITERATIONS):
            agent.iterate()
        new.update({f"pendulum/{method}/{k}": v for k, v in F.entries(agent.trace).items()})
    out = tmp_path / "run"
    assert main(["train", *F.TRAIN_ARGS, "--workers", "1", "--out", str(out)]) == 0
    rows = read_progress(out / "progress.csv", strict=True)
    log = np.array([[r[c] for c in F.LOG_COLUMNS] for r in rows], dtype=np.float64)
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ck["agent"]["workers"] == 1 and len(ck["agent"]["history"]) == 3

    def differences(path: Path) -> list[str]:
        ref = np.load(path)
        bad = differing(path, new, "pendulum/")
        bad += ["train/log"] * (log.tobytes() != ref["train/log"].tobytes())
        bad += ["train/policy_sha256"] * (F.policy_digest(ck["agent"]["policy"]) != ref["train/policy_sha256"].tobytes())
        return bad

    check_any(W1_FIXTURE, differences, W1_HOW)


def test_incremental_history_equals_the_full_rebuild(monkeypatch):
    """At every update of a run whose history wraps and whose scaler changes, the lean history view
    gives the tensors 1985b37 rebuilt from every stored row, where the draws can reach them, and the
    mean evaluated a piece at a time (pieces of 64 rows here) is the whole batch's, bit for bit."""
    monkeypatch.setattr("ppocma.policy.FORWARD_CHUNK", 64)
    # the paper's scaler: k = 1 / (rho + 0.001) moves every iteration here (the authors' stays at 1)
    agent = Agent("InvertedPendulum-v5", training_config("ppo-cma-m", iteration_budget=300, minibatch_size=64,
                                                         minibatch_steps=5, history_len=3, obs_scaler="paper"),
                  seed=1)
    full = []  # every row of each iteration, as 1985b37 stored them
    make = HistoryItem.from_iteration

    def from_iteration(obs, actions, weights, keep_all=False):
        full.append((obs.astype(np.float32), actions.astype(np.float32), np.maximum(weights, 0).astype(np.float32)))
        return make(obs, actions, weights, keep_all)

    incremental = agent._history_tensors
    checked, scales = [], []

    def compare():
        view, mu = incremental()
        obs, act, adv = view.rows(np.arange(view.total))
        sizes = view.sizes
        items = full[-len(agent.history):]
        o = agent._scaled(np.concatenate([x[0] for x in items]))  # 1985b37's _history_tensors
        a = torch.as_tensor(np.concatenate([x[1] for x in items]), dtype=torch.float32)
        w = torch.as_tensor(np.concatenate([x[2] for x in items]), dtype=torch.float32)
        with torch.no_grad():
            m = agent.policy.mean(o)
        kept = w > 0
        assert obs.shape == o.shape and torch.equal(adv, w)
        assert torch.equal(obs[kept], o[kept]) and torch.equal(act[kept], a[kept]) and torch.equal(mu[kept], m[kept])
        assert not torch.any(obs[~kept]) and 0 < int(kept.sum()) < kept.numel()
        assert list(sizes) == [x[0].shape[0] for x in items]
        with torch.no_grad():  # every row, dropped ones as zero states, in one batch and in pieces
            assert mu.shape[0] > 2 * 64 and torch.equal(mu, agent.policy.mean(obs))
        checked.append(len(items))
        scales.append(agent.scaler.scale.copy())
        return view, mu

    agent._history_tensors = compare
    HistoryItem.from_iteration = staticmethod(from_iteration)
    try:
        for _ in range(5):
            agent.iterate()
    finally:
        HistoryItem.from_iteration = classmethod(make.__func__)
    assert checked == [1, 2, 3, 3, 3]
    assert any(not np.array_equal(a, b) for a, b in zip(scales, scales[1:]))  # rescaled in place at least once
    assert sum(len(x) for x in agent.history) < sum(x.size for x in agent.history)  # lean


def test_format1_checkpoint_converts_exactly():
    """A format-1 state (every history row, written by 1985b37) loads into the lean history without
    loss: the same rows where the weights are positive, the same full sizes, and the converted agent
    continues exactly as 1985b37 did, and as one loaded from its own format-2 state does."""
    check_any(DATA / "format1_agent.pt", _format1_differences,
              "`PYTHONPATH=/tmp/old1985 OMP_NUM_THREADS=1 python tests/data/make_format1_checkpoint.py "
              "tests/data/format1_agent.<numerics>.pt` (1985b37 checked out at /tmp/old1985)")


def _format1_differences(path: Path) -> list[str]:
    """What the converted agent does unlike the code that wrote ``path``; the lossless conversion
    itself (rows, sizes, weights) does not depend on the machine and is asserted outright."""
    old = torch.load(path, weights_only=True)
    assert old["state"]["format"] == 1 and all(isinstance(h, list) for h in old["state"]["history"])
    import make_format1_checkpoint as G

    def loaded(state):
        agent = Agent("InvertedPendulum-v5", training_config("ppo-cma-m", **G.CONFIG), seed=5)
        agent.load_state_dict(state)
        set_env_rng_state(agent.env, old["env_rng"])
        return agent

    agent = loaded(old["state"])
    for item, (o, a, w) in zip(agent.history, old["state"]["history"], strict=True):
        kept = w.numpy() > 0
        assert item.size == w.shape[0] and np.array_equal(item.kept, kept) and 0 < len(item) < item.size
        assert np.array_equal(item.obs, o.numpy()[kept]) and np.array_equal(item.actions, a.numpy()[kept])
        assert np.array_equal(item.weights, w.numpy()[kept])
    state = copy.deepcopy(agent.state_dict())  # it shares the optimisers' live tensors
    assert state["format"] == 2 and isinstance(state["history"][0], dict)
    again = loaded(state)
    s1, s2 = agent.iterate(), again.iterate()
    assert s1 == s2  # the format-1 and the format-2 state continue alike, on any machine
    assert all(torch.equal(v, again.policy.state_dict()[k]) for k, v in agent.policy.state_dict().items())
    bad = [k for k in old["next"] if s1[k] != old["next"][k]]  # what 1985b37 did next
    return bad + [k for k, v in agent.policy.state_dict().items() if not torch.equal(v, old["next_policy"][k])]


def test_slim_humanoid_run_of_the_book_loads():
    run = (Path(__file__).parents[1] / "book" / "results" / "humanoid"
           / "Humanoid-v5-ppo-cma-m-H=9-N=32000-minibatch=512-0")
    assert read_checkpoint(run)["agent"]["format"] == 2
    agent = load_agent(run)
    assert agent.workers == 1 and len(agent.history) == 0 and agent.iteration > 0


def test_workers_argument_is_checked():
    cfg = training_config("ppo-cma-m", **W2)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers must be a whole number >= 1"):
            Agent("InvertedPendulum-v5", cfg, workers=bad)
    from ppocma import QuadraticEnv

    with pytest.raises(ValueError, match="needs an env made from a gymnasium id"):
        Agent(QuadraticEnv(), cfg, workers=2)


class _Doubled(gym.ObservationWrapper):  # records no constructor arguments: a worker cannot rebuild it
    def observation(self, obs):
        return 2 * obs


def test_wrappers_after_make_are_carried_to_workers_or_refused():
    cfg = training_config("ppo-cma-m", network="plain", **W2)  # plain: no 2000-step pretraining
    with pytest.raises(ValueError, match=r"the wrapper _Doubled \(.*does not record its constructor arguments.*"
                                         r"Allowed with workers > 1"):
        Agent(_Doubled(gym.make("InvertedPendulum-v5")), cfg, workers=2)
    with pytest.raises(ValueError, match="wrappers after gym.make: TransformObservation.*cannot be sent to a worker process"):
        Agent(gym.wrappers.TransformObservation(gym.make("InvertedPendulum-v5"), lambda o: 2 * o, None), cfg,
              workers=2)
    assert Agent(_Doubled(gym.make("InvertedPendulum-v5")), cfg, workers=1).workers == 1  # W = 1 keeps it
    # a recordable wrapper is carried: each worker's gym.make(spec) has it (no worker started here)
    agent = Agent(gym.wrappers.RescaleAction(gym.make("InvertedPendulum-v5"), -1.0, 1.0), cfg, workers=2)
    rebuilt = gym.make(agent._pool.spec)
    assert isinstance(rebuilt, gym.wrappers.RescaleAction) and agent.worker_pids == []
    rebuilt.close()
    agent.close()


# --- W = 2 ----------------------------------------------------------------------------------------



@pytest.fixture(scope="module")
def w2_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("w2") / "ref"
    train_run(out, "InvertedPendulum-v5", training_config("ppo-cma-m", history_len=3, **W2), seed=4,
              steps=2000, progress=False, workers=2)
    return out


@pytest.mark.slow  # two InvertedPendulum runs with two worker processes
def test_w2_is_deterministic_across_two_runs(w2_run, tmp_path):
    again = tmp_path / "again"
    train_run(again, "InvertedPendulum-v5", training_config("ppo-cma-m", history_len=3, **W2), seed=4,
              steps=2000, progress=False, workers=2)
    rows = read_progress(w2_run / "progress.csv", strict=True)
    assert len(rows) == 4
    assert without_times(read_progress(again / "progress.csv", strict=True)) == without_times(rows)
    a, b = (torch.load(d / "checkpoint.pt", weights_only=True)["agent"] for d in (w2_run, again))
    assert all(torch.equal(v, b["policy"][k]) for k, v in a["policy"].items())
    assert a["workers"] == 2 and len(a["worker_rng"]) == 2 and a["worker_rng"] == b["worker_rng"]
    # each worker collects whole episodes until it has ceil(N / W) steps
    assert all(r["total_steps"] - p >= 500 for r, p in zip(rows, [0] + [r["total_steps"] for r in rows]))


@pytest.mark.slow  # two worker processes, each importing MuJoCo, and an InvertedPendulum iteration
def test_workers_run_one_blas_thread_and_the_parent_environment_is_kept(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    agent = Agent("InvertedPendulum-v5", training_config("ppo-cma-m", **W2), seed=1, workers=2)
    try:
        agent.iterate()
        envs = [dict(kv.split("=", 1) for kv in Path(f"/proc/{pid}/environ").read_text().split("\0") if "=" in kv)
                for pid in agent.worker_pids]
    finally:
        agent.close()
    assert len(envs) == 2
    for env in envs:
        assert {k: env.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")} == \
            {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert os.environ["OPENBLAS_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ


@pytest.mark.slow  # an InvertedPendulum run with two worker processes, killed and resumed
def test_killed_worker_gives_a_clear_error_and_resume_continues_exactly(w2_run, tmp_path):
    out = tmp_path / "killed"
    killed = {}

    def kill_in_iteration_3(agent, stats):
        if stats["iteration"] == 2:
            conn, pid = agent._pool.conns[1], agent.worker_pids[1]
            send = conn.send

            def send_then_kill(msg):  # worker 1 gets iteration 3's command, then dies collecting it
                send(msg)
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid

            conn.send = send_then_kill

    with pytest.raises(WorkerError) as info:
        train_run(out, "InvertedPendulum-v5", training_config("ppo-cma-m", history_len=3, **W2), seed=4,
                  steps=2000, progress=False, workers=2, callback=kill_in_iteration_3)
    assert str(info.value).startswith(f"collection worker 1 of 2 (pid {killed['pid']}) was killed by signal 9 "
                                      "during iteration 3")
    assert "--resume" in str(info.value)
    assert read_checkpoint(out)["agent"]["iteration"] == 2 and len(read_progress(out / "progress.csv", strict=True)) == 2
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.pt", "progress.csv", "run.json"]
    with pytest.raises(ValueError, match=r"workers 3 \(the run's is 2"):
        train_run(out, resume=True, progress=False, workers=3)
    train_run(out, resume=True, progress=False)
    assert without_times(read_progress(out / "progress.csv", strict=True)) == without_times(
        read_progress(w2_run / "progress.csv", strict=True))


def test_cli_reports_a_worker_error_without_a_traceback(tmp_path, capsys, monkeypatch):
    import ppocma.runs.launch as T

    def dies(*args, **kwargs):
        raise WorkerError("collection worker 1 of 2 (pid 123) was killed by signal 9 during iteration 3; ...")

    monkeypatch.setattr(T, "train_run", dies)
    code = main(["train", "--env", "InvertedPendulum-v5", "--workers", "2", "--quiet", "--out", str(tmp_path / "x")])
    assert code == 1 and "ppocma train: error: collection worker 1 of 2" in capsys.readouterr().err
