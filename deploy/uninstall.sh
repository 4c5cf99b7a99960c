#!/usr/bin/env bash
# Removes what deploy/install.sh installed (read from its manifest). Configuration,
# run results and the rig's user stay unless --purge is given.
set -euo pipefail

PREFIX=/usr/local
DESTDIR=
DRY=0
PURGE=0
RIG_USER=piezo-hil
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) PREFIX="${2:?}"; shift 2 ;;
    --destdir) DESTDIR="${2:?}"; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    --purge) PURGE=1; shift ;;
    --user) RIG_USER="${2:?}"; shift 2 ;;
    -h|--help) echo "usage: deploy/uninstall.sh [--prefix DIR] [--destdir DIR] [--dry-run] [--purge] [--user NAME]"; exit 0 ;;
    *) echo "uninstall.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
run() {
  if [ "$DRY" = 1 ]; then printf '+'; printf ' %q' "$@"; printf '\n'; else "$@"; fi
}
MANIFEST="$DESTDIR$PREFIX/lib/piezo-hil/install-manifest"
if [ ! -f "$MANIFEST" ]; then
  echo "uninstall.sh: no manifest at $MANIFEST: nothing installed with --prefix $PREFIX${DESTDIR:+ --destdir $DESTDIR}" >&2
  exit 1
fi
if [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; then
  # Stopping drives the outputs safe (SIGTERM) before the programs disappear.
  run systemctl disable --now hil-daemon.service 'hil-io@sim.service' 'hil-io@daq.service' || true
fi
dirs=()
while IFS= read -r f; do
  [ -n "$f" ] || continue
  run rm -f "$DESTDIR$f"
  case "$f" in */hil-io@*.service.d/*) dirs+=("$DESTDIR$(dirname "$f")") ;; esac
done < "$MANIFEST"
for d in "${dirs[@]}"; do run rmdir --ignore-fail-on-non-empty "$d" 2>/dev/null || true; done
run rmdir --ignore-fail-on-non-empty "$DESTDIR$PREFIX/lib/piezo-hil/io" "$DESTDIR$PREFIX/lib/piezo-hil" \
  "$DESTDIR$PREFIX/share/doc/piezo-hil/examples" "$DESTDIR$PREFIX/share/doc/piezo-hil" 2>/dev/null || true
if [ "$PURGE" = 1 ]; then
  run rm -rf "$DESTDIR/etc/piezo-hil" "$DESTDIR/var/lib/piezo-hil"
  if [ -z "$DESTDIR" ] && getent passwd "$RIG_USER" >/dev/null; then
    run userdel "$RIG_USER"
  fi
else
  echo "uninstall.sh: kept /etc/piezo-hil, /var/lib/piezo-hil and user $RIG_USER (--purge removes them)"
fi
if [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; then
  run systemctl daemon-reload
fi
echo "uninstall.sh: done"
