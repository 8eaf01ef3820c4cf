"""`uwbf deploy credentials`: the Zenoh configs, passwords and TLS certificates of a deployment.

``uwbf deploy credentials --vehicles uav1,uav2 DEST`` writes one folder per host, each to be copied to that
host as /etc/uwbf/zenoh:

    DEST/ca/ca.crt, ca.key          the deployment's certificate authority (keep ca.key off the hosts)
    DEST/<vehicle>/                 the drone: router.json5, router-users.txt, router.crt/.key, ca.crt,
                                    clients/<role>.json5 (one per drone role, user "<vehicle>-<role>")
    DEST/ground/                    the ground station: router.json5 (connects to every drone over TLS),
                                    router-users.txt, router.crt/.key, ca.crt, clients/{viewer,recorder,operator}.json5

The access rules are per vehicle: a drone router accepts from each role only the keys that role writes for
its own vehicle (samples, its own ``alive/<service>`` liveliness token, its own ``health/<service>``
queryable and replies), and delivers to it only its own vehicle's keys; the ground router accepts from each
drone router (identified by its TLS certificate's common name ``<vehicle>-router``) only that vehicle's keys.
Nobody may publish ``uwbf/@sim/**`` on a deployment.

Safety of the files: the process umask is 077 before anything is created, every file is created by
``os.open(..., O_CREAT | O_EXCL, mode)`` (secrets 0600, certificates 0640) inside a fresh 0700 staging
folder next to DEST, and only a complete, checked set is renamed into place (folders then 0750). A failed
run removes its staging folder: no secret is left behind. The routers and services read their files through
systemd ``LoadCredential=`` (deploy/systemd), so each service sees only its own role's file.

``--example DIR`` writes the same configs with ``CHANGE-ME-...`` placeholders and no keys: deploy/zenoh/example.
``uwbf deploy flood`` measures every service's memory and loop rate under an oversized-sample flood and a
high-rate flood (services/tools/deploy_flood.py).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from services.registry import Registry
from services.runtime.session import RECONNECT_RETRY, RX_MAX_MESSAGE_BYTES, low_pass_filter

# where the files live at run time (on each host, and inside the systemd units' credential folders)
ETC = "/etc/uwbf/zenoh"
ROUTER_CREDENTIALS = "/run/credentials/uwbf-router.service"
LOCAL_PORT = 7447  # plain TCP, loopback only: the services of this host
TLS_PORT = 7448  # TLS: the link that leaves the drone (drone router listens, ground router connects)
GROUND = "ground"
GROUND_ROUTER_USER = "ground-router"

VEHICLE_RE = re.compile(r"[a-z0-9_-]+")
ALL = ["uwbf/**", "uwbf/@sim/**"]


@dataclass(frozen=True)
class Role:
    """A client role: the keys (topics of its vehicle) it publishes and the service name it runs as."""

    name: str
    puts: tuple[str, ...] = ()
    services: tuple[str, ...] = ()  # alive/<service> tokens and health/<service> queryables it may declare
    doc: str = ""


DRONE_ROLES: tuple[Role, ...] = (
    Role("follower", ("vehicle/setpoint", "vehicle/command", "follower/status"), ("follower",), "the control loop"),
    Role("uwb-driver", ("uwb/measurement",), ("uwb-driver",), "the Qorvo UART driver"),
    Role("px4-gateway", ("vehicle/state", "vehicle/event"), ("px4-gateway",), "the MAVLink link"),
    Role("mocap-bridge", ("vehicle/vision", "truth/vehicle", "truth/target"), ("mocap-bridge",), "the QTM bridge"),
    Role("recorder", (), ("recorder",), "`uwbf record` on the drone (read-only)"),
    Role("viewer", (), ("viewer",), "`uwbf status`, `uwbf echo` on the drone (read-only)"),
    Role("operator", ("follower/control", "vehicle/command"), (), "`uwbf control` on the drone"),
)
GROUND_ROLES: tuple[Role, ...] = (
    Role("viewer", (), ("viewer",), "the Rerun viewer, `uwbf status` (read-only, every vehicle)"),
    Role("recorder", (), ("recorder",), "`uwbf record` on the ground (read-only, every vehicle)"),
    Role("operator", ("follower/control", "vehicle/command"), (), "`uwbf control` for every vehicle"),
)
# what the ground router may forward to a drone (its operators' requests, its own services' declarations)
GROUND_PUTS = ("follower/control", "vehicle/command")
GROUND_SERVICES = ("viewer", "recorder")


class DeployError(Exception):
    """A bad argument or a failed step; the message says which."""


@dataclass
class Plan:
    vehicles: list[str]
    addresses: dict[str, str]  # vehicle -> address of its drone router on the ground link
    ground_address: str = "192.168.10.1"
    mtls: bool = False
    passwords: dict[tuple[str, str], str] = field(default_factory=dict)  # (host, user) -> password

    def password(self, host: str, user: str, example: bool) -> str:
        if example:
            return f"CHANGE-ME-{user}"
        key = (host, user)
        if key not in self.passwords:
            self.passwords[key] = secrets.token_urlsafe(24)
        return self.passwords[key]


def parse_vehicles(spec: str) -> tuple[list[str], dict[str, str]]:
    """``uav1,uav2`` or ``uav1=192.168.10.2,uav2=192.168.10.3``: names and drone addresses (default .2, .3, ...)."""
    vehicles: list[str] = []
    addresses: dict[str, str] = {}
    for i, item in enumerate(x.strip() for x in spec.split(",") if x.strip()):
        name, _, addr = item.partition("=")
        if not VEHICLE_RE.fullmatch(name) or name == GROUND:
            raise DeployError(f"--vehicles: {name!r} is not a vehicle name ([a-z0-9_-]+, not 'ground')")
        if name in vehicles:
            raise DeployError(f"--vehicles: {name!r} given twice")
        vehicles.append(name)
        addresses[name] = addr or f"192.168.10.{2 + i}"
    if not vehicles:
        raise DeployError("--vehicles: give at least one vehicle name")
    return vehicles, addresses


# --- access rules ------------------------------------------------------------------------------------------

def _rule(rid: str, flows: list[str], messages: list[str], keys: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": keys}


# declarations and questions: harmless in themselves (what a role may RECEIVE is decided on delivery below),
# and a router must see them to route anything (a wildcard subscription must be allowed as declared)
ASK = ["declare_subscriber", "declare_liveliness_subscriber", "query", "liveliness_query"]
ROUTE = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber", "query", "liveliness_query"]
DELIVER = ["put", "delete", "reply", "liveliness_token"]


def _common_rules() -> list[dict]:
    return [_rule("ask", ["ingress"], ASK, ALL), _rule("route", ["egress"], ROUTE, ALL)]


def _service_rules(rid: str, vehicles: list[str], services: tuple[str, ...]) -> list[dict]:
    if not services:
        return []
    alive = [f"uwbf/{v}/alive/{s}" for v in vehicles for s in services]
    health = [f"uwbf/{v}/health/{s}" for v in vehicles for s in services]
    return [
        _rule(f"{rid}-token", ["ingress"], ["liveliness_token"], alive),
        _rule(f"{rid}-health", ["ingress"], ["declare_queryable", "reply"], health),
    ]


def _policy(rules: list[dict], subject: str) -> dict:
    return {"rules": [r["id"] for r in rules], "subjects": [subject]}


def drone_acl(plan: Plan, vehicle: str) -> dict:
    """The drone router's access control: per role and per vehicle; the ground router as one subject."""
    rules = _common_rules()
    subjects: list[dict] = []
    policies: list[dict] = []
    own = [f"uwbf/{vehicle}/**", "uwbf/@sim/**"]
    rules.append(_rule("deliver-own", ["egress"], DELIVER, own))
    users = [f"{vehicle}-{r.name}" for r in DRONE_ROLES]
    # the drone's own roles only over the loopback TCP listener, the ground router only over TLS: a drone
    # role's password used from the radio network (TLS port) matches no subject and may do nothing
    subjects.append({"id": "local-roles", "usernames": users, "link_protocols": ["tcp"]})
    policies.append({"id": "local-roles", "rules": ["ask", "route", "deliver-own"], "subjects": ["local-roles"]})
    for role in DRONE_ROLES:
        sid = f"{vehicle}-{role.name}"
        mine: list[dict] = []
        if role.puts:
            mine.append(_rule(f"{sid}-put", ["ingress"], ["put"], [f"uwbf/{vehicle}/{t}" for t in role.puts]))
        mine += _service_rules(sid, [vehicle], role.services)
        if mine:
            rules += mine
            subjects.append({"id": sid, "usernames": [sid], "link_protocols": ["tcp"]})
            policies.append(_policy(mine, sid))
    ground = {"id": GROUND_ROUTER_USER, "usernames": [GROUND_ROUTER_USER], "link_protocols": ["tls"]}
    if plan.mtls:
        ground["cert_common_names"] = [GROUND_ROUTER_USER]
    subjects.append(ground)
    from_ground = [
        _rule("ground-put", ["ingress"], ["put"], [f"uwbf/{vehicle}/{t}" for t in GROUND_PUTS]),
        *_service_rules("ground", [vehicle], GROUND_SERVICES),
        _rule("deliver-ground", ["egress"], DELIVER, [f"uwbf/{vehicle}/**"]),
    ]
    rules += from_ground
    policies.append({"id": "ground", "rules": ["ask", "route", *(r["id"] for r in from_ground)], "subjects": [GROUND_ROUTER_USER]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def ground_acl(plan: Plan) -> dict:
    """The ground router's access control: ground roles by user name, each drone router by its certificate."""
    v_all = plan.vehicles
    rules = _common_rules()
    rules.append(_rule("deliver-all", ["egress"], DELIVER, ALL))
    subjects = [{"id": "ground-roles", "usernames": [r.name for r in GROUND_ROLES]}]
    policies = [{"id": "ground-roles", "rules": ["ask", "route", "deliver-all"], "subjects": ["ground-roles"]}]
    for role in GROUND_ROLES:
        mine: list[dict] = []
        if role.puts:
            mine.append(_rule(f"{role.name}-put", ["ingress"], ["put"], [f"uwbf/{v}/{t}" for v in v_all for t in role.puts]))
        mine += _service_rules(role.name, v_all, role.services)
        if mine:
            rules += mine
            subjects.append({"id": role.name, "usernames": [role.name]})
            policies.append(_policy(mine, role.name))
    for v in v_all:
        sid = f"{v}-router"
        mine = [
            _rule(f"from-{v}", ["ingress"], ["put", "delete", "reply", "liveliness_token", "declare_queryable"], [f"uwbf/{v}/**"]),
            _rule(f"to-{v}", ["egress"], DELIVER, [f"uwbf/{v}/**"]),
        ]
        rules += mine
        subjects.append({"id": sid, "cert_common_names": [sid]})
        policies.append({"id": sid, "rules": ["ask", "route", *(r["id"] for r in mine)], "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


# --- configs -----------------------------------------------------------------------------------------------

def bounded_transport() -> dict:
    """Bounds shared by every shipped config (services/runtime/session.py): no huge message is reassembled."""
    return {"link": {"rx": {"max_message_size": RX_MAX_MESSAGE_BYTES}}, "shared_memory": {"enabled": False}}


def client_retry() -> dict:
    """Reconnection to a router that comes back: first try at once, then every 0.1-0.25 s."""
    return dict(RECONNECT_RETRY)


def client_config(user: str, password: str) -> dict:
    return {
        "mode": "client",
        # timeout 0: the service's own loop waits for the router (and still answers SIGTERM meanwhile);
        # once connected, a lost router is retried every 0.1-0.25 s (samples flow again within 0.5 s)
        "connect": {"endpoints": [f"tcp/127.0.0.1:{LOCAL_PORT}"], "timeout_ms": 0, "retry": client_retry()},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {**bounded_transport(), "auth": {"usrpwd": {"user": user, "password": password}}},
        "low_pass_filter": low_pass_filter(),
    }


def _tls(plan: Plan, listen: bool, connect: bool) -> dict:
    tls: dict = {"root_ca_certificate": f"{ROUTER_CREDENTIALS}/ca.crt"}
    if listen:
        tls.update(listen_certificate=f"{ROUTER_CREDENTIALS}/router.crt", listen_private_key=f"{ROUTER_CREDENTIALS}/router.key",
                   enable_mtls=plan.mtls)
    if connect and plan.mtls:  # the connecting side presents its certificate only with enable_mtls set too
        tls.update(enable_mtls=True, connect_certificate=f"{ROUTER_CREDENTIALS}/router.crt",
                   connect_private_key=f"{ROUTER_CREDENTIALS}/router.key")
    return tls


# the most a drone router accepts from one client per key (Hz): about four times the nominal rate. A role that
# floods its own key (the only one it may write) is cut at the router. Commands, events and operator requests
# are never downsampled (bursts of them are legitimate; the access rules bound who sends them).
INGRESS_MAX_HZ = {"uwb/measurement": 50.0, "vehicle/state": 200.0, "vehicle/vision": 200.0, "truth/vehicle": 400.0,
                  "truth/target": 400.0, "vehicle/setpoint": 50.0, "follower/status": 50.0}


def downsampling(vehicle: str) -> list[dict]:
    return [{"id": "ingress-rates", "flows": ["ingress"], "messages": ["put"],
             "rules": [{"key_expr": f"uwbf/{vehicle}/{t}", "freq": hz} for t, hz in INGRESS_MAX_HZ.items()]}]


def drone_router_config(plan: Plan, vehicle: str) -> dict:
    transport = bounded_transport()
    transport["link"].update(tx={"lease": 3000, "keep_alive": 4}, tls=_tls(plan, listen=True, connect=False))
    transport["auth"] = {"usrpwd": {"dictionary_file": f"{ROUTER_CREDENTIALS}/router-users.txt"}}
    return {
        "mode": "router",
        # TLS on every interface: it binds before the radio has its address (the certificate names the address)
        "listen": {"endpoints": [f"tcp/127.0.0.1:{LOCAL_PORT}", f"tls/0.0.0.0:{TLS_PORT}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
        "low_pass_filter": low_pass_filter(),
        "downsampling": downsampling(vehicle),
        "access_control": drone_acl(plan, vehicle),
    }


def ground_router_config(plan: Plan, example: bool) -> dict:
    transport = bounded_transport()
    transport["link"].update(tx={"lease": 3000, "keep_alive": 4}, tls=_tls(plan, listen=False, connect=True))
    transport["auth"] = {"usrpwd": {
        "user": GROUND_ROUTER_USER,
        "password": plan.password("drones", GROUND_ROUTER_USER, example),
        "dictionary_file": f"{ROUTER_CREDENTIALS}/router-users.txt",
    }}
    return {
        "mode": "router",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{LOCAL_PORT}"]},
        # every drone over TLS, retried like the services (0.1-0.25 s): live again soon after the radio returns
        "connect": {"endpoints": [f"tls/{plan.addresses[v]}:{TLS_PORT}" for v in plan.vehicles], "retry": dict(RECONNECT_RETRY)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
        "low_pass_filter": low_pass_filter(),
        "access_control": ground_acl(plan),
    }


def _header(lines: list[str]) -> str:
    return "".join(f"// {line}\n" for line in lines)


def render(obj: dict, header: list[str]) -> str:
    return _header(header) + json.dumps(obj, indent=2) + "\n"


@dataclass
class OutFile:
    path: str  # relative to the output folder
    text: str | None = None  # None: produced by openssl
    secret: bool = True


def host_files(plan: Plan, example: bool) -> list[OutFile]:
    """Every config file of every host (certificates and keys are added by ``make_certificates``)."""
    out: list[OutFile] = []
    gen = "generated by `uwbf deploy credentials` (services/tools/deploy.py); regenerate instead of editing"
    for v in plan.vehicles:
        out.append(OutFile(f"{v}/router.json5", render(drone_router_config(plan, v), [
            f"Zenoh router of drone {v}: `uwbf router --zenoh-config` via systemd LoadCredential (deploy/systemd).",
            f"Services of {v} connect on loopback tcp/127.0.0.1:{LOCAL_PORT}; the ground router over TLS on port {TLS_PORT}.",
            f"Each role writes only its own keys of {v}, declares only its own alive/<service> and health/<service>.", gen])))
        users = [f"{v}-{r.name}:{plan.password(v, f'{v}-{r.name}', example)}" for r in DRONE_ROLES]
        users.append(f"{GROUND_ROUTER_USER}:{plan.password('drones', GROUND_ROUTER_USER, example)}")
        out.append(OutFile(f"{v}/router-users.txt", "\n".join(users) + "\n"))
        for r in DRONE_ROLES:
            user = f"{v}-{r.name}"
            out.append(OutFile(f"{v}/clients/{r.name}.json5", render(client_config(user, plan.password(v, user, example)), [
                f"Zenoh client config of role {r.name} on drone {v} ({r.doc}); systemd passes it as $CREDENTIALS_DIRECTORY/zenoh.json5.",
                gen])))
    out.append(OutFile(f"{GROUND}/router.json5", render(ground_router_config(plan, example), [
        "Zenoh router of the ground station: serves the ground clients on loopback, connects to every drone over TLS.",
        "Drone routers are recognised by their certificate (CN <vehicle>-router, signed by the deployment's CA).", gen])))
    users = [f"{r.name}:{plan.password(GROUND, r.name, example)}" for r in GROUND_ROLES]
    out.append(OutFile(f"{GROUND}/router-users.txt", "\n".join(users) + "\n"))
    for r in GROUND_ROLES:
        out.append(OutFile(f"{GROUND}/clients/{r.name}.json5", render(client_config(r.name, plan.password(GROUND, r.name, example)), [
            f"Zenoh client config of role {r.name} on the ground station ({r.doc}).", gen])))
    return out


# --- writing -----------------------------------------------------------------------------------------------

def _write(root: Path, f: OutFile) -> None:
    p = root / f.path
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if f.secret else 0o640)
    with os.fdopen(fd, "w") as fh:
        fh.write(f.text or "")


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise DeployError("openssl not found (apt-get install openssl): it makes the TLS certificates")
    r = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        last = (r.stderr or r.stdout).strip().splitlines()[-1:] or [f"exit status {r.returncode}"]
        raise DeployError(f"openssl {args[0]} failed: {last[0]}")


def make_certificates(root: Path, plan: Plan, days: int) -> None:
    """A CA, and a certificate per router (CN <vehicle>-router / ground-router; server and client use)."""
    ca = root / "ca"
    ca.mkdir(mode=0o700)
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", "ca.key", cwd=ca)
    _openssl("req", "-x509", "-new", "-key", "ca.key", "-sha256", "-days", str(days), "-subj", "/CN=uwbf deployment CA",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
             "-out", "ca.crt", cwd=ca)
    hosts = [(v, f"{v}-router", plan.addresses[v]) for v in plan.vehicles] + [(GROUND, GROUND_ROUTER_USER, plan.ground_address)]
    for host, cn, addr in hosts:
        d = root / host
        d.mkdir(mode=0o700, exist_ok=True)
        _write(root, OutFile(f"{host}/router.ext", (
            "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName=DNS:{cn},DNS:{host},DNS:localhost,IP:{addr},IP:127.0.0.1\n"), secret=False))
        _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", "router.key", cwd=d)
        _openssl("req", "-new", "-key", "router.key", "-subj", f"/CN={cn}", "-out", "router.csr", cwd=d)
        _openssl("x509", "-req", "-in", "router.csr", "-CA", str(ca / "ca.crt"), "-CAkey", str(ca / "ca.key"),
                 "-CAcreateserial", "-days", str(days), "-sha256", "-extfile", "router.ext", "-out", "router.crt", cwd=d)
        _openssl("verify", "-CAfile", str(ca / "ca.crt"), "router.crt", cwd=d)
        for tmp in ("router.csr", "router.ext"):
            (d / tmp).unlink()
        shutil.copyfile(ca / "ca.crt", d / "ca.crt")
    srl = ca / "ca.srl"
    if srl.exists():
        srl.unlink()


def _check(root: Path, example: bool) -> None:
    """Every config loads in Zenoh; no placeholder in a real set."""
    import zenoh

    for p in sorted(root.rglob("*.json5")):
        try:
            zenoh.Config.from_file(str(p))
        except Exception as exc:
            raise DeployError(f"generated {p.relative_to(root)} does not load in Zenoh: {exc}") from None
        if not example and "CHANGE-ME" in p.read_text():
            raise DeployError(f"placeholder left in {p.relative_to(root)}")


def _final_modes(root: Path, example: bool) -> None:
    for d in [root, *[p for p in root.rglob("*") if p.is_dir()]]:
        os.chmod(d, 0o755 if example else 0o750)
    for p in root.rglob("*"):
        if p.is_file() and (example or p.suffix == ".crt"):
            os.chmod(p, 0o644 if example else 0o640)  # certificates are public; every other file holds a secret


def write_set(dest: Path, plan: Plan, example: bool = False, force: bool = False, days: int = 3650) -> Path:
    """Builds the whole set in a 0700 staging folder beside ``dest`` and renames it into place when complete."""
    dest = dest.absolute()
    if dest.exists() and not (dest.is_dir() and not any(dest.iterdir())) and not force:
        raise DeployError(f"{dest} exists and is not empty (--force replaces it)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    # a run killed outright (SIGKILL, power loss) cannot clean up: its 0700 staging folder goes now
    for stale in [*dest.parent.glob(f".{dest.name}.new-*"), *dest.parent.glob(f".{dest.name}.old-*")]:
        shutil.rmtree(stale, ignore_errors=True)
    old_umask = os.umask(0o077)
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.new-", dir=dest.parent))
    try:
        for f in host_files(plan, example):
            _write(stage, f)
        if not example:
            make_certificates(stage, plan, days)
        _check(stage, example)
        _final_modes(stage, example)
        if dest.exists():
            trash = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
            os.rename(dest, trash / "set")
            os.rename(stage, dest)
            shutil.rmtree(trash)
        else:
            os.rename(stage, dest)
        return dest
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    finally:
        os.umask(old_umask)


# --- command -----------------------------------------------------------------------------------------------

def credentials_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="uwbf deploy credentials", description=(
        "Write the Zenoh routers' and clients' configs of a deployment: a random password per role and host, "
        "per-vehicle access rules, a CA and TLS certificates for the drone-ground links. DEST gets one folder per "
        "host (copy DEST/<vehicle> to that drone, DEST/ground to the ground station, as /etc/uwbf/zenoh) and ca/."))
    p.add_argument("dest", help="output folder (default layout: DEST/<vehicle>, DEST/ground, DEST/ca)")
    p.add_argument("--vehicles", default="uav1", help="vehicle names, optionally with the drone's address: uav1=192.168.10.2,uav2=192.168.10.3")
    p.add_argument("--ground-address", default="192.168.10.1", help="the ground station's address (in its certificate)")
    p.add_argument("--mtls", action="store_true", help="mutual TLS: drone routers also require the ground router's certificate")
    p.add_argument("--days", type=int, default=3650, help="certificate validity (days)")
    p.add_argument("--force", action="store_true", help="replace DEST if it exists (atomically)")
    p.add_argument("--example", action="store_true", help="placeholders instead of passwords, no keys (deploy/zenoh/example)")
    ns = p.parse_args(argv)
    try:
        vehicles, addresses = parse_vehicles(ns.vehicles)
        if not 1 <= ns.days <= 36500:
            raise DeployError("--days: between 1 and 36500")
        plan = Plan(vehicles, addresses, ground_address=ns.ground_address, mtls=ns.mtls)
        out = write_set(Path(ns.dest), plan, example=ns.example, force=ns.force, days=ns.days)
    except DeployError as exc:
        print(f"uwbf deploy credentials: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"uwbf deploy credentials: {exc}", file=sys.stderr)
        return 1
    hosts = ", ".join(f"{out}/{v} -> drone {v} ({addresses[v]})" for v in vehicles)
    print(f"uwbf deploy credentials: wrote {hosts}, {out}/{GROUND} -> the ground station; keep {out}/ca/ca.key off the hosts"
          if not ns.example else f"uwbf deploy credentials: wrote the example set to {out}")
    return 0


# the flood (deploy_flood.py) builds its router from this module's configs, so it is dispatched by name
SUBCOMMANDS = Registry("deploy subcommand", {
    "credentials": "services.tools.deploy:credentials_main",
    "flood": "services.tools.deploy_flood:main",
})


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: uwbf deploy credentials DEST --vehicles uav1,uav2 [--mtls]   (Zenoh configs, passwords, TLS)\n"
              "       uwbf deploy flood [--json]                                 (RSS and loop rates under floods)",
              file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    if args[0] in SUBCOMMANDS:
        return SUBCOMMANDS.load(args[0])(args[1:])
    print(f"uwbf deploy: unknown subcommand {args[0]!r} ({', '.join(SUBCOMMANDS.names())})", file=sys.stderr)
    return 2
