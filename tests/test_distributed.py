"""Runs across machines, on loopback: `fleet router` (Zenoh's router mode), a distributed
`fleet run` (the world and the recorder) and `fleet agent` hosts that connect only to the
router; the claims and their refusals."""

from __future__ import annotations

import json
import queue
import secrets
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from comms.zenoh_bus import free_tcp_port

PY = [sys.executable, "-m", "fleet"]


def _no_timing(doc: dict) -> dict:
    for a in doc["aircraft"]:
        a.pop("solve_ms", None)
    return doc


class Proc:
    """A fleet command in the background, its stdout and stderr lines in a queue."""

    def __init__(self, *args: str) -> None:
        self.p = subprocess.Popen(
            [*PY, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.out: list[str] = []
        for stream in (self.p.stdout, self.p.stderr):
            threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:  # noqa: ANN001
        for line in stream:
            self.out.append(line)
            self.lines.put(line)

    def wait_line(self, text: str, timeout: float = 120.0) -> str:
        """The first output line holding ``text`` (an event: the line arriving)."""
        while True:
            line = self.lines.get(timeout=timeout)
            if text in line:
                return line

    def wait(self, timeout: float = 300.0) -> int:
        rc = self.p.wait(timeout=timeout)
        return rc

    @property
    def text(self) -> str:
        return "".join(self.out)

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()


@pytest.fixture(scope="module")
def six(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("six")
    r = subprocess.run(
        [*PY, "scenario", "new", "--aircraft", "6", "--seed", "4", "--out", str(d / "six.toml")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    (d / "run.key").write_text(secrets.token_hex(32) + "\n")
    return d / "six.toml"


@pytest.fixture
def router() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    r = Proc("router", "--listen", ep)
    try:
        r.wait_line("router listening")
        yield ep
    finally:
        r.stop()


def _world(six: Path, router: str, out: Path, run_id: str, *extra: str) -> Proc:
    return Proc(
        "run", str(six), "--out", str(out), "--mode", "distributed", "--router", router,
        "--run-id", run_id, "--key-file", str(six.with_name("run.key")), "--steps", "10", "-q",
        *extra,
    )  # fmt: skip


def _agent(six: Path, router: str, run_id: str, aircraft: str, *extra: str) -> Proc:
    return Proc(
        "agent", str(six), "--router", router, "--run-id", run_id, "--aircraft", aircraft,
        "--key-file", str(six.with_name("run.key")), "--workers", "1", *extra,
    )  # fmt: skip


def test_two_agent_hosts_fly_half_each_and_the_summary_is_the_in_process_one(
    six: Path, router: str, tmp_path: Path
) -> None:
    world = _world(six, router, tmp_path / "d", "d1")
    a = _agent(six, router, "d1", "AC1,AC2,AC3")
    b = _agent(six, router, "d1", "AC4,AC5,AC6")
    try:
        assert world.wait() == 0, world.text
        assert a.wait() == 0, a.text
        assert b.wait() == 0, b.text
    finally:
        for p in (world, a, b):
            p.stop()
    assert "hosting AC1, AC2, AC3" in a.text and "hosting AC4, AC5, AC6" in b.text
    r = subprocess.run(
        [*PY, "run", str(six), "--out", str(tmp_path / "i"), "--steps", "10", "-q",
         "--workers", "1"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    dist = json.loads((tmp_path / "d" / "summary.json").read_text())
    solo = json.loads((tmp_path / "i" / "summary.json").read_text())
    assert len(dist["aircraft"]) == 6 and _no_timing(dist) == _no_timing(solo)
    from logs.reader import read_run

    log = read_run(tmp_path / "d" / "run.mcap")
    assert log.metadata["mode"] == "distributed" and log.metadata["signing"] == "on"


def test_an_agent_for_an_aircraft_the_scenario_does_not_have_is_refused(
    six: Path, router: str
) -> None:
    a = _agent(six, router, "d2", "AC1,AC99")
    assert a.wait() == 2
    assert "no aircraft AC99" in a.text and "Traceback" not in a.text


def test_a_second_claim_of_an_aircraft_is_refused_and_the_first_host_flies_it(
    six: Path, router: str, tmp_path: Path
) -> None:
    world = _world(six, router, tmp_path / "d", "d3")
    a = _agent(six, router, "d3", "AC1,AC2,AC3,AC4,AC5,AC6")
    try:
        a.wait_line("hosting AC1")  # its claims are accepted
        b = _agent(six, router, "d3", "AC3")
        assert b.wait() == 2, b.text
        assert "AC3" in b.text and "already claimed" in b.text and "Traceback" not in b.text
        assert world.wait() == 0, world.text
        assert a.wait() == 0, a.text
    finally:
        for p in (world, a):
            p.stop()
    doc = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert [x["agent_lost_at_s"] for x in doc["aircraft"]] == [None] * 6


def test_an_aircraft_nobody_claims_stops_the_world_before_it_writes_anything(
    six: Path, router: str, tmp_path: Path
) -> None:
    out = tmp_path / "d"
    world = _world(six, router, out, "d4", "--wait-agents-s", "3")
    a = _agent(six, router, "d4", "AC1,AC2,AC3,AC4,AC5")
    try:
        assert world.wait() == 2
        assert "no agent claimed AC6" in world.text and "Traceback" not in world.text
        assert a.wait(60) != 0  # the world is gone: its agents stop
    finally:
        for p in (world, a):
            p.stop()
    assert not (out / "run.mcap").exists() and not (out / "summary.json").exists()


def test_a_distributed_run_needs_its_key_file_and_run_id(six: Path, tmp_path: Path) -> None:
    r = subprocess.run(
        [*PY, "run", str(six), "--out", str(tmp_path), "--mode", "distributed", "--router",
         "tcp/127.0.0.1:1", "--run-id", "d5"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and "--key-file" in r.stderr
    r = subprocess.run(
        [*PY, "run", str(six), "--out", str(tmp_path), "--mode", "distributed", "--router",
         "tcp/127.0.0.1:1", "--key-file", str(six.with_name("run.key"))],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and "--run-id" in r.stderr
    bad = six.with_name("bad.key")
    bad.write_text("not a key")
    r = subprocess.run(
        [*PY, "agent", str(six), "--router", "tcp/127.0.0.1:1", "--run-id", "d5",
         "--aircraft", "AC1", "--key-file", str(bad)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and "--key-file" in r.stderr and "64 hex digits" in r.stderr
