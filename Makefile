# Two commands set everything up: `make demo` and `make test`.
# Both (re)build .venv when it is missing or older than pyproject.toml.
#
# torch is pinned here and only here. The default is the CPU wheel these
# machines carry; a GPU user overrides it, e.g.
#   make test TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu126"
PYTHON ?= python3
TORCH  ?= torch==2.13.0
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# The oldest onnxruntime the registry offers for Python 3.11: the exported models are
# tested against it (tests/test_onnx_compat.py) in a venv holding only it and numpy.
ORT_MIN     ?= 1.15.0
ORT_VENV    := .venv-ort-min
ORT_STAMP   := $(ORT_VENV)/.installed

# Blender (the bpy module, Python 3.11 only) renders a shared mesh whose multilayer EXR goes through the
# mesh-free path: its own venv, never the project's. Skips with the reason where bpy cannot be installed.
BLENDER_VENV  := .venv-blender
BLENDER_STAMP := $(BLENDER_VENV)/.installed
PYTHON311     ?= python3.11

.PHONY: demo test test-fast test-numerics test-blender lint docs docs-performance package readme check bench bench-quick bench-gpu bench-compare ort-min venv clean

$(STAMP): pyproject.toml Makefile
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e ".[test]"
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/arelief render -o arelief-demo.png

test: $(STAMP) ort-min
	$(PY) -m pytest -q tests
	$(PY) -m pytest -q --doctest-modules torch_arelief -p no:cacheprovider

# The quick tier (docs/contributing.md): the unit-level test files, less the tests marked gl, browser or slow
# (markers registered in pyproject.toml). Chosen from one timed run of every unmarked test (2026-12-22, 2 cores
# at a load average of 9: 1068 tests in 31 min): the files under 0.5 s a test. make test runs everything.
FAST_MARKERS ?= not gl and not browser and not slow
FAST_TESTS ?= animation arm batch camera cel checks cli compose curvature defaults docs errors gbuffer \
              geometry_cache imageio mesh packaging pipeline precision refine relief scene studio_server styles
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "$(FAST_MARKERS)" -p no:cacheprovider $(patsubst %,tests/test_%.py,$(FAST_TESTS))

# ruff (lint and format) and mypy, configured in pyproject.toml. On a tree formatted by `ruff format`
# and fixed by `ruff check --fix` this passes; new findings fail it.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# The docs site (Sphinx + MyST, warnings are errors) into docs/_build/html. The performance page is
# generated from benchmarks/*.json: `make docs-performance` rewrites it, `make docs` fails when it is stale.
docs: $(STAMP)
	$(PY) -m benchmarks.docs_page --check docs/guides/performance.md
	$(PY) -m sphinx -W --keep-going -b html -q docs docs/_build/html

docs-performance: $(STAMP)
	$(PY) -m benchmarks.docs_page docs/guides/performance.md

# The wheel carries its data (studio page, shaders, GLSL, py.typed, entry point, licence) and the
# metadata is one version, MIT, cited: tests/test_packaging.py builds the wheel and looks.
package: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider tests/test_packaging.py

# The front page: at most 300 lines, its example runs, its links and pictures resolve.
readme: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider tests/test_readme.py

# Everything CI runs before the whole suite.
check: lint docs readme package test-fast

# The floating-point tolerance tests (marker `numerics`) again under the CPU kernels other machines
# pick: ATen's scalar (default) and AVX2 paths, whatever this CPU is (make test covers the native one),
# so an AVX-512 machine catches what an AVX2 one would hit. Each bound is derived in its test's docstring.
NUMERICS_CAPS ?= default avx2
test-numerics: $(STAMP)
	@set -e; for cap in $(NUMERICS_CAPS); do \
	  echo "test-numerics: ATEN_CPU_CAPABILITY=$$cap"; \
	  ATEN_CPU_CAPABILITY=$$cap $(PY) -m pytest -q -m numerics -p no:cacheprovider tests; \
	done

# Never fails the build: offline, the compatibility test skips and says why.
$(ORT_STAMP): Makefile
	@($(PYTHON) -m venv $(ORT_VENV) && \
	  $(ORT_VENV)/bin/python -m pip install -q --retries 1 --timeout 20 --no-deps "onnxruntime==$(ORT_MIN)" "numpy<2" && \
	  touch $(ORT_STAMP)) || (rm -rf $(ORT_VENV); \
	  echo "ort-min: could not install onnxruntime==$(ORT_MIN); tests/test_onnx_compat.py will skip")

ort-min: $(ORT_STAMP)

$(BLENDER_STAMP): pyproject.toml Makefile
	@($(PYTHON311) -m venv $(BLENDER_VENV) && \
	  $(BLENDER_VENV)/bin/python -m pip install -q $(TORCH) && \
	  $(BLENDER_VENV)/bin/python -m pip install -q -e ".[test,blender]" && \
	  touch $(BLENDER_STAMP)) || (rm -rf $(BLENDER_VENV); \
	  echo "test-blender: could not build $(BLENDER_VENV) with bpy (it needs Python 3.11 and the bpy wheel)")

# tests/test_blender.py in the Blender venv (its bpy test skips with the reason without bpy), then the dated
# measurement: benchmarks/blender_results.json and the recipe's picture.
test-blender: $(BLENDER_STAMP)
	@if test -x $(BLENDER_VENV)/bin/python; then \
	  $(BLENDER_VENV)/bin/python -m pytest -q -rs tests/test_blender.py && \
	  $(BLENDER_VENV)/bin/python -m benchmarks.bench_blender --out benchmarks/blender_results.json \
	    --figure docs/images/blender_bunny.png; \
	else $(PY) -m pytest -q -rs tests/test_blender.py; fi

bench: $(STAMP)
	$(PY) -m benchmarks.run

# Before/after ratios of the hot paths (cel 1024^2 fused, onnxruntime, S) against a revision, from one
# alternating run: make bench-compare BASE=<rev>
BASE ?= HEAD~1
bench-compare: $(STAMP)
	$(PY) -m benchmarks.compare --base $(BASE)

bench-quick: $(STAMP)
	$(PY) -m benchmarks.run --quick

# Every GPU measurement in one script (a few minutes); skips with the reason without CUDA.
bench-gpu: $(STAMP)
	$(PY) -m benchmarks.run --device cuda

clean:
	rm -rf $(VENV) $(ORT_VENV) $(BLENDER_VENV) build dist *.egg-info arelief-demo.png docs/_build
