"""Moved to ppocma.sweep.estimate (`python -m ppocma.sweep.estimate`); this path stays for ESTIMATE.md and legacy/reproduce.sh."""
from ppocma.sweep.estimate import main
raise SystemExit(main())
