# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO := demo_out
SHARED ?= ../shared

.PHONY: setup demo lint test test-fast clean train-demo eval-demo bench test-aarch64 cpp-aarch64

setup: $(STAMP)

# torch is pinned through constraints.txt (its CPU build, torch==2.13.0+cpu), not in pyproject.toml.
# Every extra, for the tests: the suite generates clips with the training generator (its skimage photographs
# included), runs ettrack-vot, the Ray runner, the OpenVINO backend and NNCF (the OpenVINO-native int8 model). Then
# the VOT toolkit's numba code is compiled into the environment once, as pip compiles bytecode (~50 s of CPU that
# the first long-term oracle test would otherwise pay inside make test's budget: scripts/warm_vot_numba.py).
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[export,dev,plot,vot,openvino,nncf,ray,train]'
	$(PY) scripts/warm_vot_numba.py
	touch $(STAMP)

# What the demo needs and no more: the runtime and the export extra (torch's CPU build, onnx). A venv that
# `make setup` already filled has it all: nothing is installed again.
DEMO_STAMP := $(VENV)/.demo-installed

$(DEMO_STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	if [ $(STAMP) -nt pyproject.toml ] && [ $(STAMP) -nt constraints.txt ]; then :; else \
		$(PY) -m pip install --quiet -c constraints.txt -e '.[export]'; fi
	touch $(DEMO_STAMP)

# The demo: export the demo weights shipped with ettrack (model/weights/ettrack_demo.pth, trained on
# synthetic data by `make train-demo`; ettrack-export's default when no checkpoint is given) and track
# the bundled clip runtime/data/orbit, which the training never saw.
demo: $(DEMO_STAMP)
	$(VENV)/bin/ettrack-export $(DEMO)/onnx
	$(VENV)/bin/ettrack-track --onnx $(DEMO)/onnx runtime/data/orbit \
		--output $(DEMO)/boxes.txt --json $(DEMO)/track.jsonl --output-video $(DEMO)/annotated.mp4
	@echo
	@echo "Demo done with ettrack's DEMO weights (trained on synthetic data only, not the authors' weights:"
	@echo "export the official E.T.Track checkpoint for real use: ettrack-export ckpt.pth out/)."
	@echo "  graphs + manifest: $(DEMO)/onnx/"
	@echo "  boxes:             $(DEMO)/boxes.txt"
	@echo "  per-frame JSON:    $(DEMO)/track.jsonl"
	@echo "  annotated video:   $(DEMO)/annotated.mp4"

# ruff (rules in pyproject.toml); `make test` runs it first.
lint: setup
	$(VENV)/bin/ruff check .

# Everything, on TEST_WORKERS pytest-xdist workers (default: one per core; each test file runs on one worker, and the
# run's exports, traces and C++ build are made once and shared: tests/once.py), the slowest 15 printed at the end,
# then the run's wall time against the budget of docs/testing.md (12 min on a quiet 2-core machine): a test added
# later must keep to it. pytest's exit status 5 (no tests collected) fails here like any other: a run that checked
# nothing is no pass.
TEST_WORKERS ?= $(shell nproc 2>/dev/null || echo 2)
TEST_BUDGET_S := 720
XDIST = -n $(TEST_WORKERS) --dist loadscope --no-loadscope-reorder
# tests/aarch64 runs under the emulator, in `make test-aarch64` of its own (it has its own time budget: docs/arm.md).
NO_ARM = --ignore=tests/aarch64

test: lint
	@start=$$(date +%s); \
	$(PY) -m pytest -q $(XDIST) $(NO_ARM) --durations=15 $(PYTEST_ARGS); rc=$$?; \
	took=$$(( $$(date +%s) - start )); \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests (exit 5): nothing was checked" >&2; fi; \
	if [ $$took -le $(TEST_BUDGET_S) ]; then verdict="within"; else verdict="OVER"; fi; \
	echo "make test: $$took s wall ($$((took / 60)) min $$((took % 60)) s) on $(TEST_WORKERS) workers, $$verdict the" \
		"$(TEST_BUDGET_S) s budget (docs/testing.md)"; \
	exit $$rc

# Demo weights that track: the three-stage synthetic-data recipe of ettrack.train.recipe (about
# 2.5 h on 2 CPU cores; a GPU is used when present), then held-out evaluation clips (a disjoint seed
# stream), the export and the tracker scored on them beside OpenCV's NanoTrack and VitTrack when
# ../shared/peers is there. Resumable: rerunning goes on from each stage's last checkpoint.
# The result is $(TRAIN_OUT)/ettrack_demo.pth; copy it to model/weights/ to make it the default.
TRAIN_OUT ?= demo_weights
TRAIN_THREADS ?= 2
TRAIN_STAMP := $(VENV)/.train-installed
PEERS := $(wildcard $(SHARED)/peers/nanotrack_backbone_sim.onnx)
PEER_ARGS := $(if $(PEERS),--peer nanotrack=$(SHARED)/peers --peer vittrack=$(SHARED)/peers,)

$(TRAIN_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[train]'
	touch $(TRAIN_STAMP)

train-demo: $(TRAIN_STAMP)
	$(PY) -m ettrack.train.recipe --out $(TRAIN_OUT) --threads $(TRAIN_THREADS)
	$(PY) -m ettrack.train.synthetic $(TRAIN_OUT)/eval_clips --count 8 --first-seed 1000 --frames 100
	$(VENV)/bin/ettrack-export $(TRAIN_OUT)/ettrack_demo.pth $(TRAIN_OUT)/onnx
	$(VENV)/bin/ettrack-eval --onnx $(TRAIN_OUT)/onnx --dataset $(TRAIN_OUT)/eval_clips --format otb \
		--results $(TRAIN_OUT)/eval --threads $(TRAIN_THREADS) $(PEER_ARGS)
	@echo
	@echo "Trained weights: $(TRAIN_OUT)/ettrack_demo.pth (float16; stage logs in $(TRAIN_OUT)/stage*/, figures: $(TRAIN_OUT)/eval/summary.md)"

# The README's accuracy figures for the demo weights: fp32 and int8 on the 8 held-out synthetic clips
# (seeds 1000-1007, a stream training never draws from), ../shared's otb_crossing and vot_bag, beside
# OpenCV's NanoTrack and VitTrack on the same frames. int8 is calibrated on runtime/data/orbit and a synthetic
# clip of another seed (2000), none of the evaluated clips. Reports: $(EVAL_OUT)/<set>/summary.md.
EVAL_OUT ?= eval_out

eval-demo: $(TRAIN_STAMP)
	$(PY) -m ettrack.train.synthetic $(EVAL_OUT)/data/synthetic --count 8 --first-seed 1000 --frames 100
	$(PY) -m ettrack.train.synthetic $(EVAL_OUT)/calibration --count 1 --first-seed 2000 --frames 100
	$(VENV)/bin/ettrack-export $(EVAL_OUT)/onnx --int8 --calibration runtime/data/orbit --calibration $(EVAL_OUT)/calibration/synth_02000
	$(PY) scripts/prepare_shared_eval.py $(EVAL_OUT)/data --shared $(SHARED) || true
	for set in synthetic:otb otb:otb vot:vot; do \
		d=$${set%%:*}; f=$${set##*:}; test -d $(EVAL_OUT)/data/$$d || continue; \
		$(VENV)/bin/ettrack-eval --onnx $(EVAL_OUT)/onnx --dataset $(EVAL_OUT)/data/$$d --format $$f \
			--results $(EVAL_OUT)/$$d --threads $(TRAIN_THREADS) $(PEER_ARGS) --no-progress || exit 1; \
		$(VENV)/bin/ettrack-eval --onnx $(EVAL_OUT)/onnx --dataset $(EVAL_OUT)/data/$$d --format $$f \
			--results $(EVAL_OUT)/$$d --threads $(TRAIN_THREADS) --precision int8 --name ettrack-int8 \
			--compare ettrack=$(EVAL_OUT)/$$d/ettrack $(PEER_ARGS) --no-progress || exit 1; \
	done

# The full benchmark: export the demo weights (trained, so the int8-vs-fp32 tracking figures mean something) with the
# int8 variant calibrated on runtime/data/orbit and, when present, otb_crossing; then every row on the shared bag
# clip (held out from calibration), a 10,000-frame soak and the peers.
BENCH := bench_out
BENCH_CKPT := model/weights/ettrack_demo.pth
BENCH_CALIB := --calibration runtime/data/orbit $(if $(wildcard $(SHARED)/data/otb_crossing),--calibration $(SHARED)/data/otb_crossing)
BENCH_CLIP := $(wildcard $(SHARED)/data/vot_bag/bag.avi)
BENCH_PEERS := $(if $(wildcard $(SHARED)/peers/nanotrack_backbone_sim.onnx),--peer nanotrack=$(SHARED)/peers --peer vittrack=$(SHARED)/peers/object_tracking_vittrack_2023sep.onnx)

bench: setup
	$(VENV)/bin/ettrack-export $(BENCH_CKPT) $(BENCH)/onnx --int8 $(BENCH_CALIB)
	$(VENV)/bin/ettrack-bench --onnx $(BENCH)/onnx --checkpoint $(BENCH_CKPT) $(if $(BENCH_CLIP),--clip $(BENCH_CLIP)) --soak 10000 $(BENCH_PEERS) \
		--json bench/results/latest.json --markdown bench/results/latest.md

# The edit loop (under 3 min): no exports, no wheel builds, no clusters (the tests marked slow, and every test
# that uses an export fixture: tests/conftest.py marks those).
test-fast: setup
	@$(PY) -m pytest -q $(XDIST) $(NO_ARM) -m "not slow" --durations=10 $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test-fast: pytest collected no tests (exit 5): nothing was checked" >&2; fi; \
	exit $$rc

clean:
	rm -rf $(DEMO) $(EVAL_OUT) build *.egg-info .pytest_cache

# The C++ runtime (cpp/, docs/cpp.md): libettrack and build/cpp/ettrack-track-cpp, configured against the OpenVINO
# wheel of the venv (its headers, libs and OpenVINOConfig.cmake). Needs cmake, g++ and the Debian packages
# libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-videoio-dev nlohmann-json3-dev.
# Install: cmake --install build/cpp --prefix PREFIX (library, headers, tool, find_package(ettrack) config).
.PHONY: cpp
CPP_BUILD := build/cpp
cpp: setup
	cmake -S cpp -B $(CPP_BUILD) -DCMAKE_BUILD_TYPE=Release \
		-DOpenVINO_DIR="$$($(PY) -c 'import openvino, os; print(os.path.join(os.path.dirname(openvino.__file__), "cmake"))')"
	cmake --build $(CPP_BUILD) -j2

# ARM (docs/arm.md): the same boxes on aarch64 as on x86, checked under qemu-user on this x86 machine. `cpp-aarch64`
# cross-builds the C++ tool (Debian's aarch64 g++, arm64 OpenCV/nlohmann-json unpacked into .aarch64/cpp/sysroot, the
# OpenVINO aarch64 wheel's CMake package); `test-aarch64` builds the emulated Python in .aarch64/python (Debian's arm64
# Python 3.11 and the aarch64 wheels pip resolves for the project's dependency lines; both kept between runs) and runs
# tests/aarch64: crops, fp32/int8 network parity, boxes against x86, OpenVINO on ARM, the C++ tool's boxes.
test-aarch64: setup
	bash scripts/aarch64/test.sh

cpp-aarch64: setup
	bash scripts/aarch64/cpp.sh
