# The two commands of the README. Both build .venv on first use and reuse it afterwards.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PYTHON ?= python3

.PHONY: run test lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,dev]'
	touch $(STAMP)

# A fresh clone compiles the kernels once first (about a minute), not in the middle of the first flight.
run: $(STAMP)
	$(PY) scripts/compile_kernels.py --if-cold
	$(VENV)/bin/swingfree serve

# The kernels compile once, in one process, before the test workers start (a second from the cache).
test: $(STAMP)
	$(PY) scripts/compile_kernels.py
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/pyright core transports web app

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: $(STAMP)
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/recorder_append.py
	$(PY) benchmarks/report_speed.py

clean:
	rm -rf $(VENV) build *.egg-info
