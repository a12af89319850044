# LieSub build, test, demo and benchmark entry points.
# Every target creates what it needs on a fresh machine (virtual environments, bpy wheels,
# Debian packages); nothing has to be installed beforehand.

SHELL := /bin/bash
PYTHON ?= python3
VERSION := $(shell sed -n 's/^version *= *"\(.*\)"/\1/p' blender_manifest.toml)

# bpy 5.0 (current), bpy 4.2 (LTS) and bpy 4.4 (the first with slotted actions, where
# F-curves are created without group names), each in its own virtual environment.
VENV := .venv
VENV42 := .venv-bpy42
VENV44 := .venv-bpy44
BPY_VERSION := 5.0.1
BPY42_VERSION := 4.2.23
BPY44_VERSION := 4.4.0
TEST_DEPS := pytest hypothesis scipy ruff openjd-cli

PY := $(VENV)/bin/python
PY42 := $(VENV42)/bin/python
PY44 := $(VENV44)/bin/python

# The manual's tools, in their own environment (pinned: a strict build must not change
# with a release); numpy for the tables computed from the core while the site is built,
# ruff to format the API pages' signatures.
VENVDOCS := .venv-docs
DOCS_DEPS := mkdocs==1.6.1 mkdocs-material==9.8.3 mkdocstrings-python==2.0.11 numpy ruff
MKDOCS := env NO_MKDOCS_2_WARNING=1 $(VENVDOCS)/bin/mkdocs

.PHONY: all test test-core test-blender test-bpy42 test-bpy44 test-older-files test-real real-blender lint demo build bench clean docs test-docs

all: test

$(VENV)/.done: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "bpy==$(BPY_VERSION)" $(TEST_DEPS)
	$(PY) -m pip install -q --no-deps -e .
	touch $@

$(VENV42)/.done: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install -q --upgrade pip
	$(PY42) -m pip install -q "bpy==$(BPY42_VERSION)" pytest hypothesis scipy openjd-cli
	$(PY42) -m pip install -q --no-deps -e .
	touch $@

# bpy 4.4 was built against numpy 1.x.
$(VENV44)/.done: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV44)
	$(PY44) -m pip install -q --upgrade pip
	$(PY44) -m pip install -q "bpy==$(BPY44_VERSION)" "numpy<2" pytest hypothesis scipy openjd-cli
	$(PY44) -m pip install -q --no-deps -e .
	touch $@

$(VENVDOCS)/.done:
	$(PYTHON) -m venv $(VENVDOCS)
	$(VENVDOCS)/bin/python -m pip install -q --upgrade pip
	$(VENVDOCS)/bin/python -m pip install -q $(DOCS_DEPS)
	touch $@

venv: $(VENV)/.done

lint: $(VENV)/.done
	tools/timed.sh $@ $(VENV)/bin/ruff check .

# The manual (mkdocs.yml, docs/) built into site/: its option, flag and scheme tables are
# generated from the code (docs/hooks/), its API pages from the docstrings.
docs: $(VENVDOCS)/.done
	$(MKDOCS) build

# The manual built strictly (a broken link or anchor, or a docstring the API pages cannot
# render, fails), and every example of it and of README.md run (tests/test_docs.py).
test-docs: $(VENVDOCS)/.done $(VENV)/.done
	tools/timed.sh "$@ (strict build)" $(MKDOCS) build --strict --site-dir .cache/site-strict
	tools/timed.sh $@ $(PY) -m pytest -q tests/test_docs.py

test-core: $(VENV)/.done
	tools/timed.sh $@ $(PY) -m pytest -q tests/core tests/test_import_without_bpy.py tests/test_layout.py

test-blender: $(VENV)/.done
	tools/timed.sh $@ $(PY) -m pytest -q tests/blender -m "not real_blender"

test-bpy42: $(VENV42)/.done
	tools/timed.sh $@ $(PY42) -m pytest -q tests/blender -m "not real_blender"

test-bpy44: $(VENV44)/.done
	tools/timed.sh $@ $(PY44) -m pytest -q tests/blender -m "not real_blender"

# Files saved by bpy 4.2 (legacy actions) and 4.4 (slotted), fitted and refined in bpy 5.0.
test-older-files: $(VENV)/.done $(VENV42)/.done $(VENV44)/.done
	tools/timed.sh $@ $(PY) -m pytest -q tests/older_files

# The whole suite: lint, the manual (strict build, its examples), core, Blender layer on bpy 5.0, 4.2 and 4.4 (including the built zip's
# install test), files saved by the older two opened in 5.0, and the zip in Debian's real
# Blender binaries 4.3 and 5.2 (needs root for the chroots). The stages run TEST_JOBS at a
# time (one per core; each stage's output is printed whole when it ends, with its time);
# `make test TEST_JOBS=1` runs them one after another. The real binaries' chroots (mostly
# downloads) are set up first, beside the virtual environments; their tests go last, one
# stage per binary (beside the bpy suites they slowed the whole run from 14.4 to 16.5
# minutes).
TEST_JOBS ?= $(shell nproc 2>/dev/null || echo 2)
TEST_STAGES := real-blender lint test-docs test-core test-blender test-bpy42 test-bpy44 test-older-files test-real
test:
	@start=$$SECONDS; $(MAKE) --no-print-directory -j$(TEST_JOBS) --output-sync=target \
		$(TEST_STAGES); rc=$$?; echo "== make test: $$((SECONDS - start)) s"; exit $$rc

# The demo scenes, rendered headless (Workbench) into demo_scenes/out/, with their .blend
# files; small copies of the pictures shown in the README are refreshed in docs/.
DEMO_OUT := demo_scenes/out
demo: $(VENV)/.done
	$(PY) demo_scenes/figure1.py --out $(DEMO_OUT) --docs docs
	$(PY) demo_scenes/figure2.py --out $(DEMO_OUT) --docs docs --animation
	$(PY) demo_scenes/compare.py --out $(DEMO_OUT) --docs docs
	$(PY) demo_scenes/fit_die.py --out $(DEMO_OUT) --docs docs

# Benchmarks against pytransform3d, scipy, nla.bake and the foreach_set floor (bench/README.md):
# prints the tables and writes bench/results.md and docs/scaling.png (5 to 10 minutes).
bench: $(VENV)/.done
	$(PY) -m pip install -q pytransform3d matplotlib
	$(VENV)/bin/python bench/run_all.py

# dist/liesub-$(VERSION).zip, built and validated with Blender's extension tool from the bpy wheel.
build: $(VENV)/.done
	$(PY) tools/build_extension.py

# Debian's blender in debootstrap chroots, one per suite, cached in .cache/<suite>-blender
# (root): trixie ships Blender 4.3, sid 5.2 (tests/real_blender/realblender.py, SUITES).
REAL_SUITES := trixie sid
real-blender:
	for suite in $(REAL_SUITES); do \
		LIESUB_SUITE=$$suite tools/timed.sh "$@ $$suite" tools/real_blender.sh setup || exit 1; done

# The built zip installed into and run by each real Blender binary (every test once per binary;
# 4.3 also opens a file bpy 4.2 saved, and 5.2 one that 4.3 saved), one binary per stage
# (test-real-trixie, test-real-sid), so that make test runs them side by side.
REAL_TESTS := $(addprefix test-real-,$(REAL_SUITES))
.PHONY: $(REAL_TESTS)
test-real: $(REAL_TESTS)
$(REAL_TESTS): test-real-%: build real-blender $(VENV42)/.done
	LIESUB_REAL_SUITES="$*" LIESUB_ZIP=dist/liesub-$(VERSION).zip \
		tools/timed.sh $@ $(PY) -m pytest -q tests/real_blender

clean:
	rm -rf $(VENV) $(VENV42) $(VENV44) $(VENVDOCS) dist build site .pytest_cache .ruff_cache demo_scenes/out
