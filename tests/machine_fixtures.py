"""Bit-exact fixtures per machine kind.

Some tests check a computation bit for bit against a record: a refactor's output against the code
before it, a shipped run against its recomputation.  Such a record holds only on a machine whose
floating-point kernels are the ones it was written with (:mod:`ppocma.utils.numerics`): on another CPU
the last bits differ and an RL run amplifies them within a few iterations, so no tolerance fits.

So a fixture ``name.ext`` may have siblings ``name.<fingerprint>.ext``, each written on a machine
with that :func:`ppocma.utils.numerics.fingerprint` (``name.ext`` itself on a machine that was not
recorded).  :func:`check_any` passes when the computation equals any of them.  When it equals none,
it fails if one was written on a machine like this one (the code changed the numbers), and skips,
saying how to write this machine's, if none was.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pytest

from ppocma.utils.numerics import cpu_model, fingerprint


def variants(path: Path, where: Path | None = None) -> list[tuple[str | None, Path]]:
    """(fingerprint or None, file) of ``path`` and of its per-machine siblings that exist, which are
    in ``path``'s folder or, given ``where``, in that one."""
    path = Path(path)
    stem, ext = path.name.split(".", 1)
    out = [(None, path)] if path.exists() else []
    for p in sorted(Path(where or path.parent).glob(f"{stem}.*.{ext}")):
        fp = p.name[len(stem) + 1:-len(ext) - 1]
        if len(fp) == 12 and all(c in "0123456789abcdef" for c in fp):
            out.append((fp, p))
    return out


def machine_path(path: Path, where: Path | None = None) -> Path:
    """Where this machine's sibling of ``path`` goes (in ``where`` if given)."""
    stem, ext = Path(path).name.split(".", 1)
    return Path(where or Path(path).parent) / f"{stem}.{fingerprint()}.{ext}"


def check_any(path: Path, differences: Callable[[Path], list[str]], how_to_write: str,
              where: Path | None = None) -> Path:
    """Return the fixture (``path`` or a sibling, see :func:`variants`) that ``differences(fixture)``
    finds none with; see the module docstring for when it fails and when it skips instead."""
    found = variants(path, where)
    assert found, f"no fixture {path} nor any per-machine sibling of it"
    seen = {}
    for fp, p in found:
        bad = differences(p)
        if not bad:
            return p
        seen[p.name] = bad
    here = fingerprint()
    if here in {fp for fp, _ in found}:
        mine = machine_path(path, where).name
        pytest.fail(f"differs from {mine}, written on a machine with these same "
                    f"floating-point kernels (numerics {here}): {seen[mine][:3]}")
    pytest.skip(f"this machine ({cpu_model()}, numerics {here}) has floating-point kernels that none of "
                f"{sorted(seen)} was written with, so a bit-exact check cannot apply here; "
                f"{how_to_write} writes its fixture")
