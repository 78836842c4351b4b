# Two entry points for a fresh clone: `make report` (main job) and `make test`.
# Both create .venv on first use. torch is pinned and installed first so that
# stable-baselines3 does not pull a CUDA build.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup report test lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e ".[train,dev]"
	touch $(STAMP)

setup: $(STAMP)

report: $(STAMP)
	$(BIN)/python -m training.main --out runs/report

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python -m benchmarks.bench_env

clean:
	rm -rf $(VENV) runs
