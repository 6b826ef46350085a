# The two commands of the README.  Both set everything up (idempotently) and then run.
.PHONY: setup book test lab clean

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

clean:
	rm -rf .venv book/_build
