# Two entry points for a fresh clone: `make report` (main job) and `make test`.
# Both create their venvs on first use. torch is pinned and installed first so that
# stable-baselines3 (and Ray) do not pull a CUDA build. Ray pins gymnasium 1.2.2, so the
# Ray/RLlib tests run in a second venv (.venv-ray) beside the main one.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RAY_VENV := .venv-ray
RAY_BIN := $(RAY_VENV)/bin
RAY_STAMP := $(RAY_VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs
# the kernels compiled for shipping (nmr_env.prebuilt): made again whenever a source they come from changes
PREBUILT := nmr_env/prebuilt.zip
KERNEL_SOURCES := $(shell find nmr_env baselines -name '*.py' -not -path '*/__pycache__/*')

.PHONY: setup report test lint bench sweep docs wheel clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e ".[train,dev,torchrl,examples,oc]"
	touch $(STAMP)

# compiled once, for x86-64-v3; the warm-up then loads them into this user's cache (about a second)
$(PREBUILT): $(STAMP) $(KERNEL_SOURCES)
	$(BIN)/python -m nmr_env prebuild
	$(BIN)/python -m nmr_env warmup

$(RAY_STAMP): pyproject.toml
	$(PY) -m venv $(RAY_VENV)
	$(RAY_BIN)/pip install --upgrade pip
	$(RAY_BIN)/pip install torch==2.13.0
	$(RAY_BIN)/pip install -e ".[train,dev,ray]"
	touch $(RAY_STAMP)

$(DOCS_STAMP): $(STAMP)
	$(BIN)/pip install -e ".[docs]"
	touch $(DOCS_STAMP)

setup: $(STAMP) $(PREBUILT)

report: $(STAMP) $(PREBUILT)
	$(BIN)/python -m training.main --out runs/report

# three phases, each timed by pytest's last line: the fast tests, the slow (training, packaging) ones,
# both on TEST_WORKERS processes (pytest-xdist), then the Ray/RLlib ones in their own venv
TEST_WORKERS ?= 2
test: $(STAMP) $(RAY_STAMP) $(DOCS_STAMP) $(PREBUILT)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) -m "not slow" --durations=10
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup -m slow --durations=10
	$(RAY_BIN)/python -m pytest -q tests/test_ray.py tests/test_env_api.py

sweep: $(RAY_STAMP)
	$(RAY_BIN)/python -m training.sweep --config ppo_residual --out runs/sweep

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/pip install -e ".[bench]"
	$(BIN)/python -m benchmarks.bench_env
	$(BIN)/python -m benchmarks.bench_scale --out docs/benchmarks

# the site (README, env docstring, docs/ pages, API reference) into site/; a warning fails it
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# the wheel, with the prebuilt kernels in it (build/ first removed: setuptools would ship a module
# deleted since from it, and the wheel's sources would no longer be the archive's)
wheel: $(STAMP) $(PREBUILT)
	rm -rf build
	$(BIN)/pip wheel --no-deps --no-build-isolation -w dist .

clean:
	rm -rf $(VENV) $(RAY_VENV) runs site dist build $(PREBUILT)
