# Two commands a new user needs: `make demo` and `make test`. Both create .venv if it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH := torch==2.13.0
# pip's index for torch, e.g. https://download.pytorch.org/whl/cpu for the CPU-only wheel (empty: pip's default)
TORCH_INDEX ?=
# optional extras: `make install EXTRAS=dev,ray` adds the Ray backend of `dataset generate`
EXTRAS ?= dev
DEMO_OUT ?= runs/demo

.PHONY: install demo test lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Install torch first, pinned, unless a torch is already there (a user's CUDA build is kept):
# an unpinned torch would pull a multi-GB CUDA wheel.
$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install --quiet $(TORCH) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/pip install --quiet -e ".[$(EXTRAS)]"
	touch $@

install: $(VENV)/.installed

demo: install
	$(BIN)/evonerf declutter --methods evonerf,oracle,label --captures early --scenes 1 --objects 3 --seed 0 --out $(DEMO_OUT)

test: install
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) runs .pytest_cache
