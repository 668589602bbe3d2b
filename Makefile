# successrl — common tasks. `make test` is the test command CI runs (.ci/run).

CARGO ?= cargo
VENV  ?= .venv
PY    := $(VENV)/bin/python

SIM_VENV := .venv-sim
SIM_PY := $(SIM_VENV)/bin/python
SB3_VENV := .venv-sb3
SB3_PY := $(SB3_VENV)/bin/python

.PHONY: build build-tch setup system-packages install test docs book lint doc verify bench-setup bench bench-update bench-bridge bench-sb3-setup bench-learn metaworld-versions clean

build:
	$(CARGO) build --release

## The simulator stack of the benchmark suites (pinned; see deep/python/requirements.txt),
## in .venv-sim where the runner looks for it (or set SUCCESSRL_PYTHON).
$(SIM_PY): deep/python/requirements.txt
	python3 -m venv $(SIM_VENV) || { python3 -m pip install --user --quiet virtualenv && python3 -m virtualenv $(SIM_VENV); }
	$(SIM_PY) -m pip install --quiet -r deep/python/requirements.txt
	touch $(SIM_PY)

setup: $(SIM_PY)

## `make install PREFIX=…` (default ~/.local): the binary in PREFIX/bin and, beside it in
## PREFIX/share/successrl, the bridge package (python/successrl_sim) and a venv with the
## simulator stack (venv/bin/python), where the installed binary looks for them (the book,
## "Install"). Re-running updates the binary and package; the venv is reused.
PREFIX ?= $(HOME)/.local
SHARE := $(PREFIX)/share/successrl
install:
	$(CARGO) build --release
	install -d $(PREFIX)/bin $(SHARE)/python
	install -m 755 target/release/successrl $(PREFIX)/bin/successrl
	rm -rf $(SHARE)/python/successrl_sim
	cp -r deep/python/successrl_sim $(SHARE)/python/successrl_sim
	find $(SHARE)/python -name __pycache__ -prune -exec rm -rf {} +
	test -x $(SHARE)/venv/bin/python || python3 -m venv $(SHARE)/venv
	$(SHARE)/venv/bin/python -m pip install --quiet -r deep/python/requirements.txt

## The test command: unit tests, the theorem tests of proofs-tests/, the CLI and
## bad-input tests (including `successrl verify --mdps 200`), the notebook doctests, and
## every benchmark task on the real simulators through the bridge, a short `bench learn`
## beside Stable-Baselines3 (.venv-sb3), and the book (built; its links, generated CLI
## reference and quick commands are checked by tests/docs.rs).
test: system-packages setup $(SB3_PY) book
	MUJOCO_GL=disable $(SIM_PY) deep/python/tests/test_sources.py
	MUJOCO_GL=disable $(SIM_PY) deep/python/tests/test_dmc_custom.py
	MUJOCO_GL=disable $(SIM_PY) deep/python/tests/test_datasets.py
	$(SIM_PY) deep/python/tests/test_own.py
	MUJOCO_GL=disable $(SIM_PY) deep/python/tests/test_metaworld_versions.py
	$(CARGO) test --workspace

## The Debian packages the tests need beyond the toolchain (Slurm and munge for the Slurm
## test, EGL/Mesa for the video tests): installed with apt-get as root or with
## passwordless sudo, else one line names them, before anything is built.
system-packages:
	@tests/system-packages.sh

## The book (mdBook 0.5): `make docs` regenerates its CLI reference from the clap
## definitions and builds docs/book/; `make book` only builds (what `make test` runs; the
## reference is checked by a test). An mdbook 0.5 on PATH is used, else `make` installs
## mdBook into .tools/ with cargo (once, about 3 minutes).
TOOLS := $(CURDIR)/.tools
MDBOOK_VERSION := 0.5.4
MDBOOK ?= $(shell mdbook --version 2>/dev/null | grep -q '^mdbook v0\.5\.' && echo mdbook || echo $(TOOLS)/bin/mdbook)

$(TOOLS)/bin/mdbook:
	@echo "make: installing mdBook $(MDBOOK_VERSION) into .tools/ (cargo install; it builds the book)"
	$(CARGO) install mdbook --locked --version $(MDBOOK_VERSION) --root $(TOOLS) --quiet

docs: build
	./target/release/successrl help-markdown > docs/src/reference/cli.md
	$(MAKE) book
	./target/release/successrl help-man docs/book/man

book: $(filter $(TOOLS)/bin/mdbook,$(MDBOOK))
	$(MDBOOK) build docs

lint:
	@$(CARGO) fmt --version >/dev/null 2>&1 && $(CARGO) clippy --version >/dev/null 2>&1 \
	  || { echo "make lint: adding rustup's rustfmt and clippy"; rustup component add rustfmt clippy; }
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) test --test modules
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --workspace --no-deps

doc:
	$(CARGO) doc --workspace --no-deps

verify: build
	./target/release/successrl verify --mdps 200

$(PY): benches/requirements.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet -r benches/requirements.txt
	touch $(PY)

bench-setup: $(PY)

## faer vs numpy.linalg.solve on the same matrices, same run (see BENCHMARKS.md).
bench: build bench-setup
	./target/release/successrl bench solve --states 500,1000,2000 --reps 11 --python $(PY)

TORCH_VENV := .venv-torch
TORCH_PY := $(TORCH_VENV)/bin/python

$(TORCH_PY): benches/requirements-torch.txt
	python3 -m venv $(TORCH_VENV)
	$(TORCH_PY) -m pip install --quiet -r benches/requirements-torch.txt
	touch $(TORCH_PY)

## The LibTorch build (`--backend tch | tch-cuda`) against .venv-torch's PyTorch (the book, "GPU and LibTorch builds").
build-tch: $(TORCH_PY)
	LIBTORCH_USE_PYTORCH=1 LIBTORCH_BYPASS_VERSION_CHECK=1 VIRTUAL_ENV=$(CURDIR)/$(TORCH_VENV) \
	  PATH=$(CURDIR)/$(TORCH_VENV)/bin:$$PATH CARGO_TARGET_DIR=target/tch \
	  $(CARGO) build --release --features tch

## Deep agent updates/s vs PyTorch CPU at a small config, same run (see BENCHMARKS.md).
bench-update: build $(TORCH_PY)
	for rule in td psplus hl-gauss c51; do \
	  ./target/release/successrl bench update --rule $$rule --preset d4rl --width 256 --depth 3 \
	    --updates 30 --python $(TORCH_PY) || exit 1; \
	done

## Simulator steps/s through the bridge vs in-process Python, same run (see BENCHMARKS.md).
bench-bridge: build setup
	./target/release/successrl bench bridge --steps 20000 --reps 7

## Stable-Baselines3's SAC and CPU PyTorch, with the simulator pins of .venv-sim.
$(SB3_PY): benches/requirements-sb3.txt
	python3 -m venv $(SB3_VENV)
	$(SB3_PY) -m pip install --quiet -r benches/requirements-sb3.txt
	touch $(SB3_PY)

bench-sb3-setup: $(SB3_PY)

## The project's TD agent (SB3's settings, and the paper's residual LayerNorm networks)
## and SB3's SAC, 100k steps x 3 seeds on HalfCheetah-v5 and Hopper-v5, two runs at a time,
## each on one core (SB3 with one PyTorch thread); the finished runs are kept in
## figures/bench-learn/runs, so a second call trains only the rest, and the table and
## curves cover every configuration (BENCHMARKS.md). The speed comparison, each run alone on
## two cores: benches/learn_speed.sh.
bench-learn: build setup $(SB3_PY)
	./target/release/successrl bench learn --tasks halfcheetah,hopper --steps 100000 --seeds 3 \
	  --rules td --configs sb3,paper --with sb3 --jobs 2 --python $(SB3_PY) \
	  --runs figures/bench-learn/runs --out figures/bench-learn

## Meta-World v2 against v3 (the suites chapter, figures/metaworld-v2-v3): records v2
## episodes from Meta-World's scripted policies under Meta-World v2 (the last v2 commit,
## on the `mujoco` bindings; a clone from GitHub, installed editable because that commit's
## wheel lacks its assets) and compares every transition, and every episode replayed open
## loop, with the installed v3. Not part of `make figures`: it needs GitHub.
MW2_VENV := .venv-mw2
MW2_COMMIT := a9230609408d6e741b6fca1d71e7823bf9589435
MW2_SRC := $(TOOLS)/Metaworld-v2
MW2_DATA ?= runs/metaworld-v2
metaworld-versions: setup
	test -d $(MW2_SRC) || git clone --quiet https://github.com/Farama-Foundation/Metaworld.git $(MW2_SRC)
	git -C $(MW2_SRC) checkout --quiet $(MW2_COMMIT)
	test -x $(MW2_VENV)/bin/python || python3 -m venv $(MW2_VENV)
	$(MW2_VENV)/bin/pip install --quiet "mujoco==2.3.7" "numpy<2" "gymnasium==1.0.0" imageio scipy
	$(MW2_VENV)/bin/pip install --quiet --no-deps -e $(MW2_SRC)
	MUJOCO_GL=disable $(MW2_VENV)/bin/python deep/python/metaworld_versions.py record --out $(MW2_DATA) --episodes 4
	MUJOCO_GL=disable $(SIM_PY) deep/python/metaworld_versions.py replay --data $(MW2_DATA) \
	  --csv figures/metaworld-v2-v3/results.csv
	MUJOCO_GL=disable $(MW2_VENV)/bin/python deep/python/metaworld_versions.py replay --version 2 \
	  --data $(MW2_DATA) --csv figures/metaworld-v2-v3/control-v2-v2.csv

## `make figures`: the tabular figures, the deep experiments and the report (Tables 4–6
## layout, Figures 2–4, and each experiment's tables and figures) from those runs. The
## deep runs are sweep specs (configs/sweeps/; `successrl sweep SPEC --list` prints their
## runs), which also give the report its agents' labels and column order.
## SCALE=embedded (default), on a CPU (the book, "Reproducing the paper"):
##   pendulum-reward-scale: every rule on the native Pendulum at rewards × 0.01, × 1, × 100
##     (72 runs of 10k steps, the critic's calibration recorded after every evaluation),
##     and Ps⁺ and HL-Gauss started at V = 0 (18 runs, the initialisation ablation);
##   pendulum-multitask: one online multitask agent on four pendulums whose rewards span
##     10⁴, TD / HL-Gauss / Distributional / two-hot / Ps⁺ each on raw rewards and on the
##     per-task reward map, TD also into a unit range (33 runs), with each task's gradient share.
## SCALE=paper: `paper-d4rl` (130 runs), `paper-exorl` (72) and `paper-mt80` (5 multitask
## runs), the protocol of Appendix A on the real simulators, which needs datasets in
## data/<suite>/<task> and data/mt80 (`successrl data import`) and far more compute.
## Runs are resumable: re-running continues unfinished runs and skips done ones.
SCALE ?= embedded
RUNS ?= runs/figures-$(SCALE)
JOBS ?= 2
BIN := ./target/release/successrl
ifeq ($(SCALE),paper)
SWEEPS ?= paper-d4rl paper-exorl paper-mt80
else
SWEEPS ?= pendulum-reward-scale pendulum-multitask
endif

## LAUNCHER=slurm submits the runs as Slurm job arrays (`successrl sweep --launch slurm`,
## options in SLURM_ARGS, e.g. SLURM_ARGS="--partition gpu --gpus-per-run 1 --time
## 12:00:00") and renders nothing until they have all finished: run `make figures` again
## then (it submits nothing twice, and resubmits runs that failed).
LAUNCHER ?= local
SLURM_ARGS ?=

.PHONY: figures figures-tabular figures-deep figures-reliability
figures: figures-tabular figures-deep $(if $(filter embedded,$(SCALE)),figures-reliability)
	@waiting=""; if [ "$(LAUNCHER)" = slurm ]; then \
	  for s in $(SWEEPS); do \
	    $(BIN) sweep configs/sweeps/$$s.toml --out $(RUNS)/$$s --status >/dev/null || waiting="$$waiting $$s"; \
	  done; \
	fi; \
	if [ -n "$$waiting" ]; then \
	  echo "make figures: the Slurm runs of$$waiting are not all finished (successrl sweep configs/sweeps/SPEC.toml --out $(RUNS)/SPEC --status); run make figures again when they are"; \
	else \
	  echo "$(BIN) report $(RUNS) --out figures/report"; $(BIN) report $(RUNS) --out figures/report; \
	fi

## Reliability diagrams (`successrl calibrate`, 10 stochastic-actor episodes, steps with
## at most 20% of their target in the critic's own tail) of seed 0 of every rule at
## rewards × 1 and × 100, in figures/calibration/<task>/<agent>/ (runs are not touched).
figures-reliability: figures-deep
	for d in $(RUNS)/pendulum-reward-scale/native/pendulum/*/seed0 \
	         $(RUNS)/pendulum-reward-scale/native/pendulum-r100/*/seed0; do \
	  agent=$$(basename $$(dirname $$d)); task=$$(basename $$(dirname $$(dirname $$d))); \
	  $(BIN) calibrate $$d --episodes 10 --max-tail-weight 0.2 \
	    --out figures/calibration/$$task/$$agent > /dev/null || exit 1; \
	done

figures-tabular: build
	for c in configs/tabular/*.toml; do $(BIN) ablate $$c || exit 1; done

figures-deep: build $(if $(filter paper,$(SCALE)),setup)
	for s in $(SWEEPS); do \
	  if [ "$(LAUNCHER)" = slurm ]; then \
	    $(BIN) sweep configs/sweeps/$$s.toml --launch slurm $(SLURM_ARGS) --out $(RUNS)/$$s || exit 1; \
	  else \
	    $(BIN) sweep configs/sweeps/$$s.toml --launch $(LAUNCHER) --jobs $(JOBS) --out $(RUNS)/$$s || exit 1; \
	  fi; \
	done

clean:
	$(CARGO) clean
