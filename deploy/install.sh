#!/usr/bin/env bash
# Installs microgripd as a systemd service on a lab PC, in one command (as root):
#   sudo deploy/install.sh [CONFIG]          # CONFIG: default config/rig.ron
# It creates the service's system user and group, installs the binaries, the configuration
# (readable by the group only), the unit rendered from that configuration, the mount unit of
# the domain's own tmpfs (/run/microgrip: 2770, the service's user and group, bounded by
# DOMAIN_SIZE_MIB and DOMAIN_INODES), and the docs; it enables the mount so the domain
# exists from boot. Then: systemctl enable --now microgripd, and add each operator to the
# group (usermod -aG microgrip NAME).
# deploy/uninstall.sh reverses it. Every path and name can be overridden (tests do):
#   PREFIX=/usr/local SYSCONFDIR=/etc UNITDIR=/etc/systemd/system
#   SVC_USER=microgrip SVC_GROUP=microgrip BIN_DIR=target/release CPUS=<online CPUs>
#   DOMAIN_SIZE_MIB=64 DOMAIN_INODES=16384
set -euo pipefail
cd "$(dirname "$0")/.."
config_src=${1:-config/rig.ron}
PREFIX=${PREFIX:-/usr/local}
SYSCONFDIR=${SYSCONFDIR:-/etc}
UNITDIR=${UNITDIR:-/etc/systemd/system}
SVC_USER=${SVC_USER:-microgrip}
SVC_GROUP=${SVC_GROUP:-microgrip}
BIN_DIR=${BIN_DIR:-target/release}
CPUS=${CPUS:-$(cat /sys/devices/system/cpu/online)}
DOMAIN_SIZE_MIB=${DOMAIN_SIZE_MIB:-64}
DOMAIN_INODES=${DOMAIN_INODES:-16384}

die() { echo "install: $*" >&2; exit 1; }
[ "$(id -u)" = 0 ] || die "run as root (it creates a system user and installs a unit)"
for b in microgripd gripctl; do
    [ -x "$BIN_DIR/$b" ] || die "$BIN_DIR/$b is missing: cargo build --release --workspace"
done
[ -f "$config_src" ] || die "no configuration $config_src"
# Nothing is installed for a configuration that does not validate.
"$BIN_DIR/microgripd" check-config --config "$config_src" || die "fix $config_src first"

getent group "$SVC_GROUP" >/dev/null || groupadd --system "$SVC_GROUP"
getent passwd "$SVC_USER" >/dev/null ||
    useradd --system --gid "$SVC_GROUP" --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin "$SVC_USER"

install -d -m 755 "$PREFIX/bin"
install -m 755 "$BIN_DIR/microgripd" "$BIN_DIR/gripctl" "$PREFIX/bin/"
bin="$PREFIX/bin/microgripd"

conf_dir="$SYSCONFDIR/microgrip"
install -d -m 750 -o root -g "$SVC_GROUP" "$conf_dir"
install -m 640 -o root -g "$SVC_GROUP" "$config_src" "$conf_dir/microgripd.ron"

install -d -m 755 "$UNITDIR"
"$bin" unit --config "$conf_dir/microgripd.ron" --installed-config "$conf_dir/microgripd.ron" \
    --bin "$bin" --user "$SVC_USER" --group "$SVC_GROUP" --cpus "$CPUS" \
    > "$UNITDIR/microgripd.service.new"
chmod 644 "$UNITDIR/microgripd.service.new"
mv "$UNITDIR/microgripd.service.new" "$UNITDIR/microgripd.service"

# The domain: a tmpfs of its own, mounted from boot, so clients never look for the gripper
# elsewhere and its members can fill nothing but it.
mount_unit=$("$bin" unit --mount --config "$conf_dir/microgripd.ron" \
    --uid "$(id -u "$SVC_USER")" --gid "$(getent group "$SVC_GROUP" | cut -d: -f3)" \
    --size-mib "$DOMAIN_SIZE_MIB" --inodes "$DOMAIN_INODES")
mount_name=$(printf '%s\n' "$mount_unit" | sed -n 's/^Where=//p' | sed 's|^/||; s|/|-|g').mount
printf '%s\n' "$mount_unit" > "$UNITDIR/$mount_name.new"
chmod 644 "$UNITDIR/$mount_name.new"
mv "$UNITDIR/$mount_name.new" "$UNITDIR/$mount_name"

install -d -m 755 "$PREFIX/share/doc/microgrip"
install -m 644 docs/deployment.md README.md "$PREFIX/share/doc/microgrip/"

echo "install: installed $bin, $conf_dir/microgripd.ron, $UNITDIR/microgripd.service, $UNITDIR/$mount_name"
if [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]; then
    systemctl daemon-reload
    # A changed size or owner takes effect at the next mount (a remount keeps what is there).
    systemctl enable --now "$mount_name"
    echo "install: start it with: systemctl enable --now microgripd"
else
    echo "install: systemd is not PID 1 here ($(cat /proc/1/comm 2>/dev/null)): the unit is installed but cannot be started on this machine"
fi
echo "install: operators: usermod -aG $SVC_GROUP NAME (then they log in again)"
