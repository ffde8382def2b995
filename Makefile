# percept: set-up, demo, tests and benchmarks on a fresh Debian/Ubuntu machine.
# Every target first installs what is missing: the Vulkan loader and Mesa's
# software Vulkan driver (lavapipe) when no Vulkan driver is present.

SHELL := /bin/bash
CARGO ?= cargo
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
PERCEPT := ./target/release/percept

FASHION_DIR := /usr/share/datasets/fashion-mnist

.PHONY: demo test lint lint-tools bench vulkan-driver toolchain fashion-mnist

# The main job: the adapter, the conformance suite on it, training the digits
# classifier on real data and evaluating it, FusionVAE with the shipped
# weights on the bundled MNIST digits (a results table and the Fig. 5.3
# picture), then PillarFlowNet with the shipped weights on the first 4 pairs
# of the simulated test split (the bundled simulator, fixed seeds): Tables
# 3.2-3.4 with the zero-flow and ICP baselines and a bird's-eye view; then
# MV6D with the shipped weights on 4 held-out fixcam scenes (the test split
# of the training set's generator run): Table 4.4's metrics with the
# single-view and late-fusion baselines (from the network trained on single
# views), and one scene's poses (BOP CSV and
# overlays); the MV6D fine-tuned on movingcam with 1-4 views on 4 of its
# held-out scenes, by view count; and SyMFM6D on 4 held-out symmovcam scenes
# (Table 4.6's columns: with and without the symmetry loss, 1 and 3 views,
# MV6D trained on the same scenes), Fig. 4.10's picture and one scene's poses.
demo: vulkan-driver toolchain
	$(CARGO) build --release --bin percept
	$(PERCEPT) info
	$(PERCEPT) conformance
	$(PERCEPT) train digits-mlp --out target/demo/digits-mlp.safetensors --metrics target/demo/digits-mlp.metrics.jsonl
	$(PERCEPT) eval digits-mlp --weights target/demo/digits-mlp.safetensors
	$(PERCEPT) eval fusionvae --weights weights/fusionvae-fusion-mnist.safetensors --images 40 --samples 4 \
	    --picture target/demo/fusionvae-fusion-mnist.png
	$(PERCEPT) synth-lidar --out target/demo/lidar-test --sequences 4 --frames 11 --seed 2 --first 100
	$(PERCEPT) eval pillarflownet --weights weights/pillarflownet-tiny.safetensors --data target/demo/lidar-test --max-pairs 4 \
	    --picture target/demo/pillarflownet-bev.png
	$(PERCEPT) synth-rgbd --out target/demo/fixcam --preset fixcam --scenes 300 --seed 0 --size 160x120 --only test \
	    --picture target/demo/mv6d-fixcam-scene.png
	$(PERCEPT) eval mv6d --weights weights/mv6d-tiny.safetensors --baseline-weights weights/mv6d-tiny-single.safetensors \
	    --data target/demo/fixcam --views 1,3 --max-scenes 4
	$(PERCEPT) pose --weights weights/mv6d-tiny.safetensors --scene target/demo/fixcam/test/000270 --views 0,1,2 \
	    --out target/demo/mv6d-pose
	$(PERCEPT) synth-rgbd --out target/demo/movingcam --preset movingcam --scenes 300 --seed 0 --size 160x120 --only test
	$(PERCEPT) eval mv6d --weights weights/mv6d-tiny-movingcam.safetensors --data target/demo/movingcam --views 1,2,4 --max-scenes 4
	$(PERCEPT) synth-rgbd --out target/demo/symmovcam --preset symmovcam --scenes 300 --seed 0 --size 160x120 --only test
	$(PERCEPT) eval symfm6d --weights weights/symfm6d-tiny.safetensors --plain-weights weights/symfm6d-tiny-plain.safetensors \
	    --mv6d-weights weights/mv6d-tiny-symmovcam.safetensors --data target/demo/symmovcam --views 3 --max-scenes 4 \
	    --picture target/demo/symfm6d-keypoints.png
	$(PERCEPT) pose --weights weights/symfm6d-tiny.safetensors --scene target/demo/symmovcam/test/000270 --views 0,1,2 \
	    --out target/demo/symfm6d-pose

# The lint gates, then the whole test suite (unit, integration, CLI, examples,
# README doctest).
test: vulkan-driver toolchain lint
	$(CARGO) test --release

# Formatting, clippy with warnings as errors, and no hand-written line over
# 120 characters (rustfmt cannot shorten strings and comments, so it is
# checked here).
RUST_SOURCES := src tests benches examples build.rs
lint: toolchain lint-tools
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets --quiet -- -D warnings
	@long=$$(find $(RUST_SOURCES) -name '*.rs' -print0 | xargs -0 awk 'length > 120 {print FILENAME ":" FNR ": " length " characters"}'); \
	if [ -n "$$long" ]; then echo "$$long"; echo "percept: lines over 120 characters (see above)" >&2; exit 1; fi

# rustfmt and clippy come with rustup's default profile; add them where a
# minimal profile left them out.
lint-tools:
	@if ! $(CARGO) fmt --version >/dev/null 2>&1 || ! $(CARGO) clippy --version >/dev/null 2>&1; then \
	  command -v rustup >/dev/null || { echo "percept: cargo fmt and cargo clippy are needed: install the rustfmt and clippy components" >&2; exit 1; }; \
	  echo "percept: adding the rustfmt and clippy components: rustup component add rustfmt clippy"; \
	  rustup component add rustfmt clippy; \
	fi

bench: vulkan-driver toolchain
	$(CARGO) build --release --bin percept
	$(PERCEPT) bench
	$(PERCEPT) bench --points
	$(CARGO) bench --bench kernels

# A Vulkan ICD manifest plus the loader (libvulkan.so.1) means a driver is there.
# (ls fails when either glob matches nothing, e.g. an empty /etc/vulkan/icd.d,
# so the test is whether it lists any manifest at all.)
vulkan-driver:
	@if ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json 2>/dev/null | grep -q . \
	    && /sbin/ldconfig -p | grep -q 'libvulkan.so.1'; then \
	  echo "percept: Vulkan driver present"; \
	else \
	  echo "percept: no Vulkan driver found; installing Mesa's software Vulkan driver (lavapipe): apt-get install mesa-vulkan-drivers libvulkan1"; \
	  command -v apt-get >/dev/null || { echo "percept: apt-get not found: install a Vulkan driver (e.g. Mesa lavapipe) and the Vulkan loader by hand" >&2; exit 1; }; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 >/dev/null && \
	  echo "percept: installed lavapipe"; \
	fi

# Fashion-MNIST (FusionFashion, FusionOcclusion): Debian's dataset-fashion-mnist (MIT).
fashion-mnist:
	@if [ -f $(FASHION_DIR)/train-images-idx3-ubyte.gz ]; then \
	  echo "percept: Fashion-MNIST present in $(FASHION_DIR)"; \
	else \
	  echo "percept: installing Fashion-MNIST: apt-get install dataset-fashion-mnist (31 MB)"; \
	  command -v apt-get >/dev/null || { echo "percept: apt-get not found: put the Fashion-MNIST IDX files in a directory and set PERCEPT_FASHION_MNIST" >&2; exit 1; }; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends dataset-fashion-mnist >/dev/null && \
	  echo "percept: installed Fashion-MNIST in $(FASHION_DIR)"; \
	fi

toolchain:
	@command -v $(CARGO) >/dev/null || { echo "percept: cargo not found: install Rust from https://rustup.rs" >&2; exit 1; }
