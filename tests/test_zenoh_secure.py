"""Secured zenoh through ``--zenoh-config`` (zenoh's own JSON5): a flight between two processes over TLS with
a certificate made here, user/password authentication that refuses a wrong password in one line, and an
access-control file that lets ``swingfree/<vehicle>/cmd`` in only from the ground station. All on 127.0.0.1."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from test_mocap_bridge import free_port, spawn, stop

from transports.zenoh_link import open_session, subscribe_keyed

pytestmark = pytest.mark.network
ROOT = Path(__file__).resolve().parents[1]
NEAR_START = ["--set", "scenario.x0=0.2", "--set", "scenario.y0=-0.7", "--set", "scenario.z0=-1.65"]


def write_json5(path: Path, config: dict[str, object]) -> Path:
    path.write_text("// written by the test\n" + json.dumps(config, indent=2))
    return path


def make_certificates(folder: Path) -> tuple[Path, Path, Path]:
    """A CA and a server certificate for 127.0.0.1 and localhost, signed by it: (ca.pem, cert.pem, key.pem)."""
    now = dt.datetime.now(dt.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "swingfree test CA")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "ground")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    paths = (folder / "ca.pem", folder / "cert.pem", folder / "key.pem")
    paths[0].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    paths[1].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    paths[2].write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    return paths


def test_flight_between_two_processes_over_tls(tmp_path: Path) -> None:
    ca, cert, key = make_certificates(tmp_path)
    listen_cfg = write_json5(
        tmp_path / "ground.json5",
        {"transport": {"link": {"tls": {"listen_certificate": str(cert), "listen_private_key": str(key)}}}},
    )
    connect_cfg = write_json5(
        tmp_path / "vehicle.json5", {"transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}}}
    )
    endpoint = f"tls/127.0.0.1:{free_port()}"
    lib = ["--flights", str(tmp_path / "library")]
    folder = tmp_path / "flight"
    fly = spawn(
        ["fly", "--mocap", "zenoh", "--zenoh-listen", endpoint, "--zenoh-config", str(listen_cfg),
         "--vehicle", "tls1", "--duration", "3", "--out", str(folder), "--no-report", *lib],
        tmp_path / "fly.log",
    )  # fmt: skip
    sim = spawn(
        ["mocap-sim", "--zenoh-connect", endpoint, "--zenoh-config", str(connect_cfg), "--vehicle", "tls1",
         "--duration", "60", *NEAR_START, *lib],
        tmp_path / "sim.log",
    )  # fmt: skip
    try:
        fly.wait(180)
        sim.send_signal(signal.SIGINT)  # Ctrl-C: mocap-sim prints its closing counts
        sim.wait(60)
    finally:
        stop(fly)
        stop(sim)
    log = (tmp_path / "fly.log").read_text()
    assert fly.returncode == 0, log + (tmp_path / "sim.log").read_text()
    from app.recording.logfile import read_log

    flown = read_log(folder)
    assert flown.metadata["source"] == "zenoh"
    assert len(flown.frame) > 0  # flown on mocap that arrived over TLS
    assert flown.metadata["live"]["counters"]["mocap_accepted"] > 0
    # and the commands went the other way over the same TLS link (mocap-sim's closing line)
    assert re.search(r"[1-9][0-9]* cmd received", (tmp_path / "sim.log").read_text())


def _usrpwd_configs(tmp_path: Path, password: str) -> tuple[Path, Path]:
    (tmp_path / "credentials.txt").write_text("vehicle:vehicle-pass\nground:ground-pass\n")
    listener = write_json5(
        tmp_path / "ground.json5",
        {"transport": {"auth": {"usrpwd": {"user": "ground", "password": "ground-pass",
                                             "dictionary_file": str(tmp_path / "credentials.txt")}}}},
    )  # fmt: skip
    connector = write_json5(
        tmp_path / f"vehicle-{password}.json5",
        {"connect": {"timeout_ms": 3000},
         "transport": {"auth": {"usrpwd": {"user": "vehicle", "password": password}}}},
    )  # fmt: skip
    return listener, connector


def test_user_password_is_checked_and_a_wrong_one_is_a_one_line_error(tmp_path: Path) -> None:
    listener_cfg, right = _usrpwd_configs(tmp_path, "vehicle-pass")
    _, wrong = _usrpwd_configs(tmp_path, "guess")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ground = open_session(listen=[endpoint], config_file=str(listener_cfg))
    got: list[bytes] = []
    sub = subscribe_keyed(ground, "swingfree/quad1/mocap", lambda a, k, p, att: got.append(p))
    try:
        vehicle = open_session(connect=[endpoint], config_file=str(right))  # the right password gets in
        try:
            deadline = time.monotonic() + 30
            while not got and time.monotonic() < deadline:
                vehicle.put("swingfree/quad1/mocap", b"{}")
                time.sleep(0.05)
            assert got
        finally:
            vehicle.close()
        proc = subprocess.run(
            [sys.executable, "-m", "app.cli", "mocap-sim", "--zenoh-connect", endpoint, "--zenoh-config", str(wrong),
             "--duration", "5", "--flights", str(tmp_path / "library")],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        sub.undeclare()
        ground.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("swingfree mocap-sim: error: cannot open a zenoh session: Unable to connect")
    assert "refused user/password or certificate" in lines[0]


def test_access_control_lets_cmd_in_only_from_the_ground_station(tmp_path: Path) -> None:
    (tmp_path / "credentials.txt").write_text("ground:ground-pass\nintruder:intruder-pass\n")
    messages = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply"]
    vehicle_cfg = write_json5(
        tmp_path / "vehicle.json5",
        {
            "transport": {"auth": {"usrpwd": {"user": "vehicle", "password": "vehicle-pass",
                                                "dictionary_file": str(tmp_path / "credentials.txt")}}},
            "access_control": {
                "enabled": True,
                "default_permission": "deny",
                "rules": [
                    {"id": "cmd", "permission": "allow", "flows": ["ingress", "egress"], "messages": messages,
                     "key_exprs": ["swingfree/quad1/cmd"]},
                    {"id": "telemetry", "permission": "allow", "flows": ["ingress", "egress"],
                     "messages": messages, "key_exprs": ["swingfree/quad1/mocap", "swingfree/quad1/state"]},
                ],
                "subjects": [{"id": "ground station", "usernames": ["ground"]},
                             {"id": "anyone", "usernames": ["ground", "intruder"]}],
                "policies": [{"rules": ["cmd", "telemetry"], "subjects": ["ground station"]},
                             {"rules": ["telemetry"], "subjects": ["anyone"]}],
            },
        },
    )  # fmt: skip

    def user_cfg(name: str) -> Path:
        return write_json5(
            tmp_path / f"{name}.json5",
            {"transport": {"auth": {"usrpwd": {"user": name, "password": f"{name}-pass"}}}},
        )

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    vehicle = open_session(listen=[endpoint], config_file=str(vehicle_cfg))
    ground = open_session(connect=[endpoint], config_file=str(user_cfg("ground")))
    intruder = open_session(connect=[endpoint], config_file=str(user_cfg("intruder")))
    cmds: list[bytes] = []
    mocap_seen: dict[str, int] = {"ground": 0, "intruder": 0}
    lock = threading.Lock()

    def count(who: str) -> object:
        def on(a: float, k: str, p: bytes, att: bytes | None) -> None:
            with lock:
                mocap_seen[who] += 1

        return on

    subs = [
        subscribe_keyed(vehicle, "swingfree/quad1/cmd", lambda a, k, p, att: cmds.append(p)),
        subscribe_keyed(ground, "swingfree/quad1/mocap", count("ground")),  # type: ignore[arg-type]
        subscribe_keyed(intruder, "swingfree/quad1/mocap", count("intruder")),  # type: ignore[arg-type]
    ]
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (cmds and all(mocap_seen.values())):
            ground.put("swingfree/quad1/cmd", b"ground")
            intruder.put("swingfree/quad1/cmd", b"intruder")
            vehicle.put("swingfree/quad1/mocap", b"{}")
            time.sleep(0.05)
        for _ in range(20):  # more chances for the intruder, after every route is up
            intruder.put("swingfree/quad1/cmd", b"intruder")
            time.sleep(0.01)
        time.sleep(0.5)
    finally:
        for s in subs:
            s.undeclare()
        for session in (intruder, ground, vehicle):
            session.close()
    assert cmds and set(cmds) == {b"ground"}  # the intruder's commands never arrived
    assert mocap_seen["intruder"] > 0 and mocap_seen["ground"] > 0  # it is only cmd that is closed to it
