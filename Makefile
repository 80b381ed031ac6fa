# Set-up and main jobs. Both `make demo` and `make test` create .venv on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --upgrade pip >/dev/null
	$(VENV)/bin/pip install -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(PY) -m assemblykit.demo

test: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/pytest -q -p no:cacheprovider

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/pip install -q ruff && $(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) runs build *.egg-info
