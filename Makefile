# One entry point for everything: `make run`, `make test`; `make help` lists the rest.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
BUILD  := build

CC      ?= gcc
CSTD    := -std=c99 -Wall -Wextra -Werror -pedantic
SAN     := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
FUZZ_N  ?= 100000

PROTO_C := protocol/c/proto.c
PROTO_H := protocol/c/proto.h
FW_SRC  := firmware/app.c firmware/hal.c firmware/ring.c $(PROTO_C)
FW_HDR  := $(wildcard firmware/*.h) $(PROTO_H)
EMU_SRC := $(wildcard sim_mcu/csrc/*.c)
EMU_HDR := $(wildcard sim_mcu/csrc/*.h)
FW_INC  := -Ifirmware -Iprotocol/c -Isim_mcu/csrc
IMAGE   := $(BUILD)/firmware.img
SLOT    := $(BUILD)/flash/firmware.img

.PHONY: help setup run test ctest fuzz firmware flash conformance paper bench lint clean

help:
	@echo "make run                     run the main job"
	@echo "make test                    all tests (Python and C, sanitizers on)"
	@echo "make setup                   create .venv with the pinned packages (automatic)"
	@echo "make firmware | flash        build the emulation image | write it to the emulator's flash"
	@echo "make conformance PORT=...    check a serial device against protocol v1"
	@echo "make paper | bench | fuzz    paper figures | benchmarks | long C decoder fuzz"
	@echo "make lint | clean"

# The venv is rebuilt when the lock file or the project metadata changes.
$(STAMP): requirements.lock pyproject.toml
	@command -v python3 >/dev/null || { echo "error: python3 not found (need Python >= 3.11)"; exit 1; }
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

setup: $(STAMP)

# --- protocol C codec, built with sanitizers for the tests ---------------------------------
$(BUILD)/proto_tool: protocol/c/tests/proto_tool.c $(PROTO_C) $(PROTO_H)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) $(SAN) -Iprotocol/c -o $@ protocol/c/tests/proto_tool.c $(PROTO_C)

$(BUILD)/proto_fuzz: protocol/c/tests/fuzz.c $(PROTO_C) $(PROTO_H)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) $(SAN) -Iprotocol/c -o $@ protocol/c/tests/fuzz.c $(PROTO_C)

# --- firmware: the emulation image (firmware + peripheral models) and its C tests ----------
$(IMAGE): $(FW_SRC) $(FW_HDR) $(EMU_SRC) $(EMU_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) -O2 -fPIC -shared $(FW_INC) -o $@ $(FW_SRC) $(EMU_SRC)

$(BUILD)/test_firmware: firmware/tests/test_firmware.c $(FW_SRC) $(FW_HDR) $(EMU_SRC) $(EMU_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) $(SAN) $(FW_INC) -o $@ firmware/tests/test_firmware.c $(FW_SRC) $(EMU_SRC)

$(BUILD)/fuzz_firmware: firmware/tests/fuzz_firmware.c $(FW_SRC) $(FW_HDR) $(EMU_SRC) $(EMU_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) $(SAN) $(FW_INC) -o $@ firmware/tests/fuzz_firmware.c $(FW_SRC) $(EMU_SRC)

firmware: $(IMAGE)

# The flash slot is rewritten only when the image changed.
$(SLOT): $(IMAGE) $(STAMP)
	$(PY) -m sim_mcu.flash $(IMAGE)

flash: $(STAMP) $(IMAGE)
	$(PY) -m sim_mcu.flash $(IMAGE)

ctest: $(BUILD)/proto_tool $(BUILD)/proto_fuzz $(BUILD)/test_firmware $(BUILD)/fuzz_firmware
	$(BUILD)/proto_fuzz $(FUZZ_N) 1
	$(BUILD)/test_firmware
	$(BUILD)/fuzz_firmware 300 1

fuzz: $(BUILD)/proto_fuzz $(BUILD)/fuzz_firmware
	$(BUILD)/proto_fuzz 10000000 $$RANDOM
	$(BUILD)/fuzz_firmware 20000 $$RANDOM

test: $(STAMP) ctest $(SLOT)
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# The main job: the paper's circle with its disturbance and mass change, 140 s in real time,
# on the emulated MCU running the firmware, with the rigid-body robot. Override any of these:
# make run DURATION=30 CLOCK=lockstep TRAJECTORY=square PLANT=analytic CONTROLLER=proposed-ec
DURATION   ?= 140
CLOCK      ?= realtime
TRAJECTORY ?= circle
PLANT      ?= pymunk
CONTROLLER ?= proposed
SCENARIO   ?= $(TRAJECTORY)
run: $(STAMP) $(SLOT)
	$(PY) -m sim_mcu.with_host --clock $(CLOCK) --plant $(PLANT) --scenario $(SCENARIO) -- \
	  $(PY) -m host run --port {port} --trajectory $(TRAJECTORY) --scenario $(SCENARIO) \
	  --controller $(CONTROLLER) --duration $(DURATION) $(if $(OUT),--out $(OUT))

conformance: $(STAMP)
	@if [ -z "$(PORT)" ]; then echo "usage: make conformance PORT=/dev/ttyUSB0 (or the link of a running emulator)" >&2; exit 2; fi
	$(PY) -m host.conformance --port $(PORT)

bench: $(STAMP) $(SLOT)
	$(PY) bench/run.py

PAPER_OUT ?= runs/paper
paper: $(STAMP) $(SLOT)
	$(PY) -m host paper --out $(PAPER_OUT)

clean:
	rm -rf $(BUILD) .pytest_cache .ruff_cache .hypothesis
