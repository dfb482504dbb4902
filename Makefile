# Two commands: `make demo` and `make test`. Each builds .venv itself on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_OUT ?= runs/demo

.PHONY: demo test test-slow test-all bench clean venv

# --no-compile: Python compiles a module on its first import instead of pip compiling all of them
# (taichi's, scipy's, matplotlib's: about 25 s of a fresh clone's setup on 2 cores)
$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python >= 3.11 is required, found " + sys.version.split()[0]'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[test]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/vipfluid run --scene single-dam --method vip --n-star 2000 --frames 120 --save-every 10 --render --view shaded,level --out $(DEMO_OUT) --force
	@echo "demo: videos $(DEMO_OUT)/video.mp4 (shaded) and $(DEMO_OUT)/video-level.mp4 (particle levels), report $(DEMO_OUT)/report.md"

# every physics check (kernels, neighbour search, rest density, dam break, two time steps,
# conservation, split/merge, the saliency terms) is in `make test`; `slow` marks the evaluation
# pipeline, the viewer's subprocesses and round trips a faster test already covers
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/python -m pytest -q -ra -n 2 --dist loadfile -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -ra -n 2 --dist loadfile -m slow

test-all: test test-slow

bench: $(STAMP)
	$(BIN)/python benchmarks/solver.py
	$(BIN)/python benchmarks/render.py

clean:
	rm -rf $(VENV) runs build *.egg-info src/*.egg-info
