#!/usr/bin/env bash
# Reverses deploy/install.sh (as root): stops and disables the service, removes the unit, the
# tmpfiles rule, the binaries, the docs, the configuration (KEEP_CONFIG=1 keeps it), the
# domain directory, and the service's user and group. Same overrides as install.sh.
set -euo pipefail
PREFIX=${PREFIX:-/usr/local}
SYSCONFDIR=${SYSCONFDIR:-/etc}
UNITDIR=${UNITDIR:-/etc/systemd/system}
TMPFILESDIR=${TMPFILESDIR:-/etc/tmpfiles.d}
RUNDIR=${RUNDIR:-/run}
SVC_USER=${SVC_USER:-microgrip}
SVC_GROUP=${SVC_GROUP:-microgrip}
[ "$(id -u)" = 0 ] || { echo "uninstall: run as root" >&2; exit 1; }

unit="$UNITDIR/microgripd.service"
runtime_dir=""
[ -f "$unit" ] && runtime_dir=$(sed -n 's/^RuntimeDirectory=//p' "$unit")
if [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]; then
    systemctl disable --now microgripd 2>/dev/null || true
fi
rm -f "$unit" "$TMPFILESDIR/microgrip.conf"
[ "$(cat /proc/1/comm 2>/dev/null)" = systemd ] && systemctl daemon-reload
rm -f "$PREFIX/bin/microgripd" "$PREFIX/bin/gripctl"
rm -rf "$PREFIX/share/doc/microgrip"
[ "${KEEP_CONFIG:-0}" = 1 ] || rm -rf "$SYSCONFDIR/microgrip"
[ -n "$runtime_dir" ] && rm -rf "${RUNDIR:?}/$runtime_dir"
getent passwd "$SVC_USER" >/dev/null && userdel "$SVC_USER"
getent group "$SVC_GROUP" >/dev/null && groupdel "$SVC_GROUP"
echo "uninstall: done"
