"""Writing a figure to a file that the same figure always writes byte for byte."""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

from ppocma.utils.fileio import atomic_path

from .. import style

SAVE_SUFFIXES = (".png", ".svg", ".pdf")
"""File types :func:`save_figure` writes."""

_METADATA = {
    ".png": {"Software": None},
    ".svg": {"Date": None, "Creator": None},
    ".pdf": {"CreationDate": None, "ModDate": None, "Creator": None, "Producer": None},
}


def save_figure(fig: Figure, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Write ``fig`` to ``path`` (.png, .svg or .pdf) without timestamps or version strings, so the
    same figure writes the same bytes; written to a temporary file first, then renamed, so a
    failure leaves an existing file untouched."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SAVE_SUFFIXES:
        raise ValueError(f"save_figure: cannot write {path.name!r}; the file name must end in "
                         f"{', '.join(SAVE_SUFFIXES)}")
    if not path.parent.exists():
        raise ValueError(f"save_figure: the folder {str(path.parent)!r} does not exist")
    dpi = style.DPI if dpi is None else style.check_dpi(dpi, "save_figure")
    import matplotlib as mpl

    with atomic_path(path, suffix=suffix) as tmp, mpl.rc_context({"svg.hashsalt": "ppocma"}):
        fig.savefig(tmp, format=suffix[1:], dpi=dpi, metadata=_METADATA[suffix])
    return path
