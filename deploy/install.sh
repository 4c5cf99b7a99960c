#!/usr/bin/env bash
# Installs piezo-hil on a lab PC: release binaries built by cargo, the systemd units,
# a default configuration under /etc/piezo-hil, the rig's user. Run from a checkout:
#   sudo deploy/install.sh                 build and install into /usr/local
#   deploy/install.sh --dry-run            print what would be done, change nothing
#   deploy/install.sh --destdir /tmp/root  stage into a directory (packaging, tests)
# See docs/lab-pc.md. Undo with deploy/uninstall.sh (same --prefix/--destdir).
set -euo pipefail

usage() {
  cat <<'USAGE'
usage: deploy/install.sh [options]
  --prefix DIR     installation prefix (default /usr/local)
  --destdir DIR    stage everything under DIR (paths inside the units stay unprefixed)
  --dry-run        print the commands, change nothing
  --user NAME      the rig's user, shared by daemon, I/O process and clients (default piezo-hil)
  --etc DIR        configuration root (default /etc): DIR/piezo-hil, DIR/systemd/system,
                   DIR/tmpfiles.d; the units refer to DIR/piezo-hil (tests use a temp dir)
  --no-user        do not create the user (staging, or it exists elsewhere)
  --no-build       do not run cargo; take binaries from --bin-dir
  --bin-dir DIR    where the built binaries are (default target/release)
  -h, --help       this text
USAGE
}

PREFIX=/usr/local
DESTDIR=
DRY=0
RIG_USER=piezo-hil
MAKE_USER=1
BUILD=1
ETC=/etc
# Physical paths: run through a link to deploy/, the checkout is where the link points.
here="$(cd "$(dirname "$0")" && pwd -P)"
repo="$(cd "$here/.." && pwd -P)"
BIN_DIR="$repo/target/release"

while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) PREFIX="${2:?--prefix needs a directory}"; shift 2 ;;
    --destdir) DESTDIR="${2:?--destdir needs a directory}"; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    --user) RIG_USER="${2:?--user needs a name}"; shift 2 ;;
    --etc) ETC="${2:?--etc needs a directory}"; shift 2 ;;
    --no-user) MAKE_USER=0; shift ;;
    --no-build) BUILD=0; shift ;;
    --bin-dir) BIN_DIR="${2:?--bin-dir needs a directory}"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "install.sh: unknown option $1" >&2; usage >&2; exit 2 ;;
  esac
done
case "$PREFIX" in /*) ;; *) echo "install.sh: --prefix must be absolute: $PREFIX" >&2; exit 2 ;; esac

BINDIR="$PREFIX/bin"
LIBEXECDIR="$PREFIX/lib/piezo-hil"
DOCDIR="$PREFIX/share/doc/piezo-hil"
CONFDIR="$ETC/piezo-hil"
UNITDIR="$ETC/systemd/system"
TMPFILESDIR="$ETC/tmpfiles.d"
MANIFEST="$LIBEXECDIR/install-manifest"

run() {
  if [ "$DRY" = 1 ]; then
    printf '+'; printf ' %q' "$@"; printf '\n'
  else
    "$@"
  fi
}
installed=()
note() { installed+=("$1"); }

if [ "$DRY" = 0 ] && [ -z "$DESTDIR" ] && [ "$(id -u)" != 0 ]; then
  echo "install.sh: installing into the system needs root (or use --destdir/--dry-run)" >&2
  exit 1
fi

# 1. Binaries.
bins=(hil hil-daemon hil-plant-sim hil-jitter hil-daq hil-daq-emulator)
if [ "$BUILD" = 1 ]; then
  build=(cargo build --release --manifest-path "$repo/Cargo.toml"
    -p hil-cli -p hil-daemon -p hil-plant-sim -p hil-jitter -p hil-daq --bins)
  if [ "$(id -u)" = 0 ] && [ -n "${SUDO_USER:-}" ] && [ "$SUDO_USER" != root ]; then
    # Build as the user who ran sudo: rustup puts cargo in their home, not on root's
    # PATH, and a root-owned target/ would break their next build.
    home="$(getent passwd "$SUDO_USER" | cut -d: -f6)"
    run sudo -u "$SUDO_USER" -H env "PATH=$home/.cargo/bin:$PATH" "${build[@]}"
  elif command -v cargo >/dev/null 2>&1 || [ "$DRY" = 1 ]; then
    run "${build[@]}"
  else
    echo "install.sh: cargo is not on this user's PATH: build as yourself first" \
      "(cargo build --release), then run: sudo deploy/install.sh --no-build" >&2
    exit 1
  fi
fi
for b in "${bins[@]}"; do
  if [ "$DRY" = 0 ] && [ ! -x "$BIN_DIR/$b" ]; then
    echo "install.sh: $BIN_DIR/$b is missing (build it, or drop --no-build)" >&2
    exit 1
  fi
  run install -D -m 0755 "$BIN_DIR/$b" "$DESTDIR$BINDIR/$b"
  note "$BINDIR/$b"
done
# The I/O unit runs io/<instance>: one link per kind of I/O process.
run install -d -m 0755 "$DESTDIR$LIBEXECDIR/io"
run ln -sfn "$BINDIR/hil-plant-sim" "$DESTDIR$LIBEXECDIR/io/sim"
run ln -sfn "$BINDIR/hil-daq" "$DESTDIR$LIBEXECDIR/io/daq"
note "$LIBEXECDIR/io/sim"; note "$LIBEXECDIR/io/daq"

# 2. Units, with this installation's paths.
subst() {
  sed -e "s|@BINDIR@|$BINDIR|g" -e "s|@LIBEXECDIR@|$LIBEXECDIR|g" \
      -e "s|@CONFDIR@|$CONFDIR|g" -e "s|@DOCDIR@|$DOCDIR|g" \
      -e "s|User=piezo-hil|User=$RIG_USER|; s|Group=piezo-hil|Group=$RIG_USER|"
}
run install -d -m 0755 "$DESTDIR$UNITDIR" "$DESTDIR$TMPFILESDIR"
for u in hil-daemon.service hil-io@.service; do
  if [ "$DRY" = 1 ]; then
    echo "+ subst < $here/systemd/$u > $DESTDIR$UNITDIR/$u"
  else
    subst < "$here/systemd/$u" > "$DESTDIR$UNITDIR/$u"
    chmod 0644 "$DESTDIR$UNITDIR/$u"
  fi
  note "$UNITDIR/$u"
done
# Clients enter the rig's private /dev/shm and /tmp/iceoryx2 through this wrapper.
if [ "$DRY" = 1 ]; then
  echo "+ sed @RIG_USER@ -> $RIG_USER < $here/hil-rig > $DESTDIR$BINDIR/hil-rig"
else
  sed "s|@RIG_USER@|$RIG_USER|g" "$here/hil-rig" > "$DESTDIR$BINDIR/hil-rig"
  chmod 0755 "$DESTDIR$BINDIR/hil-rig"
fi
note "$BINDIR/hil-rig"
# Only one I/O process per rig: each instance conflicts with the other.
for pair in sim:daq daq:sim; do
  me="${pair%%:*}" other="${pair##*:}"
  d="$UNITDIR/hil-io@$me.service.d"
  run install -d -m 0755 "$DESTDIR$d"
  if [ "$DRY" = 1 ]; then
    echo "+ write $DESTDIR$d/10-one-io-process.conf (Conflicts=hil-io@$other.service)"
  else
    printf '# Starting one I/O process stops the other (one command swaps them).\n[Unit]\nConflicts=hil-io@%s.service\n' \
      "$other" > "$DESTDIR$d/10-one-io-process.conf"
  fi
  note "$d/10-one-io-process.conf"
done
if [ "$DRY" = 1 ]; then
  echo "+ sed piezo-hil -> $RIG_USER < $here/systemd/piezo-hil.tmpfiles > $DESTDIR$TMPFILESDIR/piezo-hil.conf"
else
  sed "s/ piezo-hil piezo-hil / $RIG_USER $RIG_USER /; s/ root piezo-hil / root $RIG_USER /" \
    "$here/systemd/piezo-hil.tmpfiles" > "$DESTDIR$TMPFILESDIR/piezo-hil.conf"
fi
note "$TMPFILESDIR/piezo-hil.conf"

# 3. The rig's user (system account, no login, home = state directory). A staged
# install (--destdir) is for another system: the user is created where it is deployed.
if [ "$MAKE_USER" = 1 ] && [ -n "$DESTDIR" ]; then
  echo "install.sh: staging into $DESTDIR: not creating user $RIG_USER on this machine"
elif [ "$MAKE_USER" = 1 ]; then
  if getent passwd "$RIG_USER" >/dev/null; then
    echo "install.sh: user $RIG_USER exists"
  else
    run useradd --system --user-group --home-dir /var/lib/piezo-hil --no-create-home \
      --shell /usr/sbin/nologin --comment "piezo-hil rig" "$RIG_USER"
  fi
fi

# 4. Default configuration, never overwriting an edited one. Readable by the rig's group.
run install -d -m 0755 "$DESTDIR$CONFDIR"
for c in daemon.toml sim.toml; do
  if [ -e "$DESTDIR$CONFDIR/$c" ]; then
    echo "install.sh: keeping existing $CONFDIR/$c"
  else
    run install -m 0644 "$here/config/$c" "$DESTDIR$CONFDIR/$c"
  fi
done
# The driver's configuration is the lab's to write for its card: a commented template
# beside it (the driver's built-in default, a serial board), never daq.toml itself, so
# hil-io@daq cannot start talking to whatever sits on /dev/ttyACM0.
run install -m 0644 "$repo/dac-adc-driver/default-daq.toml" "$DESTDIR$CONFDIR/daq.toml.example"
note "$CONFDIR/daq.toml.example"
if [ ! -e "$DESTDIR$CONFDIR/daq.toml" ]; then
  echo "install.sh: no $CONFDIR/daq.toml yet: copy $CONFDIR/daq.toml.example and edit it for your card (docs/daq.md) before starting hil-io@daq"
fi

# 5. Documentation, the example experiments, and the manifest uninstall.sh reads.
for d in "$repo/README.md" "$repo"/docs/*.md; do
  run install -D -m 0644 "$d" "$DESTDIR$DOCDIR/$(basename "$d")"
  note "$DOCDIR/$(basename "$d")"
done
for e in "$repo"/examples/*.toml; do
  run install -D -m 0644 "$e" "$DESTDIR$DOCDIR/examples/$(basename "$e")"
  note "$DOCDIR/examples/$(basename "$e")"
done
note "$MANIFEST"
if [ "$DRY" = 1 ]; then
  echo "+ write manifest $DESTDIR$MANIFEST (${#installed[@]} entries)"
else
  printf '%s\n' "${installed[@]}" > "$DESTDIR$MANIFEST"
fi

# 6. Tell systemd, when installing into the running system.
if [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; then
  run systemctl daemon-reload
  run systemd-tmpfiles --create "$TMPFILESDIR/piezo-hil.conf"
fi

done_note=""
[ "$DRY" = 1 ] && done_note=" (dry run: nothing changed)"
cat <<DONE
install.sh: done$done_note.
Next (docs/lab-pc.md):
  systemctl enable --now hil-io@sim.service hil-daemon.service
  sudo $BINDIR/hil-rig $BINDIR/hil status
  sudo $BINDIR/hil-rig $BINDIR/hil-jitter live
Documentation and example experiments: $DOCDIR (examples/ there).
DONE
