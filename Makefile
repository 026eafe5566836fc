# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.hapose-setup
DEMO ?= demo
DEMO_STEPS ?= 200
HAPOSE := $(VENV)/bin/hapose

.PHONY: setup demo test lint bench clean-demo

$(STAMP): pyproject.toml scripts/setup.sh
	VENV=$(VENV) bash scripts/setup.sh
	touch $(STAMP)

setup: $(STAMP)

# The main job on an embedded default, no KITTI needed: simulate three short drives, preprocess
# them into a verified store, train the cpu preset briefly on two, predict the third and
# evaluate it against its GT (the table is printed; JSON and plots land in $(DEMO)/).
demo: $(STAMP)
	rm -rf $(DEMO)
	$(HAPOSE) simulate $(DEMO)/kitti --sequences 00-02 --frames 80 --seed 0
	$(HAPOSE) preprocess $(DEMO)/kitti $(DEMO)/store.zarr --config sim
	$(HAPOSE) inspect $(DEMO)/store.zarr --verify
	$(HAPOSE) train $(DEMO)/store.zarr $(DEMO)/run --preset cpu --steps $(DEMO_STEPS) --val-sequences 02
	$(HAPOSE) predict $(DEMO)/store.zarr $(DEMO)/run/checkpoints/last.pt $(DEMO)/pred --sequences 02
	$(HAPOSE) evaluate $(DEMO)/kitti $(DEMO)/pred --protocol all --json $(DEMO)/eval.json --plots $(DEMO)/plots

# The linter first (configured in pyproject.toml), then the suite.
lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: lint
	$(PY) -m pytest -q --durations=15

bench: $(STAMP)
	$(PY) benchmarks/preprocess.py

clean-demo:
	rm -rf $(DEMO)
