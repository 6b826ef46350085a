"""The sweep's Ray backend: a local Ray bound to 127.0.0.1, or a cluster joined by address, with
Ray's own logging kept quiet, and a local Ray that does not outlive its driver: a watchdog
process (:data:`WATCHDOG`) clears it the moment the driver is gone, however it went (SIGKILL too),
and what an older version's killed driver left is cleared at the next start.
"""

from __future__ import annotations

import os
import shutil
import stat
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def is_loopback(address: str | None) -> bool:
    if address is None:
        return True
    host = address.rsplit(":", 1)[0]
    return host in ("localhost", "::1") or host.startswith("127.")


def quiet_ray_env(loopback: bool) -> None:
    """Environment for Ray before it is imported: no usage stats; for a machine-local Ray also the
    switch that makes Ray take 127.0.0.1 as the node's address (by default it picks the machine's
    outward address and listens on every interface)."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    if loopback:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        if "ray" in sys.modules:
            from ray._private import ray_constants

            ray_constants.ENABLE_RAY_CLUSTER = False


PREFIX = "ppocma-ray-"
"""The local Ray's folder, ``$TMPDIR/ppocma-ray-XXXXXXXX``: its sockets, logs and session."""

DRIVER_MARK = "driver.pid"
"""In that folder: the PID and start time of the driver that started the Ray (:func:`reap_stale_ray`)."""


def _started(pid: int) -> float | None:
    import psutil

    try:
        return psutil.Process(pid).create_time()
    except psutil.Error:
        return None


def reap_stale_ray(base: str | os.PathLike | None = None) -> list[str]:
    """Clear what a local Ray leaves when its driver is killed (SIGKILL gives :func:`stop_local_ray` no
    chance): for each folder ``base/ppocma-ray-*`` of this user whose :data:`DRIVER_MARK` names a
    driver that is gone, stop this user's processes that run from that folder (Ray's GCS, raylet and
    agents, each named by PID; their command lines name the folder) and remove it.  A folder without
    the mark (a start under way, or one from an older version) or of a live driver is left alone.
    Returns the folders removed.  ``base``: default the temporary folder."""
    import psutil

    base = Path(base or tempfile.gettempdir())
    removed = []
    for folder in sorted(base.glob(PREFIX + "*")):
        try:
            st = folder.lstat()
            pid_text, created_text = (folder / DRIVER_MARK).read_text().split()
            pid, created = int(pid_text), float(created_text)
        except (OSError, ValueError):
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
            continue
        now = _started(pid)
        if now is not None and abs(now - created) < 1.0:  # the driver lives (not a reused PID)
            continue
        needle = str(folder) + "/"
        for proc in psutil.process_iter(["pid", "uids", "cmdline"]):
            try:
                mine = proc.info["uids"] is not None and proc.info["uids"].real == os.getuid()
                if mine and proc.pid != os.getpid() and needle in " ".join(proc.info["cmdline"] or []):
                    proc.kill()
            except psutil.Error:
                pass
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(str(folder))
    return removed


WATCHDOG = r"""
import os, shutil, signal, sys, time
import psutil

folder = sys.argv[1]
signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the driver's to handle; its stop closes the pipe
while os.read(0, 4096):  # the pipe's other end is the driver's alone: EOF when it is gone
    pass
needle, me = folder + "/", os.getpid()
for _ in range(20):  # a raylet may start a worker while the others are killed: until none is left
    procs = []
    for p in psutil.process_iter(["pid", "uids", "cmdline"]):
        try:
            if (p.pid != me and p.info["uids"] is not None and p.info["uids"].real == os.getuid()
                    and needle in " ".join(p.info["cmdline"] or [])):
                p.kill()
                procs.append(p)
        except psutil.Error:
            pass
    if not procs:
        break
    psutil.wait_procs(procs, timeout=10)
shutil.rmtree(folder, ignore_errors=True)
"""
"""The watchdog of a local Ray: started by :func:`start_local_ray` in a session of its own (a signal
to the driver's process group does not reach it), it blocks on a pipe whose writing end only the
driver holds (close-on-exec, so none of Ray's processes inherits it).  When the driver closes it
(:func:`stop_local_ray`) or dies (the kernel closes it, SIGKILL too), the watchdog kills, by PID,
this user's processes whose command line names the Ray's folder (the GCS, the raylet, its agents
and workers) and removes the folder.  Ray itself ties only its GCS and raylet to the driver
(``prctl(PR_SET_PDEATHSIG)``, "kernel fate-sharing", ray 2.60's ``ray._private.services``); its
dashboard and runtime-env agents poll for the raylet (5 polls 0.4 s apart) and then try to report
its death to the GCS, which is gone too, before they exit: issue 31 saw two of them outlive a
killed driver by 1-2 minutes (here, on one try, all were gone within 5 s), and nothing of Ray
removes the folder."""


def _start_watchdog(folder: str) -> dict[str, Any]:
    import subprocess

    read, write = os.pipe()  # both close-on-exec (PEP 446): only the watchdog gets ``read``, as its stdin
    try:
        proc = subprocess.Popen([sys.executable, "-I", "-c", WATCHDOG, folder], stdin=read,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    finally:
        os.close(read)
    return {"pid": proc.pid, "fd": write, "proc": proc}


def _end_watchdog(watchdog: dict[str, Any] | None) -> None:
    """Close the driver's end of the pipe; the watchdog clears what is left and exits; reap it."""
    if not watchdog:
        return
    try:
        os.close(watchdog["fd"])
    except OSError:
        pass
    watchdog["proc"].wait()


def _mark_driver(folder: str) -> None:
    with open(os.path.join(folder, DRIVER_MARK), "w") as fh:
        fh.write(f"{os.getpid()} {_started(os.getpid())!r}\n")


def start_local_ray(num_cpus: int | None = None, attempts: int = 3) -> dict[str, Any]:
    """Start Ray inside this process, bound to 127.0.0.1, with ``num_cpus`` (default: every core),
    no dashboard, no usage stats, logs in a temporary folder.  Returns ``{"temp_dir", "seconds",
    "address"}``; stop it with :func:`stop_local_ray`.

    A watchdog process (:data:`WATCHDOG`) stops this Ray's processes and removes its folder as
    soon as this process is gone, whether it stopped it (:func:`stop_local_ray`) or was killed.

    Ray's raylet gives its agent processes a fixed 15 s to come up (compiled in; no setting changes
    it).  On this shared 2-core machine at a load average of 20-30 they took longer and every start
    failed; at lighter loads a start takes 10-40 s.  A failed start is tried again, ``attempts`` times
    in all, then raises ``RuntimeError``.
    """
    quiet_ray_env(loopback=True)
    import ray

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    t0 = time.perf_counter()
    reap_stale_ray()  # a driver killed before: its Ray's processes and folder
    for attempt in range(1, attempts + 1):
        tmp = tempfile.mkdtemp(prefix=PREFIX)  # short: Ray's socket paths must stay under 108 bytes
        _mark_driver(tmp)
        watchdog = _start_watchdog(tmp)  # before Ray: a kill during its start is covered too
        os.environ["RAY_TMPDIR"] = tmp
        try:
            ray.init(num_cpus=num_cpus or cores, include_dashboard=False, _temp_dir=os.path.join(tmp, "ray"),
                     log_to_driver=False, logging_level="ERROR", configure_logging=True)
            break
        except BaseException as exc:  # Ray raises a bare Exception when its node times out at start-up
            ray.shutdown()
            _end_watchdog(watchdog)
            shutil.rmtree(tmp, ignore_errors=True)
            if not isinstance(exc, Exception):
                raise
            if attempt == attempts:
                raise RuntimeError(f"could not start a local Ray in {attempts} attempts ({exc}); the machine "
                                   f"may be too loaded (load average {os.getloadavg()[0]:.1f})") from exc
    return {"temp_dir": tmp, "seconds": time.perf_counter() - t0,
            "address": ray.get_runtime_context().gcs_address, "watchdog": watchdog}


def stop_local_ray(info: dict[str, Any]) -> None:
    """Stop a Ray of :func:`start_local_ray`: Ray's own shutdown, then its watchdog clears what
    lingers (an agent still winding down) and the folder."""
    import ray

    ray.shutdown()
    _end_watchdog(info.get("watchdog"))
    shutil.rmtree(info["temp_dir"], ignore_errors=True)
