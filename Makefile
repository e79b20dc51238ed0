# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench constraints clean

# everything (the core and its extras manip, learn, viz, ray, tamp) plus the test tools, at the tested versions
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,dev]' -c constraints.txt
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fnlp demo

test: $(STAMP)
	$(PY) -m pytest

# the linter, the formatter's check and the type checker on the core: fast, and green on main
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) bench/bench_core.py

# record the installed set as the tested one, after upgrading a dependency and passing `make test`
constraints: $(STAMP)
	$(PY) .ci/constraints.py > constraints.txt

clean:
	rm -rf $(VENV) build *.egg-info
