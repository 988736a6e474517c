# The two commands a newcomer needs: `make demo` and `make test`.
# Each installs missing Debian packages, configures and builds, then runs.
PRESET ?= release
BUILD_DIR := build/$(PRESET)
JOBS ?= $(shell nproc)

.PHONY: all deps configure build demo test asan-test fuzz fuzz-ci install examples bench format clean

all: build

deps:
	@scripts/install-deps.sh

$(BUILD_DIR)/build.ninja: CMakePresets.json | deps
	cmake --preset $(PRESET)

configure: deps $(BUILD_DIR)/build.ninja

build: configure
	cmake --build --preset $(PRESET) -j $(JOBS)

# The demo needs only the command-line tool: build that target, not the test suite.
demo: configure
	cmake --build --preset $(PRESET) -j $(JOBS) --target mirrorcal
	$(BUILD_DIR)/apps/mirrorcal demo --out-dir $(BUILD_DIR)/demo

test: build
	ctest --preset $(PRESET) -j $(JOBS)

asan-test:
	$(MAKE) test PRESET=asan

# libFuzzer targets of the loaders (fuzz preset, clang): FUZZ_SECONDS per target (docs/fuzzing.md).
FUZZ_SECONDS ?= 60
fuzz: deps
	fuzz/run.sh $(FUZZ_SECONDS)

# The CI's fuzz stage: a fixed number of inputs per target from a fixed seed (reproducible).
fuzz-ci: deps
	FUZZ_RUNS=ci fuzz/run.sh

install: build
	cmake --install $(BUILD_DIR)

# Builds examples/consumer against the installed package, as an outside project would.
examples: install
	cmake -S examples/consumer -B $(BUILD_DIR)/consumer -G Ninja \
	  -DCMAKE_PREFIX_PATH=$(abspath $(BUILD_DIR)/install)
	cmake --build $(BUILD_DIR)/consumer
	$(BUILD_DIR)/consumer/consumer
	$(BUILD_DIR)/install/bin/mirrorcal --version
	test -f $(BUILD_DIR)/install/share/mirrorcal/plot_study.py
	test -f $(BUILD_DIR)/install/share/mirrorcal/cells/default.yaml
	$(BUILD_DIR)/install/bin/mirrorcal-import-rosbag --help > /dev/null
	for f in LICENSE CHANGELOG.md CITATION.cff README.md rosbag.md formats.md; do \
	  test -f $(BUILD_DIR)/install/share/doc/mirrorcal/$$f || { echo "not installed: $$f"; exit 1; }; done
	@# The installed Python package imports from the prefix alone (docs/python.md).
	pydir=$$(sed -n 's/^MIRRORCAL_PYTHON_INSTALL_DIR:STRING=//p' $(BUILD_DIR)/CMakeCache.txt); \
	if [ -n "$$pydir" ]; then cd / && PYTHONPATH=$(abspath $(BUILD_DIR)/install)/$$pydir \
	  /usr/bin/python3 -c 'import mirrorcal; print("python package:", mirrorcal.__file__, mirrorcal.default_cell())'; fi

bench: build
	$(BUILD_DIR)/bench/bench_geometry

format:
	find geometry solvers calib datasets pipeline studies apps tests bench examples -name '*.[ch]pp' | xargs clang-format -i

clean:
	rm -rf build
