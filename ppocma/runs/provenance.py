"""Where a run came from: the commit that trained it, the machine, the date.
"""

from __future__ import annotations

import os
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Any


def commit() -> str:
    """``git rev-parse HEAD`` of the checkout ppocma runs from (with ``-dirty`` if it has changes)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
        if not head:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine() -> dict[str, Any]:
    """What ran it: ``uname -a``'s fields, cores, the CPU's model, PyTorch's CPU capability and
    :func:`ppocma.numerics.fingerprint` (which floating-point kernels ran: a run repeats bit for
    bit only where it is the same), and library versions."""
    import gymnasium
    import torch

    from ppocma.utils.numerics import cpu_model, fingerprint

    u = platform.uname()
    info = {"uname": " ".join([u.system, u.node, u.release, u.version, u.machine]), "cores": os.cpu_count(),
            "cpu": cpu_model(), "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
            "numerics": fingerprint(),
            "python": platform.python_version(), "torch": str(torch.__version__),
            "gymnasium": str(gymnasium.__version__),
            "torch_threads": torch.get_num_threads()}
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
