# Two commands do all set-up on a fresh clone with Python 3.11: `make serve` and `make test`.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin
HOST ?= 127.0.0.1
PORT ?= 8000
# The robot image: podman or docker, whichever is here (ENGINE=docker to choose).
ENGINE ?= $(shell command -v podman 2>/dev/null || command -v docker 2>/dev/null)
IMAGE ?= rescnn-grasp:cpu
PYTHON_IMAGE ?= python:3.11-slim-bookworm
# The cpu image's platform: manylinux wheels a glibc-2.36 (bookworm) x86_64 CPython 3.11 accepts.
WHEEL_PLATFORMS := manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64

.PHONY: serve test lint format clean lock wheelhouse image image-test

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# The serving install: onnxruntime, numpy, OpenCV, FastAPI. No torch.
$(VENV)/.serve: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

# Everything: training/export (torch, pinned) and the test tools.
$(VENV)/.dev: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[train,dev,ros2]"
	touch $@ $(VENV)/.serve

serve: $(VENV)/.serve
	GRASP_HOST=$(HOST) GRASP_PORT=$(PORT) $(BIN)/grasp serve

lint: $(VENV)/.dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q

format: $(VENV)/.dev
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# Re-resolve the image's exact pins (requirements/serve-*.txt, build.txt) from pyproject.toml.
lock: | $(BIN)/python
	$(BIN)/python requirements/lock.py

# The cpu image's wheels, downloaded here for its platform: with them the image build needs no network.
wheelhouse: requirements/serve-cpu.txt requirements/build.txt | $(BIN)/python
	$(BIN)/python -m pip download --quiet --only-binary=:all: $(addprefix --platform ,$(WHEEL_PLATFORMS)) \
	  --python-version 3.11 --implementation cp --abi cp311 -d wheelhouse \
	  -r requirements/serve-cpu.txt -r requirements/build.txt

# podman needs --format docker to keep the HEALTHCHECK (OCI images drop it).
image:
	$(ENGINE) build $(if $(findstring podman,$(ENGINE)),--format docker) --target cpu \
	  --build-arg PYTHON_IMAGE=$(PYTHON_IMAGE) -t $(IMAGE) .

# Build the cpu image and check it for real: port, /readyz, /detect, health, user, graceful stop.
image-test: $(VENV)/.dev wheelhouse
	$(BIN)/python -m pytest -q -s -m image tests/image

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
