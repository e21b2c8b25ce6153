# Two commands on a fresh machine: `make bench` and `make test`. Both set up first: `make bench` only what
# it needs (setup-bench: no test tools, no Ray, no ORB vocabulary); `make test` and the tables everything (setup).
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
CACHE ?= $(CURDIR)/.cache
export NGEL_CACHE := $(CACHE)
APT_PKGS := libusb-1.0-0 libgl1 libegl1 libopengl0 libsm6 libice6 libx11-6 libxext6
# headless browser check of the HTML report (tests/test_report.py): installed for make test only, not make bench
TEST_APT_PKGS := chromium
BENCH := $(BIN)/bench
# pip installs with --no-compile (byte-compiling every file of torch, open3d & co. was ~40 % of set-up); the
# modules a run imports are compiled once after install instead, with PYTHONDONTWRITEBYTECODE lifted for that
# one import (machines that set it would otherwise recompile them in every process).
PIP := $(BIN)/pip install -q --no-compile
# The list is what a run imports (no torch._dynamo: the mapper's own Adam, ngel/mapping/adam.py, does not
# import it as torch.optim's first optimiser did, ~900 modules with sympy), scipy.ndimage by the 7-Scenes colour
# registration, SSIM, marching cubes and evo's metrics by the evaluation, pandas and its pyarrow glue by
# `bench report` and the tables (skimage loads its submodules lazily: named by their module); the project's own modules are compiled
# whole (compileall).
WARM_IMPORTS := torch numpy scipy scipy.ndimage cv2 open3d skimage skimage.metrics._structural_similarity \
                skimage.measure._marching_cubes_lewiner pandas pyarrow.pandas_compat matplotlib yaml rich tqdm \
                colorama evo.core.trajectory evo.core.metrics evo.core.sync \
                ngel.slam bench.cli bench.runner bench.eval.evaluate bench.figures
WARM_IMPORTS_TEST := pytest ray

.PHONY: setup setup-bench apt apt-test venv assets assets-bench bench lint test test-fast table-replica table-tum \
        table-scannet table-runtime table-ablation-ft table-compare tables perf clean

setup: apt $(VENV)/.installed assets
setup-bench: apt $(VENV)/.installed-core assets-bench

apt-test:
	@$(MAKE) --no-print-directory apt APT_PKGS="$(TEST_APT_PKGS)"

apt:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

# the run's own dependencies (what make bench needs)
$(VENV)/.installed-core: pyproject.toml Makefile
	@command -v $(PY) >/dev/null || { echo "need $(PY) (Python 3.11)"; exit 1; }
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip >/dev/null
	$(PIP) torch==2.13.0
	$(PIP) -e .
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -c "import importlib; [importlib.import_module(m) for m in '$(WARM_IMPORTS)'.split()]"
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m compileall -q ngel bench
	@touch $@

# plus the test tools and Ray (make test, sweeps on Ray)
$(VENV)/.installed: $(VENV)/.installed-core
	$(PIP) -e '.[test,ray]'
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -c "import importlib; [importlib.import_module(m) for m in '$(WARM_IMPORTS_TEST)'.split()]"
	@touch $@

# C++ kernels into the cache (no-op when built; a failure is reported, not fatal) and the LPIPS weights
assets-bench: $(VENV)/.installed-core
	$(BIN)/python -m ngel.native
	$(BIN)/python -m bench.assets --cache $(CACHE) --only lpips-alex

# plus the ORB-SLAM3 vocabulary (trained here, ~2 min; runs with --tracker orb need it)
assets: $(VENV)/.installed assets-bench
	$(BIN)/python -m bench.assets --cache $(CACHE)

bench: setup-bench
	$(BENCH) run --overwrite --scene synthetic/default --tracker gt --mapper octree --out results/bench/synthetic_default
	$(BENCH) figure mesh results/bench/synthetic_default

# ruff and mypy (configured in pyproject.toml) before the tests
lint: setup
	$(BIN)/ruff check .
	$(BIN)/mypy

test: setup apt-test lint
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

TUM_SCENES := fr1_desk_snippet fr1_xyz_snippet fr1_desk fr2_xyz fr3_office
REPLICA_SCENES := room0 room1 room2 office0 office1 office2 office3 office4
SCANNET_SCENES := scene0000_00 scene0059_00 scene0106_00 scene0169_00 scene0181_00 scene0207_00

# Each table target runs what is present (a missing dataset is skipped with one line), then builds
# the table from the saved run folders. Replica falls back to the synthetic scene when absent.
table-replica: setup
	@for s in $(REPLICA_SCENES); do $(BENCH) run --overwrite --scene replica/$$s --tracker orb --mapper ngel --if-present --quiet >/dev/null || exit 1; done
	@if ls results/runs 2>/dev/null | grep -q '^replica_'; then $(BENCH) table replica; else \
	  echo "Replica not found (datasets/README.md): running the table on the synthetic scene instead (paper protocol: 100 random frames)"; \
	  $(BENCH) run --overwrite --scene synthetic/default --tracker orb --mapper ngel --set eval.every=0 --quiet --out results/runs/synthetic_default-orb-ngel && \
	  $(BENCH) table replica --synthetic; fi

table-tum: setup
	@for s in $(TUM_SCENES); do $(BENCH) run --overwrite --scene tum/$$s --tracker orb --mapper none --no-resample --if-present --quiet \
	  --out results/runs/tum_$$s-orb-none >/dev/null || exit 1; done
	$(BENCH) table tum

table-scannet: setup
	@for s in $(SCANNET_SCENES); do $(BENCH) run --overwrite --scene scannet/$$s --tracker orb --mapper none --if-present --quiet >/dev/null || exit 1; done
	$(BENCH) table scannet

table-runtime: setup
	$(BENCH) perf mapping --rays 1000
	$(BENCH) perf mapping --rays 5000
	$(BENCH) table runtime

# Methods side by side on synthetic/default with GT poses: our one-sub-map octree mapper vs TSDF fusion
# (Open3D voxel block grid, every frame) at 4, 2 and 1 cm. Reduced so that it fits a shared 2-core machine,
# the same for every row: the first 100 frames (10 keyframes), 5 random evaluation views (eval.every=0).
# Finished runs are not re-run; the table is built from the run folders.
COMPARE_DIR := results/compare
COMPARE_RUN := --scene synthetic/default --tracker gt --set dataset.frames=100 --set eval.n_random=5 \
               --set eval.every=0 --quiet
table-compare: setup
	@test -f $(COMPARE_DIR)/synthetic_default-gt-octree/metrics.json || \
	  $(BENCH) run $(COMPARE_RUN) --mapper octree --out $(COMPARE_DIR)/synthetic_default-gt-octree >/dev/null
	@for v in 4 2 1; do d=$(COMPARE_DIR)/synthetic_default-gt-tsdf$${v}cm; test -f $$d/metrics.json || \
	  $(BENCH) run $(COMPARE_RUN) --mapper tsdf --set mapper.tsdf.voxel_size=0.0$$v --out $$d >/dev/null || exit 1; done
	$(BENCH) table compare --runs $(COMPARE_DIR)

# Loop-closing ablation: Replica room0 (ORB-SLAM3) when present, else the synthetic loop scene with
# the drift-injecting tracker (configs/synthetic/loop.yaml). Finished sweep cells are not re-run.
table-ablation-ft: setup
	@if [ -d datasets/data/Replica/room0 ]; then \
	  $(BENCH) sweep --scenes replica/room0 --ablate none no-ft --tracker orb --mapper ngel --out results/sweeps/ablation-room0 --quiet && \
	  $(BENCH) table ablation-ft --runs results/sweeps/ablation-room0; \
	else echo "Replica room0 not found (datasets/README.md): running the loop-closing ablation on synthetic/loop instead"; \
	  $(BENCH) sweep --scenes synthetic/loop --ablate none no-ft no-adjust single-map --out results/sweeps/loop --quiet && \
	  $(BENCH) table ablation-ft --synthetic --runs results/sweeps/loop; fi

tables: table-replica table-tum table-scannet table-runtime table-ablation-ft

perf: setup
	$(BENCH) perf mapping --rays 1000
	$(BENCH) perf mapping --rays 5000

clean:
	rm -rf results/bench results/runs
