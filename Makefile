# LagMemo memory pipeline. `make install` then `make test`; `make localize` is the main command; `make help` lists all.
# Studies and benchmarks write under the artifact root's studies/ folder; ARGS=publish=true updates benchmarks/results/.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENE ?= demo
ARGS ?=
export PYTHONUNBUFFERED := 1

.PHONY: install warmup test test-slow localize navigate status clean view view-shot sweep ablate bench calibrate calibrate-verify study-verify evaluate evaluate-nav tune tune-nav train-sensor sensor-ladder sensor-card check-repro numerics-probe diagnose help

# One line per target: the text after "## " (tests/foundation/test_commands.py checks none is missing).
help: ## this list
	@echo "usage: make TARGET [SCENE=demo] [ARGS='hydra overrides or options']"
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  %-17s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

install: $(VENV)/.installed ## .venv with every dependency, then compile the numba kernels (once)

# The last step compiles the numba kernels into their cache, so the first run does not (pipeline/splat/warmup.py).
$(VENV)/.installed: requirements.txt requirements-dev.txt pyproject.toml scripts/install.sh
	PY=$(PY) bash scripts/install.sh
	$(BIN)/python -m pipeline.splat.warmup
	@touch $@

warmup: install ## compile the numba kernels into their cache again (install does it)
	$(BIN)/python -m pipeline.splat.warmup

# The fast suite runs on every core (pytest-xdist; each test file runs whole on one worker, so its fixtures are built
# once); TEST_WORKERS=0 runs it in this one process.
TEST_WORKERS ?= auto
test: install ## the fast test suite
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-slow: install ## the end-to-end tests (-m slow)
	$(BIN)/python -m pytest -q -m slow

localize: install ## the pipeline through score for SCENE: memory, VLMaps, top-5 goal localisation, report
	$(BIN)/python -m pipeline stage=score scene=$(SCENE) $(ARGS)

# Memory-guided navigation (pipeline/nav/): every method of conf/nav/default.yaml, then SR / SPL per modality.
navigate: install ## the pipeline through score_nav for SCENE: navigation to every goal, SR / SPL
	$(BIN)/python -m pipeline stage=score_nav scene=$(SCENE) $(ARGS)

status: install ## each stage's key for SCENE: cached or not, size, time
	$(BIN)/python -m pipeline status scene=$(SCENE) $(ARGS)

clean: install ## remove leftover tmp and damaged artifact directories (ARGS=clean.unreferenced=true: more)
	$(BIN)/python -m pipeline clean scene=$(SCENE) $(ARGS)

# Browser viewer of the cached artifacts (pipeline/viewer/): http://127.0.0.1:8080 (ARGS='view.port=8090').
view: install ## browser viewer of SCENE's cached artifacts (http://127.0.0.1:8080)
	$(BIN)/python -m pipeline view scene=$(SCENE) $(ARGS)

# Headless-Chromium screenshot of the viewer with one query (docs/img/viewer_$(SCENE).png; the tests' code path).
view-shot: install ## headless-Chromium screenshot of the viewer (docs/img/viewer_SCENE.png)
	$(BIN)/python -m pipeline.viewer.shot scene=$(SCENE) $(ARGS)

# Example sweep: three codebook sizes, two local parallel jobs, upstream stages shared through the cache.
sweep: install ## example Hydra multirun: three codebook sizes, two local jobs
	$(BIN)/python -m pipeline -m scene=$(SCENE) memory.codebook.sizing=fixed memory.codebook.k1=32,64,96 hydra/launcher=local_parallel $(ARGS)

ablate: install ## Table V(a) ablation of LagMemo on SCENE
	$(BIN)/python -m pipeline.eval.ablate scene=$(SCENE) $(ARGS)

bench: install ## every benchmarks/bench_*.py and their RESULTS.md
	$(BIN)/python -m benchmarks.run $(ARGS)

# Same bytes as the reference run? Runs score for SCENE and compares every stage's key and content with
# benchmarks/results/repro_$(SCENE).json (ARGS=write=true rewrites it; pipeline/eval/repro.py).
check-repro: install ## same bytes as benchmarks/results/repro_SCENE.json? (ARGS=write=true rewrites it)
	$(BIN)/python -m pipeline.eval.repro scene=$(SCENE) $(ARGS)

# Which kernel computes other bytes on another machine? ARGS='--out here.json' on each machine, then
# ARGS='--compare a.json b.json' (pipeline/numerics_probe.py; docs/architecture.md "One result on every machine").
numerics-probe: install ## sha256 of every CPU-dependent kernel (ARGS='--out F.json' or '--compare F.json')
	$(BIN)/python -m pipeline.numerics_probe $(ARGS)

calibrate: install ## calibration of the perception sensor (pipeline/perception/calibrate.py)
	$(BIN)/python -m pipeline.perception.calibrate $(ARGS)

# Dev-house calibration of the navigation verifier's thresholds and image mode (pipeline/nav/calibrate/).
calibrate-verify: install ## dev-house calibration of the navigation verifier's thresholds and image mode
	$(BIN)/python -m pipeline.nav.calibrate $(ARGS)

# Dev-house study of the on-site (object-hypothesis) verifier on both memories' candidate lists (pipeline/nav/onsite_study.py).
study-verify: install ## dev-house study of the on-site verifier on both memories' candidate lists
	$(BIN)/python -m pipeline.nav.onsite_study $(ARGS)

# Evaluation over the test houses (eval.evaluate in conf/eval/default.yaml; docs/evaluation.md).
evaluate: install ## localisation over the test houses, paired statistics (docs/evaluation.md)
	$(BIN)/python -m pipeline.eval.evaluate $(ARGS)

# Navigation half of the evaluation: score_nav over the first 13 test houses (eval.evaluate.nav_*; docs/evaluation.md).
evaluate-nav: install ## navigation over the test houses, paired statistics (docs/evaluation.md)
	$(BIN)/python -m pipeline.eval.evaluate_nav $(ARGS)

# Dev-house tuning study of one method (conf/tune/$(METHOD).yaml), same budget for every method.
METHOD ?= vlmaps
tune: install ## dev-house tuning study of METHOD=vlmaps|lagmemo (conf/tune/METHOD.yaml)
	$(BIN)/python -m pipeline.eval.tune method=$(METHOD) $(ARGS)

# Dev-house navigation study of the verifier thresholds (conf/tune/nav/verify.yaml; pipeline/eval/tune_nav.py).
tune-nav: install ## dev-house navigation study (conf/tune/nav/verify.yaml; ARGS=study=NAME of conf/tune/nav/)
	$(BIN)/python -m pipeline.eval.tune_nav $(ARGS)

# Why LagMemo misses on the dev houses of its study (reads ground truth; a scorer-side analysis).
diagnose: install ## why LagMemo misses on the dev houses (reads ground truth; scorer side)
	$(BIN)/python -m pipeline.eval.diagnose $(ARGS)

# The offline vision-language model: retrain its image tower (train houses only) / measure its card (test houses).
train-sensor: install ## retrain the offline vision-language model's image tower (train houses)
	$(BIN)/python -m pipeline.perception.train_tinyvlm $(ARGS)

# The sensor ladder (conf/perception/ladder.yaml): one change per rung, measured on dev houses.
sensor-ladder: install ## grow the offline sensor one measured change per rung on dev houses (ARGS=publish=true)
	$(BIN)/python -m pipeline.perception.ladder $(ARGS)

# The card goes under the artifact root's studies/; ARGS='--out benchmarks/results/sensor_card.json' publishes it.
sensor-card: install ## the sensor's card on the test houses
	@mkdir -p "$${LAGMEMO_ARTIFACTS:-artifacts}/studies"
	$(BIN)/python -m pipeline.perception.sensor_card --out "$${LAGMEMO_ARTIFACTS:-artifacts}/studies/sensor_card.json" $(ARGS)
