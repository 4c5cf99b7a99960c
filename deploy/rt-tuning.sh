#!/usr/bin/env bash
# Real-time tuning of a lab PC for piezo-hil, explicit and reversible:
#
#   sudo deploy/rt-tuning.sh status
#   sudo deploy/rt-tuning.sh on  [RT_CORE]   # default RT_CORE: realtime.cpu of daemon.toml, or 1
#   sudo deploy/rt-tuning.sh off
#
# "on" does two things, each undone by "off":
#  1. kernel.sched_rt_runtime_us = -1 (sysctl drop-in): a loop that spins through whole
#     periods (50 kHz and up) is no longer stalled 50 ms every second by RT throttling.
#  2. Every other systemd slice (system, user, machine) is kept off RT_CORE with
#     AllowedCPUs=, except the rig's own units, so no ordinary task becomes runnable on
#     the loop's core. On kernels 6.12 and later a runnable ordinary task on a core where
#     a SCHED_FIFO thread spins is given up to 50 ms a second by the fair server whatever
#     sched_rt_runtime_us says; keeping them off that core is what makes the loop's time
#     its own.
# A kernel command line with isolcpus=RT_CORE nohz_full=RT_CORE rcu_nocbs=RT_CORE does
# the second more thoroughly (interrupts and kernel threads too) but needs a reboot and a
# bootloader edit; docs/lab-pc.md shows it.
set -euo pipefail

SYSCTL=/etc/sysctl.d/60-piezo-hil-rt.conf
DROPIN_NAME=60-piezo-hil-rt.conf
SLICES=(system.slice user.slice machine.slice)
RIG_UNITS=(hil-daemon.service hil-io@.service)
CONF=${PIEZO_HIL_CONF:-/etc/piezo-hil/daemon.toml}

need_root() {
  if [ "$(id -u)" != 0 ]; then
    echo "rt-tuning: run as root (sudo)" >&2
    exit 1
  fi
}

rt_core() {
  if [ -n "${1:-}" ]; then
    echo "$1"
  elif [ -r "$CONF" ] && grep -Eq '^[[:space:]]*cpu[[:space:]]*=' "$CONF"; then
    grep -E '^[[:space:]]*cpu[[:space:]]*=' "$CONF" | head -1 | sed -E 's/.*=[[:space:]]*([0-9]+).*/\1/'
  else
    echo 1
  fi
}

other_cores() {
  local rt=$1 n
  n=$(nproc --all)
  local list=()
  for ((c = 0; c < n; c++)); do
    [ "$c" = "$rt" ] || list+=("$c")
  done
  (IFS=,; echo "${list[*]}")
}

status() {
  echo "kernel.sched_rt_runtime_us = $(cat /proc/sys/kernel/sched_rt_runtime_us)"
  echo "isolated cores: $(cat /sys/devices/system/cpu/isolated 2>/dev/null || echo '?')"
  if [ -e "$SYSCTL" ]; then echo "sysctl drop-in: $SYSCTL"; else echo "sysctl drop-in: none"; fi
  for s in "${SLICES[@]}"; do
    local f=/etc/systemd/system/$s.d/$DROPIN_NAME
    if [ -e "$f" ]; then echo "$s: $(grep AllowedCPUs "$f")"; else echo "$s: not restricted"; fi
  done
}

on() {
  need_root
  local rt others
  rt=$(rt_core "${1:-}")
  if ! [[ "$rt" =~ ^[0-9]+$ ]] || [ "$rt" -ge "$(nproc --all)" ]; then
    echo "rt-tuning: no core $rt on this machine ($(nproc --all) cores)" >&2
    exit 1
  fi
  others=$(other_cores "$rt")
  if [ -z "$others" ]; then
    echo "rt-tuning: a single-core machine has no core to spare for the loop" >&2
    exit 1
  fi
  printf '# piezo-hil: no RT throttling (undo: deploy/rt-tuning.sh off)\nkernel.sched_rt_runtime_us = -1\n' >"$SYSCTL"
  sysctl -q -p "$SYSCTL"
  if command -v systemctl >/dev/null 2>&1 && [ -d /run/systemd/system ]; then
    for s in "${SLICES[@]}"; do
      mkdir -p "/etc/systemd/system/$s.d"
      printf '# piezo-hil: keep ordinary work off the loop core %s (undo: deploy/rt-tuning.sh off)\n[Slice]\nAllowedCPUs=%s\n' \
        "$rt" "$others" >"/etc/systemd/system/$s.d/$DROPIN_NAME"
    done
    # The rig's own units may use every core; each pins itself where its config says.
    for u in "${RIG_UNITS[@]}"; do
      mkdir -p "/etc/systemd/system/$u.d"
      printf '# piezo-hil: the rig may use the loop core (undo: deploy/rt-tuning.sh off)\n[Service]\nAllowedCPUs=\n' \
        >"/etc/systemd/system/$u.d/$DROPIN_NAME"
    done
    systemctl daemon-reload
    echo "rt-tuning: on. Core $rt is the loop's; others: $others. Restart the rig's units."
  else
    echo "rt-tuning: no systemd here: RT throttling is off, but keeping other work off core $rt is left to isolcpus=" >&2
  fi
  status
}

off() {
  need_root
  rm -f "$SYSCTL"
  echo 950000 >/proc/sys/kernel/sched_rt_runtime_us
  for s in "${SLICES[@]}" "${RIG_UNITS[@]}"; do
    rm -f "/etc/systemd/system/$s.d/$DROPIN_NAME"
    rmdir "/etc/systemd/system/$s.d" 2>/dev/null || true
  done
  if command -v systemctl >/dev/null 2>&1 && [ -d /run/systemd/system ]; then
    systemctl daemon-reload
  fi
  echo "rt-tuning: off (the kernel's defaults again)."
  status
}

case "${1:-status}" in
  status) status ;;
  on) on "${2:-}" ;;
  off) off ;;
  *) echo "usage: $0 status | on [RT_CORE] | off" >&2; exit 2 ;;
esac
