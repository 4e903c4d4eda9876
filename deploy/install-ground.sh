#!/usr/bin/env bash
# Install the ground station (a GPU machine or a laptop) in a venv, and make its plan key.
# Usage: deploy/install-ground.sh [VENV]   (run from the repository root)
set -euo pipefail
VENV=${1:-$HOME/.local/flynerf}
python3 -m venv "$VENV"
"$VENV/bin/pip" install --upgrade pip
"$VENV/bin/pip" install torch==2.13.0   # or the CUDA build for this GPU, within >=2.1,<2.14
"$VENV/bin/pip" install ".[ground]"
install -d -m 0700 "$HOME/.config/flynerf"
KEY="$HOME/.config/flynerf/plan.key"
[ -f "$KEY" ] || { "$VENV/bin/python" -c "import secrets; print(secrets.token_hex(32))" > "$KEY"; chmod 0600 "$KEY"; }
echo "plan key: $KEY — copy it to each drone's /etc/flynerf/plan.key out of band"
echo "run: $VENV/bin/flynerf ground mission --out MISSION --plan-key $KEY --zenoh-config deploy/zenoh/peer-lan.json5"
