# Two commands on a fresh machine:  make demo   |   make test
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO_OUT ?= demo_output

.PHONY: demo test install clean-venv

# Only ever call the venv's python (-m pip, -m pytest): a venv's pip script can carry a stale shebang.
$(STAMP): pyproject.toml constraints.txt scripts/ensure_system_deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test,ray]'
	bash scripts/ensure_system_deps.sh $(PY)
	$(PY) -c "import gcl, lerobot, robosuite, mujoco, torch, torchcodec.decoders, rosbags, h5py" 2>/dev/null
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(PY) -m gcl.cli.main run --config gcl/configs/demo.toml --output $(DEMO_OUT)/reacher3
	$(PY) -m gcl.cli.main run --config gcl/configs/demo_vision.toml --output $(DEMO_OUT)/reach_visual

clean-venv:
	rm -rf $(VENV)
