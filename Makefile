# Set-up, main job and tests. Every target creates the virtual environment when it is missing.
VENV ?= .venv
# Where torch's CPU build comes from: empty (the default) takes pip's own indexes and wheel
# house; elsewhere use https://download.pytorch.org/whl/cpu (PyPI's Linux wheel is CUDA's).
TORCH_INDEX ?=
# pytest-xdist workers of `make test` and `make test-slow` (the tests are independent)
TEST_WORKERS ?= 2
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-all test-slow lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	# The CPU build of torch first, so the project's torch range installs nothing more.
	$(PY) -m pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(PY) -m pip install --quiet -e '.[all]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/shearband rollout --out runs/demo

test: $(STAMP)
	$(PY) -m pytest -m "not slow" -q --durations=15 -n $(TEST_WORKERS)

test-all: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q --durations=15 -n $(TEST_WORKERS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/bench_core.py

clean:
	rm -rf $(VENV) runs
