#!/usr/bin/env bash
# Install the onboard agent on the drone's computer (Orange Pi 5, Ubuntu/Debian aarch64).
# Python 3.10 or 3.12: pyrealsense2 has aarch64 wheels for those, not for 3.11.
# Usage: sudo deploy/install-onboard.sh [PYTHON]   (run from the repository root)
set -euo pipefail
PY=${1:-python3.12}
command -v "$PY" >/dev/null || { echo "need $PY (3.10 or 3.12: pyrealsense2 wheels)"; exit 1; }
apt-get install -y libusb-1.0-0 udev
id flynerf >/dev/null 2>&1 || useradd --system --home /var/lib/flynerf --shell /usr/sbin/nologin flynerf
usermod -aG dialout,plugdev,video flynerf
install -d -m 0755 /opt/flynerf
"$PY" -m venv /opt/flynerf/venv
/opt/flynerf/venv/bin/pip install --upgrade pip
/opt/flynerf/venv/bin/pip install ".[onboard,realsense]"   # no torch, nothing from the ground station
install -m 0644 README.md /opt/flynerf/README.md
# the RealSense D435i (Intel, vendor 8086) for the plugdev group
cat > /etc/udev/rules.d/99-flynerf-realsense.rules <<'RULES'
SUBSYSTEM=="usb", ATTRS{idVendor}=="8086", ATTRS{idProduct}=="0b3a", MODE="0660", GROUP="plugdev"
KERNEL=="video*", ATTRS{idVendor}=="8086", MODE="0660", GROUP="video"
RULES
udevadm control --reload-rules && udevadm trigger
install -d -m 0750 -o root -g flynerf /etc/flynerf
[ -f /etc/flynerf/agent.env ] || install -m 0640 -g flynerf deploy/agent.env.example /etc/flynerf/agent.env
# Zenoh closed by default: mutual TLS to the fleet's router (which enforces the per-drone access
# control); FLYNERF_ZENOH=peer installs the open LAN peer config instead (development only)
if [ "${FLYNERF_ZENOH:-tls}" = peer ]; then
  echo "WARNING: FLYNERF_ZENOH=peer: no authentication, no encryption, anyone on the LAN can talk to this drone"
  [ -f /etc/flynerf/zenoh.json5 ] || install -m 0640 -g flynerf deploy/zenoh/peer-lan.json5 /etc/flynerf/zenoh.json5
else
  install -d -m 0750 -o root -g flynerf /etc/flynerf/tls
  [ -f /etc/flynerf/zenoh.json5 ] || sed "s#this-key.pem#drone-key.pem#; s#this-cert.pem#drone-cert.pem#" \
      deploy/zenoh/client-tls.json5 | install -m 0640 -g flynerf /dev/stdin /etc/flynerf/zenoh.json5
  [ -f /etc/flynerf/tls/drone-cert.pem ] || echo "put ca.pem, drone-key.pem and drone-cert.pem (common name DRONE_ID.flynerf) in /etc/flynerf/tls/"
fi
# the ground station's public key (its private key never leaves the station): the agent flies only plans it signed
[ -f /etc/flynerf/station.pub ] || echo "copy the ground station's public key (STATION.pub from 'flynerf keys new') to /etc/flynerf/station.pub"
[ -f /etc/flynerf/survey.json ] || echo "write the survey poses to /etc/flynerf/survey.json"
install -m 0644 deploy/systemd/flynerf-agent.service /etc/systemd/system/flynerf-agent.service
systemctl daemon-reload
systemctl enable flynerf-agent.service
echo "installed; start with: systemctl start flynerf-agent  (logs: journalctl -u flynerf-agent)"
