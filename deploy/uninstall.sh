#!/usr/bin/env bash
# Reverses deploy/install.sh (as root): stops and disables the service, unmounts the domain
# and removes its mount unit, the unit, the binaries, the docs, the configuration
# (KEEP_CONFIG=1 keeps it), and the service's user and group. Same overrides as install.sh.
set -euo pipefail
PREFIX=${PREFIX:-/usr/local}
SYSCONFDIR=${SYSCONFDIR:-/etc}
UNITDIR=${UNITDIR:-/etc/systemd/system}
SVC_USER=${SVC_USER:-microgrip}
SVC_GROUP=${SVC_GROUP:-microgrip}
[ "$(id -u)" = 0 ] || { echo "uninstall: run as root" >&2; exit 1; }

unit="$UNITDIR/microgripd.service"
mount_name=""
[ -f "$unit" ] && mount_name=$(sed -n 's/^RequiresMountsFor=//p' "$unit" | sed 's|^/||; s|/|-|g')
[ -n "$mount_name" ] && mount_name="$mount_name.mount"
if [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]; then
    systemctl disable --now microgripd 2>/dev/null || true
    [ -n "$mount_name" ] && { systemctl disable --now "$mount_name" 2>/dev/null || true; }
fi
rm -f "$unit"
[ -n "$mount_name" ] && rm -f "${UNITDIR:?}/$mount_name"
[ "$(cat /proc/1/comm 2>/dev/null)" = systemd ] && systemctl daemon-reload
rm -f "$PREFIX/bin/microgripd" "$PREFIX/bin/gripctl"
rm -rf "$PREFIX/share/doc/microgrip"
[ "${KEEP_CONFIG:-0}" = 1 ] || rm -rf "$SYSCONFDIR/microgrip"
getent passwd "$SVC_USER" >/dev/null && userdel "$SVC_USER"
getent group "$SVC_GROUP" >/dev/null && groupdel "$SVC_GROUP"
echo "uninstall: done"
