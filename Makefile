# teleview: `make demo` runs the system on simulated hardware, `make test` runs every check.
# Both bootstrap what they need; nothing has to be installed by hand.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test test-slow lint typecheck pytest demo clean browser toxiproxy gstreamer node

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

# The operator page's JavaScript is served as it is (no build step); ESLint and TypeScript's checker
# (tsc --checkJs, jsconfig.json) read it, from the versions package-lock.json pins.
NODE_STAMP := node_modules/.installed
node: $(NODE_STAMP)

$(NODE_STAMP): package.json package-lock.json
	@command -v npm >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm; }
	npm ci --no-audit --no-fund --loglevel=error
	@touch $@

lint: install node
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	npx --no-install eslint operator/src/teleview/operator/static

typecheck: install node
	$(BIN)/mypy
	npx --no-install tsc -p jsconfig.json

# The operator page is tested in Debian's Chromium (Playwright drives it; no browser download).
browser:
	@test -x /usr/bin/chromium || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

# GStreamer and its Python binding (PyGObject, built against the system's introspection library): the
# gstreamer camera driver (Jetson pipelines, hardware JPEG and H.264) and its tests use real pipelines.
GST_PACKAGES := gstreamer1.0-tools gstreamer1.0-plugins-base gstreamer1.0-plugins-good \
	gstreamer1.0-plugins-ugly gstreamer1.0-plugins-bad gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0 libgirepository1.0-dev \
	libcairo2-dev pkg-config
GST_STAMP := $(VENV)/.gstreamer
gstreamer: $(GST_STAMP)

$(GST_STAMP): $(STAMP)
	@{ gst-inspect-1.0 x264enc && gst-inspect-1.0 h264parse && pkg-config --exists gobject-introspection-1.0 cairo; } >/dev/null 2>&1 || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(GST_PACKAGES); }
	$(BIN)/python -m pip install --quiet -e '.[gstreamer]'
	@touch $@

# Toxiproxy injects latency and faults into the Zenoh links (the kernel here has no netem).
TOXIPROXY := .tools/bin/toxiproxy-server
toxiproxy: $(TOXIPROXY)

$(TOXIPROXY):
	@command -v go >/dev/null || { echo "make: Go is needed to build Toxiproxy (apt-get install golang)"; exit 1; }
	GOBIN=$(CURDIR)/.tools/gobin go install github.com/Shopify/toxiproxy/v2/cmd/server@v2.11.0
	@mkdir -p .tools/bin && mv .tools/gobin/server $(TOXIPROXY)

# pytest exits 5 when it collected no test; that is a failure here, as any non-zero exit is. The 25
# slowest tests are listed at the end: the suite must stay well under 15 minutes.
pytest: install browser toxiproxy gstreamer
	$(BIN)/pytest -m "not slow" --durations=25

# The soak variants: longer outages and bandwidth runs.
test-slow: install browser toxiproxy gstreamer
	$(BIN)/pytest -m slow

test: lint typecheck pytest

demo: install
	$(BIN)/teleview demo --servo

clean:
	rm -rf $(VENV) .tools node_modules .mypy_cache .pytest_cache .ruff_cache
