"""tests/waiting.py, which the tests use to wait on another process: it tells work from a hang and a
runaway, whatever the load."""

import subprocess
import sys
import threading
import time

import pytest

from waiting import communicate, family, finish, patient, run, settled, tree, until, usage

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="waiting.py reads /proc")


def test_a_sleeping_process_is_a_hang_and_a_spinning_one_a_runaway():
    sleeper = subprocess.Popen(["sleep", "600"])
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        waited = until(lambda: False, tree(sleeper.pid), cpu=60, hang=1.0)
        assert not waited and waited.why.startswith("hang") and waited.cpu < 0.5, waited
        waited = until(lambda: False, tree(spinner.pid), cpu=0.3, hang=1.0)  # runnable: never a hang
        assert not waited and waited.why.startswith("runaway") and waited.cpu > 0.3, waited
    finally:
        for p in (sleeper, spinner):
            p.kill()
            p.wait()


def test_work_is_waited_for_and_a_thread_of_this_process_is_watched():
    box = []

    def work():
        t = time.thread_time()
        while time.thread_time() < t + 0.2:  # a fifth of a CPU second in this thread
            pass
        box.append(1)

    thread = threading.Thread(target=work)
    thread.start()
    waited = until(lambda: box, cpu=30, hang=60)
    thread.join()
    assert waited and waited.why == "done", waited
    got = run([sys.executable, "-c", "import sys; print('out'); print('err', file=sys.stderr); sys.exit(3)"], cpu=30)
    assert (got.returncode, got.stdout, got.stderr) == (3, "out\n", "err\n")
    with pytest.raises(AssertionError, match="hang"):
        run(["sleep", "600"], cpu=30, hang=1.0)


def test_finish_communicate_settled_and_patient_wait_on_progress():
    procs = [subprocess.Popen([sys.executable, "-c", "pass"]) for _ in range(2)]
    finish(*procs, cpu=60)
    assert [p.returncode for p in procs] == [0, 0]
    with pytest.raises(AssertionError, match="did not end: hang"):
        sleeper = subprocess.Popen(["sleep", "600"])
        try:
            finish(sleeper, cpu=60, hang=1.0)
        finally:
            sleeper.kill()
            sleeper.wait()
    proc = subprocess.Popen([sys.executable, "-c", "print('x' * 200_000)"], stdout=subprocess.PIPE, text=True)
    out, _ = communicate(proc, cpu=60)  # more than a pipe holds: read while waiting
    assert out == "x" * 200_000 + "\n" and proc.returncode == 0
    event = threading.Event()
    threading.Timer(0.3, event.set).start()
    assert settled(event.wait, cpu=30)
    calls = []

    def flaky():
        calls.append(1)
        if len(calls) < 3:
            raise TimeoutError
        return "answer"
    assert patient(flaky) == "answer" and len(calls) == 3
    with pytest.raises(ValueError):  # only a timeout is retried
        patient(lambda: int("x"))


def test_family_counts_this_process_threads_and_its_children():
    before, _ = usage(family())
    got = run([sys.executable, "-c", "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass"],
              cpu=30, watch=family())
    assert got.returncode == 0
    after, _ = usage(family())
    assert after - before >= 0.3 - 0.02  # the reaped child's CPU (ticks of 10 ms)
