# LagMemo memory pipeline. `make install` then `make test`; `make localize` is the main command.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENE ?= demo
ARGS ?=
export PYTHONUNBUFFERED := 1

.PHONY: install test test-slow localize navigate status clean view view-shot sweep ablate bench calibrate calibrate-verify study-verify evaluate evaluate-nav tune tune-nav train-sensor sensor-ladder sensor-card check-repro diagnose help

help:
	@echo "make install | test | test-slow | localize SCENE=demo ARGS='...' | navigate SCENE=demo | status | clean | view SCENE=demo | sweep | ablate | bench | evaluate | evaluate-nav | tune METHOD=vlmaps | tune-nav | calibrate-verify | study-verify | diagnose | train-sensor | sensor-card | check-repro SCENE=tiny"

install: $(VENV)/.installed

$(VENV)/.installed: requirements.txt requirements-dev.txt pyproject.toml scripts/install.sh
	PY=$(PY) bash scripts/install.sh
	@touch $@

test: install
	$(BIN)/python -m pytest -q

test-slow: install
	$(BIN)/python -m pytest -q -m slow

localize: install
	$(BIN)/python -m pipeline stage=score scene=$(SCENE) $(ARGS)

# Memory-guided navigation (pipeline/nav/): every method of conf/nav/default.yaml, then SR / SPL per modality.
navigate: install
	$(BIN)/python -m pipeline stage=score_nav scene=$(SCENE) $(ARGS)

status: install
	$(BIN)/python -m pipeline status scene=$(SCENE) $(ARGS)

clean: install
	$(BIN)/python -m pipeline clean scene=$(SCENE) $(ARGS)

# Browser viewer of the cached artifacts (pipeline/viewer/): http://127.0.0.1:8080 (ARGS='view.port=8090').
view: install
	$(BIN)/python -m pipeline view scene=$(SCENE) $(ARGS)

# Headless-Chromium screenshot of the viewer with one query (docs/img/viewer_$(SCENE).png; the tests' code path).
view-shot: install
	$(BIN)/python -m pipeline.viewer.shot scene=$(SCENE) $(ARGS)

# Example sweep: three codebook sizes, two local parallel jobs, upstream stages shared through the cache.
sweep: install
	$(BIN)/python -m pipeline -m scene=$(SCENE) memory.codebook.sizing=fixed memory.codebook.k1=32,64,96 hydra/launcher=local_parallel $(ARGS)

ablate: install
	$(BIN)/python -m pipeline.eval.ablate scene=$(SCENE) $(ARGS)

bench: install
	$(BIN)/python -m benchmarks.run $(ARGS)

# Same bytes as the reference run? Runs score for SCENE and compares every stage's key and content with
# benchmarks/results/repro_$(SCENE).json (ARGS=write=true rewrites it; pipeline/eval/repro.py).
check-repro: install
	$(BIN)/python -m pipeline.eval.repro scene=$(SCENE) $(ARGS)

calibrate: install
	$(BIN)/python -m pipeline.perception.calibrate $(ARGS)

# Dev-house calibration of the navigation verifier's thresholds and image mode (pipeline/nav/calibrate.py).
calibrate-verify: install
	$(BIN)/python -m pipeline.nav.calibrate $(ARGS)

# Dev-house study of the on-site (object-hypothesis) verifier on both memories' candidate lists
# (pipeline/nav/onsite_study.py; writes under the artifact root's studies/, ARGS=out=benchmarks/results publishes).
study-verify: install
	$(BIN)/python -m pipeline.nav.onsite_study $(ARGS)

# Evaluation over the test houses (eval.evaluate in conf/eval/default.yaml; docs/evaluation.md).
evaluate: install
	$(BIN)/python -m pipeline.eval.evaluate $(ARGS)

# Navigation half of the evaluation: score_nav over the first 13 test houses (eval.evaluate.nav_*; docs/evaluation.md).
evaluate-nav: install
	$(BIN)/python -m pipeline.eval.evaluate_nav $(ARGS)

# Dev-house tuning study of one method (conf/tune/$(METHOD).yaml), same budget for every method.
METHOD ?= vlmaps
tune: install
	$(BIN)/python -m pipeline.eval.tune method=$(METHOD) $(ARGS)

# Dev-house navigation study of the verifier thresholds (conf/tune/nav/verify.yaml; pipeline/eval/tune_nav.py).
tune-nav: install
	$(BIN)/python -m pipeline.eval.tune_nav $(ARGS)

# Why LagMemo misses on the dev houses of its study (reads ground truth; a scorer-side analysis).
diagnose: install
	$(BIN)/python -m pipeline.eval.diagnose $(ARGS)

# The offline vision-language model: retrain its image tower (train houses only) / measure its card (test houses).
train-sensor: install
	$(BIN)/python -m pipeline.perception.train_tinyvlm $(ARGS)

# The sensor ladder: tinyvlm grown one change per rung on dev houses (conf/perception/ladder.yaml).
sensor-ladder: install
	$(BIN)/python -m pipeline.perception.ladder $(ARGS)

sensor-card: install
	$(BIN)/python -m pipeline.perception.sensor_card --out benchmarks/results/sensor_card.json $(ARGS)
