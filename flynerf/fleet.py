"""``flynerf fleet``: the fleet's Zenoh identities, and its router.

``new`` makes (or extends) a fleet folder: one CA, and for the router and every drone and ground
station a certificate named ``NAME.flynerf`` with its key, a password, and the Zenoh config that
uses them (mutual TLS *and* user/password: a stolen certificate alone, or a password alone, gets
nowhere). The router's folder also holds the users file and its access-control rules, written
from the fleet's list: each drone on its own keys only, ground stations sending plans. Running
``new`` again with more names adds them and keeps every identity already made. Each machine's
folder is what its install script takes (``FLYNERF_FLEET=DIR/NAME``); ``ca/ca-key.pem`` stays
offline. ``router --config FILE`` runs a Zenoh router in this process (no zenohd needed).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import secrets
import signal
import threading
from pathlib import Path

from flynerf.shared.messages import MessageError, check_id

__all__ = ["main", "make_fleet", "router_acl"]

CONF = "/etc/flynerf"  #: where an installed machine keeps its files; install scripts rewrite it for a user install
DOMAIN = "flynerf"


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _pem_key(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert(subject_cn: str, key, issuer_cn: str, issuer_key, days: int, ca: bool, dns: list[str]) -> bytes:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    b = (x509.CertificateBuilder()
         .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn)]))
         .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer_cn)]))
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(True, False, False, False, False, True, True, False, False), critical=True)
    else:
        b = (b.add_extension(x509.SubjectAlternativeName([x509.DNSName(d) for d in dns]), critical=False)
             .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                            critical=False))
    return b.sign(issuer_key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM)


def _write(path: Path, data: bytes | str, mode: int = 0o644) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    os.chmod(path, mode)


def router_acl(drones: list[str], stations: list[str]) -> dict:
    """Zenoh access control for the fleet: each drone publishes and answers on its own keys only,
    ground stations listen to every drone and query stores and plans; the rest is denied. A
    subject is a certificate name *and* a username (Zenoh matches a subject on all its attributes)."""
    rules, subjects, policies = [], [], []
    for d in drones:
        own = [f"flynerf/{d}/{k}" for k in ("frame", "telemetry", "status", "store/**", "plan", "alive")]
        rules += [{"id": f"{d}-out", "permission": "allow", "flows": ["ingress"],
                   "messages": ["put", "declare_queryable", "reply", "liveliness_token"], "key_exprs": own},
                  {"id": f"{d}-in", "permission": "allow", "flows": ["egress"], "messages": ["query"],
                   "key_exprs": [f"flynerf/{d}/store/**", f"flynerf/{d}/plan"]},
                  # that a station listens to its frames (a publisher's matching status), nothing more
                  {"id": f"{d}-heard", "permission": "allow", "flows": ["egress"], "messages": ["declare_subscriber"],
                   "key_exprs": [f"flynerf/{d}/{k}" for k in ("frame", "telemetry", "status")]}]
        subjects.append({"id": d, "cert_common_names": [f"{d}.{DOMAIN}"], "usernames": [d]})
        policies.append({"rules": [f"{d}-out", f"{d}-in", f"{d}-heard"], "subjects": [d]})
    rules += [{"id": "ground-out", "permission": "allow", "flows": ["ingress"],
               "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
               "key_exprs": ["flynerf/**"]},
              {"id": "ground-in", "permission": "allow", "flows": ["egress"],
               "messages": ["put", "reply", "liveliness_token"], "key_exprs": ["flynerf/**"]}]
    for s in stations:
        subjects.append({"id": s, "cert_common_names": [f"{s}.{DOMAIN}"], "usernames": [s]})
    if stations:
        policies.append({"rules": ["ground-out", "ground-in"], "subjects": list(stations)})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _tls(role: str) -> dict:
    side = "listen" if role == "router" else "connect"
    return {"root_ca_certificate": f"{CONF}/tls/ca.pem", f"{side}_private_key": f"{CONF}/tls/key.pem",
            f"{side}_certificate": f"{CONF}/tls/cert.pem", "enable_mtls": True, "verify_name_on_connect": True}


def _client_config(name: str, password: str, router: str, port: int) -> dict:
    return {"mode": "client", "connect": {"endpoints": [f"tls/{router}:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": _tls("client")}, "auth": {"usrpwd": {"user": name, "password": password}}}}


def _router_config(drones, stations, port: int) -> dict:
    return {"mode": "router", "listen": {"endpoints": [f"tls/0.0.0.0:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": _tls("router")},
                          "auth": {"usrpwd": {"dictionary_file": f"{CONF}/zenoh-users.txt"}}},
            "access_control": router_acl(drones, stations)}


def _password(folder: Path) -> str | None:
    cfg = folder / "zenoh.json5"
    if cfg.is_file():
        return json.loads(cfg.read_text())["transport"]["auth"]["usrpwd"]["password"]
    return None


def make_fleet(out: Path, router: str, drones: list[str], stations: list[str], port: int = 7447,
               days: int = 825) -> dict[str, Path]:
    """Make or extend the fleet folder ``out``; the machines' folders, by name (see the module)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    for n in [*drones, *stations]:
        check_id(n, "machine name")
        if n == "router" or n == "ca":
            raise MessageError(f"machine name {n!r} is reserved")
    if len(set(drones) | set(stations)) != len(drones) + len(stations):
        raise MessageError("a name is given twice (each drone and station needs its own)")
    out = Path(out)
    meta_path = out / "fleet.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {"drones": [], "stations": []}
    if meta.get("router", router) != router:
        raise MessageError(f"{out} is a fleet for router {meta['router']!r}, not {router!r}")
    for kind, new in (("drones", drones), ("stations", stations)):
        other = meta["stations" if kind == "drones" else "drones"]
        clash = [n for n in new if n in other]
        if clash:
            raise MessageError(f"{', '.join(clash)} already in the fleet as {'a station' if kind == 'drones' else 'a drone'}")
        meta[kind] += [n for n in new if n not in meta[kind]]
    ca_key_path, ca_path = out / "ca" / "ca-key.pem", out / "ca" / "ca.pem"
    if ca_key_path.is_file():
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), None)
        ca_pem = ca_path.read_bytes()
        ca_cn = x509.load_pem_x509_certificate(ca_pem).subject.rfc4514_string().removeprefix("CN=")
    else:
        ca_key, ca_cn = _key(), f"{DOMAIN} fleet CA"
        ca_pem = _cert(ca_cn, ca_key, ca_cn, ca_key, 3650, ca=True, dns=[])
        _write(ca_key_path, _pem_key(ca_key), 0o600)
        _write(ca_path, ca_pem)
    folders = {}

    def identity(name: str, folder: Path, dns: list[str]) -> None:
        tls = folder / "tls"
        _write(tls / "ca.pem", ca_pem)
        if not (tls / "cert.pem").is_file():
            key = _key()
            _write(tls / "key.pem", _pem_key(key), 0o600)
            _write(tls / "cert.pem", _cert(f"{name}.{DOMAIN}", key, ca_cn, ca_key, days, ca=False, dns=dns))

    identity("router", out / "router", [router])
    users = []
    for n in [*meta["drones"], *meta["stations"]]:
        folder = out / n
        identity(n, folder, [f"{n}.{DOMAIN}"])
        pw = _password(folder) or secrets.token_urlsafe(18)
        _write(folder / "zenoh.json5", json.dumps(_client_config(n, pw, router, port), indent=2), 0o600)
        users.append(f"{n}:{pw}")
        folders[n] = folder
    _write(out / "router" / "zenoh-users.txt", "\n".join(users) + "\n", 0o600)
    _write(out / "router" / "zenoh.json5", json.dumps(_router_config(meta["drones"], meta["stations"], port), indent=2))
    folders["router"] = out / "router"
    _write(meta_path, json.dumps({**meta, "router": router, "port": port}, indent=1))
    return folders


def run_router(config: Path, stop: threading.Event | None = None) -> None:
    """A Zenoh router from ``config`` in this process, until SIGTERM / SIGINT (or ``stop``)."""
    import zenoh

    stop = stop or threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh.open(zenoh.Config.from_file(str(config))) as s:
        print(f"zenoh router {s.zid()} up ({config})", flush=True)
        stop.wait()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf fleet", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    n = sub.add_parser("new", help="make or extend a fleet folder: CA, certificates, passwords, Zenoh configs")
    n.add_argument("--out", type=Path, required=True, help="the fleet folder (keep it, and ca/ca-key.pem, offline)")
    n.add_argument("--router", required=True, help="the router's host name, as the machines reach it")
    n.add_argument("--drones", default="", help="comma-separated drone ids, e.g. drone1,drone2")
    n.add_argument("--stations", default="", help="comma-separated ground station ids, e.g. ground1")
    n.add_argument("--port", type=int, default=7447)
    n.add_argument("--days", type=int, default=825, help="how long the machines' certificates are valid")
    r = sub.add_parser("router", help="run a Zenoh router (the fleet's router/zenoh.json5, installed)")
    r.add_argument("--config", type=Path, required=True)
    a = p.parse_args(argv)
    if a.cmd == "router":
        if not a.config.is_file():
            raise SystemExit(f"flynerf fleet router: {a.config} does not exist")
        run_router(a.config)
        return 0
    names = lambda s: [x.strip() for x in s.split(",") if x.strip()]  # noqa: E731
    try:
        folders = make_fleet(a.out, a.router, names(a.drones), names(a.stations), a.port, a.days)
    except (MessageError, ValueError, OSError) as e:
        raise SystemExit(f"flynerf fleet new: {e}") from None
    for name, folder in folders.items():
        print(f"{name}: {folder}  (on that machine: FLYNERF_FLEET={folder} deploy/install-*.sh)")
    print(f"keep {a.out / 'ca' / 'ca-key.pem'} offline; the machines need only their own folder")
    return 0
