#!/usr/bin/env bash
# Install the ground station (a GPU machine or a laptop) and make its plan key.
# Usage (run from the repository root):
#   deploy/install-ground.sh [VENV]        a user install (default ~/.local/flynerf)
#   sudo deploy/install-ground.sh --system the station as a service: /opt/flynerf/venv, /etc/flynerf,
#                                          the flynerf user, deploy/systemd/flynerf-ground.service
set -euo pipefail
SYSTEM=0
if [ "${1:-}" = "--system" ]; then SYSTEM=1; VENV=/opt/flynerf/venv; CONF=/etc/flynerf; else VENV=${1:-$HOME/.local/flynerf}; CONF=$HOME/.config/flynerf; fi
if [ $SYSTEM = 1 ]; then
  id flynerf >/dev/null 2>&1 || useradd --system --home /var/lib/flynerf --shell /usr/sbin/nologin flynerf
  install -d -m 0755 /opt/flynerf
fi
python3 -m venv "$VENV"
"$VENV/bin/pip" install --upgrade pip
"$VENV/bin/pip" install torch==2.13.0   # or the CUDA build for this GPU, within >=2.1,<2.14
"$VENV/bin/pip" install ".[ground]"
install -d -m 0750 "$CONF"
KEY="$CONF/plan.key"   # this station's Ed25519 private key; plan.pub goes to the drones
[ -f "$KEY" ] || { "$VENV/bin/flynerf" keys new --name plan --out "$CONF" && chmod 0640 "$KEY"; }
[ -f "$CONF/station.json5" ] || sed "s#/etc/flynerf#$CONF#g" deploy/ground/station.json5 > "$CONF/station.json5"
# Zenoh closed by default (mutual TLS and a password; FLYNERF_FLEET, FLYNERF_ROUTER, FLYNERF_ZENOH=peer:
# see deploy/install-zenoh.sh)
bash deploy/install-zenoh.sh "$CONF" zenoh-client.json5
echo "plan key: $KEY stays here; copy $CONF/plan.pub to each drone's /etc/flynerf/station.pub"
echo "edit $CONF/station.json5 (drones, geofences, Zenoh), then:"
if [ $SYSTEM = 1 ]; then
  chgrp -R flynerf "$CONF"
  install -m 0644 README.md /opt/flynerf/README.md
  install -m 0644 deploy/systemd/flynerf-ground.service /etc/systemd/system/flynerf-ground.service
  if [ -n "${FLYNERF_ROUTER:-}" ]; then  # the fleet's router on this machine
    install -m 0644 deploy/systemd/flynerf-router.service /etc/systemd/system/flynerf-router.service
  fi
  systemctl daemon-reload
  systemctl enable flynerf-ground.service
  [ -z "${FLYNERF_ROUTER:-}" ] || systemctl enable flynerf-router.service
  echo "  systemctl start flynerf-ground   (logs: /var/log/flynerf/, status: /var/lib/flynerf/station/station.json)"
else
  echo "  $VENV/bin/flynerf ground run --config $CONF/station.json5"
fi
