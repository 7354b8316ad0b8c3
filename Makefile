# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO := demo_out

.PHONY: setup demo test test-fast clean train-demo bench

setup: $(STAMP)

# torch is pinned through constraints.txt (the CPU build on these machines' disk), not in pyproject.toml.
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[export,dev,plot,vot]'
	touch $(STAMP)

demo: setup
	$(PY) scripts/make_random_checkpoint.py $(DEMO)/untrained_random.pth
	$(VENV)/bin/ettrack-export $(DEMO)/untrained_random.pth $(DEMO)/onnx
	$(VENV)/bin/ettrack-track --onnx $(DEMO)/onnx demo/orbit \
		--output $(DEMO)/boxes.txt --json $(DEMO)/track.jsonl --output-video $(DEMO)/annotated.mp4
	@echo
	@echo "Demo done (UNTRAINED random weights: the boxes show the pipeline working, not real tracking)."
	@echo "  graphs + manifest: $(DEMO)/onnx/"
	@echo "  boxes:             $(DEMO)/boxes.txt"
	@echo "  per-frame JSON:    $(DEMO)/track.jsonl"
	@echo "  annotated video:   $(DEMO)/annotated.mp4"

test: setup
	$(PY) -m pytest -q

# Demo weights that track: the synthetic-data recipe of ettrack.model.train (batch 16 x 1000 steps, about
# 1.5-2 h on 2 CPU cores, see model/train/train.py; a GPU is used when present). Resumable: rerunning
# goes on from the last checkpoint in $(TRAIN_OUT).
# Then: evaluation clips from a disjoint seed, export, and the tracker scored on them.
TRAIN_OUT ?= demo_weights
TRAIN_STEPS ?= 1000
TRAIN_BATCH ?= 16
TRAIN_THREADS ?= 2
TRAIN_STAMP := $(VENV)/.train-installed

$(TRAIN_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[train]'
	touch $(TRAIN_STAMP)

train-demo: $(TRAIN_STAMP)
	$(PY) -m ettrack.model.train.train --out $(TRAIN_OUT) --steps $(TRAIN_STEPS) --batch-size $(TRAIN_BATCH) \
		--threads $(TRAIN_THREADS) --seed 0
	$(PY) -m ettrack.model.train.synthetic $(TRAIN_OUT)/eval_clips --count 8 --first-seed 1000 --frames 100
	$(VENV)/bin/ettrack-export $(TRAIN_OUT)/weights.pth $(TRAIN_OUT)/onnx
	$(VENV)/bin/ettrack-eval --onnx $(TRAIN_OUT)/onnx --dataset $(TRAIN_OUT)/eval_clips --format otb \
		--results $(TRAIN_OUT)/eval --threads $(TRAIN_THREADS)
	@echo
	@echo "Trained weights: $(TRAIN_OUT)/weights.pth (log: train_log.json, figures: summary.json, eval/summary.md)"

# The full benchmark: export the fixture checkpoint (random weights, the official architecture) with the
# int8 variant calibrated on demo/orbit and, when present, otb_crossing; then every row on the shared bag
# clip (held out from calibration), a 10,000-frame soak and the peers.
SHARED ?= ../shared
BENCH := bench_out
BENCH_CKPT := $(if $(wildcard $(SHARED)/fixtures/ref_ckpt.pth),$(SHARED)/fixtures/ref_ckpt.pth,$(BENCH)/untrained_random.pth)
BENCH_CALIB := --calibration demo/orbit $(if $(wildcard $(SHARED)/data/otb_crossing),--calibration $(SHARED)/data/otb_crossing)
BENCH_PEERS := $(if $(wildcard $(SHARED)/peers/nanotrack_backbone_sim.onnx),--peer nanotrack=$(SHARED)/peers --peer vittrack=$(SHARED)/peers/object_tracking_vittrack_2023sep.onnx)

bench: setup
	test -f $(BENCH_CKPT) || $(PY) scripts/make_random_checkpoint.py $(BENCH_CKPT)
	$(VENV)/bin/ettrack-export $(BENCH_CKPT) $(BENCH)/onnx --int8 $(BENCH_CALIB)
	$(VENV)/bin/ettrack-bench --onnx $(BENCH)/onnx --checkpoint $(BENCH_CKPT) --soak 10000 $(BENCH_PEERS) \
		--json bench/results/latest.json --markdown bench/results/latest.md

test-fast: setup
	$(PY) -m pytest -q -m "not slow"

clean:
	rm -rf $(DEMO) build *.egg-info .pytest_cache
