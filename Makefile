# ipet — one command to set up and run everything on a fresh machine.
#   make demo    install what is missing, build, run the pipeline on a synthetic session
#   make test    install what is missing, run every Rust and Python test
SHELL := /bin/bash
.ONESHELL:
.SHELLFLAGS := -eu -o pipefail -c

VENV      ?= .venv
PYTHON    ?= python3
PY        := $(VENV)/bin/python
CARGO     ?= cargo
DEMO_OUT  ?= demo-out
IPET      := target/release/ipet

.PHONY: all setup setup-system setup-python build test test-rust test-python demo lint fmt clean bench-synth bench-triangulate

all: build

## System packages (Debian/Ubuntu): ffmpeg for videos and sync.
setup-system:
	@if ! command -v $(CARGO) >/dev/null 2>&1; then \
	  echo "error: cargo not found; install Rust with rustup (https://rustup.rs) and re-run make" >&2; exit 1; fi
	@if ! command -v ffmpeg >/dev/null 2>&1 || ! command -v ffprobe >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing ffmpeg (apt-get)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null; \
	  else \
	    echo "error: ffmpeg/ffprobe not found; install them: sudo apt-get install ffmpeg (or brew install ffmpeg)" >&2; exit 1; \
	  fi; \
	fi

## Python virtual environment with python-train and its test dependencies (pinned).
$(VENV)/.installed: python-train/pyproject.toml
	@if [ ! -x $(PY) ]; then $(PYTHON) -m venv $(VENV); fi
	$(PY) -m pip install -q -e 'python-train[test]'
	touch $@

setup-python: $(VENV)/.installed

setup: setup-system setup-python

build: setup-system
	$(CARGO) build --release --workspace

test-rust: setup-system
	$(CARGO) test --workspace --release

test-python: setup-python build
	IPET_BIN=$(abspath $(IPET)) $(PY) -m pytest -q python-train/tests

test: setup lint test-rust test-python
	@echo "all tests passed"

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

fmt:
	$(CARGO) fmt --all

demo: setup build
	@rm -rf $(DEMO_OUT)
	$(IPET) synth --out $(DEMO_OUT)/dataset --sessions 2 --seconds 10 --seed 1
	@echo
	$(IPET) triangulate $(DEMO_OUT)/dataset/sessions/s0001 --stages dlt,robust,rts,refine
	@echo
	@echo "demo outputs:"
	@echo "  dataset        $(DEMO_OUT)/dataset/dataset.toml"
	@echo "  sessions       $(DEMO_OUT)/dataset/sessions/<id>/ (session.toml, calibration.toml, keypoints2d/, masks/, audio.wav, gt/)"
	@echo "  triangulation  $(DEMO_OUT)/dataset/sessions/s0001/triangulated/dog.npz, dog.csv, dog_report.toml"

bench-synth: build
	bash scripts/bench_synth.sh

bench-triangulate: build
	bash scripts/bench_triangulate.sh

clean:
	rm -rf target $(VENV) $(DEMO_OUT)
