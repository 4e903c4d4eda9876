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
# Zenoh closed by default: mutual TLS and a password to the fleet's router, which enforces the
# per-drone access control (FLYNERF_FLEET=FLEET/DRONE_ID, FLYNERF_ZENOH=peer: see deploy/install-zenoh.sh)
bash deploy/install-zenoh.sh /etc/flynerf zenoh.json5 flynerf
# the ground station's public key (its private key never leaves the station): the agent flies only plans it signed
[ -f /etc/flynerf/station.pub ] || echo "copy the ground station's public key (STATION.pub from 'flynerf keys new') to /etc/flynerf/station.pub"
[ -f /etc/flynerf/survey.json ] || echo "write the survey poses to /etc/flynerf/survey.json"
install -m 0644 deploy/systemd/flynerf-agent.service /etc/systemd/system/flynerf-agent.service
systemctl daemon-reload
systemctl enable flynerf-agent.service
echo "installed; start with: systemctl start flynerf-agent  (logs: journalctl -u flynerf-agent)"
