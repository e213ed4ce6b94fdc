# uavloc: two-command quick start (`make demo`, `make test`). Every target
# bootstraps the virtual environment it needs; nothing is installed by hand.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.uavloc-installed
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-slow lint typecheck lock bench bench-all sensitivity system venv clean figures docs-figures figures-system

# $(call debian_need,CHECK,PACKAGES,WHAT): run the shell test CHECK; if it fails, install PACKAGES
# with apt-get when root, otherwise print the exact command and fail.
define debian_need
	@if $(1); then :; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	  echo "uavloc: $(3) missing; installing Debian packages: $(2)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(2); \
	else \
	  echo "uavloc: $(3) missing. Install it with:"; \
	  echo "  sudo apt-get install $(2)"; exit 1; \
	fi
endef

# Debian packages that provide EGL + Mesa's software rasteriser for pyrender.
SYSTEM_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglu1-mesa

system:
	$(call debian_need,ldconfig -p | grep -q 'libEGL.so.1' && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1,$(SYSTEM_PKGS),EGL/Mesa software rendering)

# The packages come from requirements.lock (pinned: the golden checks depend on exact versions), the
# project itself without dependencies; pip check fails if pyproject.toml needs what the lock lacks
# (then: make lock).
$(STAMP): pyproject.toml requirements.lock
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.lock
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m pip check
	@touch $(STAMP)

# Refresh requirements.lock from pyproject.toml: a fresh environment resolves '.[test]' and is frozen.
LOCK_VENV := .lock-venv
lock:
	rm -rf $(LOCK_VENV) && $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install -q --upgrade pip
	$(LOCK_VENV)/bin/pip install -q -e '.[test]'
	{ echo "# The test environment, pinned: generated from pyproject.toml ('.[test]') by \`make lock\` on $$(date +%F)"; \
	  echo "# (Python $$($(LOCK_VENV)/bin/python -c 'import platform; print(platform.python_version())')). make venv / make test / .ci/run install exactly these."; \
	  $(LOCK_VENV)/bin/pip freeze --exclude-editable; } > requirements.lock
	rm -rf $(LOCK_VENV)

venv: system $(STAMP)

# The main job: the thesis flight, closed loop, headless, writing a recording (each demo replaces the last).
demo: venv
	$(VENV)/bin/uavloc run scenarios/thesis_orbit.yaml --out runs/demo --force

test: venv
	$(PY) -m pytest -q -n 2

test-slow: venv
	$(PY) -m pytest -q -m slow

# ruff's lint rules and its formatter ([tool.ruff] of pyproject.toml) over the whole tree; .ci/run runs
# it before the tests (`ruff format .` fixes what the format check finds).
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# mypy over the files of pyproject.toml ([tool.mypy] files: localization/, sim/roles.py, sim/loop.py,
# sim/world.py, sim/harness/resume.py); .ci/run runs it after the lint, before the tests.
typecheck: venv
	$(PY) -m mypy

# The issue's goal figures as ratios, under 5 minutes (benchmarks/bench_goals.py); bench-all: every benchmark.
bench: venv
	$(PY) -m benchmarks.bench_goals

bench-all: venv
	$(PY) -m benchmarks

sensitivity: venv
	$(VENV)/bin/uavloc sensitivity

# README figures from the native rerun viewer, headless: it renders with Vulkan, so it needs a
# Vulkan driver; Mesa's software one (lavapipe) is Debian's mesa-vulkan-drivers. Only this target
# needs it (not `system`).
FIGURES_PKGS := mesa-vulkan-drivers

figures-system:
	$(call debian_need,ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1,$(FIGURES_PKGS),a Vulkan driver for the headless rerun viewer)

# Fly `uavloc run thesis_orbit --duration 60 --out runs/figures` and screenshot its recording
# into runs/figures/rerun_viewer.png; docs-figures writes the README's copy, docs/img/rerun_viewer.png
# (a tracked file: commit it when it should change).
figures: venv figures-system
	$(VENV)/bin/uavloc figures --run-dir runs/figures

docs-figures: venv figures-system
	@echo "make docs-figures: writes the README's screenshots docs/img/rerun_viewer.png and report_first_screen.png (tracked in git)"
	$(VENV)/bin/uavloc figures --out docs/img --run-dir runs/figures
	$(call debian_need,command -v chromium >/dev/null,chromium,the headless browser for the report's screenshot)
	$(VENV)/bin/uavloc run thesis_orbit --duration 60 --out runs/report_shot --force --quiet
	$(VENV)/bin/uavloc report runs/report_shot --quiet
	chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1400,1100 \
	  --screenshot=docs/img/report_first_screen.png "file://$(CURDIR)/runs/report_shot/report.html"

clean:
	rm -rf runs .pytest_cache
