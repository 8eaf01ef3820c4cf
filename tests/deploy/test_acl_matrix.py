"""The access matrix of a deployment: routers started from `uwbf deploy credentials` output (drones uav1 and
uav2, the ground station over TLS), one session per role and host, every role x {put, subscribe, liveliness
token, queryable, get} x key family, expected allow or deny, each checked from separate sessions (a session
sees its own puts locally, so what a role publishes is judged by observers, and what it receives is sent
by the legitimate publisher's own session).

Run with ``-s`` to see the matrix as a table: a cell is two characters, uav1's key then uav2's key
(``Y`` allowed, ``.`` denied).
"""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from services.tools.deploy import DRONE_ROLES, GROUND_ROLES
from tests.deploy.zenoh_deploy import VEHICLES, make_credentials, start_routers

pytestmark = pytest.mark.slow

TOPICS = ["uwb/measurement", "vehicle/state", "vehicle/event", "vehicle/setpoint", "vehicle/command", "vehicle/vision",
          "truth/vehicle", "truth/target", "follower/status", "follower/control"]
CLOCK = "uwbf/@sim/clock"
SERVICES = ["follower", "uwb-driver", "px4-gateway", "mocap-bridge", "recorder", "viewer"]
# the legitimate publisher of each topic: (host, role); "*" = the vehicle's own drone
PUBLISHER = {"uwb/measurement": ("*", "uwb-driver"), "vehicle/state": ("*", "px4-gateway"), "vehicle/event": ("*", "px4-gateway"),
             "vehicle/setpoint": ("*", "follower"), "vehicle/command": ("*", "follower"), "vehicle/vision": ("*", "mocap-bridge"),
             "truth/vehicle": ("*", "mocap-bridge"), "truth/target": ("*", "mocap-bridge"), "follower/status": ("*", "follower"),
             "follower/control": ("ground", "operator")}
ROLES = {**{r.name: r for r in DRONE_ROLES}}
GROUND = {r.name: r for r in GROUND_ROLES}
SUBJECTS = [(v, r.name) for v in VEHICLES for r in DRONE_ROLES] + [("ground", r.name) for r in GROUND_ROLES]


def role_of(host: str, role: str):
    return GROUND[role] if host == "ground" else ROLES[role]


def expect_put(host, role, vehicle, topic) -> bool:
    r = role_of(host, role)
    return topic in r.puts and (host == "ground" or host == vehicle)


def expect_receive(host, vehicle) -> bool:
    return host == "ground" or host == vehicle


def expect_declare(host, role, vehicle, service) -> bool:
    return service in role_of(host, role).services and (host == "ground" or host == vehicle)


class Collector:
    def __init__(self) -> None:
        self.got: set = set()
        self.cond = threading.Condition()

    def add(self, item) -> None:
        with self.cond:
            self.got.add(item)
            self.cond.notify_all()

    def wait_all(self, items: set, timeout_s: float) -> set:
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while not items <= self.got:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
            return items - self.got


SHORT = {"uwb/measurement": "uwb", "vehicle/state": "state", "vehicle/event": "event", "vehicle/setpoint": "setpt",
         "vehicle/command": "cmd", "vehicle/vision": "vision", "truth/vehicle": "truthV", "truth/target": "truthT",
         "follower/status": "status", "follower/control": "ctrl", "@sim/clock": "clock", "follower": "follower",
         "uwb-driver": "uwb-drv", "px4-gateway": "px4-gw", "mocap-bridge": "mocap", "recorder": "recorder", "viewer": "viewer",
         "health": "health/follower"}


def _table(title: str, columns: list[str], cells: dict) -> str:
    w = max(len(f"{h}/{r}") for h, r in SUBJECTS)
    names = [SHORT.get(c.split(" ", 1)[1], c) for c in columns]
    cw = max(6, *(len(n) for n in names))
    lines = [title, f"{'':<{w}} " + " ".join(f"{n:>{cw}}" for n in names)]
    for h, r in SUBJECTS:
        lines.append(f"{h + '/' + r:<{w}} " + " ".join(f"{cells[(h, r, c)]:>{cw}}" for c in columns))
    return "\n".join(lines)


def test_access_matrix_two_vehicles_and_ground(procs, tmp_path):
    creds = tmp_path / "creds"
    r = make_credentials(creds)
    assert r.returncode == 0, r.stderr
    dep = start_routers(procs, creds, tmp_path / "run")
    sessions: list[zenoh.Session] = []

    def open_(host, role):
        s = dep.open(host, role)
        sessions.append(s)
        return s

    try:
        subj = {(h, r): open_(h, r) for h, r in SUBJECTS}
        observers = {h: open_(h, "recorder") for h in (*VEHICLES, "ground")}
        legit = {(h, r): open_(h, r) for h, r in {(h, rr) for (hh, rr) in PUBLISHER.values() for h in (VEHICLES if hh == "*" else ["ground"])}}
        # the ground router reaches both drones over TLS before anything is judged
        probe = Collector()
        probe_subs = [observers["ground"].declare_subscriber(f"uwbf/{v}/follower/status", lambda s, v=v: probe.add(("probe", v))) for v in VEHICLES]
        deadline = time.monotonic() + 30
        while probe.wait_all({("probe", v) for v in VEHICLES}, 0.3) and time.monotonic() < deadline:
            for v in VEHICLES:
                legit[(v, "follower")].put(f"uwbf/{v}/follower/status", b"probe")
        assert not probe.wait_all({("probe", v) for v in VEHICLES}, 0.1), "the ground router never heard both drones\n" + dep.tails()
        for s in probe_subs:
            s.undeclare()

        # --- put and subscribe: all at once, told apart by payload ------------------------------------------------
        seen_by = {h: Collector() for h in observers}
        obs_subs = []
        for h, o in observers.items():
            for ke in ("uwbf/**", "uwbf/@sim/**"):
                obs_subs.append(o.declare_subscriber(ke, lambda s, h=h: seen_by[h].add((str(s.key_expr), s.payload.to_bytes()))))
        received = Collector()
        sub_handles = []
        for (h, r), s in subj.items():
            for v in VEHICLES:
                for t in TOPICS:
                    key = f"uwbf/{v}/{t}"
                    sub_handles.append(s.declare_subscriber(key, lambda smp, h=h, r=r: received.add((h, r, str(smp.key_expr), smp.payload.to_bytes()))))
        keys = [f"uwbf/{v}/{t}" for v in VEHICLES for t in TOPICS]

        def observer_of(key):
            v = key.split("/")[1]
            return v if v in VEHICLES else None

        want_put = {(observer_of(k), k, f"put|{h}|{r}".encode()) for (h, r) in SUBJECTS for k in keys if expect_put(h, r, k.split("/")[1], k.split("/", 2)[2])}
        want_sub = set()
        for (h, r) in SUBJECTS:
            for v in VEHICLES:
                for t in TOPICS:
                    if expect_receive(h, v):
                        want_sub.add((h, r, f"uwbf/{v}/{t}", f"legit|{t}".encode()))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            for (h, r), s in subj.items():
                for k in [*keys, CLOCK]:
                    s.put(k, f"put|{h}|{r}".encode())
            for v in VEHICLES:
                for t in TOPICS:
                    ph, pr = PUBLISHER[t]
                    legit[(v if ph == "*" else ph, pr)].put(f"uwbf/{v}/{t}", f"legit|{t}".encode())
            missing_put = {(o, k, p) for (o, k, p) in want_put if (k, p) not in seen_by[o].got}
            missing_sub = want_sub - received.got
            if not missing_put and not missing_sub:
                break
            time.sleep(0.2)
        time.sleep(0.5)  # anything denied would have arrived by now, on the same routes
        cells = {}
        problems = []
        for (h, r) in SUBJECTS:
            payload = f"put|{h}|{r}".encode()
            for t in [*TOPICS, "@sim/clock"]:
                marks = ""
                for v in (VEHICLES if t != "@sim/clock" else ("-",)):
                    key = CLOCK if t == "@sim/clock" else f"uwbf/{v}/{t}"
                    anywhere = {o for o in observers if (key, payload) in seen_by[o].got}
                    exp = False if t == "@sim/clock" else expect_put(h, r, v, t)
                    got = bool(anywhere) if t == "@sim/clock" else (v in anywhere)
                    if got != exp or (not exp and anywhere):
                        problems.append(f"put {h}/{r} {key}: expected {'allow' if exp else 'deny'}, reached {sorted(anywhere)}")
                    marks += "Y" if got else "."
                cells[(h, r, "put " + t)] = marks
            for t in TOPICS:
                marks = ""
                for v in VEHICLES:
                    key = f"uwbf/{v}/{t}"
                    got = (h, r, key, f"legit|{t}".encode()) in received.got
                    if got != expect_receive(h, v):
                        problems.append(f"subscribe {h}/{r} {key}: expected {'allow' if expect_receive(h, v) else 'deny'}, got {got}")
                    marks += "Y" if got else "."
                cells[(h, r, "sub " + t)] = marks
        for s in [*sub_handles, *obs_subs]:
            s.undeclare()

        # --- queryables (impostor replies carry the subject) and gets (of the legitimate follower's health) -----
        qables = []

        for (h, r), s in subj.items():
            for v in VEHICLES:
                for svc in SERVICES:
                    key = f"uwbf/{v}/health/{svc}"

                    def on_query(q, key=key, payload=f"qable|{h}|{r}".encode()):
                        q.reply(key, payload)
                    qables.append(s.declare_queryable(key, on_query))
        for v in VEHICLES:
            key = f"uwbf/{v}/health/follower"
            qables.append(legit[(v, "follower")].declare_queryable(key, lambda q, key=key: q.reply(key, b"legit")))

        def replies_of(session, keyexpr, timeout_s=3.0):
            # no consolidation: an impostor's reply on the same key must not hide the real one (or vice versa)
            return session.get(keyexpr, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)

        def collect(handler) -> set:
            out = set()
            for rep in handler:
                if rep.ok is not None:
                    out.add((str(rep.ok.key_expr), rep.ok.payload.to_bytes()))
            return out

        want_q = {(f"uwbf/{v}/health/{svc}", f"qable|{h}|{r}".encode()) for (h, r) in SUBJECTS for v in VEHICLES for svc in SERVICES
                  if expect_declare(h, r, v, svc)}
        deadline = time.monotonic() + 20
        while True:
            pending = {h: replies_of(o, "uwbf/*/health/*" if h == "ground" else f"uwbf/{h}/health/*") for h, o in observers.items()}
            gets = {(h, r, v): replies_of(s, f"uwbf/{v}/health/follower") for (h, r), s in subj.items() for v in VEHICLES}
            answered = {h: collect(p) for h, p in pending.items()}
            got_gets = {k: collect(p) for k, p in gets.items()}
            complete = want_q <= answered["ground"] and all(
                item in answered[item[0].split("/")[1]] for item in want_q)
            complete = complete and all(("legit" in str(got) or not expect_receive(h, v)) for (h, r, v), got in got_gets.items())
            if complete or time.monotonic() > deadline:
                break
        for (h, r) in SUBJECTS:
            for svc in SERVICES:
                marks = ""
                for v in VEHICLES:
                    item = (f"uwbf/{v}/health/{svc}", f"qable|{h}|{r}".encode())
                    at = {o for o, got in answered.items() if item in got}
                    exp = expect_declare(h, r, v, svc)
                    if exp and at != {"ground", v}:
                        problems.append(f"queryable {h}/{r} {item[0]}: expected allow, answered {sorted(at)}")
                    if not exp and at:
                        problems.append(f"queryable {h}/{r} {item[0]}: expected deny, answered {sorted(at)}")
                    marks += "Y" if at else "."
                cells[(h, r, "qable " + svc)] = marks
            marks = ""
            for v in VEHICLES:
                got = (f"uwbf/{v}/health/follower", b"legit") in got_gets[(h, r, v)]
                if got != expect_receive(h, v):
                    problems.append(f"get {h}/{r} uwbf/{v}/health/follower: expected {'allow' if expect_receive(h, v) else 'deny'}, got {got}")
                marks += "Y" if got else "."
            cells[(h, r, "get health")] = marks
        for q in qables:
            q.undeclare()

        # --- liveliness tokens: one subject at a time (a token does not say who holds it) -------------------------
        for (h, r), s in subj.items():
            want = {f"uwbf/{v}/alive/{svc}" for v in VEHICLES for svc in SERVICES if expect_declare(h, r, v, svc)}
            tokens = [s.liveliness().declare_token(f"uwbf/{v}/alive/{svc}") for v in VEHICLES for svc in SERVICES]
            seen: dict[str, set] = {}
            deadline = time.monotonic() + 10
            while True:
                for o_host, o in observers.items():
                    seen[o_host] = {str(rep.ok.key_expr) for rep in o.liveliness().get("uwbf/*/alive/*", timeout=1.0) if rep.ok is not None}
                if all(k in seen["ground"] and k in seen[k.split("/")[1]] for k in want) or time.monotonic() > deadline:
                    break
            if not want:  # nothing should appear: look once more after the routes had time
                time.sleep(0.5)
                for o_host, o in observers.items():
                    seen[o_host] = {str(rep.ok.key_expr) for rep in o.liveliness().get("uwbf/*/alive/*", timeout=1.0) if rep.ok is not None}
            for t in tokens:
                t.undeclare()
            for svc in SERVICES:
                marks = ""
                for v in VEHICLES:
                    key = f"uwbf/{v}/alive/{svc}"
                    at = {o for o, keys_ in seen.items() if key in keys_}
                    exp = expect_declare(h, r, v, svc)
                    if exp and not {"ground", v} <= at:
                        problems.append(f"token {h}/{r} {key}: expected allow, seen at {sorted(at)}")
                    if not exp and at:
                        problems.append(f"token {h}/{r} {key}: expected deny, seen at {sorted(at)}")
                    marks += "Y" if at else "."
                cells[(h, r, "token " + svc)] = marks
            # wait until this subject's tokens are gone everywhere before the next one declares
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                left = {str(rep.ok.key_expr) for rep in observers["ground"].liveliness().get("uwbf/*/alive/*", timeout=1.0) if rep.ok is not None}
                if not left:
                    break
                time.sleep(0.1)

        tables = [
            _table("put (sample reaches the vehicle's router)", ["put " + t for t in [*TOPICS, "@sim/clock"]], cells),
            _table("subscribe (receives the legitimate publisher's samples)", ["sub " + t for t in TOPICS], cells),
            _table("liveliness token alive/<service>", ["token " + s for s in SERVICES], cells),
            _table("queryable health/<service> (its replies reach the querier)", ["qable " + s for s in SERVICES], cells),
            _table("get health/follower (the follower's reply arrives)", ["get health"], cells),
        ]
        print("\n\n" + "\n\n".join(tables) + "\n")
        assert not problems, "\n".join(problems[:60]) + f"\n({len(problems)} in all)\n" + "\n\n".join(tables)
    finally:
        for s in sessions:
            s.close()
