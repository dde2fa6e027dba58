"""The command line end to end, as on a lab PC: `ocm emulate` and `ocm run` in separate
processes talking over pseudo-terminals. Killing the emulator mid-run must vent, exit
non-zero with a clear message, and leave every sample in the log. How fast the host exits
(the 200 ms budget of docs/hardware.md) depends on the machine's load: it is measured by
benchmarks/reaction.py, not judged here. `ocm emulate --write-rig` writes a test rig's
limits (ocm.hardware.testrig), so a paused process is no fault in these runs."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from ocm.cli import cli
from ocm.hardware.devices import FirstOrderModel
from ocm.hardware.emulator import Emulator
from ocm.hardware.testrig import emulated_rig_config

OCM = [sys.executable, "-c", "from ocm.cli import main; main()"]
SETUP_TIMEOUT_S = 120.0  # process start-up and exit on an overloaded 2-core machine; waits, not what is tested


def start_emulator(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    rig = tmp_path / "rig.toml"
    proc = subprocess.Popen(
        [*OCM, "emulate", "--model", "first-order", "--write-rig", str(rig), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + SETUP_TIMEOUT_S
    lines = []
    for line in proc.stdout:  # blocks until the emulator prints; it prints "ready" last
        lines.append(line)
        if line.startswith("ready") or time.monotonic() > deadline:
            break
    assert lines and lines[-1].startswith("ready"), (lines, proc.stderr.read() if proc.poll() is not None else "")
    assert lines[0].startswith("board: /dev/") and lines[1].startswith("imu1: /dev/")
    return proc, rig


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def log_rows(path: Path) -> tuple[list[list[str]], list[str]]:
    lines = path.read_text().splitlines()
    return [ln.split(",") for ln in lines[1:] if not ln.startswith("#")], [ln for ln in lines if ln.startswith("#")]


def _default_sigint() -> None:
    """In the child before exec: Ctrl-C's default action, as in a terminal's foreground job
    (a suite started as a background job inherits SIGINT ignored, and so would the host)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_host_holding(tmp_path, rig, min_rows: int):
    """`ocm run RIG hold` in a subprocess, returned once its log has ``min_rows`` lines."""
    log = tmp_path / "log.csv"
    host = subprocess.Popen(
        [*OCM, "run", "--rig", str(rig), "hold", "--duration", "60", "--log", str(log), "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
    )
    deadline = time.monotonic() + SETUP_TIMEOUT_S
    while not (log.exists() and log.read_text().count("\n") > min_rows):
        if host.poll() is not None or time.monotonic() >= deadline:
            host.kill()
            raise AssertionError(f"the host never started logging: {host.communicate()}")
        time.sleep(0.01)
    return host, log


def test_killing_the_emulator_mid_run_vents_and_exits_with_a_clear_message(tmp_path):
    emulator, rig = start_emulator(tmp_path)
    try:
        host, log = start_host_holding(tmp_path, rig, 60)
    except AssertionError:
        stop(emulator)
        raise
    try:
        t_kill = time.monotonic()
        os.kill(emulator.pid, signal.SIGKILL)
        rc = host.wait(SETUP_TIMEOUT_S)
        reaction = time.monotonic() - t_kill
        out, err = host.communicate()
    finally:
        stop(host)
        stop(emulator)
    print(f"host reaction to the kill: {reaction * 1e3:.1f} ms")
    assert rc == 2, (out, err)
    assert err.startswith("error: ") and "disappeared" in err and "VENT" in err
    n = int(re.search(r"(\d+) samples\]", err).group(1))
    rows, comments = log_rows(log)
    assert len(rows) == n >= 60  # every sample the host received is in the log
    assert [int(r[2]) for r in rows] == list(range(1, n + 1))
    seq = [int(r[3]) for r in rows]
    assert all((b - a) % 65536 == 1 for a, b in zip(seq, seq[1:]))  # none lost on the way
    assert comments[-1].startswith("# fault at") and "disappeared" in comments[-1]


def test_ocm_run_completes_and_vents(tmp_path):
    emulator, rig = start_emulator(tmp_path)
    try:
        result = subprocess.run(
            [*OCM, "run", "--rig", str(rig), "sine", "--duration", "1", "--out", str(tmp_path)],
            capture_output=True, text=True, timeout=SETUP_TIMEOUT_S,
        )
        assert emulator.poll() is None
    finally:
        stop(emulator)
    assert result.returncode == 0, result.stderr
    assert "done:" in result.stdout and "vented" in result.stdout
    summary = json.loads((tmp_path / "run_summary.json").read_text())
    assert summary["result"]["steps"] == 100 and summary["stats"][0]["fault"] is None
    rows, comments = log_rows(tmp_path / "rig_log.csv")
    # every sample the host received is logged (how many arrived in the 1 s depends on the load)
    assert len(rows) == summary["stats"][0]["board"]["samples"] > 0 and comments[-1].startswith("# end")
    assert emulator.returncode == 0


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 130)])
def test_ctrl_c_and_sigterm_vent_the_board(tmp_path, sig, code):
    emulator, rig = start_emulator(tmp_path)
    try:
        host, log = start_host_holding(tmp_path, rig, 30)
    except AssertionError:
        stop(emulator)
        raise
    try:
        host.send_signal(sig)
        rc = host.wait(SETUP_TIMEOUT_S)
        emulator.send_signal(signal.SIGTERM)
        summary = emulator.communicate(timeout=SETUP_TIMEOUT_S)[0]
    finally:
        stop(host)
        stop(emulator)
    assert rc == code
    assert "stopped: board VENTED, outputs 0.000, 0.000, 0.000 V" in summary and "1 VENT" in summary
    rows, comments = log_rows(log)
    assert comments[-1].startswith("# end") and "vented" in comments[-1]


def test_ocm_run_names_bad_devices(tmp_path, monkeypatch):
    """In-process CLI with an in-process emulator: wrong version and wrong port."""
    import tomli_w

    from ocm.cli import hardware

    monkeypatch.setattr(hardware, "FAST_EXIT_ON_FAULT", False)  # never os._exit the test process

    runner = CliRunner()
    with Emulator(FirstOrderModel(), version="OCM/3") as em:
        rig = tmp_path / "rig.toml"
        rig.write_text(tomli_w.dumps(emulated_rig_config(em)))
        result = runner.invoke(cli, ["run", "--rig", str(rig), "hold", "--out", str(tmp_path)])
    assert result.exit_code != 0
    assert "speaks protocol OCM/3" in str(result.exception)
    bad = tmp_path / "bad.toml"
    bad.write_text('[board]\nport = "/dev/ttyNOPE"\n')
    result = runner.invoke(cli, ["run", "--rig", str(bad), "hold"])
    assert "board.port = '/dev/ttyNOPE'" in str(result.exception)
    result = runner.invoke(cli, ["run", "--rig", str(bad), "no-such-experiment"])
    assert "no-such-experiment" in str(result.exception)


@pytest.mark.parametrize("args", [["--help"]])
def test_commands_are_registered(args):
    runner = CliRunner()
    for command in ("emulate", "run"):
        result = runner.invoke(cli, [command, *args])
        assert result.exit_code == 0 and "Example" in result.output
