# make demo: set up and run the main job on the sample data; make test: set up, run the lint,
# layers and type gates (ruff, lint-imports, mypy: pyproject.toml) and the tests.
.PHONY: setup demo test bench

setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh

test: setup
	.venv/bin/ruff check labtool bench tests scripts
	.venv/bin/lint-imports
	.venv/bin/mypy
	.venv/bin/python -m pytest -q

bench: setup
	for b in bench/*.py; do .venv/bin/python "$$b" || exit 1; done
