# nullimpact exported controller: a static library and the example programs.
# Needs only a C99 compiler, ar and make (no Python). `make WERROR=-Werror` makes warnings
# fatal; `make OPT="-O3 -march=native -ffp-contract=fast"` tunes for the machine that builds it
# (fused multiply-adds; not -ffast-math: it would drop the NaN checks).
CC      ?= cc
AR      ?= ar
OPT     ?= -O2
CFLAGS  ?= -std=c99 $(OPT) -Wall -Wextra -pedantic
WERROR  ?=
LDLIBS  = -lm
LIB     = libnullimpact_controller.a
HEADERS = nullimpact_controller.h ni_config.h ni_kernels.h

.PHONY: all clean

all: $(LIB) example_replay bench_step

ni_kernels.o: ni_kernels.c ni_kernels.h
	$(CC) $(CFLAGS) $(WERROR) -c -o $@ ni_kernels.c

nullimpact_controller.o: nullimpact_controller.c $(HEADERS)
	$(CC) $(CFLAGS) $(WERROR) -c -o $@ nullimpact_controller.c

$(LIB): ni_kernels.o nullimpact_controller.o
	$(AR) rcs $@ ni_kernels.o nullimpact_controller.o

example_replay: example_replay.c example_params.h $(HEADERS) $(LIB)
	$(CC) $(CFLAGS) $(WERROR) -o $@ example_replay.c $(LIB) $(LDLIBS)

bench_step: bench_step.c example_params.h example_samples.h $(HEADERS) $(LIB)
	$(CC) $(CFLAGS) $(WERROR) -o $@ bench_step.c $(LIB) $(LDLIBS)

clean:
	rm -f ni_kernels.o nullimpact_controller.o $(LIB) example_replay bench_step
