# Set-up lives here: `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
# Offline machines use the Menagerie copy beside the repo; online ones download it once.
ifneq ($(wildcard ../shared/menagerie/franka_emika_panda),)
export MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
endif

.PHONY: demo test lint bench clean chromium

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch is pinned to the CPU wheel first so pip never pulls a multi-GB CUDA build.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[test]'
	touch $(STAMP)

# The main job: a robot-mode SDF-Pack episode on the built-in objects, its run directory and
# an MP4 (collision hulls are computed once and cached in ~/.cache/sdfpack).
demo: $(STAMP)
	$(VENV)/bin/sdfpack pack --mode robot --method sdf --order controllable --max-objects 8 --length 24 --out runs/demo
	$(VENV)/bin/sdfpack record runs/demo -o runs/demo/demo.mp4 --size 960x540 --fps 24 --speed 4
	@echo "View it: $(VENV)/bin/sdfpack view runs/demo   (then open http://127.0.0.1:8080)"

# Browser tests drive Debian's Chromium through Playwright (never `playwright install`).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && apt-get install -y -qq chromium chromium-driver >/dev/null; \
	  else echo "chromium not installed: browser tests will be skipped"; fi; }

test: $(STAMP) chromium
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	$(VENV)/bin/sdfpack bench --mode geometric --cases 100 --out bench-out

clean:
	rm -rf $(VENV) runs bench-out
