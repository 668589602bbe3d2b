# successrl — common tasks. `make test` is the test command CI runs (.ci/run).

CARGO ?= cargo
VENV  ?= .venv
PY    := $(VENV)/bin/python

.PHONY: build test lint doc verify bench-setup bench bench-update clean

build:
	$(CARGO) build --release

## The test command: unit tests, the theorem tests of proofs-tests/, the CLI and
## bad-input tests (including `successrl verify --mdps 200`), and the notebook doctests.
test:
	$(CARGO) test --workspace

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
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

## Deep agent updates/s vs PyTorch CPU at a small config, same run (see BENCHMARKS.md).
bench-update: build $(TORCH_PY)
	for rule in td psplus hl-gauss c51; do \
	  ./target/release/successrl bench update --rule $$rule --preset d4rl --width 256 --depth 3 \
	    --updates 30 --python $(TORCH_PY) || exit 1; \
	done

clean:
	$(CARGO) clean
