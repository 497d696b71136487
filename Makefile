PY ?= python
.PHONY: install test test-all lint type bench
install:
	$(PY) -m pip install torch==2.13.0 && $(PY) -m pip install -e ".[test]"
test:
	MUJOCO_GL=egl $(PY) -m pytest -m "not slow" -n 2 -q
test-all:
	MUJOCO_GL=egl $(PY) -m pytest -q
lint:
	ruff check mjrace tests scripts bench
	lint-imports
type:
	mypy
bench:
	for f in bench/*.py; do $(PY) $$f; done
