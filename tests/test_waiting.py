"""tests/waiting.py, which the tests use to wait on another process: it tells work from a hang and a
runaway, whatever the load."""

import subprocess
import sys
import threading
import time

import pytest

from waiting import run, tree, until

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
