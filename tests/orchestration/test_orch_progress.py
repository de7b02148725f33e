"""Progress of ``ftcfmu run``: a tqdm bar on a terminal (driven through a pseudo-terminal),
one line per 10 % through a pipe, nothing with ``--quiet``.

``FTCFMU_PROGRESS_DELAY=0`` shows the progress of a short run (by default only runs past 2 s).
"""
from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios

import pytest

from conftest import write_system

STOP, STEP = 200.0, 0.01  # 20 000 steps of the toy loop (well under a second of FMU time)


@pytest.fixture
def long_toy(tmp_path, fmus):
    return write_system(tmp_path, "long.toml", f"""
        name = "longtoy"
        connections = ["plant.meas_0 -> ctrl.x[1]", "plant.meas_1 -> ctrl.x[2]",
                       "ctrl.u[1] -> plant.act_cmd_0"]
        [experiment]
        stop = {STOP}
        step = {STEP}
        [components.ctrl]
        fmu = "{fmus['ftcfix_statefb']}"
        parameters = {{ K = [[4.0, 2.0]], g = 1.0 }}
        [components.plant]
        fmu = "{fmus['ftcfix_cplant']}"
        parameters = {{ Ad_12 = 0.01, Bd_11 = 5e-5, Bd_21 = 0.01, x0_1 = 0.5 }}
        """)


def _cmd(system, out, *extra):
    return [sys.executable, "-m", "ftcfmu.orchestration.cli", "run", "--system", str(system), "--out", str(out),
            *extra]


def _env(delay="0"):
    return {**os.environ, "FTCFMU_PROGRESS_DELAY": delay, "COLUMNS": "120"}


def _run_on_pty(cmd, env) -> tuple[int, str]:
    """Run ``cmd`` with stderr on a pseudo-terminal; return its status and what the terminal got."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # a 120-column terminal
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    while True:
        r, _, _ = select.select([master], [], [], 60)
        if not r:
            break
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return p.wait(timeout=120), b"".join(chunks).decode(errors="replace")


def test_terminal_gets_a_tqdm_bar(long_toy, tmp_path):
    status, text = _run_on_pty(_cmd(long_toy, tmp_path / "o"), _env())
    assert status == 0, text
    assert "\r" in text, text                      # redrawn in place
    final = text.replace("\r\n", "\n").split("\r")[-1]
    assert "longtoy: 100%|" in final, final
    assert re.search(rf"t = {STOP:g}/{STOP:g} s", final), final    # simulated time
    assert re.search(r"\d sim s/s\]", final), final                # speed: simulated s per wall s
    assert re.search(r"\[\d+:\d\d<\d+:\d\d", final), final         # elapsed < ETA
    assert (tmp_path / "o" / "results.csv").is_file()


def test_pipe_gets_a_line_per_ten_percent(long_toy, tmp_path):
    r = subprocess.run(_cmd(long_toy, tmp_path / "o"), capture_output=True, text=True, env=_env())
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert [int(re.match(r"longtoy:\s+(\d+) %", ln).group(1)) for ln in lines] == list(range(10, 101, 10)), lines
    assert all("sim s/s" in ln and "ETA" in ln for ln in lines)
    assert lines[-1].split("t = ")[1].startswith(f"{STOP:g} s")
    assert "\r" not in r.stderr


def test_quiet_shows_nothing(long_toy, tmp_path):
    r = subprocess.run(_cmd(long_toy, tmp_path / "o", "--quiet"), capture_output=True, text=True, env=_env())
    assert r.returncode == 0 and r.stderr == "", r.stderr
    status, text = _run_on_pty(_cmd(long_toy, tmp_path / "p", "--quiet"), _env())
    assert status == 0 and text == "", text


def test_a_short_run_shows_nothing_by_default(long_toy, tmp_path):
    """Below the 2 s delay nothing is drawn (the run takes well under 2 s of wall time here:
    checked with the stop time cut to 2 s, 200 steps)."""
    r = subprocess.run(_cmd(long_toy, tmp_path / "o", "--stop", "2"), capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items() if k != "FTCFMU_PROGRESS_DELAY"})
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_case_study_progress_per_variant(built_fmus, tmp_path):
    """The case study (here multi-rate, 2.5 s) shows each run's progress labelled with its variant."""
    fmu_dir = next(iter(built_fmus.values())).parent
    cmd = [sys.executable, "-m", "ftcfmu.orchestration.cli", "run", "--out", str(tmp_path / "o"),
           "--fmu-dir", str(fmu_dir), "--stop", "2.5", "--controller-step", "0.01"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    assert r.returncode == 0, r.stderr
    got: dict[str, list[int]] = {}
    for ln in r.stderr.splitlines():
        m = re.match(r"(\w+):\s+(\d+) %  t = ", ln)
        assert m, ln
        got.setdefault(m.group(1), []).append(int(m.group(2)))
    assert got == {v: list(range(10, 101, 10)) for v in
                   ("nominal", "disturbed", "faulty", "accommodated", "accommodated_oracle")}
    assert "detection_delay_s" in r.stdout                          # the summary table still on stdout
