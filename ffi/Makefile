# libencircle for a C or C++ user: build, install (with pkg-config file), and the examples.
#
#     make -C ffi                            # the library (cargo build --release -p encircle-ffi)
#     make -C ffi install PREFIX=$HOME/.local   # after `make -C ffi`
#     cc my_plant.c $(pkg-config --cflags --libs encircle)
#     make -C ffi examples                   # examples/c/plant and examples/cpp/agent
#
# The examples are compiled with -ffp-contract=off: a plant whose record must be bit-identical
# to `encircle plant`'s must round every product on its own (no fused multiply-add).

ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/..)
PREFIX ?= /usr/local
BUILD ?= $(ROOT)/target/release
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' $(ROOT)/Cargo.toml | head -1)
CFLAGS ?= -O2 -Wall -Wextra
CXXFLAGS ?= -O2 -Wall -Wextra
EXAMPLE_FLAGS := -ffp-contract=off -I$(ROOT)/include
LINK := -L$(BUILD) -Wl,-rpath,$(BUILD) -lencircle -lm

.PHONY: lib install examples clean
lib:
	cd $(ROOT) && cargo build --release --locked -p encircle-ffi

install:
	install -d $(PREFIX)/lib/pkgconfig $(PREFIX)/include
	install -m 644 $(ROOT)/include/encircle.h $(ROOT)/include/encircle_lib.h $(PREFIX)/include/
	install -m 755 $(BUILD)/libencircle.so $(PREFIX)/lib/
	install -m 644 $(BUILD)/libencircle.a $(PREFIX)/lib/
	sed -e 's|@PREFIX@|$(PREFIX)|' -e 's|@VERSION@|$(VERSION)|' $(ROOT)/ffi/encircle.pc.in \
		> $(PREFIX)/lib/pkgconfig/encircle.pc

examples: $(ROOT)/examples/c/plant $(ROOT)/examples/cpp/agent
$(ROOT)/examples/c/plant: $(ROOT)/examples/c/plant.c $(ROOT)/include/encircle_lib.h
	$(CC) -std=c11 $(CFLAGS) $(EXAMPLE_FLAGS) $< $(LINK) -o $@
$(ROOT)/examples/cpp/agent: $(ROOT)/examples/cpp/agent.cpp $(ROOT)/include/encircle_lib.h
	$(CXX) -std=c++17 $(CXXFLAGS) $(EXAMPLE_FLAGS) $< $(LINK) -o $@

clean:
	rm -f $(ROOT)/examples/c/plant $(ROOT)/examples/cpp/agent
