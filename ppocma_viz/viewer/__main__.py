"""``python -m ppocma_viz.viewer``: the same as ``ppocma-viz viewer``."""

import sys

from .command import main

sys.exit(main())
