#!/usr/bin/env bash
# Reverses deploy/install.sh (as root), from the manifest it wrote and from nothing else.
# deploy/uninstall.sh --help says what it does.
set -euo pipefail

usage() {
    cat <<'EOF'
usage: sudo deploy/uninstall.sh [--dry-run] [--keep-config]
       deploy/uninstall.sh --help

Reverses deploy/install.sh from the manifest the install wrote
(PREFIX/share/microgrip/install.manifest): stops and disables the service and the domain's
mount, and removes the files, units and directories listed there. The service's user and
group are removed only if the manifest records that the install created them (and the user
still has the uid it was created with); a user or group that existed before the install is
never removed. Without a manifest it removes nothing and says so.

  --dry-run       print what would be done, change nothing (needs no root)
  --keep-config   keep SYSCONFDIR/microgrip (same as KEEP_CONFIG=1)
  --help          this text

Environment overrides (defaults): PREFIX=/usr/local (where the manifest is looked for)
EOF
}

dry_run=0
keep_config=${KEEP_CONFIG:-0}
for arg in "$@"; do
    case "$arg" in
        --help | -h) usage; exit 0 ;;
        --dry-run) dry_run=1 ;;
        --keep-config) keep_config=1 ;;
        *) echo "uninstall: unknown argument $arg (see --help)" >&2; exit 2 ;;
    esac
done
PREFIX=${PREFIX:-/usr/local}
manifest="$PREFIX/share/microgrip/install.manifest"

die() { echo "uninstall: $*" >&2; exit 1; }
act() {
    if [ "$dry_run" = 1 ]; then
        echo "uninstall: would $1"
    else
        shift
        "$@"
    fi
}
[ "$dry_run" = 1 ] || [ "$(id -u)" = 0 ] || die "run as root, or try --dry-run"
[ -f "$manifest" ] ||
    die "no install manifest at $manifest: nothing recorded as installed there, so nothing is removed (PREFIX= names another install)"
grep -q '^installed-by install.sh' "$manifest" || die "$manifest is not an install manifest of deploy/install.sh"

entries() { sed -n "s/^$1 //p" "$manifest"; }
systemd=0
[ "$(cat /proc/1/comm 2>/dev/null)" = systemd ] && systemd=1
if [ "$systemd" = 1 ]; then
    # The service first (it needs the domain), then the domain's mount.
    while read -r u; do
        [ -n "$u" ] && act "stop and disable $u" bash -c 'systemctl disable --now "$1" 2>/dev/null || true' _ "$u"
    done < <(entries unit)
fi
while read -r f; do
    [ -n "$f" ] && act "remove $f" rm -f "$f"
done < <(entries file)
[ "$systemd" = 1 ] && act "reload systemd" systemctl daemon-reload
while read -r d; do
    [ -n "$d" ] && [ "$d" != "$(dirname "$manifest")" ] && act "remove $d" rm -rf "$d"
done < <(entries dir)
if [ "$keep_config" = 1 ]; then
    entries config-dir | sed 's/^/uninstall: keeping /'
else
    while read -r d; do
        [ -n "$d" ] && act "remove $d" rm -rf "$d"
    done < <(entries config-dir)
fi
# The user and group, only if this install created them.
while read -r u uid; do
    [ -n "$u" ] || continue
    now=$(getent passwd "$u" | cut -d: -f3 || true)
    if [ -z "$now" ]; then
        echo "uninstall: the user $u is gone already"
    elif [ "$now" != "$uid" ]; then
        echo "uninstall: the user $u has uid $now, not the install's $uid: not the install's user, kept"
    else
        act "remove the user $u (uid $uid, created by the install)" userdel "$u"
    fi
done < <(entries created-user)
while read -r g gid; do
    [ -n "$g" ] || continue
    now=$(getent group "$g" | cut -d: -f3 || true)
    if [ -z "$now" ]; then
        echo "uninstall: the group $g is gone already"
    elif [ "$now" != "$gid" ]; then
        echo "uninstall: the group $g has gid $now, not the install's $gid: not the install's group, kept"
    else
        act "remove the group $g (gid $gid, created by the install)" groupdel "$g"
    fi
done < <(entries created-group)
grep -q '^created-user ' "$manifest" ||
    echo "uninstall: the service's user was not created by the install: kept"
grep -q '^created-group ' "$manifest" ||
    echo "uninstall: the service's group was not created by the install: kept"
act "remove the manifest $manifest" rm -rf "$(dirname "$manifest")"
if [ "$dry_run" = 1 ]; then
    echo "uninstall: dry run: nothing was changed"
else
    echo "uninstall: done"
fi
