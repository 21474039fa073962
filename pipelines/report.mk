# Rules of `make report`: each stage runs only when its inputs changed.
# Included by the top-level Makefile (BIN, STAMP are defined there).
RECEPFL := $(BIN)/recepfl
BUILD   := build

report: $(STAMP)
	@echo "make report: the pipeline stages are not implemented yet"
