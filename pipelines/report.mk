# Rules of `make report`: each stage runs only when one of its inputs changed, so a second
# `make report` with nothing changed runs no stage. Included by the top-level Makefile
# (BIN, STAMP and the $(STAMP) rule that creates the venv are defined there).
#
#   sample_data/* ─import─▶ build/frf.h5 ─fit─▶ build/modal.h5 ─sweep─▶ build/sweep.h5 ─zerodyn─▶ build/zerodyn.h5
#   build/modal.h5 (+ build/zerodyn.h5) ─simulate─▶ build/sim.h5 (ideal loop), ─simulate_loop─▶ build/sim_loop.h5
#   (the loop as built: filter + force limit, table [simulate_loop]), ─simulate_compensated─▶ build/sim_comp.h5
#   (the compensated design in the loop as built, table [simulate_compensated]);   build/*.h5 ─report─▶ report/index.html
#   build/modal.h5 (+ build/sim_loop.h5) ─export─▶ build/ctl/controller.{json,h,c,mat} (table [export])
#
# The options of every stage come from pipelines/study.toml (python -m recepfl.study). A stage
# whose command or input is not available yet is skipped with a message, and the report is made
# from the files that exist (the index notes what is missing).
# Override on the command line to run your own study (docs/report.md):
#   make report STUDY=my/study.toml SAMPLE_DATA=my/data BUILD=my/build REPORT=my/report
RECEPFL     := $(BIN)/recepfl
STUDY       ?= pipelines/study.toml
RIG         ?= pipelines/gap_rig.toml
SAMPLE_DATA ?= sample_data
BUILD       ?= build
REPORT      ?= report
OPTIONS  = $(BIN)/python -m recepfl.study $(STUDY)
# options of `recepfl report`, e.g. REPORT_OPTIONS=--pdf for a PDF of every figure (with make -B
# or after removing $(REPORT)/index.html: a change of options alone does not rerun the report)
REPORT_OPTIONS ?=
# Python's bytecode: with PYTHONDONTWRITEBYTECODE set in the caller's environment (some shells
# and sandboxes set it) no stage ever writes the .pyc of what it imports, so every stage compiled
# numpy's, scipy's, numba's and h5py's sources again: ≈ 2 s CPU a stage (`import
# recepfl.closedloop` 3.3 s against 1.3 s), ≈ 25 s a make report. The venv is installed without
# bytecode (pip --no-compile): the first stage to import a module writes its .pyc, once.
unexport PYTHONDONTWRITEBYTECODE

# real file dependencies: a stage reruns when its input, the settings, the rig, the environment
# or the library code changes (the report's own code only reruns the report)
# (every subpackage of recepfl/ is globbed: recepfl/closedloop/, recepfl/report/, …)
REPORT_SRC := $(wildcard recepfl/report/*.py) recepfl/cli/report.py
LIB_SRC    := $(filter-out $(REPORT_SRC) recepfl/study.py,$(wildcard recepfl/*.py recepfl/*/*.py))
SAMPLE     := $(wildcard $(SAMPLE_DATA)/*.uff $(SAMPLE_DATA)/*.unv $(SAMPLE_DATA)/*.csv)
MATRIX     := $(wildcard pipelines/test_matrix.toml)
STAGE_DEPS := $(STAMP) $(STUDY) $(LIB_SRC)

# a stage runs when its command exists, the study has its table and its input can be made
have = $(and $(wildcard recepfl/cli/$(1).py),$(shell grep -qs '^\[$(2)\]' $(STUDY) && echo yes))
HAVE_IMPORT  := $(and $(SAMPLE),$(call have,import_,import))
HAVE_FIT     := $(and $(HAVE_IMPORT),$(call have,fit,fit))
HAVE_SWEEP   := $(and $(HAVE_FIT),$(call have,sweep,sweep))
HAVE_ZERODYN := $(and $(HAVE_SWEEP),$(call have,zerodyn,zerodyn))
HAVE_SIM     := $(and $(HAVE_FIT),$(call have,simulate,simulate))
HAVE_SIM_LOOP := $(and $(HAVE_FIT),$(call have,simulate,simulate_loop))
HAVE_ROBUST  := $(and $(HAVE_IMPORT),$(call have,robust,robust))
HAVE_SIM_COMP := $(and $(HAVE_FIT),$(call have,simulate,simulate_compensated))
HAVE_EXPORT  := $(and $(HAVE_FIT),$(call have,export,export))

STAGE_FILES := $(if $(HAVE_IMPORT),$(BUILD)/frf.h5) $(if $(HAVE_FIT),$(BUILD)/modal.h5) \
               $(if $(HAVE_SWEEP),$(BUILD)/sweep.h5) $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5) \
               $(if $(HAVE_SIM),$(BUILD)/sim.h5) $(if $(HAVE_SIM_LOOP),$(BUILD)/sim_loop.h5) \
               $(if $(HAVE_SIM_COMP),$(BUILD)/sim_comp.h5) $(if $(HAVE_ROBUST),$(BUILD)/robust.h5) \
               $(if $(HAVE_EXPORT),$(BUILD)/ctl/controller.json)
SKIPPED := $(if $(HAVE_IMPORT),,import) $(if $(HAVE_FIT),,fit) $(if $(HAVE_SWEEP),,sweep) \
           $(if $(HAVE_ZERODYN),,zerodyn) $(if $(HAVE_SIM),,simulate) $(if $(HAVE_SIM_LOOP),,simulate_loop) \
           $(if $(HAVE_SIM_COMP),,simulate_compensated) $(if $(HAVE_ROBUST),,robust) $(if $(HAVE_EXPORT),,export)
# the identification of the nonlinearity (issue 14, docs/nonlinear.md): a virtual stepped-sine test
# of the rig ([synth_stepped] → build/stepped/), then identify with the fitted modal model
# ([identify] → build/nl.h5 and the [nonlinearity] snippet build/nl.toml)
HAVE_IDENTIFY := $(and $(HAVE_FIT),$(call have,synth,synth_stepped),$(call have,identify,identify))
STAGE_FILES += $(if $(HAVE_IDENTIFY),$(BUILD)/nl.h5)
SKIPPED += $(if $(HAVE_IDENTIFY),,identify)
SKIP_MESSAGE = make report: skipped (no command, no table in $(STUDY), or no input yet): $(strip $(SKIPPED))
# run a stage: `recepfl $(1)` with the options of study table $(3) (default: the table named like
# the stage; a table named otherwise must say `command = "$(1)"`, checked before the run), then
# the chain's input and output (eval: shell-quoted); the wall time of each stage is printed
elapsed = awk -v a=$$t0 -v b=$$(date +%s.%N) 'BEGIN{printf "make report: $(1) took %.1f s\n", b - a}'
check_command = $(if $(3),test "$$($(OPTIONS) $(3) --command)" = $(1) || { echo "make report: [$(3)] of $(STUDY) does not run $(1)" >&2; exit 1; } &&)
run_stage = @t0=$$(date +%s.%N) && $(check_command) opts=$$($(OPTIONS) $(or $(3),$(1))) && \
            echo "$(RECEPFL) $(1) $$opts $(2)" && eval "$(STAGE_ENV) $(RECEPFL) $(1) $$opts $(2)" && $(call elapsed,$(or $(3),$(1)))
# every stage, the warm-up and the report run with one BLAS/OpenMP thread: the stages run
# REPORT_JOBS at a time on a small machine, and the BLAS threads of two stages spin while they
# wait for each other (a cached `synth --stepped-sine` took 10.2 s of CPU at load 6 with OpenBLAS's
# default threads, 3.0 s with one; the matrices here are 3×3 to 12×12, too small to share out).
# STAGE_THREADS= (empty) leaves the caller's environment as it is.
STAGE_THREADS ?= 1
STAGE_ENV = $(if $(STAGE_THREADS),OPENBLAS_NUM_THREADS=$(STAGE_THREADS) OMP_NUM_THREADS=$(STAGE_THREADS) MKL_NUM_THREADS=$(STAGE_THREADS))

# the stages run REPORT_JOBS at a time where the chain allows (synth_stepped beside import … zerodyn,
# robust beside sweep, the three simulate runs two by two …; -Otarget keeps each stage's output
# together); REPORT_JOBS=1 runs them in turn. A second `make report` runs nothing.
REPORT_JOBS ?= 2
report: $(STAMP)
	@t0=$$(date +%s.%N) && $(MAKE) --no-print-directory -j$(REPORT_JOBS) -Otarget $(REPORT)/index.html && \
	  $(call elapsed,everything (REPORT_JOBS=$(REPORT_JOBS)))
	$(if $(strip $(SKIPPED)),@echo "$(SKIP_MESSAGE)")
	$(if $(strip $(STAGE_FILES)),@echo "make report: $(REPORT)/index.html is up to date")

# nl.h5 first: make starts ready jobs in the order of these prerequisites, and its chain (the
# stepped sine's warm-up, synth, identify) must run beside the simulate stages, not after them
$(REPORT)/index.html: $(filter %/nl.h5,$(STAGE_FILES)) $(STAGE_FILES) $(REPORT_SRC) $(STAMP)
	$(if $(strip $(STAGE_FILES)),@t0=$$(date +%s.%N) && echo "$(RECEPFL) report $(BUILD) -o $(REPORT) $(REPORT_OPTIONS)" && $(STAGE_ENV) $(RECEPFL) report $(BUILD) -o $(REPORT) $(REPORT_OPTIONS) && $(call elapsed,report),@echo "make report: no stage file to report on yet")

$(BUILD):
	mkdir -p $@

# the numba kernels (python -m recepfl.closedloop.warmup) compile once into numba's cache, in jobs
# of their own beside import, fit, sweep and zerodyn: first the plant's step, then, each loading
# it from the cache, the ideal loop's kernel with the open-loop one (every simulate stage runs
# that: sim.h5 waits for this job), the loop as built's (sim_loop.h5 and sim_comp.h5 wait for
# both) and the stepped sine (synth): three jobs that can run beside each other and beside the
# first stages. In one job after the plant the closed-loop kernels kept a core idle after zerodyn and
# the simulate stages waiting for both. Order-only: a rerun of a warm-up alone reruns no stage;
# nothing is compiled twice at once. A warm-up that fails only costs time: each stage compiles
# what it runs.
WARM_PLANT   := $(BUILD)/.numba-warm-plant
WARM_IDEAL   := $(BUILD)/.numba-warm-ideal
WARM_BUILT   := $(BUILD)/.numba-warm-built
WARM_STEPPED := $(BUILD)/.numba-warm-stepped
NEED_WARM_IDEAL := $(if $(HAVE_SIM),$(WARM_IDEAL))
NEED_WARM_BUILT := $(if $(HAVE_SIM_LOOP)$(HAVE_SIM_COMP),$(WARM_IDEAL) $(WARM_BUILT))
NEED_WARM_STEPPED := $(if $(HAVE_IDENTIFY),$(WARM_STEPPED))

# $(call warm_part,part,label)
define warm_part
@t0=$$(date +%s.%N) && { $(STAGE_ENV) $(BIN)/python -m recepfl.closedloop.warmup $(RIG) $(1) >/dev/null 2>&1 || \
  echo "make report: the numba warm-up ($(2)) failed (each stage compiles what it runs)"; } && touch $@ && \
  $(call elapsed,numba warm-up of $(2))
endef

$(WARM_PLANT): $(RIG) $(STAGE_DEPS) | $(BUILD)
	$(call warm_part,plant,the plant step)

# after zerodyn too (order-only, when the study has it): every simulate stage waits for zerodyn.h5,
# a 1 s stage that otherwise waited behind these two 5 s jobs
$(WARM_IDEAL): $(RIG) $(STAGE_DEPS) | $(BUILD) $(WARM_PLANT) $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5)
	$(call warm_part,ideal,the ideal loop)

$(WARM_BUILT): $(RIG) $(STAGE_DEPS) | $(BUILD) $(WARM_PLANT) $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5)
	$(call warm_part,built,the loop as built)

$(WARM_STEPPED): $(RIG) $(STAGE_DEPS) | $(BUILD) $(WARM_PLANT)
	$(call warm_part,stepped,the stepped sine)

$(BUILD)/frf.h5: $(SAMPLE) $(STAGE_DEPS) | $(BUILD)
	$(call run_stage,import,-o $@)

$(BUILD)/modal.h5: $(BUILD)/frf.h5 $(STAGE_DEPS)
	$(call run_stage,fit,$< -o $@)

$(BUILD)/sweep.h5: $(BUILD)/modal.h5 $(RIG) $(STAGE_DEPS)
	$(call run_stage,sweep,$< -o $@)

$(BUILD)/zerodyn.h5: $(BUILD)/sweep.h5 $(STAGE_DEPS)
	$(call run_stage,zerodyn,$< -o $@)

$(BUILD)/sim.h5: $(BUILD)/modal.h5 $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5) $(RIG) $(MATRIX) $(STAGE_DEPS) | $(NEED_WARM_IDEAL)
	$(call run_stage,simulate,--controller $< $(if $(HAVE_ZERODYN),--zerodyn $(BUILD)/zerodyn.h5) -o $@)

$(BUILD)/sim_loop.h5: $(BUILD)/modal.h5 $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5) $(RIG) $(MATRIX) $(STAGE_DEPS) | $(NEED_WARM_BUILT)
	$(call run_stage,simulate,--controller $< $(if $(HAVE_ZERODYN),--zerodyn $(BUILD)/zerodyn.h5) -o $@,simulate_loop)

# how sure the verdict is (docs/robust.md): a population of plausible tests from frf.h5
$(BUILD)/robust.h5: $(BUILD)/frf.h5 $(RIG) $(MATRIX) $(STAGE_DEPS)
	$(call run_stage,robust,$< -o $@)

$(BUILD)/sim_comp.h5: $(BUILD)/modal.h5 $(if $(HAVE_ZERODYN),$(BUILD)/zerodyn.h5) $(RIG) $(MATRIX) $(STAGE_DEPS) | $(NEED_WARM_BUILT)
	$(call run_stage,simulate,--controller $< $(if $(HAVE_ZERODYN),--zerodyn $(BUILD)/zerodyn.h5) -o $@,simulate_compensated)

# the controller of one case for a real-time target; rerun from its JSON against sim_loop.h5 when there is one
$(BUILD)/ctl/controller.json: $(BUILD)/modal.h5 $(if $(HAVE_SIM_LOOP),$(BUILD)/sim_loop.h5) $(RIG) $(STAGE_DEPS)
	$(call run_stage,export,$< $(if $(HAVE_SIM_LOOP),--verify-sim $(BUILD)/sim_loop.h5) -o $(BUILD)/ctl)

$(BUILD)/stepped/stepped.uff: $(RIG) $(STAGE_DEPS) | $(BUILD) $(NEED_WARM_STEPPED)
	$(call run_stage,synth,-o $(BUILD)/stepped,synth_stepped)

$(BUILD)/nl.h5: $(BUILD)/modal.h5 $(BUILD)/stepped/stepped.uff $(STAGE_DEPS)
	$(call run_stage,identify,$< $(BUILD)/stepped/stepped.uff -o $@)
