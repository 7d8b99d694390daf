# Builds our FMUs into build/ with a C compiler and python3 only (fmus/README.md):
#
#     make -C fmus                 # every FMU, incrementally
#     make -C fmus abi-check OFFICIAL=<dir of the standard's fmi2Functions.h, fmi3Functions.h>
#     make -C fmus clean
#
# No fused multiply-add (-ffp-contract=off): the Qball-X4 and unicycle steps then round exactly
# as the built-in Rust models do, to the last bit.

CC ?= cc
SHELL := /bin/bash
PYTHON ?= python3
CFLAGS ?= -O2
# What every build needs, whatever CFLAGS the command line gives.
FMU_CFLAGS := -std=c11 -fPIC -ffp-contract=off -fvisibility=hidden -Wall -Wextra
BUILD := build

# The platform folders an importer looks in (FMI 2.0: linux64; FMI 3.0: <arch>-linux).
ARCH := $(shell uname -m)
PLATFORM2 := $(if $(filter x86_64,$(ARCH)),linux64,$(ARCH)-linux)
PLATFORM3 := $(ARCH)-linux

COMMON := src/instance.c src/instance.h src/model.h

FMUS := qball-fmi2 qball-fmi3 unicycle-fmi2 unicycle-fmi3 bouncing-ball-fmi2 bouncing-ball-fmi3 \
        me-only-fmi2 no-binary-fmi2

all: $(FMUS:%=$(BUILD)/%.fmu)

# $(1) FMU, $(2) model, $(3) FMI version, $(4) interface (cs, me), $(5) platform folder or empty
# for an FMU without a binary.
define FMU_RULES
$(BUILD)/$(1)/described: models/$(2).json describe.py
	$(PYTHON) describe.py models/$(2).json --fmi $(3) --interface $(4) --out $(BUILD)/$(1)
	touch $$@

$(BUILD)/$(1)/$(2).so: src/$(2).c src/fmi$(3).c include/fmi$(3)_abi.h $(COMMON) $(BUILD)/$(1)/described
	$(CC) $(CFLAGS) $(FMU_CFLAGS) -shared -Iinclude -Isrc -I$(BUILD)/$(1) -o $$@ src/$(2).c src/fmi$(3).c \
	    src/instance.c -lm

$(BUILD)/$(1).fmu: $(BUILD)/$(1)/described $(if $(5),$(BUILD)/$(1)/$(2).so)
	rm -rf $(BUILD)/$(1)/archive && mkdir -p $(BUILD)/$(1)/archive
	cp $(BUILD)/$(1)/modelDescription.xml $(BUILD)/$(1)/archive/
	$(if $(5),mkdir -p $(BUILD)/$(1)/archive/binaries/$(5) && \
	    cp $(BUILD)/$(1)/$(2).so $(BUILD)/$(1)/archive/binaries/$(5)/)
	cd $(BUILD)/$(1)/archive && $(PYTHON) -m zipfile -c ../../$(1).fmu.part * && \
	    mv ../../$(1).fmu.part ../../$(1).fmu
endef

$(eval $(call FMU_RULES,qball-fmi2,qball,2,cs,$(PLATFORM2)))
$(eval $(call FMU_RULES,qball-fmi3,qball,3,cs,$(PLATFORM3)))
$(eval $(call FMU_RULES,unicycle-fmi2,unicycle,2,cs,$(PLATFORM2)))
$(eval $(call FMU_RULES,unicycle-fmi3,unicycle,3,cs,$(PLATFORM3)))
$(eval $(call FMU_RULES,bouncing-ball-fmi2,bouncing_ball,2,cs,$(PLATFORM2)))
$(eval $(call FMU_RULES,bouncing-ball-fmi3,bouncing_ball,3,cs,$(PLATFORM3)))
$(eval $(call FMU_RULES,me-only-fmi2,bouncing_ball,2,me,$(PLATFORM2)))
$(eval $(call FMU_RULES,no-binary-fmi2,qball,2,cs,))

# Our ABI against the standard's: each wrapper compiled with the official header force-included
# (fmi2_abi.h and fmi3_abi.h say what that checks), for a co-simulation and a model-exchange
# build; then every function the official header declares must be a symbol each library exports.
abi-check: $(BUILD)/qball-fmi2/described $(BUILD)/me-only-fmi2/described \
           $(BUILD)/qball-fmi3/described $(BUILD)/qball-fmi2/qball.so \
           $(BUILD)/me-only-fmi2/bouncing_ball.so $(BUILD)/qball-fmi3/qball.so
	@test -n "$(OFFICIAL)" && test -f "$(OFFICIAL)/fmi2Functions.h" && \
	    test -f "$(OFFICIAL)/fmi3Functions.h" || \
	    { echo "abi-check: OFFICIAL=$(OFFICIAL) has no fmi2Functions.h and fmi3Functions.h"; exit 2; }
	$(CC) $(CFLAGS) $(FMU_CFLAGS) -Werror -c -o /dev/null -I$(OFFICIAL) -include fmi2Functions.h -Iinclude \
	    -Isrc -I$(BUILD)/qball-fmi2 src/fmi2.c
	$(CC) $(CFLAGS) $(FMU_CFLAGS) -Werror -c -o /dev/null -I$(OFFICIAL) -include fmi2Functions.h -Iinclude \
	    -Isrc -I$(BUILD)/me-only-fmi2 src/fmi2.c
	$(CC) $(CFLAGS) $(FMU_CFLAGS) -Werror -c -o /dev/null -I$(OFFICIAL) -include fmi3Functions.h -Iinclude \
	    -Isrc -I$(BUILD)/qball-fmi3 src/fmi3.c
	@for pair in 2:$(BUILD)/qball-fmi2/qball.so 2:$(BUILD)/me-only-fmi2/bouncing_ball.so \
	             3:$(BUILD)/qball-fmi3/qball.so; do \
	    v=$${pair%%:*}; lib=$${pair#*:}; \
	    want=$$(sed -n "s/^ *FMI$${v}_Export *fmi$${v}[A-Za-z0-9]*TYPE *\(fmi$${v}[A-Za-z0-9]*\);.*/\1/p" \
	        $(OFFICIAL)/fmi$${v}Functions.h | sort -u); \
	    have=$$(nm -D --defined-only $$lib | awk '{print $$3}' | grep "^fmi$${v}" | sort -u); \
	    missing=$$(comm -23 <(echo "$$want") <(echo "$$have")); \
	    extra=$$(comm -13 <(echo "$$want") <(echo "$$have")); \
	    n=$$(echo "$$want" | grep -c .); \
	    if [ -n "$$missing$$extra" ] || [ $$n -lt 40 ]; then \
	        echo "abi-check: $$lib: missing [$$missing], not in the standard [$$extra], $$n declared"; \
	        exit 1; fi; \
	    echo "abi-check: $$lib exports the $$n functions of fmi$${v}Functions.h and no other"; \
	done

clean:
	rm -rf $(BUILD)

.PHONY: all abi-check clean
