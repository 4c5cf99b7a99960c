#!/usr/bin/env bash
# Does recording cost the loop anything? Runs the same realtime experiment twice back to
# back — recording off, then on — against the plant simulator, and compares the loop's
# p99.9 wake-up latency and exchange round trip, with the recorder's losses and CPU.
#
#   recorder/scripts/record-overhead.sh [RATE_HZ] [DURATION_S] [PAIRS]
#   e.g. recorder/scripts/record-overhead.sh 20000 600     (the 10-minute acceptance run)
#
# Needs root (SCHED_FIFO, mlock) and the release binary (built if missing). HIL=path
# overrides the binary, OUT=dir the output directory.
set -euo pipefail
cd "$(dirname "$0")/../.."
RATE=${1:-20000}
DUR=${2:-60}
PAIRS=${3:-1}
HIL=${HIL:-target/release/hil}
OUT=${OUT:-$(mktemp -d -t record-overhead.XXXXXX)}
if [ ! -x "$HIL" ]; then cargo build --release -p hil-cli; fi
mkdir -p "$OUT"

cat > "$OUT/exp.toml" <<TOML
name = "overhead-${RATE}hz-${DUR}s"
mode = "realtime"
rate_hz = ${RATE}.0
duration_s = ${DUR}.0
seed = 1
on_missed_sample = "hold"
peer_lost_after = 1000000
[evaluation]
skip_s = 1.0
[limits]
output_min = -20.0
output_max = 150.0
[reference]
kind = "sine"
amplitude = 25.0
frequency = 10.0
[controller]
kind = "pi-ff"
kp = 0.0
ki = 50.0
g = 1.0
inverse = "nano-op65"
TOML

for mode in off on; do
  enabled=$([ $mode = on ] && echo true || echo false)
  sed "s/^enabled = true/enabled = $enabled/" daemon/default-daemon.toml > "$OUT/daemon-$mode.toml"
done

run() { # mode index
  local mode=$1 i=$2 rig="overhead-$$-$1-$2"
  "$HIL" plant-sim --rig "$rig" --cpu 0 2>/dev/null &
  local sim=$!
  "$HIL" daemon --rig "$rig" --config "$OUT/daemon-$mode.toml" --output-dir "$OUT/$mode-$i" \
    --once "$OUT/exp.toml" > "$OUT/$mode-$i.json" 2> "$OUT/$mode-$i.log" || true
  kill -TERM $sim 2>/dev/null || true
  wait $sim 2>/dev/null || true
  tail -n +1 "$OUT/$mode-$i.log" | grep -E "^(experiment|recorded|missed)" || true
}

for i in $(seq 1 "$PAIRS"); do
  echo "== pair $i: recording off"; run off "$i"
  echo "== pair $i: recording on";  run on "$i"
done

python3 - "$OUT" "$PAIRS" <<'PY'
import json, sys
out, pairs = sys.argv[1], int(sys.argv[2])
def load(m, i):
    return json.loads(open(f"{out}/{m}-{i}.json").read().strip().splitlines()[-1])
print(f"\n{'':26}{'off':>12}{'on':>12}{'on/off':>9}")
for i in range(1, pairs + 1):
    off, on = load("off", i), load("on", i)
    for key, name in [("wake_latency", "wake-up p99.9 (µs)"), ("exchange", "exchange p99.9 (µs)")]:
        a, b = off["timing"][key]["p999"] / 1e3, on["timing"][key]["p999"] / 1e3
        print(f"{name:26}{a:12.2f}{b:12.2f}{b / a:9.2f}")
    for key in ["overruns", "missed_samples", "cycles_done"]:
        print(f"{key:26}{off[key]:12}{on[key]:12}")
    r = on.get("recording") or {}
    print(f"recorded {r.get('records_written')} of {r.get('records_expected')}, lost "
          f"{r.get('records_lost')}, max backlog {r.get('max_backlog')}/{r.get('queue')}, "
          f"recorder CPU {100 * r.get('cpu_share', 0):.2f} % of a core, "
          f"{r.get('bytes', 0) / 1e6:.0f} MB")
print(f"(runs in {out})")
PY
