# FDPE top-level entry points. Every target installs missing Debian packages first.
BUILD_DIR ?= build
BUILD_ASAN_DIR ?= build-asan
BUILD_TSAN_DIR ?= build-tsan
JOBS ?= $(shell nproc)
CTEST_ARGS ?=
CONFIG ?=

.PHONY: deps deps-live deps-fuzz configure build demo fleet-demo sim-demo test test-long test-live test-asan test-asan-ci test-tsan secure-starts \
        install package compose-file bench bench-lossy bench-secure bench-lockstep bench-checkpoint bench-memory bench-load bench-steps bench-steps-sweep \
        bench-k100-lockstep bench-record configure-fuzz build-fuzz fuzz fuzz-smoke fuzz-corpus clean

deps:
	@bash scripts/install-deps.sh

# The live deployment tests' packages too (Docker engine, docker-compose, debootstrap, nspawn).
deps-live:
	@bash scripts/install-deps.sh --live

# The fuzzers' packages (clang, libFuzzer): `make fuzz` and friends, docs/fuzzing.md.
deps-fuzz:
	@bash scripts/install-deps.sh --fuzz

configure: deps
	@cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=Release -DFDPE_WERROR=ON > $(BUILD_DIR).configure.log 2>&1 || (cat $(BUILD_DIR).configure.log; exit 1)

build: configure
	@cmake --build $(BUILD_DIR) -j $(JOBS)

# The main job: a real multi-process DDS swarm on loopback (10 agents + data generator), then
# Figure 1, the summary and a bit-for-bit check against the in-process simulator.
DEMO_CONFIG ?= config/swarm-demo.yaml
demo: build
	@$(BUILD_DIR)/services/swarm/fdpe-swarm up $(if $(CONFIG),$(CONFIG),$(DEMO_CONFIG))

# The worked example of logged data (docs/datasets.md): six robots' HDF5 logs written by
# scripts/fleet_logs.py, a new controller evaluated by a DDS swarm (one fdpe-agent per robot, each
# reading only its own file) and in fdpe-sim with each robot alone; prints V(s) of the network,
# of each robot and the closed-form v_pi, writes results/fleet-demo/fleet-demo.png (docs/benchmarks.md, "Demos and long runs",
# has its duration).
fleet-demo: build
	@/usr/bin/python3 scripts/fleet_demo.py $(BUILD_DIR) results/fleet-demo

# The in-process simulator on the embedded default (the paper's K=100 scenario, 2000 epochs):
# reproduces Figure 1 in a few seconds.
sim-demo: build
	@$(BUILD_DIR)/services/sim/fdpe-sim $(if $(CONFIG),--config $(CONFIG),)

test: build
	@cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS) -LE 'long|live' $(CTEST_ARGS)

# The Debian packages (docs/deployment.md, "Packages"): fdpe_<version>_amd64.deb and
# fdpe-dev_<version>_amd64.deb in $(BUILD_DIR)/packages; lintian checks them in `make test`.
package: build
	@bash scripts/package.sh $(BUILD_DIR)

# Long runs (K=100 process swarm and friends), not run by CI.
test-long: build
	@cd $(BUILD_DIR) && ctest --output-on-failure -L long -LE live $(CTEST_ARGS)

# Live deployment tests (docs/deployment.md): systemd as PID 1 in systemd-nspawn containers and
# a docker-compose swarm on a Docker engine the test starts itself; each ends after a kill -9
# bit-identical to fdpe-sim. Builds (once, cached in $(BUILD_DIR)/live) the base rootfs.
test-live: deps-live build
	@cd $(BUILD_DIR) && ctest --output-on-failure -L live $(CTEST_ARGS)

# Sanitizer builds (docs/sanitizers.md): FDPE's own code instrumented, Fast DDS not; each in its
# own build folder, built by clang (`make deps-fuzz` installs it and its sanitizer runtimes) with
# line tables for file:line in the reports. scripts/sanitized-ctest.sh sets the runtime options
# and suppression files (tests/sanitizers/), which every spawned agent inherits, and fails on any
# report. Test timeouts are scaled (FDPE_TEST_TIME_SCALE: 3 and 8). ASan + UBSan by clang at
# -O0: a cold build of everything takes minutes where gcc's -O2 -g took over 25 for a third of it
# (measured, docs/sanitizers.md); the checks are the same at any level. TSan stays gcc -O2 -g,
# the build its reviewed suppressions (tests/sanitizers/tsan.supp) were made against.
SAN_CMAKE_ARGS = -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFDPE_WERROR=ON -DFDPE_BUILD_BENCH=OFF
ASAN_CMAKE = CC=clang CXX=clang++ cmake -S . $(SAN_CMAKE_ARGS) "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O0 -gline-tables-only" \
	  -DFDPE_SANITIZE=address,undefined
TSAN_CMAKE = cmake -S . $(SAN_CMAKE_ARGS) -DFDPE_SANITIZE=thread

# ASan + UBSan over the whole suite of `make test` (not long, not live).
test-asan: deps deps-fuzz
	@$(ASAN_CMAKE) -B $(BUILD_ASAN_DIR) > $(BUILD_ASAN_DIR).configure.log 2>&1 || (cat $(BUILD_ASAN_DIR).configure.log; exit 1)
	@cmake --build $(BUILD_ASAN_DIR) -j $(JOBS)
	@scripts/sanitized-ctest.sh asan $(BUILD_ASAN_DIR) -j $(JOBS) -LE 'long|live' $(CTEST_ARGS)

# What CI runs: ASan + UBSan over the unit tests and one real 10-agent swarm (fdpe-swarm, agents
# and data generator as processes over Fast DDS, bit-identical to the simulator). Builds only
# what those need (fdpe_unit_and_swarm_tests in tests/CMakeLists.txt): about 4 minutes cold on
# 2 cores. Its own folder, so that it never reuses a tree of another configuration.
BUILD_ASAN_CI_DIR ?= build-asan-ci
ASAN_CI_SWARM_TEST = ^K/SwarmBitIdentity.EveryAgentEqualsTheSimulatorForEveryAlgorithm/10$$
test-asan-ci: deps deps-fuzz
	@$(ASAN_CMAKE) -B $(BUILD_ASAN_CI_DIR) > $(BUILD_ASAN_CI_DIR).configure.log 2>&1 || (cat $(BUILD_ASAN_CI_DIR).configure.log; exit 1)
	@cmake --build $(BUILD_ASAN_CI_DIR) -j $(JOBS) --target fdpe_unit_and_swarm_tests
	@scripts/sanitized-ctest.sh asan $(BUILD_ASAN_CI_DIR) -j $(JOBS) -L unit $(CTEST_ARGS)
	@scripts/sanitized-ctest.sh asan $(BUILD_ASAN_CI_DIR) -R '$(ASAN_CI_SWARM_TEST)' $(CTEST_ARGS)

# TSan over the tests where Fast DDS's listener threads meet the agent's thread: the DDS,
# swarm and durable tests (labels dds and swarm; the durable ones are all labelled swarm too).
# Builds only their targets (fdpe_dds_and_swarm_tests). Not in CI.
test-tsan: deps
	@$(TSAN_CMAKE) -B $(BUILD_TSAN_DIR) > $(BUILD_TSAN_DIR).configure.log 2>&1 || (cat $(BUILD_TSAN_DIR).configure.log; exit 1)
	@cmake --build $(BUILD_TSAN_DIR) -j $(JOBS) --target fdpe_dds_and_swarm_tests
	@scripts/sanitized-ctest.sh tsan $(BUILD_TSAN_DIR) -j $(JOBS) -L 'dds|swarm' -LE 'long|live' $(CTEST_ARGS)

# Installs like a Debian package would: `make install PREFIX=/usr DESTDIR=/tmp/pkg`.
PREFIX ?= /usr/local
install: build
	@DESTDIR=$(DESTDIR) cmake --install $(BUILD_DIR) --prefix $(PREFIX)

# Regenerates docker/compose.yaml from docker/swarm-5.yaml (a test keeps the two in sync).
compose-file: build
	@cd docker && ../$(BUILD_DIR)/services/swarm/fdpe-swarm compose swarm-5.yaml --build-context .. > compose.yaml

# ---- benchmarks (docs/benchmarks.md) ---------------------------------------------------------
# Each target prints its figures and writes its run, {"meta": {command, date, commit, machine},
# "results": {...}}, to $(BUILD_DIR)/bench/<variant>.json (bench, lossy, secure, lockstep, memory,
# load, checkpoint, steps, steps-sweep). The docs' tables are generated from docs/benchmarks.json: record a run
# and render them with
#   python3 scripts/benchmarks.py record $(BUILD_DIR)/bench/lockstep.json && python3 scripts/benchmarks.py render
# or `make bench-record` (every run file in $(BUILD_DIR)/bench, oldest first). Never edit the tables by hand.

# Simulator, K=2 latency against raw Fast DDS, K=10 swarm and memory, durable agents, the combine protocols.
bench: build
	@bash scripts/bench.sh $(BUILD_DIR)

# Lossy links only (root: network namespaces): K=10 over 10 hosts at 0/5/20/40% loss, ~6 min.
bench-lossy: build
	@bash scripts/bench.sh $(BUILD_DIR) --lossy-only

# The combine protocols (dds.combine_protocol): K=2 reliable and lockstep against the raw round
# trips, interleaved, medians of 5; as root also K=10 over 10 hosts at 20% loss. ~6 min.
bench-lockstep: build
	@bash scripts/bench.sh $(BUILD_DIR) --lockstep-only

# What a checkpoint costs (build/tests/bench/bench_checkpoint): encode, durable save and the
# retention window's copy, with glibc's allocator defaults and the services' settings, ~2 min.
bench-checkpoint: build
	@bash scripts/bench.sh $(BUILD_DIR) --checkpoint-only

# The paper's network of 100 lockstep agent processes for 200 epochs (tests/bench/k100-lockstep.yaml,
# 5-8 minutes on 2 cores): docs/benchmarks.md, "K=100 agent processes, lockstep".
bench-k100-lockstep: build
	@bash scripts/bench.sh $(BUILD_DIR) --k100-lockstep-only

# Memory against N (the O(1) claim): K=2 peak RSS per agent at N = 60, 6000 and 60 000, the
# checkpoint interval capped (agent.checkpoint_max_rounds) and uncapped, about a minute.
bench-memory: build
	@bash scripts/bench.sh $(BUILD_DIR) --memory-only

# Loading a robot's log (scenario.kind dataset): 10^6 transitions from CSV and from HDF5 (the
# Minari layout), episodes of 100 and of 1000 steps, medians of 5 interleaved loads, each in a
# fresh process; time and peak memory. ~2 min. JSON lines in $(BUILD_DIR)/bench/load-*.json; under
# GLIBC_TUNABLES=glibc.malloc.hugetlb=1 the run is load-hugetlb.json.
bench-load: build
	@bash scripts/bench.sh $(BUILD_DIR) --load-only

# DDS-Security against plain DDS, both combine protocols: K=2 iteration time and K=10 iterations/s, ~6 min.
bench-secure: build
	@bash scripts/bench.sh $(BUILD_DIR) --secure-only

# Secure discovery across hosts (root: network namespaces): a secure 10-agent swarm over
# --hosts 10 started 20 times in a row, each must end bit-identical (docs/security.md). ~12 min.
secure-starts: build
	@bash scripts/secure-starts.sh $(BUILD_DIR) 20

# mu_theta: auto against a grid search of constant steps over the declared grid of networks
# (docs/benchmarks.md, "Steps that need no tuning"), ~20 min on 2 cores.
bench-steps: build
	@python3 scripts/bench_steps.py $(BUILD_DIR) --jobs $(JOBS)

# mu_theta: auto alone on networks drawn at random inside the grid's ranges (AUV and finite-MDP),
# the way a tester picks them: never diverge, reach 1e-10. SWEEP_SEED picks the draw; ~5 min.
SWEEP_SEED ?= 11
bench-steps-sweep: build
	@python3 scripts/sweep_auto_steps.py $(BUILD_DIR) --jobs $(JOBS) --seed $(SWEEP_SEED)

# Records the bench runs of $(BUILD_DIR)/bench (or BENCH_RUNS=FILE...) into docs/benchmarks.json, the
# oldest first, then renders the tables and figures of docs/benchmarks.md, README.md and docs/.
BENCH_RUNS ?= $(wildcard $(addprefix $(BUILD_DIR)/bench/,bench.json lossy.json secure.json lockstep.json memory.json \
              load.json load-hugetlb.json checkpoint.json steps.json steps-sweep.json))
bench-record:
	$(if $(BENCH_RUNS),,$(error no bench run in $(BUILD_DIR)/bench: run make bench or one of its variants first))
	@for f in $$(ls -tr $(BENCH_RUNS)); do python3 scripts/benchmarks.py record $$f || exit 1; done
	@python3 scripts/benchmarks.py render

# ---- fuzzing (docs/fuzzing.md) ---------------------------------------------------------------
# A separate clang build with libFuzzer, ASan and UBSan; each fuzzer runs FUZZ_SECONDS on a copy
# of its seed corpus in $(BUILD_FUZZ_DIR)/fuzz-runs/ and the target fails on any finding.
# `make fuzz` (120 s each) is the documented 2-minute run; `make fuzz-smoke` is CI's short one.
BUILD_FUZZ_DIR ?= build-fuzz
FUZZ_SECONDS ?= 120
FUZZ_SMOKE_SECONDS ?= 15
FUZZ_JOBS ?= $(JOBS)
FUZZERS ?= config wire checkpoint checkpoint_file journal csv_log

configure-fuzz: deps deps-fuzz
	@CC=clang CXX=clang++ cmake -S . -B $(BUILD_FUZZ_DIR) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFDPE_BUILD_FUZZERS=ON \
	  -DFDPE_BUILD_TESTS=OFF -DFDPE_BUILD_BENCH=OFF > $(BUILD_FUZZ_DIR).configure.log 2>&1 \
	  || (cat $(BUILD_FUZZ_DIR).configure.log; exit 1)

build-fuzz: configure-fuzz
	@cmake --build $(BUILD_FUZZ_DIR) --target fdpe_fuzzers -j $(FUZZ_JOBS)

fuzz: build-fuzz
	@bash tests/fuzz/run.sh $(BUILD_FUZZ_DIR) $(FUZZ_SECONDS) $(FUZZERS)

fuzz-smoke: build-fuzz
	@bash tests/fuzz/run.sh $(BUILD_FUZZ_DIR) $(FUZZ_SMOKE_SECONDS) $(FUZZERS)

# Regenerates the committed seed corpora (tests/fuzz/corpus) from a real session.
fuzz-corpus: build-fuzz
	@bash tests/fuzz/make_corpus.sh $(BUILD_FUZZ_DIR)

clean:
	@rm -rf $(BUILD_DIR) $(BUILD_DIR).configure.log $(BUILD_FUZZ_DIR) $(BUILD_FUZZ_DIR).configure.log \
	  $(BUILD_ASAN_DIR) $(BUILD_ASAN_CI_DIR) $(BUILD_TSAN_DIR) $(BUILD_ASAN_DIR).configure.log \
	  $(BUILD_ASAN_CI_DIR).configure.log $(BUILD_TSAN_DIR).configure.log
