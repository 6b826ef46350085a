# The commands of the README.  Each sets everything up (idempotently) and then runs.
.PHONY: setup book test test-fast lab clean

setup:
	bash scripts/setup.sh

# Execute every chapter once (jupytext + nbclient) and build the HTML site offline with Jupyter
# Book 1; the last line printed is the path of index.html.
book: setup
	.venv/bin/python scripts/build_book.py

# JupyterLab on book/, bound to 127.0.0.1, with the chapters' .md files opening as notebooks.
lab: setup
	.venv/bin/python scripts/build_book.py lab

# Two xdist workers (one builds and checks the book, the other takes the rest); the 20 slowest
# tests are listed at the end, so that a CI log says where the time went.
test: setup
	.venv/bin/python -m pytest -n 2 -q --durations=20

# The fast tier, for development: every test that needs no book build, no Ray, no browser and no
# training beyond seconds (the markers in pyproject.toml); at most 2 minutes on 2 cores.
FAST = not slow and not browser and not ray and not book
test-fast: setup
	.venv/bin/python -m pytest -n 2 -q --durations=10 -m "$(FAST)"

clean:
	rm -rf .venv book/_build
