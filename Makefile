# Two commands do everything on a fresh machine:  `make demo`  and  `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
PROFILE ?= quick
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.dex-installed

.PHONY: demo test test-all lint bench clean-venv syslibs

# The system library open3d links against. Installed with apt-get when root, else a clear stop.
syslibs:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    (apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq libusb-1.0-0)) ; \
	  else \
	    echo "error: open3d needs the system library libusb-1.0.so.0; install the Debian/Ubuntu package 'libusb-1.0-0' (sudo apt-get install libusb-1.0-0)" >&2; exit 1; \
	  fi; \
	fi

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# torch first (CPU build by default), then the project with every dependency constrained to it.
$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PIP) install -q --upgrade pip
	$(PIP) install -q "$(TORCH_SPEC)"
	$(VENV)/bin/python -c "import torch; print('torch==' + torch.__version__.split('+')[0])" > $(VENV)/torch-constraint.txt
	$(PIP) install -q -c $(VENV)/torch-constraint.txt -e ".[test]"
	touch $(STAMP)

# The shipped laptop policy (results/, trained from the grasp prior): a few test episodes and one
# rendered episode (test instance 4, placement 0: one it opens), after the quick chain. Its test
# inits are the ones it recorded, found by content hash (they moved in results/ since).
SHIPPED_RUN ?= results/laptop/runs/grasp-0.zarr

demo: syslibs $(STAMP)
	$(VENV)/bin/dex run pipeline.toml --profile $(PROFILE)
	$(VENV)/bin/dex evaluate $(SHIPPED_RUN) --episodes-per-object 1 --overwrite --out out/shipped/laptop-grasp-eval.zarr
	$(VENV)/bin/dex show-episode $(SHIPPED_RUN) --instance 4 --placement-seed 0 --overwrite --out out/shipped/laptop-grasp-episode.gif

test: syslibs $(STAMP)
	$(VENV)/bin/python -m pytest -q -m "not slow"

test-all: syslibs $(STAMP)
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check stages tests bench

clean-venv:
	rm -rf $(VENV)
