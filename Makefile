# make demo: set up and run the main job on the sample data; make test: set up, run the lint,
# layers and type gates (ruff, lint-imports, mypy: pyproject.toml) and the tests.
.PHONY: setup demo test soak bench

setup:
	bash scripts/setup.sh

demo: setup
	bash scripts/demo.sh

# The tests run in two worker processes (pytest-xdist), each test file in one worker, so that a
# file's shared set-ups (a calibrated store, the DEM smoke scene, the wheel) are built once.
test: setup
	.venv/bin/ruff check labtool bench tests scripts
	.venv/bin/lint-imports
	.venv/bin/mypy
	.venv/bin/python -m pytest -q -n 2 --dist loadfile

# The long variants of the crash, fuzz and size tests (marked slow): the same checks at scale.
soak: setup
	.venv/bin/python -m pytest -q -n 2 -m slow

bench: setup
	for b in bench/*.py; do .venv/bin/python "$$b" || exit 1; done
