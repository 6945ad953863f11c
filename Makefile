# `make demo` and `make test` create or refresh the virtual environment themselves.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: venv demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,validate]'
	touch $(STAMP)

venv: $(STAMP)

demo: venv
	$(PY) experiments/toy_study.py
	$(PY) experiments/toy_table.py
	$(PY) experiments/weights_figure.py
	$(PY) experiments/fit_study.py
	$(PY) experiments/fit_report.py
	$(PY) experiments/render_study.py
	$(PY) experiments/render_report.py

test: venv
	$(PY) -m pytest -n 2 --dist loadfile -q

bench: venv
	$(PY) benchmarks/bench_solve.py
	$(PY) benchmarks/bench_render.py

clean:
	rm -rf $(VENV) results
