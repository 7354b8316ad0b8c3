# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO := demo_out

.PHONY: setup demo test test-fast clean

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

test-fast: setup
	$(PY) -m pytest -q -m "not slow"

clean:
	rm -rf $(DEMO) build *.egg-info .pytest_cache
