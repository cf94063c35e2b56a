# Quick start: `make demo` (simulated fleet on the fake driver) and `make test` (the whole suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The Kinect binding builds against Debian's libfreenect-dev; without it the Kinect tests skip.
# train: PyTorch (CPU) + onnx, for the tests that train the detector on a tiny subset.
EXTRAS := test,train$(shell pkg-config --exists libfreenect 2>/dev/null && echo ,kinect)
DEMO_OUT ?= demo-out

.PHONY: demo test lint-imports typecheck bench clean venv

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[$(EXTRAS)]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/qbotd demo --out $(DEMO_OUT)

test: lint-imports
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

# The import contracts of pyproject.toml (layers, independence) and no file-level import cycle.
lint-imports: $(STAMP)
	tools/lint-imports.sh
	$(BIN)/python tools/import_cycles.py

typecheck: $(STAMP)
	tools/typecheck.sh

bench: $(STAMP)
	$(BIN)/qbotd bench render
	$(BIN)/qbotd bench vision
	$(BIN)/qbotd bench loop

clean:
	rm -rf $(VENV) $(DEMO_OUT) build *.egg-info
