#!/usr/bin/env bash
# This machine's Zenoh config, closed by default (run by install-ground.sh and install-onboard.sh).
# Usage: deploy/install-zenoh.sh CONF CONFIG_NAME [GROUP]     (from the repository root)
#   FLYNERF_FLEET=DIR/NAME      this machine's folder from 'flynerf fleet new': its certificate,
#                               key, password and client config (mutual TLS and user/password)
#   FLYNERF_ROUTER=DIR/router   also the fleet's router on this machine (config, users, certificate;
#                               run it with 'flynerf fleet router --config CONF/router/zenoh.json5')
#   FLYNERF_ZENOH=peer          the open LAN peer config instead (development only, with a warning)
#   none of them                the TLS client template, for certificates put in CONF/tls by hand
set -euo pipefail
CONF=$1; NAME=$2; GROUP=${3:-}
own() { if [ -n "$GROUP" ]; then chgrp "$GROUP" "$@"; fi; }
need() { for f in "$@"; do [ -f "$f" ] || { echo "no $f: make the fleet's folders with 'flynerf fleet new'" >&2; exit 1; }; done; }
if [ "${FLYNERF_ZENOH:-tls}" = peer ]; then
  echo "WARNING: FLYNERF_ZENOH=peer: no authentication, no encryption, anyone on the LAN can talk to this machine"
  [ -f "$CONF/$NAME" ] || { install -m 0640 deploy/zenoh/peer-lan.json5 "$CONF/$NAME"; own "$CONF/$NAME"; }
  exit 0
fi
install -d -m 0750 "$CONF/tls"; own "$CONF/tls"
if [ -n "${FLYNERF_FLEET:-}" ]; then
  B=$FLYNERF_FLEET
  need "$B/tls/ca.pem" "$B/tls/cert.pem" "$B/tls/key.pem" "$B/zenoh.json5"
  install -m 0644 "$B/tls/ca.pem" "$B/tls/cert.pem" "$CONF/tls/"
  install -m 0640 "$B/tls/key.pem" "$CONF/tls/key.pem"
  sed "s#/etc/flynerf#$CONF#g" "$B/zenoh.json5" > "$CONF/$NAME"
  chmod 0640 "$CONF/$NAME"; own "$CONF/tls/key.pem" "$CONF/$NAME"
  echo "zenoh: $CONF/$NAME (mutual TLS, user $(basename "$B"))"
elif [ ! -f "$CONF/$NAME" ]; then
  sed "s#/etc/flynerf/#$CONF/#g" deploy/zenoh/client-tls.json5 > "$CONF/$NAME"
  chmod 0640 "$CONF/$NAME"; own "$CONF/$NAME"
  echo "zenoh: $CONF/$NAME needs ca.pem, cert.pem and key.pem in $CONF/tls/ and this machine's user and password:"
  echo "  make them with 'flynerf fleet new' and rerun with FLYNERF_FLEET=FLEET/NAME"
fi
if [ -n "${FLYNERF_ROUTER:-}" ]; then
  R=$FLYNERF_ROUTER
  need "$R/tls/ca.pem" "$R/tls/cert.pem" "$R/tls/key.pem" "$R/zenoh.json5" "$R/zenoh-users.txt"
  install -d -m 0750 "$CONF/router" "$CONF/router/tls"
  install -m 0644 "$R/tls/ca.pem" "$R/tls/cert.pem" "$CONF/router/tls/"
  install -m 0640 "$R/tls/key.pem" "$CONF/router/tls/key.pem"
  install -m 0640 "$R/zenoh-users.txt" "$CONF/router/zenoh-users.txt"
  sed "s#/etc/flynerf#$CONF/router#g" "$R/zenoh.json5" > "$CONF/router/zenoh.json5"
  own -R "$CONF/router"
  echo "router: flynerf fleet router --config $CONF/router/zenoh.json5"
fi
