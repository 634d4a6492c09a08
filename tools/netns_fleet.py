#!/usr/bin/env python3
"""A fleet across three hosts on one machine (issue 13, item 6), with link cuts.

Network namespaces stand for the hosts, each with its own addresses:

    base   (router + aggregator)   10.201.1.1 ── veth ── 10.201.1.2   host A (trainer t1 + its sim)
                                   10.201.2.1 ── veth ── 10.201.2.2   host B (rangers r1, r2 + sims)

Every robot service is a zenoh client of the router (deploy/zenoh/robot.json5's choice): the
robots reach each other only through the base station. While the robots drive, host B's link
is cut (`ip link set … down`, then `up`) at the times given by `--cut AT_S:FOR_S` (repeatable),
and with `--restart-ranger` r1's ranger is SIGKILLed and started again in the middle of the
longest cut (its outbox on disk must bring back what it published before). At the end the
script waits until the aggregator has merged what every robot published (or `--drain-s` has
passed), stops everything, and writes `omnirange summarize`'s summary of the three hosts'
folders to OUT/summary/summary.md + summary.json. It prints one JSON line: per robot, published
(robot side) and merged, plus the rangers' histogram refetches and versions; it exits 1 if a
scan was lost, 77 if namespaces cannot be made here.

With `--secure` every link is TLS with mutual authentication and the router enforces the
fleet's access control (issue 29): `omnirange certs` writes one bundle per host into OUT/certs,
and each host's services use only their own bundle (`hosts/base`, `hosts/robot-<id>`).

Needs root (ip netns). Run from the repository:

    cargo build --release -p omnirange
    sudo python3 tools/netns_fleet.py --bin target/release/omnirange --out /tmp/netns \
        --cut 15:5 --cut 30:60 --restart-ranger

Namespaces, links and processes are removed at the end, also on failure or Ctrl-C.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROBOT_HOSTS = {"a": {"robots": ["t1"], "subnet": 1}, "b": {"robots": ["r1", "r2"], "subnet": 2}}
PORT = 7447


def sh(*args, check=True):
    return subprocess.run(list(args), check=check, capture_output=True, text=True)


class Hosts:
    """The three namespaces and their links; removed by `close`."""

    def __init__(self, tag):
        self.tag = tag
        self.base = f"om-base-{tag}"
        self.ns = {name: f"om-{name}-{tag}" for name in ROBOT_HOSTS}
        self.made = []

    def veth_base(self, host):
        return f"ob{host}{self.tag}"

    def setup(self):
        sh("ip", "netns", "add", self.base)
        self.made.append(self.base)
        sh("ip", "-n", self.base, "link", "set", "lo", "up")
        for host, spec in ROBOT_HOSTS.items():
            ns = self.ns[host]
            sh("ip", "netns", "add", ns)
            self.made.append(ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
            outer, inner = self.veth_base(host), f"or{host}{self.tag}"
            sh("ip", "link", "add", outer, "netns", self.base, "type", "veth", "peer", "name", inner, "netns", ns)
            net = spec["subnet"]
            sh("ip", "-n", self.base, "addr", "add", f"10.201.{net}.1/24", "dev", outer)
            sh("ip", "-n", ns, "addr", "add", f"10.201.{net}.2/24", "dev", inner)
            sh("ip", "-n", self.base, "link", "set", outer, "up")
            sh("ip", "-n", ns, "link", "set", inner, "up")

    def router_address(self, host):
        return f"10.201.{ROBOT_HOSTS[host]['subnet']}.1"

    def cut(self, host, down):
        sh("ip", "-n", self.base, "link", "set", self.veth_base(host), "down" if down else "up")

    def close(self):
        for ns in reversed(self.made):
            sh("ip", "netns", "del", ns, check=False)


class Fleet:
    def __init__(self, args, hosts, out):
        self.args, self.hosts, self.out = args, hosts, out
        self.procs = {}
        self.scenario = str(Path(args.scenario).resolve())

    def dirs(self, host):
        d = self.out / host
        (d / "run").mkdir(parents=True, exist_ok=True)
        return d

    def start(self, host, name, service_args):
        ns = self.hosts.base if host == "base" else self.hosts.ns[host]
        d = self.dirs(host)
        log = open(d / f"{name}.log", "ab")
        cmd = ["ip", "netns", "exec", ns, self.args.bin] + service_args
        env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "info"))
        self.procs[name] = (host, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env))

    def wait_ready(self, host, name, timeout_s=60):
        ready = self.dirs(host) / "run" / f"{name}.ready"
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            if ready.exists():
                return
            proc = self.procs[name][1]
            if proc.poll() is not None:
                raise SystemExit(f"{name} exited with {proc.returncode} before it was ready: see {self.out / host / (name + '.log')}")
            time.sleep(0.1)
        raise SystemExit(f"{name} not ready after {timeout_s} s")

    def robot_common(self, host, robot):
        d = self.dirs(host)
        return [
            "--scenario", self.scenario, "--robot", robot, "--run-dir", str(d / "run"),
            "--iox-prefix", f"omn{host}{self.hosts.tag}_", "--pacing", "real_time",
        ]

    def scheme(self):
        return "tls" if self.args.secure else "tcp"

    def tls(self, bundle, name):
        if not self.args.secure:
            return []
        return ["--tls-dir", str(self.out / "certs" / "hosts" / bundle), "--tls-name", name]

    def zenoh_client(self, host, robot, role):
        connect = f"{self.scheme()}/{self.hosts.router_address(host)}:{PORT}"
        return ["--mode", "client", "--connect", connect] + self.tls(f"robot-{robot}", f"{role}-{robot}")

    def make_certs(self):
        hosts = [self.hosts.router_address(h) for h in ROBOT_HOSTS]
        cmd = [self.args.bin, "certs", "--scenario", self.scenario, "--out", str(self.out / "certs")]
        for h in hosts:
            cmd += ["--host", h]
        subprocess.run(cmd, check=True, capture_output=True, text=True)

    def start_service(self, host, robot, role):
        args = [role] + self.robot_common(host, robot) + self.zenoh_client(host, robot, role)
        args += ["--state-dir", str(self.dirs(host) / "state")]
        if role == "ranger":
            args += ["--calibration", "published" if robot == "r1" else "intrinsic"]
        name = f"{role}-{robot}"
        self.start(host, name, args)
        self.wait_ready(host, name)

    def start_all(self):
        base = self.dirs("base")
        router = ["router", "--listen", f"{self.scheme()}/0.0.0.0:{PORT}"]
        if self.args.secure:
            self.make_certs()
            router += ["--tls-dir", str(self.out / "certs" / "hosts" / "base"),
                       "--acl", str(self.out / "certs" / "acl.json")]
        self.start("base", "router", router)
        time.sleep(1.0)
        self.start("base", "aggregator", [
            "aggregator", "--scenario", self.scenario, "--run-dir", str(base / "run"), "--out", str(base / "maps"),
            "--mode", "client", "--connect", f"{self.scheme()}/127.0.0.1:{PORT}",
        ] + self.tls("base", "aggregator"))
        self.wait_ready("base", "aggregator")
        for host, spec in ROBOT_HOSTS.items():
            for robot in spec["robots"]:
                self.start_service(host, robot, "trainer" if robot.startswith("t") else "ranger")
        for host, spec in ROBOT_HOSTS.items():
            for robot in spec["robots"]:
                self.start(host, f"sim-{robot}", ["sim"] + self.robot_common(host, robot))

    def status(self, host, name):
        try:
            return json.loads((self.out / host / "run" / f"{name}.status.json").read_text())
        except (OSError, ValueError):
            return {}

    def published(self, host, robot):
        role = "trainer" if robot.startswith("t") else "ranger"
        s = self.status(host, f"{role}-{robot}")
        return s.get("scans_published_total", s.get("scans_published", 0))

    def merged(self):
        return self.status("base", "aggregator").get("merged_by_robot", {})

    def sims_done(self):
        return all(p.poll() is not None for n, (_, p) in self.procs.items() if n.startswith("sim-"))

    def stop(self, name, timeout_s=60):
        host, proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def kill_all(self):
        for _, proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def timeline(fleet, hosts, args, started):
    """Cuts host B's link as asked; returns what happened, with times since the start."""
    events = []
    cuts = sorted(args.cut)
    longest = max(cuts, key=lambda c: c[1]) if cuts else None
    for at_s, for_s in cuts:
        while time.time() - started < at_s:
            time.sleep(0.05)
        hosts.cut("b", True)
        events.append({"t_s": round(time.time() - started, 1), "event": f"link of host b down for {for_s} s"})
        if args.restart_ranger and (at_s, for_s) == longest:
            time.sleep(for_s / 2)
            fleet.procs["ranger-r1"][1].kill()
            fleet.procs["ranger-r1"][1].wait()
            events.append({"t_s": round(time.time() - started, 1), "event": "ranger-r1 SIGKILLed"})
            (fleet.out / "b" / "run" / "ranger-r1.ready").unlink(missing_ok=True)
            # Ready needs the router, which is unreachable now: start it and do not wait.
            args_r1 = ["ranger"] + fleet.robot_common("b", "r1") + fleet.zenoh_client("b", "r1", "ranger")
            args_r1 += ["--state-dir", str(fleet.dirs("b") / "state"), "--calibration", "published"]
            fleet.start("b", "ranger-r1", args_r1)
            events.append({"t_s": round(time.time() - started, 1), "event": "ranger-r1 started again"})
            while time.time() - started < at_s + for_s:
                time.sleep(0.05)
        else:
            time.sleep(for_s)
        hosts.cut("b", False)
        events.append({"t_s": round(time.time() - started, 1), "event": "link of host b up"})
    return events


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", required=True, help="the omnirange binary")
    p.add_argument("--scenario", default=str(Path(__file__).resolve().parent.parent / "tests/data/netns_fleet.toml"))
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--cut", action="append", default=[], type=lambda s: tuple(float(x) for x in s.split(":")),
                   help="AT_S:FOR_S — cut host b's link AT_S seconds after the drivers start, for FOR_S seconds")
    p.add_argument("--restart-ranger", action="store_true", help="SIGKILL and restart r1's ranger mid-cut")
    p.add_argument("--drain-s", type=float, default=60.0, help="how long to wait for the last scans")
    p.add_argument("--secure", action="store_true", help="TLS everywhere, the router enforcing the fleet's ACL")
    args = p.parse_args()
    args.bin = str(Path(args.bin).resolve())
    args.out = args.out.resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    hosts = Hosts(f"{os.getpid() % 100000}")
    fleet = Fleet(args, hosts, args.out)
    try:
        try:
            hosts.setup()
        except subprocess.CalledProcessError as e:
            print(f"cannot make network namespaces ({e.stderr.strip()}): needs root and ip netns", file=sys.stderr)
            return 77
        fleet.start_all()
        started = time.time()
        events = timeline(fleet, hosts, args, started)
        while not fleet.sims_done():
            time.sleep(0.2)
        events.append({"t_s": round(time.time() - started, 1), "event": "every driver done"})
        robots = {r: h for h, spec in ROBOT_HOSTS.items() for r in spec["robots"]}
        deadline = time.time() + args.drain_s
        while time.time() < deadline:
            merged = fleet.merged()
            if all(merged.get(r, 0) >= fleet.published(h, r) for r, h in robots.items()):
                break
            time.sleep(0.5)
        events.append({"t_s": round(time.time() - started, 1), "event": "drained"})
        for name in [n for n in fleet.procs if n.startswith(("trainer-", "ranger-"))]:
            fleet.stop(name)
        fleet.stop("aggregator", 120)
        fleet.stop("router", 10)
    finally:
        fleet.kill_all()
        hosts.close()
    summary_dir = args.out / "summary"
    run_dirs = [str(args.out / h / "run") for h in ["base"] + list(ROBOT_HOSTS)]
    cmd = [args.bin, "summarize", "--scenario", fleet.scenario, "--out", str(summary_dir)]
    for d in run_dirs:
        cmd += ["--run-dir", d]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
    summary = json.loads((summary_dir / "summary.json").read_text()) if (summary_dir / "summary.json").exists() else {}
    result = {
        "events": events,
        "summarize_exit": done.returncode,
        "scans_published": summary.get("scans_published"),
        "scans_merged": summary.get("scans_merged"),
        "scans_lost": summary.get("scans_lost"),
        "refused_by_reason": summary.get("refused_by_reason"),
        "robots": [
            {k: r.get(k) for k in ["robot_id", "frames_published", "scans_published", "scans_merged",
                                   "histogram_versions", "calibration_version", "histogram_refetches", "outbox_replayed"]}
            for r in summary.get("robots", [])
        ],
    }
    print(json.dumps(result))
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
