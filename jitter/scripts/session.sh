#!/usr/bin/env bash
# One measurement session on this machine, everything on the daemon's core and priority:
#   1. hil-jitter compare: timer beside cyclictest at 100 µs and 1 ms;
#   2. the daemon at 10 kHz (examples/realtime-10khz.toml through `hil demo`), then
#      `timer` at 10 kHz for as long, and `report` of the two side by side with plots.
# Needs root (SCHED_FIFO, mlockall, /dev/cpu_dma_latency) and rt-tests' cyclictest.
#   jitter/scripts/session.sh [OUT_DIR] [SECONDS_PER_MEASUREMENT]
# Uses the release binaries (cargo build --release -p hil-cli); BIN_DIR overrides.
set -eu
repo="$(cd "$(dirname "$0")/../.." && pwd)"
out="${1:-jitter-session-$(date -u +%Y%m%dT%H%M%SZ)}"
secs="${2:-30}"
bin="${BIN_DIR:-$repo/target/release}"
hil="$bin/hil"
[ -x "$hil" ] || { echo "session.sh: $hil missing: cargo build --release -p hil-cli" >&2; exit 1; }
cpu="${CPU:-1}" prio="${PRIO:-80}"
mkdir -p "$out"
echo "== machine: $(uname -r), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)" | tee "$out/session.txt"

echo "== 1. timer beside cyclictest, core $cpu, SCHED_FIFO $prio, $secs s each" | tee -a "$out/session.txt"
"$hil" jitter compare --periods-us 100,1000 --duration-s "$secs" --cpu "$cpu" --priority "$prio" \
  -o "$out/compare" | tee -a "$out/session.txt"

echo "== 2. daemon at 10 kHz beside timer at 10 kHz" | tee -a "$out/session.txt"
# The example runs 60 s; the daemon takes core and priority from its default config
# (core 1, SCHED_FIFO 80), the simulator runs on core 0.
# A run that ends in a fault (e.g. the simulator starved on a loaded machine: peer lost)
# still wrote the wake-up histogram of every cycle it ran.
"$hil" demo --experiment "$repo/examples/realtime-10khz.toml" --output-dir "$out/daemon" \
  2>&1 | tee -a "$out/session.txt" || true
run_dir="$(ls -d "$out"/daemon/*/ | tail -1)"
# As many wake-ups as the daemon ran cycles (all 600000 unless its run ended early).
cycles="$(sed -n 's/^ *"cycles_done": *\([0-9]*\).*/\1/p' "$run_dir/summary.json" | head -1)"
[ "${cycles:-0}" -gt 0 ] || cycles=600000
"$hil" jitter timer --period-us 100 --loops "$cycles" --cpu "$cpu" --priority "$prio" \
  -o "$out/timer-10khz" | tee -a "$out/session.txt"
"$hil" jitter report "$run_dir" "$out/timer-10khz/timer.hgrm" --labels "daemon wake-up,timer" \
  --plot "$out/daemon-vs-timer-10khz" --title "10 kHz, core $cpu, SCHED_FIFO $prio" \
  | tee -a "$out/session.txt"
echo "== written to $out (session.txt, compare/, daemon/, plots)" | tee -a "$out/session.txt"
