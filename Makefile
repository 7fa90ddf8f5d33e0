# teleview: `make demo` runs the system on simulated hardware, `make test` runs every check.
# Both bootstrap what they need; nothing has to be installed by hand.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test lint typecheck pytest demo clean browser

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: install
	$(BIN)/mypy

# The operator page is tested in Debian's Chromium (Playwright drives it; no browser download).
browser:
	@test -x /usr/bin/chromium || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

# pytest exits 5 when it collected no test; that is a failure here, as any non-zero exit is.
pytest: install browser
	$(BIN)/pytest

test: lint typecheck pytest

demo: install
	$(BIN)/teleview demo

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache
