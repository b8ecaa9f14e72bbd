#!/usr/bin/env bash
# Installs microgripd as a systemd service on a lab PC, in one command (as root).
# deploy/install.sh --help says what it does; docs/deployment.md says why.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
    cat <<'EOF'
usage: sudo deploy/install.sh [--dry-run] [CONFIG]
       deploy/install.sh --help

Installs microgripd as a systemd service (CONFIG: default config/rig.ron):
  - the service's system user and group (SVC_USER, SVC_GROUP; default microgrip), created
    only if they do not exist;
  - microgripd and gripctl into PREFIX/bin;
  - the configuration into SYSCONFDIR/microgrip/microgripd.ron (0640, root:SVC_GROUP);
  - the unit rendered from it (UNITDIR/microgripd.service) and the mount unit of the domain's
    own tmpfs (/run/microgrip: 2770, bounded by DOMAIN_SIZE_MIB and DOMAIN_INODES), enabled;
  - the docs into PREFIX/share/doc/microgrip;
  - a manifest of everything it created (PREFIX/share/microgrip/install.manifest), which is
    all that deploy/uninstall.sh will ever remove. A user or group that existed before the
    install is used, recorded as not created, and never removed.
The configuration is validated first: an invalid one installs nothing.

  --dry-run   print what would be done, change nothing (needs no root)
  --help      this text

Environment overrides (defaults): PREFIX=/usr/local SYSCONFDIR=/etc
  UNITDIR=/etc/systemd/system SVC_USER=microgrip SVC_GROUP=microgrip BIN_DIR=target/release
  CPUS=<online CPUs> DOMAIN_SIZE_MIB=64 DOMAIN_INODES=16384
Then: systemctl enable --now microgripd; usermod -aG SVC_GROUP NAME for each operator.
EOF
}

dry_run=0
config_src=""
for arg in "$@"; do
    case "$arg" in
        --help | -h) usage; exit 0 ;;
        --dry-run) dry_run=1 ;;
        -*) echo "install: unknown option $arg (see --help)" >&2; exit 2 ;;
        *)
            [ -z "$config_src" ] || { echo "install: one CONFIG only, got $config_src and $arg (see --help)" >&2; exit 2; }
            config_src=$arg ;;
    esac
done
config_src=${config_src:-config/rig.ron}
PREFIX=${PREFIX:-/usr/local}
SYSCONFDIR=${SYSCONFDIR:-/etc}
UNITDIR=${UNITDIR:-/etc/systemd/system}
SVC_USER=${SVC_USER:-microgrip}
SVC_GROUP=${SVC_GROUP:-microgrip}
BIN_DIR=${BIN_DIR:-target/release}
CPUS=${CPUS:-$(cat /sys/devices/system/cpu/online)}
DOMAIN_SIZE_MIB=${DOMAIN_SIZE_MIB:-64}
DOMAIN_INODES=${DOMAIN_INODES:-16384}
manifest_dir="$PREFIX/share/microgrip"
manifest="$manifest_dir/install.manifest"

die() { echo "install: $*" >&2; exit 1; }
# Every change goes through act: printed in a dry run, done otherwise.
act() {
    if [ "$dry_run" = 1 ]; then
        echo "install: would $1"
    else
        shift
        "$@"
    fi
}
[ "$dry_run" = 1 ] || [ "$(id -u)" = 0 ] ||
    die "run as root (it creates a system user and installs a unit), or try --dry-run"
for b in microgripd gripctl; do
    [ -x "$BIN_DIR/$b" ] || die "$BIN_DIR/$b is missing: cargo build --release --workspace"
done
[ -f "$config_src" ] || die "no configuration $config_src"
# Nothing is installed for a configuration that does not validate.
"$BIN_DIR/microgripd" check-config --config "$config_src" || die "fix $config_src first"

# What an earlier install created stays recorded as created (a re-install keeps the record:
# the user exists now, but it is still this install's to remove).
created_user=0
created_group=0
if [ -f "$manifest" ]; then
    grep -q "^created-user $SVC_USER " "$manifest" && created_user=1
    grep -q "^created-group $SVC_GROUP " "$manifest" && created_group=1
fi
if ! getent group "$SVC_GROUP" >/dev/null; then
    act "create the system group $SVC_GROUP" groupadd --system "$SVC_GROUP"
    created_group=1
else
    [ "$created_group" = 1 ] || echo "install: group $SVC_GROUP exists already: used, and never removed by uninstall"
fi
if ! getent passwd "$SVC_USER" >/dev/null; then
    act "create the system user $SVC_USER (group $SVC_GROUP, no home, nologin)" \
        useradd --system --gid "$SVC_GROUP" --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin "$SVC_USER"
    created_user=1
else
    [ "$created_user" = 1 ] || echo "install: user $SVC_USER exists already: used, and never removed by uninstall"
fi

bin="$PREFIX/bin/microgripd"
conf_dir="$SYSCONFDIR/microgrip"
conf="$conf_dir/microgripd.ron"
act "install $BIN_DIR/microgripd and $BIN_DIR/gripctl into $PREFIX/bin (0755)" \
    install -D -m 755 -t "$PREFIX/bin" "$BIN_DIR/microgripd" "$BIN_DIR/gripctl"
act "install $config_src as $conf (0640 root:$SVC_GROUP, directory 0750)" \
    bash -c 'install -d -m 750 -o root -g "$2" "$3" && install -m 640 -o root -g "$2" "$1" "$3/microgripd.ron"' \
    _ "$config_src" "$SVC_GROUP" "$conf_dir"

# Rendering changes nothing: the units are rendered into a scratch directory, then installed.
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
"$BIN_DIR/microgripd" unit --config "$config_src" --installed-config "$conf" \
    --bin "$bin" --user "$SVC_USER" --group "$SVC_GROUP" --cpus "$CPUS" > "$scratch/microgripd.service"
# The domain: a tmpfs of its own, mounted from boot, so clients never look for the gripper
# elsewhere and its members can fill nothing but it.
uid=$(id -u "$SVC_USER" 2>/dev/null || echo 0)
gid=$(getent group "$SVC_GROUP" | cut -d: -f3 || true)
gid=${gid:-0}
"$BIN_DIR/microgripd" unit --mount --config "$config_src" --uid "$uid" --gid "$gid" \
    --size-mib "$DOMAIN_SIZE_MIB" --inodes "$DOMAIN_INODES" > "$scratch/mount"
mount_name=$(sed -n 's/^Where=//p' "$scratch/mount" | sed 's|^/||; s|/|-|g').mount
act "install $UNITDIR/microgripd.service (rendered from the config)" \
    install -D -m 644 "$scratch/microgripd.service" "$UNITDIR/microgripd.service"
act "install $UNITDIR/$mount_name (the domain's tmpfs)" \
    install -D -m 644 "$scratch/mount" "$UNITDIR/$mount_name"
act "install the docs into $PREFIX/share/doc/microgrip" \
    install -D -m 644 -t "$PREFIX/share/doc/microgrip" docs/deployment.md README.md

# The manifest: what uninstall may remove, and nothing else.
{
    echo "# microgrip install manifest: deploy/uninstall.sh removes what is listed here, nothing else"
    echo "installed-by install.sh $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    for f in "$PREFIX/bin/microgripd" "$PREFIX/bin/gripctl" "$UNITDIR/microgripd.service" \
        "$UNITDIR/$mount_name"; do
        echo "file $f"
    done
    echo "unit microgripd.service"
    echo "unit $mount_name"
    echo "dir $PREFIX/share/doc/microgrip"
    echo "config-dir $conf_dir"
    # With the ids they were created with: a user of the same name made later by someone
    # else is not this install's.
    [ "$created_user" = 1 ] && echo "created-user $SVC_USER $uid"
    [ "$created_group" = 1 ] && echo "created-group $SVC_GROUP $gid"
    echo "dir $manifest_dir"
} > "$scratch/manifest"
act "record what was created in $manifest" \
    install -D -m 644 "$scratch/manifest" "$manifest"
if [ "$dry_run" = 1 ]; then
    echo "install: dry run: nothing was changed. The manifest would read:"
    sed 's/^/    /' "$scratch/manifest"
    exit 0
fi

echo "install: installed $bin, $conf, $UNITDIR/microgripd.service, $UNITDIR/$mount_name"
if [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]; then
    systemctl daemon-reload
    # A changed size or owner takes effect at the next mount (a remount keeps what is there).
    systemctl enable --now "$mount_name"
    echo "install: start it with: systemctl enable --now microgripd"
else
    echo "install: systemd is not PID 1 here ($(cat /proc/1/comm 2>/dev/null)): the unit is installed but cannot be started on this machine"
fi
echo "install: operators: usermod -aG $SVC_GROUP NAME (then they log in again)"
