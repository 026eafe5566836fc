# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.hapose-setup
DEMO ?= demo
DEMO_STEPS ?= 200
HAPOSE := $(VENV)/bin/hapose

.PHONY: setup demo demo-train test lint typecheck bench clean-demo

$(STAMP): pyproject.toml scripts/setup.sh
	VENV=$(VENV) bash scripts/setup.sh
	touch $(STAMP)

setup: $(STAMP)

# The main job on an embedded default, no KITTI and no training needed: simulate a drive (a
# seed the bundled model never saw) that comes back over a street it drove, preprocess it with
# the default preset into a verified store, estimate its poses with the bundled model alone,
# refined (--refine icp) without and with loop closure, run kiss-icp beside them, and compare
# the four against GT: the table is printed; report.md, report.png, the refined run's quality
# plot and a render of one window land in $(DEMO)/.
demo: $(STAMP)
	rm -rf $(DEMO)
	$(HAPOSE) simulate $(DEMO)/kitti --sequences 00 --frames 800 --seed 121 --revisits 1
	$(HAPOSE) preprocess $(DEMO)/kitti $(DEMO)/store.zarr
	$(HAPOSE) inspect $(DEMO)/store.zarr --verify
	$(HAPOSE) predict $(DEMO)/store.zarr $(DEMO)/hapose
	$(HAPOSE) predict $(DEMO)/store.zarr $(DEMO)/hapose-icp --refine icp --loops off
	$(HAPOSE) predict $(DEMO)/store.zarr $(DEMO)/hapose-loops --refine icp
	$(HAPOSE) baseline kiss-icp $(DEMO)/kitti $(DEMO)/kiss-icp --no-kitti-correction
	for m in hapose hapose-icp hapose-loops kiss-icp; do \
	  $(HAPOSE) evaluate $(DEMO)/kitti $(DEMO)/$$m --protocol all --json $(DEMO)/$$m.json || exit 1; done
	$(HAPOSE) evaluate $(DEMO)/kitti $(DEMO)/hapose-loops --plots $(DEMO)/plots > /dev/null
	$(HAPOSE) report $(DEMO)/hapose.json $(DEMO)/hapose-icp.json $(DEMO)/hapose-loops.json $(DEMO)/kiss-icp.json \
	  --names hapose,hapose+icp,hapose+icp+loops,kiss-icp --out $(DEMO)
	$(HAPOSE) render $(DEMO)/kitti --sequence 00 --start 40 --poses hapose=$(DEMO)/hapose \
	  --poses hapose+icp+loops=$(DEMO)/hapose-loops --poses kiss-icp=$(DEMO)/kiss-icp --out $(DEMO)/render.png

# The trainer's demo: simulate three short drives, preprocess them into a verified store,
# train the cpu preset briefly on two, predict the third with that checkpoint and evaluate it.
demo-train: $(STAMP)
	rm -rf $(DEMO)-train
	$(HAPOSE) simulate $(DEMO)-train/kitti --sequences 00-02 --frames 80 --seed 0
	$(HAPOSE) preprocess $(DEMO)-train/kitti $(DEMO)-train/store.zarr --config sim
	$(HAPOSE) inspect $(DEMO)-train/store.zarr --verify
	$(HAPOSE) train $(DEMO)-train/store.zarr $(DEMO)-train/run --preset cpu --steps $(DEMO_STEPS) --val-sequences 02
	$(HAPOSE) predict $(DEMO)-train/store.zarr $(DEMO)-train/pred --checkpoint $(DEMO)-train/run/checkpoints/last.pt \
	  --sequences 02
	$(HAPOSE) evaluate $(DEMO)-train/kitti $(DEMO)-train/pred --protocol all --json $(DEMO)-train/eval.json \
	  --plots $(DEMO)-train/plots

# The linter and the type checker first (both configured in pyproject.toml), then the suite.
lint: $(STAMP)
	$(VENV)/bin/ruff check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

test: lint typecheck
	$(PY) -m pytest -q --durations=15

bench: $(STAMP)
	$(PY) benchmarks/preprocess.py

clean-demo:
	rm -rf $(DEMO) $(DEMO)-train
