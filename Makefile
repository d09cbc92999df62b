# adaptarm: `make demo` sets everything up and runs the main job; `make test` runs the test-suite.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

.PHONY: all venv demo test test-slow bench bench-sweeps lint clean

all: demo

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,fast]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/adaptarm reproduce --out $(OUT)

# the suite on every core (pytest-xdist: numba's compiles are most of its time), then the few tests that
# follow the real clock on their own, so that their load is what they measure
JOBS ?= auto
test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest tests src/adaptarm --doctest-modules -q -m "not slow and not wallclock" -n $(JOBS)
	MPLBACKEND=Agg $(BIN)/python -m pytest tests -q -m "wallclock and not slow"

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

test-slow: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest tests -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/bench.py --out bench-out

# the engine issue's sweeps actually run (a 10,050-run sweep: minutes), not projected from a short one
bench-sweeps: $(STAMP)
	$(BIN)/python benchmarks/bench.py --only sweeps-full --out bench-out/sweeps

clean:
	rm -rf $(VENV) $(OUT) bench-out .pytest_cache .hypothesis
