#!/usr/bin/env bash
# Installs microgripd as a systemd service on a lab PC, in one command (as root):
#   sudo deploy/install.sh [CONFIG]          # CONFIG: default config/rig.ron
# It creates the service's system user and group, installs the binaries, the configuration
# (readable by the group only), the unit rendered from that configuration, a tmpfiles rule
# that creates the domain directory at boot, and the docs. Then: systemctl enable --now
# microgripd, and add each operator to the group (usermod -aG microgrip NAME).
# deploy/uninstall.sh reverses it. Every path and name can be overridden (tests do):
#   PREFIX=/usr/local SYSCONFDIR=/etc UNITDIR=/etc/systemd/system TMPFILESDIR=/etc/tmpfiles.d
#   SVC_USER=microgrip SVC_GROUP=microgrip BIN_DIR=target/release CPUS=<online CPUs>
set -euo pipefail
cd "$(dirname "$0")/.."
config_src=${1:-config/rig.ron}
PREFIX=${PREFIX:-/usr/local}
SYSCONFDIR=${SYSCONFDIR:-/etc}
UNITDIR=${UNITDIR:-/etc/systemd/system}
TMPFILESDIR=${TMPFILESDIR:-/etc/tmpfiles.d}
SVC_USER=${SVC_USER:-microgrip}
SVC_GROUP=${SVC_GROUP:-microgrip}
BIN_DIR=${BIN_DIR:-target/release}
CPUS=${CPUS:-$(cat /sys/devices/system/cpu/online)}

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

# The domain directory exists from boot, so clients never look for the gripper elsewhere.
runtime_dir=$(sed -n 's/^RuntimeDirectory=//p' "$UNITDIR/microgripd.service")
install -d -m 755 "$TMPFILESDIR"
echo "d /run/$runtime_dir 2770 $SVC_USER $SVC_GROUP -" > "$TMPFILESDIR/microgrip.conf"
chmod 644 "$TMPFILESDIR/microgrip.conf"

install -d -m 755 "$PREFIX/share/doc/microgrip"
install -m 644 docs/deployment.md README.md "$PREFIX/share/doc/microgrip/"

echo "install: installed $bin, $conf_dir/microgripd.ron, $UNITDIR/microgripd.service"
if [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]; then
    systemd-tmpfiles --create "$TMPFILESDIR/microgrip.conf"
    systemctl daemon-reload
    echo "install: start it with: systemctl enable --now microgripd"
else
    echo "install: systemd is not PID 1 here ($(cat /proc/1/comm 2>/dev/null)): the unit is installed but cannot be started on this machine"
fi
echo "install: operators: usermod -aG $SVC_GROUP NAME (then they log in again)"
