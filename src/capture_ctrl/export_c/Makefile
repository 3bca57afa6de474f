# Written by `capture-ctrl export-controller`. `make` builds libcapture_controller.a;
# `make check` also replays the recorded closed-loop run (replay.bin) and exits 0 only
# when the torques match the Python loop's to 1e-9 relative.
CC ?= cc
CFLAGS ?= -O2 -std=c99
KERNEL_CFLAGS ?= -O3 -std=c99
OBJS = capture_controller.o capture_controller_config.o controller_parts.o rfnn_lowrank.o $(patsubst %.c,%.o,$(sort $(wildcard model_*.c)))

all: libcapture_controller.a

libcapture_controller.a: $(OBJS)
	ar rcs $@ $(OBJS)

rfnn_lowrank.o: rfnn_lowrank.c
	$(CC) $(KERNEL_CFLAGS) -c rfnn_lowrank.c -o $@

%.o: %.c capture_controller.h capture_controller_config.h
	$(CC) $(CFLAGS) -c $< -o $@

replay: replay.o libcapture_controller.a
	$(CC) $(CFLAGS) -o $@ replay.o libcapture_controller.a -lm

check: replay
	./replay replay.bin

clean:
	rm -f $(OBJS) replay.o libcapture_controller.a replay

.PHONY: all check clean
