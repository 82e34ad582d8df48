"""A real two-node Ray cluster on this machine (issue 19, item 6): ``ray start --head``, then a
second ``ray start --address`` with its own resources, each with its own temporary folder and
ports; a sweep through the CLI (``opal bench --backend ray --address``) of tiny missions; the
second node killed while it flies a run. The sweep must finish with every run done exactly once
(its lost run sent to the head node), and a second invocation must find nothing to do.

Opt-in (``pytest -m cluster``; 67 s and about 3 min on the loaded 2-core machine): two Ray nodes
start in 20-40 s and each Ray worker loads the kernels before its first mission.

Only processes this test started are stopped: the two ``ray start --block`` processes (each in
a session of its own: its process group is the node's GCS, raylet and agents) and the Ray
workers their raylets started (children of those raylets, found by parent PID)."""

from __future__ import annotations

import contextlib
import csv
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytestmark = pytest.mark.cluster

RAY = Path(sys.executable).with_name("ray")
START_TIMEOUT_S = 120.0
SWEEP_TIMEOUT_S = 600.0
METHODS = "opal-nfp@10,opal-nf@global"
RUNS = 3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _proc_stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, process group) of a live process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return int(fields[1]), int(fields[2])


def _pids() -> list[int]:
    return [int(p) for p in os.listdir("/proc") if p.isdigit()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@dataclass
class Node:
    """One ``ray start --block`` process and its log."""

    proc: subprocess.Popen
    log: Path

    def group(self) -> list[int]:
        return [p for p in _pids() if (st := _proc_stat(p)) is not None and st[1] == self.proc.pid]

    def workers(self) -> list[int]:
        """The Ray worker processes of this node: children of its raylet (they have sessions of
        their own, so they are not in the node's process group)."""
        raylets = [p for p in self.group() if _cmdline(p).split(" ", 1)[0].endswith("/raylet")]
        return [p for p in _pids() if (st := _proc_stat(p)) is not None and st[0] in raylets]

    def running_a_run(self) -> bool:
        return any(_cmdline(p).startswith("ray::_ray_execute") for p in self.workers())

    def kill(self, sig: int = signal.SIGKILL) -> None:
        workers = self.workers()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, sig)
        for pid in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def stop(self) -> None:
        """SIGTERM (ray start --block stops its processes), then SIGKILL whatever is left."""
        workers = self.workers()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(15)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        for pid in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5)


def _start(args: list[str], folder: Path, env: dict[str, str]) -> Node:
    folder.mkdir(parents=True)
    log = folder.parent / f"{folder.name}.log"
    ports = ["--node-manager-port", _free_port(), "--object-manager-port", _free_port(),
             "--dashboard-agent-listen-port", _free_port(), "--dashboard-agent-grpc-port", _free_port(),
             "--runtime-env-agent-port", _free_port(), "--metrics-export-port", _free_port()]
    cmd = [str(RAY), "start", "--block", *args, *map(str, ports), "--temp-dir", str(folder),
           "--disable-usage-stats"]
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    node = Node(proc, log)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        text = log.read_text()
        if "Ray runtime started" in text:
            return node
        if proc.poll() is not None:
            break
        time.sleep(0.5)
    node.stop()
    pytest.fail(f"ray start {' '.join(args)} did not come up:\n{log.read_text()[-2000:]}")


@pytest.fixture
def cluster() -> Iterator[tuple[str, Node, Node, dict[str, str]]]:
    """A head node and a second node (resource ``second_node``), one CPU each; both stopped after."""
    if not RAY.is_file():
        pytest.skip(f"no ray command beside {sys.executable}")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    port = _free_port()
    nodes: list[Node] = []
    # Ray's socket paths must stay under 107 bytes: a short folder of its own, not tmp_path
    short = Path(tempfile.mkdtemp(prefix="opal-ray-", dir="/tmp"))
    try:
        nodes.append(_start(["--head", "--port", str(port), "--num-cpus", "1", "--include-dashboard", "false"],
                            short / "head", env))
        nodes.append(_start(["--address", f"127.0.0.1:{port}", "--num-cpus", "1",
                             "--resources", '{"second_node": 1}'], short / "second", env))
        yield f"127.0.0.1:{port}", nodes[0], nodes[1], env
    finally:
        for node in reversed(nodes):
            node.stop()
        shutil.rmtree(short, ignore_errors=True)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_sweep_on_a_two_node_cluster_survives_losing_a_node(cluster, tmp_path):
    address, head, second, env = cluster
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "opal_explore.cli", "bench", "--quiet", "--scenes", "office-small",
           "--methods", METHODS, "--runs", str(RUNS), "--workers", "2", "--set", "sim.max_distance_m=8",
           "--backend", "ray", "--address", address, "--out", str(out)]
    err = tmp_path / "sweep.err"
    with open(err, "w") as f:
        sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=f, env=env, text=True,
                                 start_new_session=True)
    try:
        deadline = time.monotonic() + SWEEP_TIMEOUT_S
        while time.monotonic() < deadline and sweep.poll() is None and not second.running_a_run():
            time.sleep(0.2)
        assert sweep.poll() is None, f"the sweep ended before the second node flew a run:\n{err.read_text()}"
        assert second.running_a_run(), "no run reached the second node"
        second.kill()  # the node is lost mid-run: its raylet, agents and workers at once
        stdout, _ = sweep.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if sweep.poll() is None:
            os.killpg(sweep.pid, signal.SIGKILL)
            sweep.wait(10)
    log = err.read_text()
    assert sweep.returncode == 0, log + stdout
    assert "sent to another worker after their Ray node or worker was lost" in log, log
    total = 2 * RUNS
    assert f"{total} of {total} runs done, 0 failed" in stdout, stdout
    rows = _rows(out / "results.csv")
    keys = [(r["method"], int(r["run"])) for r in rows]
    assert len(rows) == total and len(set(keys)) == total and {r["status"] for r in rows} == {"done"}
    assert sorted(keys) == sorted((m, r) for m in METHODS.split(",") for r in range(RUNS))
    folders = sorted(p.parent for p in (out / "runs" / "office-small").glob("*/[0-9]*/metrics.json"))
    assert len(folders) == total and not list((out / "runs").rglob("error.json"))
    assert not [p for p in (out / "runs").rglob(".*")]  # no half-written folder left
    # Resuming finds every run there: nothing flies again, nothing is counted twice.
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{total} of {total} runs done, 0 failed; 0 flown now" in again.stdout, again.stdout
    assert len(_rows(out / "results.csv")) == total
