"""Campaign runs of the real FMUs: worker-count invariance, kill + --resume, failing scenarios."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from ftcfmu.orchestration.campaign_run import run_campaign
from ftcfmu.orchestration.campaign_spec import load_spec, parse_spec

from tests.campaign.campaign_helpers import TINY, invariant


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory, fmu_dir):
    import tomllib
    out = tmp_path_factory.mktemp("clean")
    run_campaign(parse_spec(tomllib.loads(TINY), "tiny"), out, fmu_dir, workers=1, quiet=True)
    return out


def test_rows_are_the_single_runs_facts(clean_run):
    table, _s, _t = invariant(clean_run)
    head, rows = table[0], [dict(zip(table[0], r)) for r in table[1:]]
    assert len(rows) == 4 + 2 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        if r["noise_std"] == "0.0" and r["fault_actuators"]:  # noise-free: the paper's behaviour
            assert r["detected"] == "true" and float(r["detection_delay_s"]) <= 0.02
            assert r["isolated"] == r["fault_actuators"] and r["false_alarm"] == "false"
        if not r["fault_actuators"]:
            assert r["detected"] == "" and r["isolated"] == ""
    assert "scenario_id" == head[0] and len({r["scenario_id"] for r in rows}) == 6


def test_two_workers_give_the_same_files(clean_run, tiny_spec, tmp_path, fmu_dir):
    run_campaign(load_spec(tiny_spec), tmp_path, fmu_dir, workers=2, quiet=True)
    a, b = invariant(clean_run), invariant(tmp_path)
    assert a[0] == b[0] and a[1] == b[1]
    assert a[2] == b[2]


def test_killed_campaign_resumes_to_the_clean_files(clean_run, tiny_spec, tmp_path, fmu_dir):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ftcfmu.orchestration.campaign", str(tiny_spec), "--out", str(out),
           "--workers", "1", "--fmu-dir", str(fmu_dir), "--no-figures"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    csv_path = out / "results.csv"
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:  # kill once 2 of the 6 rows are on disk
            if csv_path.is_file() and csv_path.read_text().count("\n") >= 3:
                break
            assert p.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    kept = csv_path.read_text().count("\n") - 1
    assert 2 <= kept < 6
    r = subprocess.run(cmd + ["--resume", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert invariant(out)[:2] == invariant(clean_run)[:2]


def test_resume_of_a_finished_campaign_runs_nothing(clean_run, fmu_dir, tmp_path):
    import shutil
    import tomllib
    out = tmp_path / "copy"
    shutil.copytree(clean_run, out)
    before = (out / "results.csv").read_text()
    s = run_campaign(parse_spec(tomllib.loads(TINY), "tiny"), out, fmu_dir, workers=1, resume=True, quiet=True)
    assert (out / "results.csv").read_text() == before  # wall_s included: the rows were not re-run
    assert s["scenarios"] == 6
