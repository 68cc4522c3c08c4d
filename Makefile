# Two commands on a fresh machine (see README.md):
#   make demo   set up, start a server with a built-in dataset, a simulated scanner and a viewer
#   make test   set up, build, and run every test (C++ ctest + pytest)
SHELL := /bin/bash
VENV ?= .venv
VENV_ABS := $(abspath $(VENV))
PY := $(VENV_ABS)/bin/python
PIP := $(PY) -m pip
GOBIN := $(CURDIR)/build/gobin
export GOBIN
export PATH := $(GOBIN):$(VENV_ABS)/bin:$(PATH)
JOBS ?= $(shell nproc)

.PHONY: setup system venv tools node ghz build cpp-format-check format cpp-test cpp-sanitize cpp-arm py-test py-lint stubs test reliability demo dev clean lint

system:
	bash scripts/setup_system.sh

$(VENV_ABS)/.deps: pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q "scikit-build-core>=0.10" "pybind11==3.1.0" "grpcio-tools>=1.66" \
	  $$($(PY) scripts/deps.py)
	touch $@

venv: $(VENV_ABS)/.deps

tools: $(GOBIN)/grpcurl $(GOBIN)/grpc_health_probe
$(GOBIN)/grpcurl:
	go install github.com/fullstorydev/grpcurl/cmd/grpcurl@v1.9.3
$(GOBIN)/grpc_health_probe:
	go install github.com/grpc-ecosystem/grpc-health-probe@v0.4.57
	ln -sf grpc-health-probe $(GOBIN)/grpc_health_probe

# ghz (gRPC load generator) is only needed by `make reliability` and the service/soak benchmarks,
# so `make test` does not fetch it.
ghz: $(GOBIN)/ghz
$(GOBIN)/ghz:
	go install github.com/bojand/ghz/cmd/ghz@v0.120.0

# The Node.js conformance client's packages (tests/node_conformance, versions in its
# package-lock.json); node and npm come with the machine or Debian's nodejs (setup_system.sh).
NODE_CONFORMANCE := tests/node_conformance
node: $(NODE_CONFORMANCE)/node_modules/.package-lock.json
$(NODE_CONFORMANCE)/node_modules/.package-lock.json: $(NODE_CONFORMANCE)/package-lock.json
	cd $(NODE_CONFORMANCE) && npm ci --no-audit --no-fund --ignore-scripts

setup: system venv tools node

# Installs the project into the venv exactly as `pip install .` does (no source-tree imports).
build: venv
	$(PIP) install -q --no-build-isolation .

# The C++ layout (.clang-format) with the pinned clang-format from the venv: `cpp-format-check`
# fails on any file that differs (part of `make test`), `format` rewrites them in place.
cpp-format-check: venv
	CLANG_FORMAT=$(VENV_ABS)/bin/clang-format bash scripts/check_cpp_format.sh

format: venv
	CLANG_FORMAT=$(VENV_ABS)/bin/clang-format bash scripts/check_cpp_format.sh --fix

cpp-test:
	cmake -S core_cpp -B build/ctest -G Ninja -DCUBE3_BUILD_TESTS=ON -DCMAKE_BUILD_TYPE=Release > /dev/null
	cmake --build build/ctest -j $(JOBS)
	cd build/ctest && ctest --output-on-failure -j $(JOBS)

# The C++ units again under AddressSanitizer + UndefinedBehaviorSanitizer.
cpp-sanitize:
	cmake -S core_cpp -B build/asan -G Ninja -DCUBE3_BUILD_TESTS=ON -DCUBE3_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	cmake --build build/asan -j $(JOBS)
	cd build/asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --output-on-failure -j $(JOBS)

# The fast engine's SIMD kernels compiled for 64-bit Arm (NEON), which no x86 machine runs.
cpp-arm:
	bash scripts/check_arm_build.sh

py-test:
	cd tests && $(PY) -m pytest -q -p no:cacheprovider

# Lint (ruff, settings in pyproject.toml) and type-check the installed packages (mypy reads the
# generated gRPC stubs and cube3/_core/*.pyi from there, hence `build` first).
MYPY_PACKAGES := -p cube3 -p cube3_wire -p cube3_client -p cube3_server -p cube3_app -p cube3_bench
py-lint: build
	$(VENV_ABS)/bin/ruff check .
	$(VENV_ABS)/bin/mypy $(MYPY_PACKAGES)

# Regenerate the stub of the compiled core from the installed bindings (tests/test_core_stub.py
# fails while it is out of date); `make build` again to install the new stub.
stubs: build
	rm -rf build/stubs
	$(VENV_ABS)/bin/pybind11-stubgen cube3._core -o build/stubs
	rm -rf core_cpp/python/cube3/_core
	cp -r build/stubs/cube3/_core core_cpp/python/cube3/_core

test: setup cpp-format-check build py-lint cpp-test cpp-sanitize cpp-arm py-test

# The heavier runs, not part of `make test` (README "Reliability"): 1000 fuzzed calls per rpc,
# 400 corrupted files per reader format, the fault tests, a 5-minute soak and ghz on Render.
# Figures go to bench/results/ (fuzz_rpc.json, soak.json) and the console.
FUZZ_EXAMPLES ?= 1000
FUZZ_FILES ?= 400
SOAK_SECONDS ?= 300
reliability: setup build ghz
	mkdir -p bench/results
	cd tests && CUBE3_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) CUBE3_FUZZ_FILES=$(FUZZ_FILES) \
	  CUBE3_FUZZ_REPORT=$(CURDIR)/bench/results/fuzz_rpc.json \
	  $(PY) -m pytest -q -s -p no:cacheprovider test_fuzz_rpc.py test_fuzz_readers.py test_faults.py
	$(PY) -m cube3_app.cli bench soak --duration $(SOAK_SECONDS) --out bench/results/soak.json

demo: setup build
	$(PY) -m cube3_app.demo

# Developer build: _core and the gRPC code in the source tree; run pytest with PYTHONPATH=build/devpath.
dev: venv
	cmake -S . -B build/dev -G Ninja -DCUBE3_INPLACE=ON -DPython_EXECUTABLE=$(PY) \
	  -Dpybind11_DIR=$$($(PY) -c 'import pybind11; print(pybind11.get_cmake_dir())') > /dev/null
	cmake --build build/dev -j $(JOBS)
	mkdir -p build/devpath
	ln -sfn $(CURDIR)/core_cpp/python/cube3 build/devpath/cube3
	ln -sfn $(CURDIR)/server/cube3_server build/devpath/cube3_server
	ln -sfn $(CURDIR)/client/cube3_client build/devpath/cube3_client
	ln -sfn $(CURDIR)/proto/cube3_wire build/devpath/cube3_wire
	ln -sfn $(CURDIR)/app/cube3_app build/devpath/cube3_app
	ln -sfn $(CURDIR)/bench build/devpath/cube3_bench

lint:
	$(VENV_ABS)/bin/hadolint docker/Dockerfile

clean:
	rm -rf build core_cpp/python/cube3/_core*.so proto/cube3_wire/v1
