import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("MUJOCO_GL", "egl")

# The on-disk cache of pretrained networks (ppocma.policy.cache_dir): never the user's.  One folder
# per test session, made by the first process (xdist's controller) and inherited by its workers and
# by every subprocess a test starts, so they share it; removed when that process exits.
if "PPOCMA_TESTS_CACHE" not in os.environ:
    os.environ["PPOCMA_TESTS_CACHE"] = tempfile.mkdtemp(prefix="ppocma-tests-cache-")
    atexit.register(shutil.rmtree, os.environ["PPOCMA_TESTS_CACHE"], True)
os.environ["PPOCMA_CACHE"] = os.environ["PPOCMA_TESTS_CACHE"]

import torch  # noqa: E402

torch.set_num_threads(1)

CHROMIUM = Path("/usr/bin/chromium")
"""Debian's Chromium, which the browser tests drive through Playwright (scripts/setup.sh installs it)."""
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
"""Headless, offline: no GPU, no QUIC, no background or update requests."""


FIXTURE_MARKS = {"browser": "browser", "built_book": "book", "local_ray": "ray", "two_nodes": "ray"}
"""A test that uses one of these fixtures gets the marker (pyproject.toml), so that ``make test-fast``
(``-m "not slow and not browser and not ray and not book"``) leaves it out however it is written."""


def pytest_collection_modifyitems(items):
    for item in items:
        for name in set(FIXTURE_MARKS) & set(getattr(item, "fixturenames", ())):
            item.add_marker(FIXTURE_MARKS[name])


@pytest.fixture(scope="session")
def browser():
    """One headless Chromium per test session (per xdist worker), closed at its end; the test is
    skipped when Chromium is not installed."""
    if not CHROMIUM.exists():
        pytest.skip(f"Debian's chromium is not installed at {CHROMIUM} "
                    "(apt-get install -y chromium; scripts/setup.sh does it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()
