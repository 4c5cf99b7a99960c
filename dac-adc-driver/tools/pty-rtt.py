#!/usr/bin/env python3
"""Round-trip time of the bare pseudo-terminal hop, without hil-daq or the daemon:
sends the spec's sample-only EXCHANGE (seq 3) to a running hil-daq-emulator and times
each reply. Separates what the kernel's tty path costs from what the driver adds.

    hil daq-emulator --link /tmp/board.tty --cpu 0 --priority 70 &
    python3 pty-rtt.py /tmp/board.tty 0        # link, core to run on
"""
import os, select, sys, time, tty

link, cpu = sys.argv[1], int(sys.argv[2])
os.sched_setaffinity(0, {cpu})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(70))
except PermissionError:
    print("not privileged: SCHED_OTHER")
fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
tty.setraw(fd)
# The worked examples of docs/serial-protocol.md.
CONFIGURE = bytes.fromhex("0201020101010401010104" "40420F0232" "010101010101010101010101" "03DF4800")
SAMPLE = bytes.fromhex("02020203010103010101010103DC2D00")


def round_trip(frame):
    t0 = time.perf_counter_ns()
    os.write(fd, frame)
    buf = b""
    while not buf.endswith(b"\x00"):
        if not select.select([fd], [], [], 1.0)[0]:
            return None
        buf += os.read(fd, 256)
    return time.perf_counter_ns() - t0


round_trip(CONFIGURE)
xs = sorted(round_trip(SAMPLE) or 10**9 for _ in range(3000) if time.sleep(0.0005) is None)
n = len(xs)
print("n %d  p50 %.1f  p99 %.1f  p99.9 %.1f  max %.1f us;  over 700 us: %d" % (
    n, xs[n // 2] / 1e3, xs[int(n * 0.99)] / 1e3, xs[int(n * 0.999)] / 1e3, xs[-1] / 1e3,
    sum(x > 700e3 for x in xs)))
