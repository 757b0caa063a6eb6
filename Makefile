# renderconf: set-up, the main job, the tests. Every target is idempotent: run it again and
# it only does what is missing.
#
#   make run    system packages, .venv, the package, the example renderer; then every case
#               on every target available here, compared with the reference: a report in
#               out/report/
#   make test   the same set-up; then ruff and the test suite
#   make bench  the reference benchmark (benchmarks/reference.py)

SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
OUT := out/report

# EGL/Mesa (llvmpipe) for the OpenGL cross-checks; python3-venv so that `python3 -m venv`
# works on a fresh Debian 12; chromium for the report's browser tests and the webgl target (Playwright drives it);
# a C compiler, cJSON and libpng for the example renderer in examples/renderers/; bubblewrap
# to sandbox external renderers (without it they run with weaker, reported isolation);
# the Vulkan loader and Mesa's lavapipe for the wgpu target.
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libopengl0 libosmesa6 python3-venv chromium libllvm19 \
	gcc libc6-dev make libcjson-dev libpng-dev pkg-config bubblewrap \
	libvulkan1 mesa-vulkan-drivers

# Private caches: Mesa, Chromium and Blender write there, never to $HOME.
CACHE := $(CURDIR)/.cache
export XDG_CACHE_HOME := $(CACHE)/xdg
export XDG_RUNTIME_DIR := $(CACHE)/runtime
export COLOUR_SCIENCE__FILTER_USAGE_WARNINGS := True

.PHONY: help setup system examples run test bench clean

help:
	@echo "make setup  system packages, .venv, the package and the example renderer only"
	@echo "make run    set up, run every case on every available target, report in $(OUT)/"
	@echo "make test   set up and run ruff and the tests"
	@echo "make bench  run the reference benchmark"

setup: system $(STAMP) examples blender | dirs

# (a) system packages: checked with dpkg every time (fast); apt-get only when one is missing.
system:
	@if ! command -v dpkg >/dev/null 2>&1; then \
	  echo "make: no dpkg here (not Debian/Ubuntu); install EGL/Mesa yourself:" \
	       "$(APT_PACKAGES)" >&2; exit 0; \
	fi; \
	missing=""; \
	for p in $(APT_PACKAGES); do \
	  dpkg -s "$$p" >/dev/null 2>&1 || missing="$$missing $$p"; \
	done; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" -ne 0 ]; then \
	  echo "make: missing system packages:$$missing" >&2; \
	  echo "make: run this, then make again:" >&2; \
	  echo "  sudo apt-get update && sudo apt-get install -y --no-install-recommends$$missing" >&2; \
	  exit 1; \
	fi; \
	echo "make: installing system packages:$$missing"; \
	DEBIAN_FRONTEND=noninteractive apt-get update -qq; \
	DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing

# (b) the virtual environment, only when it is missing.
$(VENV)/bin/python: | system
	$(PYTHON) -m venv $(VENV)

# (c) the package and its dev extras, only when pyproject.toml is newer than the stamp.
$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev,cluster]'
	$(VENV)/bin/python -m pip install --quiet 'pyrender==0.1.45' && $(VENV)/bin/python -m pip install --quiet 'PyOpenGL==3.1.10'  # README.md's recipe: pyrender pins PyOpenGL 3.1.0 (no EGL devices, no OSMesa); 3.1.10 over it, pip warns harmlessly
	touch $@

# (d) the example renderer and its wrong variants (examples/renderers/build/), only what
# is out of date.
examples: | system
	@$(MAKE) --no-print-directory -C examples/renderers

# (e) Blender (bpy 5.0.1) in an environment of its own: bpy needs Python 3.11 and numpy < 2,
# the suite's .venv has numpy 2. The Blender targets run it as a worker process; when it
# cannot be built they are unavailable and say why (renderconf doctor).
BLENDER_VENV := .venv-blender
BLENDER_STAMP := $(BLENDER_VENV)/.installed
BLENDER_PYTHON ?= $(PYTHON)

.PHONY: blender
blender: $(BLENDER_STAMP)

$(BLENDER_STAMP):
	@if ! $(BLENDER_PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then \
	  echo "make: bpy 5.0.1 needs Python 3.11 ($(BLENDER_PYTHON) is not); set" \
	       "BLENDER_PYTHON=python3.11 to build $(BLENDER_VENV); the Blender targets stay" \
	       "unavailable" >&2; exit 0; \
	fi; \
	if $(BLENDER_PYTHON) -m venv $(BLENDER_VENV) \
	   && $(BLENDER_VENV)/bin/python -m pip install --quiet 'bpy==5.0.1' 'numpy<2'; then \
	  touch $@; \
	else \
	  echo "make: could not build $(BLENDER_VENV); the Blender targets are unavailable" >&2; \
	fi

.PHONY: dirs
dirs:
	@mkdir -p $(XDG_CACHE_HOME) $(XDG_RUNTIME_DIR) && chmod 700 $(XDG_RUNTIME_DIR)

run: setup
	$(VENV)/bin/renderconf run -o $(OUT)

test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest -n 2 --dist loadgroup

bench: setup
	$(VENV)/bin/python benchmarks/reference.py

clean:
	rm -rf out .cache .pytest_cache .ruff_cache
