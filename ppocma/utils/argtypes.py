"""``argparse`` types and the parser class shared by the ``ppocma`` and ``ppocma-viz`` command lines.

Each type turns a command-line string into a value or raises ``argparse.ArgumentTypeError`` with a
message that says what is allowed; argparse adds the option's name (``argument --seed: ...``) and
:class:`Parser` prints that as one line and exits with code 2, with no traceback.

Upper limits, with the reason each has (a value past one would exhaust memory or overflow long
before it did anything useful), are constants here, so that the command lines and the viewer's GUI
(:class:`ppocma_viz.viewer.Settings`) refuse the same values.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Callable, NoReturn

MAX_SEED = 2**32 - 1
"""Seeds go to NumPy's and torch's generators; 0..2^32 - 1 is the range both take from any seed."""
MAX_DIDACTIC_N = 10_000
"""N on the quadratic: every sample of every iteration is recorded for the pictures."""
MAX_DIDACTIC_K = 1_000
"""K on the quadratic: the records keep the policy after each of the up to 2K minibatch steps."""
MAX_DIDACTIC_DIM = 64
"""D on the quadratic: the records keep the D x D covariance after each minibatch step ((2K + 1) D^2 numbers)."""
MAX_H = 100
"""H: the history buffer keeps H iterations of samples."""
MAX_ITERATIONS = 10_000
"""Iterations of a didactic run: each one's records stay in memory."""
MAX_ES_DIM = 1_000
"""D for CMA-ES/EMNA: they keep a D x D covariance and decompose it (O(D^3) work) as they go."""
MAX_ES_X = 1e50
"""``|x0|`` and ``sigma0`` for CMA-ES/EMNA: the test functions (up to x^4 for rosenbrock) then stay finite in doubles."""
MAX_TRAIN_N = 10_000_000
"""N for ``ppocma train``: an iteration's rollout (and each of the H stored ones) holds N observations."""
MIN_DPI, MAX_DPI = 20, 1_200
"""Figure resolution: below 6-8 dpi the figures' smallest text (7 pt tick labels, and their
subscripts) is under half a pixel and FreeType refuses to draw it, so 20 dpi (text 2 px high, a
6.4 inch figure 128 px wide) is the least; a 6.4 x 4.8 inch figure at 1200 dpi is already 7680 x
5760 pixels (177 MB of RGBA)."""
MIN_FPS, MAX_FPS = 0.1, 100.0
"""Frame rates: a GIF stores frame delays in hundredths of a second, so 100 frames/s is its fastest."""
MAX_THREADS = 256
"""torch threads."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``prog: error: message``) and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def _whole(text: str, what: str, low: int, high: float = math.inf, reason: str = "") -> int:
    value = _number(text, what)
    if not math.isfinite(value) or value != int(value) or value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    if value > high:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}; at most {int(high)}"
                                         + (f" ({reason})" if reason else ""))
    return int(value)


def positive_int(text: str) -> int:
    """An integer >= 1 (``64``, ``1e3``)."""
    return _whole(text, "a positive integer", 1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _whole(text, "an integer >= 0", 0)


def bounded_int(low: int, high: int, reason: str) -> Callable[[str], int]:
    """An integer in ``low..high``; a value above ``high`` is refused with ``reason``."""
    what = f"an integer {low}..{high}"

    def parse(text: str) -> int:
        return _whole(text, what, low, high, reason)

    parse.__name__ = f"int_{low}_{high}"
    return parse


def seed(text: str) -> int:
    """A seed: an integer 0..2^32 - 1."""
    return _whole(text, f"a seed, an integer 0..{MAX_SEED}", 0, MAX_SEED,
                  "the range NumPy's and torch's generators take")


def port(text: str) -> int:
    """A TCP port 0..65535 (0 lets the system pick a free one)."""
    value = _whole(text, "a port number 0..65535 (0 picks a free one)", 0)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535 (0 picks a free one), got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    value = _number(text, "a finite number")
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text, "a number > 0")
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def positive_float_or_inf(text: str) -> float:
    """A number > 0, ``inf`` included (``--speed inf``: as fast as possible)."""
    value = _number(text, "a number > 0 or inf")
    if math.isnan(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or inf, got {text!r}")
    return value


def bounded_float(low: float, high: float, reason: str, open_low: bool = False) -> Callable[[str], float]:
    """A finite number in ``[low, high]`` (``(low, high]`` with ``open_low``); past ``high``: ``reason``."""
    what = f"a number {'>' if open_low else '>='} {low:g} and <= {high:g}"

    def parse(text: str) -> float:
        value = _number(text, what)
        if not math.isfinite(value) or value < low or (open_low and value == low):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        if value > high:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r} ({reason})")
        return value

    parse.__name__ = "bounded_float"
    return parse


def symmetric_float(limit: float, reason: str) -> Callable[[str], float]:
    """A finite number with ``|x| <= limit``."""
    what = f"a number between {-limit:g} and {limit:g}"

    def parse(text: str) -> float:
        value = _number(text, what)
        if not math.isfinite(value) or abs(value) > limit:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r} ({reason})")
        return value

    parse.__name__ = "symmetric_float"
    return parse


dpi = bounded_float(MIN_DPI, MAX_DPI, "a 6.4 x 4.8 inch figure at 1200 dpi is 7680 x 5760 pixels already")
fps = bounded_float(MIN_FPS, MAX_FPS, "a GIF stores frame delays in hundredths of a second")


def floats(text: str) -> list[float]:
    """Comma-separated finite numbers, ``0.5,-1``."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers like 0.5,-1, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def nonempty(text: str) -> str:
    """A string that is not empty or blank."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a name, got an empty string")
    return text


def fail(prog: str, message: str) -> int:
    """Print ``prog: error: message`` as one line on stderr; returns exit code 2."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)
    return 2
