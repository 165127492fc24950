# Two commands for a new user: `make run` (the emulated robot) and `make test`.
# Both install exactly the versions in requirements.lock (pip constraints) on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
# Constraints reach pip's isolated build environment too, so the build backend is pinned.
PIN := PIP_CONSTRAINT=$(CURDIR)/$(LOCK)

.PHONY: run test bench lint lock clean

$(STAMP): pyproject.toml $(LOCK)
	$(PY) -m venv $(VENV)
	$(PIN) $(BIN)/pip install --quiet pip setuptools wheel
	$(PIN) $(BIN)/pip install --quiet -e '.[test,bench,cluster]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/bugbot-emu run $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

bench: $(STAMP)
	$(BIN)/bugbot-emu bench $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

# Resolve the newest versions pyproject.toml allows in a scratch venv and write them down.
lock:
	rm -rf .lockvenv
	$(PY) -m venv .lockvenv
	.lockvenv/bin/pip install --quiet --upgrade pip setuptools wheel
	.lockvenv/bin/pip install --quiet '.[test,bench,cluster]'
	{ head -n 2 $(LOCK); $(PY) tests/lock_stamp.py; .lockvenv/bin/pip freeze --all --exclude bugbot-emu; } > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf .lockvenv build

clean:
	rm -rf $(VENV) build *.egg-info
