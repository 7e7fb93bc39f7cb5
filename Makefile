# Two entry points for a fresh machine: `make demo` and `make test`. Each installs what it needs into .venv.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install libusb demo test digests lint wheel-check clean constraints figures benchmarks

# constraints.txt pins every package, direct and transitive (regenerate: make constraints); setup.cfg holds
# only lower bounds, so that motlee_graph installs beside other packages.
$(STAMP): setup.cfg pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -qq --disable-pip-version-check --upgrade pip==26.3
	$(BIN)/python -m pip install -qq --disable-pip-version-check -c constraints.txt -e '.[all,dev]'
	@$(MAKE) --no-print-directory libusb
	touch $(STAMP)

# open3d (the pointcloud extra, imported only by the point-cloud front end) loads libusb-1.0.so.0 from the
# Debian package libusb-1.0-0: installed here when missing and run as root, otherwise named.
libusb:
	@if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing libusb-1.0-0 (needed by open3d, the pointcloud extra)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	else echo "note: the point-cloud front end (open3d) needs the system library libusb-1.0: install the Debian package libusb-1.0-0 (sudo apt-get install libusb-1.0-0)"; fi

install: $(STAMP)

demo: install
	@$(BIN)/python examples/demo.py

# Two test processes (pytest-xdist), each taking whole files: the suite keeps both cores busy.
test: install
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# Every method over the whole bundled logs against the reference digests (the suite checks their first 60 s).
digests: install
	MOTLEE_FULL_DIGESTS=1 $(BIN)/python -m pytest -q tests/test_replay_digests.py

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# What a user gets from `pip install .`: the wheel in a clean venv, without constraints.txt, run from outside
# the source tree; then a dry run of the resolver with versions other than the pinned ones.
wheel-check: install
	./scripts/wheel-check $(PYTHON)

clean:
	rm -rf $(VENV) out .pytest_cache build dist

constraints: install
	(echo "# Every package of the environment of make install (.[all,dev]), pinned; make constraints regenerates it from .venv."; $(BIN)/python -m pip freeze --exclude-editable) > constraints.txt

# Regenerates every figure and table of docs/results.md (docs/figures, docs/results); about 3 hours on 2 cores.
# MRCLAM: the full MRCLAM_Dataset6 directory (http://asrl.utias.utoronto.ca/datasets/mrclam/).
figures: install
	@test -n "$(MRCLAM)" || { echo "make figures needs MRCLAM=PATH/MRCLAM_Dataset6"; exit 2; }
	$(BIN)/python examples/mobile_experiment.py
	$(BIN)/python examples/static_sweep.py
	$(BIN)/python examples/mrclam_experiment.py $(MRCLAM)
	$(BIN)/python examples/ablations.py
	$(BIN)/python examples/ablations.py --seeds 20 --variants default,attach=newest --name attach_seeds
	$(BIN)/python examples/ablations.py --seeds 20 --variants default,graph-nocov --name nocov_seeds
	$(BIN)/python examples/loss_curve.py --method graph --seeds 0 1 2
	$(BIN)/python examples/seed_study.py --seeds 20
	$(MAKE) benchmarks

benchmarks: install
	mkdir -p docs/results
	$(BIN)/python benchmarks/tracker_speed.py | tee docs/results/tracker_speed.md
	$(BIN)/python benchmarks/smoother_speed.py | tee docs/results/smoother_speed.md
	$(BIN)/python benchmarks/replay_speed.py --methods graph arun none groundtruth --output docs/results/replay_speed.md
