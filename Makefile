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
VIEWER_APT := mesa-vulkan-drivers libvulkan1 libegl1 libegl-mesa0 libgl1-mesa-dri xvfb x11-apps imagemagick libxkbcommon-x11-0 libxcursor1 libxrandr2 libxi6 libx11-xcb1

.PHONY: test-rust-tch bench-generate all setup setup-system setup-python build test test-rust test-python demo lint fmt clean bench-synth bench-triangulate bench-fit bench-render bench-sync train-small train-medium tables-small tables-medium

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
	@# viewer (ipet view / render): Mesa software Vulkan + GL/EGL for headless rendering, Xvfb for the window test
	@VIEWER_PKGS="$(VIEWER_APT)"; missing=""; \
	if command -v dpkg-query >/dev/null 2>&1; then \
	  for p in $$VIEWER_PKGS; do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; done; \
	  if [ -n "$$missing" ]; then \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	      echo "installing$$missing (apt-get)"; \
	      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	    else \
	      echo "error: missing packages for ipet view/render:$$missing; install them: sudo apt-get install$$missing" >&2; exit 1; \
	    fi; \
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

test-rust: setup-system setup-python
	$(CARGO) test --workspace --release

## The libtorch backend of ipet generate (cargo feature `tch`), built against the venv's
## torch 2.13.0 (tch 0.26 needs exactly that version; never tch's download feature): lint of
## the feature build, then its tests (parity with the ort backend, broken TorchScript files).
TCH_ENV := LIBTORCH_USE_PYTORCH=1 PATH="$(abspath $(VENV))/bin:$$PATH"
test-rust-tch: setup-system setup-python
	$(TCH_ENV) $(CARGO) clippy --release -p ipmg-infer --features tch --all-targets -- -D warnings
	$(TCH_ENV) $(CARGO) clippy --release -p ipet --features tch -- -D warnings
	$(TCH_ENV) $(CARGO) test --release -p ipmg-infer --features tch

test-python: setup-python build
	IPET_BIN=$(abspath $(IPET)) $(PY) -m pytest -q python-train/tests

test: setup lint test-rust test-rust-tch test-python
	@echo "all tests passed"

lint: setup-python
	$(PYTHON) scripts/check_layering.py
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check python-train scripts
	$(VENV)/bin/ruff format --check python-train scripts

fmt:
	$(CARGO) fmt --all

demo: setup build
	@rm -rf $(DEMO_OUT)
	@# Mesa (lavapipe) warns without a private runtime dir; give it one when the session has none.
	export XDG_RUNTIME_DIR=$${XDG_RUNTIME_DIR:-$$(mktemp -d)}
	$(IPET) synth --out $(DEMO_OUT)/dataset --sessions 2 --seconds 10 --seed 1
	@echo
	$(IPET) triangulate $(DEMO_OUT)/dataset/sessions/s0001 --stages dlt,robust,rts,refine
	@echo
	$(IPET) fit $(DEMO_OUT)/dataset/sessions/s0001
	@echo
	$(IPET) render $(DEMO_OUT)/dataset/sessions/s0001 --layers gt,triangulated --frames 0,30,60 --out $(DEMO_OUT)/fig.png
	$(IPET) render $(DEMO_OUT)/dataset/sessions/s0001 --layers triangulated --focus dog --frames 0,30,60 --out $(DEMO_OUT)/dog.png
	@echo
	$(IPET) generate --model models/ipmg-small --human $(DEMO_OUT)/dataset/sessions/s0001 --samples 2 --seed 1
	@echo
	$(IPET) -q synth --out $(DEMO_OUT)/videos --sessions 1 --seconds 4 --seed 1 --videos
	$(IPET) sync $(DEMO_OUT)/videos/sessions/s0001
	@echo
	@echo "demo outputs:"
	@echo "  dataset        $(DEMO_OUT)/dataset/dataset.toml"
	@echo "  sessions       $(DEMO_OUT)/dataset/sessions/<id>/ (session.toml, calibration.toml, keypoints2d/, masks/, audio.wav, gt/)"
	@echo "  triangulation  $(DEMO_OUT)/dataset/sessions/s0001/triangulated/dog.npz, dog.csv, dog_report.toml"
	@echo "  fit            $(DEMO_OUT)/dataset/sessions/s0001/fit/dog.npz, dog.glb (skinned, animated; Blender/three.js), dog.bvh, dog_report.toml"
	@echo "  figure         $(DEMO_OUT)/fig.png (ipet render: gt + triangulated at frames 0, 30, 60)"
	@echo "  dog figure     $(DEMO_OUT)/dog.png (ipet render --focus dog: the triangulated dog filling its tiles)"
	@echo "  generated      $(DEMO_OUT)/dataset/sessions/s0001/generated/ipmg.npz (ipet generate: 2 dog-motion samples from the human motion + audio, models/ipmg-small)"
	@echo "  sync           $(DEMO_OUT)/videos/sessions/s0001/sync.toml (ipet sync: 12 cameras by timecode + glasses by clap; truth in gt/sync.toml)"

bench-fit: build setup-python
	bash scripts/bench_fit.sh

bench-generate: build setup-python
	bash scripts/bench_generate.sh

bench-sync: build
	bash scripts/bench_sync.sh

bench-synth: build
	bash scripts/bench_synth.sh

bench-triangulate: build
	bash scripts/bench_triangulate.sh

bench-render: build
	bash scripts/bench_render.sh

## Reproduce the committed models/ipmg-small (python-train, config `small`; ~30 min on 2 busy cores).
TRAIN_OUT ?= out/train-small
train-small: setup-python build
	$(IPET) -q synth --out $(TRAIN_OUT)/data --sessions 48 --seconds 20 --seed 7 --cameras 2
	nice -n 10 $(VENV)/bin/ipmg train --config small --data $(TRAIN_OUT)/data --out $(TRAIN_OUT)/run --threads 1
	$(VENV)/bin/ipmg export --run $(TRAIN_OUT)/run --out models/ipmg-small
	@echo "model bundle: models/ipmg-small (run folder: $(TRAIN_OUT)/run)"

## The committed medium bundle: 161 x 60 s synthetic sessions (the paper's count), config
## `medium`, then the bundle; the run ends with `ipmg eval reaction` on its val sessions and on
## a fresh synthetic set of another seed (reaction.md in the run folder and the bundle).
MEDIUM_OUT ?= out/train-medium
train-medium: setup-python build
	$(IPET) -q synth --out $(MEDIUM_OUT)/data --sessions 161 --seconds 60 --fps 30 --seed 11 --cameras 2
	nice -n 10 $(VENV)/bin/ipmg train --config medium --data $(MEDIUM_OUT)/data --out $(MEDIUM_OUT)/run --threads 2
	$(IPET) -q synth --out $(MEDIUM_OUT)/fresh --sessions 40 --seconds 60 --fps 30 --seed 99 --cameras 2
	$(VENV)/bin/ipmg eval reaction --data $(MEDIUM_OUT)/fresh --split all --run $(MEDIUM_OUT)/run --classifier $(MEDIUM_OUT)/run/behaviour.pt --config medium --val-stride 150 --out $(MEDIUM_OUT)/run/fresh --threads 2
	$(VENV)/bin/ipmg export --run $(MEDIUM_OUT)/run --out models/ipmg-medium
	@echo "model bundle: models/ipmg-medium (run folder: $(MEDIUM_OUT)/run)"

## Regenerate python-train/results/ (Tables 3, 4, 5, 8 on synthetic data, config `small`).
TABLES_OUT ?= out/tables-small
tables-small: setup-python build
	$(IPET) -q synth --out $(TABLES_OUT)/data --sessions 65 --seconds 20 --seed 1 --cameras 2
	nice -n 10 $(VENV)/bin/ipmg tables --data $(TABLES_OUT)/data --out $(TABLES_OUT)/run --config small --threads 1
	@echo "tables: $(TABLES_OUT)/run/tables.md (copy tables.md/tables.json to python-train/results/ to update them)"

## Tables 3/4/5/8 and R on the medium config (the paper's 161 x 60 s sessions; every row trained
## from scratch: ~5 h on 2 cores). Row by row with --resume, so an interrupted run goes on from
## the last finished row (`make tables-medium` again), then one scoring pass.
TABLES_MEDIUM_OUT ?= out/tables-medium
TABLES_MEDIUM_ROWS = ipmg ipmg_no_audio ipmg_body_only ipmg_hand_only seq2seq dit ipmg_no_petvae petvae_no_bone
tables-medium: setup-python build
	test -f $(TABLES_MEDIUM_OUT)/data/dataset.toml || $(IPET) -q synth --out $(TABLES_MEDIUM_OUT)/data --sessions 161 --seconds 60 --fps 30 --seed 11 --cameras 2
	for r in $(TABLES_MEDIUM_ROWS); do nice -n 10 $(VENV)/bin/ipmg tables --data $(TABLES_MEDIUM_OUT)/data --out $(TABLES_MEDIUM_OUT)/run --config medium --threads 2 --resume --only $$r || exit 1; done
	nice -n 10 $(VENV)/bin/ipmg tables --data $(TABLES_MEDIUM_OUT)/data --out $(TABLES_MEDIUM_OUT)/run --config medium --threads 2 --resume
	@echo "tables: $(TABLES_MEDIUM_OUT)/run/tables.md"

clean:
	rm -rf target $(VENV) $(DEMO_OUT)
