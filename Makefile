# edgegrasp: two commands for a newcomer, `make demo` and `make test`.
# Each (re)creates .venv with `python3 -m venv` when it is missing or pyproject.toml changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow test-services bench pictures lint typecheck clean lock

# constraints.txt pins every package to the versions the suite last passed with (pyproject.toml keeps the
# ranges a user's install may take): a new release on the registry changes nothing until `make lock`
$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet -e '.[dev]' -c constraints.txt
	@touch $(STAMP)

# constraints.txt from today's registry (the newest versions pyproject.toml allows), in a scratch venv;
# then `make clean test` with them before committing the new file
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade "pip>=24"
	.venv-lock/bin/python -m pip install --quiet -e '.[dev]'
	.venv-lock/bin/python -m pip freeze --exclude-editable > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt && rm -rf .venv-lock

# --force: a demo run made by an older version (another scenario format) is moved aside, never deleted
demo: $(STAMP)
	$(BIN)/edgegrasp run --prefect --seed 0 --trials 3 --out recordings/demo --force

test: $(STAMP)
	$(BIN)/ruff check src pipelines tests benchmarks
	$(BIN)/ruff format --check src pipelines tests benchmarks
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest -q --numprocesses=auto --maxprocesses=4 --dist loadscope

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

test-services: $(STAMP)
	$(BIN)/python -m pytest -q -m service

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py --out benchmarks/results

pictures: $(STAMP)
	$(BIN)/python benchmarks/readme_pictures.py

lint: $(STAMP)
	$(BIN)/ruff check src pipelines tests benchmarks
	$(BIN)/ruff format --check src pipelines tests benchmarks
	$(BIN)/lint-imports --no-cache

typecheck: $(STAMP)
	$(BIN)/mypy

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
