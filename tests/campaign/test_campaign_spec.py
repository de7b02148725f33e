"""The campaign spec: checks (one line naming the key, exit 2, before any run), expansion, ids."""
from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from ftcfmu.orchestration.campaign_spec import (CampaignSpecError, builtin_spec, expand, parse_spec,
                                                scenario_id, spec_toml)


def spec(text: str):
    return parse_spec(tomllib.loads(text), "t.toml")


@pytest.mark.parametrize("text, key", [
    ("[base]\nstopp = 3", "base.stopp"),
    ("[factors]\nmagnitud = [0.1]", "factors.magnitud"),
    ("[factors]\nmagnitude = []", "factors.magnitude"),
    ("[factors]\nmagnitude = [0.5, 1.0]", "factors.magnitude"),
    ("[factors]\nactuator = [3]", "factors.actuator"),
    ("[factors]\nonset = [9.0]", "factors.onset"),
    ("[factors]\nonset = [6.0]\nramp = [2.0]", "factors.onset"),
    ("[factors]\nseed = {seeds = 0}", "factors.seed"),
    ("[factors]\nmagnitude = {from = 0.1, to = 0.9}", "factors.magnitude"),
    ("[design]\nkind = \"sobol\"", "design.kind"),
    ("[design]\nkind = \"random\"", "design.samples"),
    ("[metrics]\nmax_delay = -1", "metrics.max_delay"),
    ("[extra]\na = 1", "extra"),
    ("[base]\nsystem = \"no_such_system.toml\"", "base.system"),
    # sizes past MAX_SCENARIOS (a typo, or level lists that would not fit in memory)
    ("[factors]\nmagnitude = {from = 0.1, to = 0.9, num = 1000000000000}", "factors.magnitude.num"),
    ("[factors]\nseed = {seeds = 100000000000}", "factors.seed"),
    ("[factors]\nseed = {seeds = 1000}\nmagnitude = {from = 0.1, to = 0.9, num = 2000}", "factors"),
    ("[design]\nkind = \"random\"\nsamples = 10000000000", "design.samples"),
    ("[design]\nfault_free = 10000000000", "design.fault_free"),
])
def test_bad_spec_names_the_key(text, key):
    with pytest.raises(CampaignSpecError) as e:
        spec(text)
    msg = str(e.value)
    assert "\n" not in msg and f": {key}" in msg


def test_bad_spec_on_the_command_line_exits_2_before_any_run(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[factors]\nmagnitude = [1.2]\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "ftcfmu.orchestration.cli", "campaign", str(p), "--out", str(out),
                        "--fmu-dir", str(tmp_path / "nofmus")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "factors.magnitude" in r.stderr, r.stderr
    assert not out.exists() and not (tmp_path / "nofmus").exists()  # nothing built, nothing run


@pytest.mark.parametrize("option", ["--out", "--fmu-dir"])
@pytest.mark.parametrize("where", ["file", "below a file"])
def test_campaign_folder_that_is_a_file_is_one_line_before_any_build(tmp_path, option, where):
    """--out or --fmu-dir that is a file (or under one): one line naming the option, exit 2, nothing built."""
    afile = tmp_path / "afile"
    afile.write_text("kept\n")
    bad = afile if where == "file" else afile / "sub"
    paths = {"--out": tmp_path / "out", "--fmu-dir": tmp_path / "fmus", option: bad}
    for cmd in (["-m", "ftcfmu.orchestration.cli", "campaign"], ["-m", "ftcfmu.orchestration.campaign"]):
        r = subprocess.run([sys.executable, *cmd, "--quiet", *(x for k, v in paths.items() for x in (k, str(v)))],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and f"{option} {bad}" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    assert afile.read_text() == "kept\n" and not (tmp_path / "fmus").exists()


def test_grid_is_the_full_factorial_with_fault_free_runs_per_noise_level():
    s = spec("[factors]\nactuator = [1, [1, 2]]\nmagnitude = {from = 0.2, to = 0.6, num = 3}\n"
             "noise_std = [0.0, 1e-3]\nseed = {seeds = 2}\n[design]\nfault_free = 4\n")
    sc = expand(s)
    faulty = [x for x in sc if not x.fault_free]
    free = [x for x in sc if x.fault_free]
    assert len(faulty) == 2 * 3 * 2 * 2
    assert len(free) == 2 * 4  # per noise level
    assert sorted({x.params["magnitude"] for x in faulty}) == pytest.approx([0.2, 0.4, 0.6], abs=1e-15)
    assert {x.params["actuator"] for x in faulty} == {(1,), (1, 2)}
    assert len({x.id for x in sc}) == len(sc)  # every scenario its own id (fault-free: own seed)


def test_random_design_latin_hypercube_has_one_sample_per_stratum():
    s = spec("[factors]\nmagnitude = {from = 0.1, to = 0.9, num = 2}\n"
             "[design]\nkind = \"random\"\nsamples = 8\nseed = 3\n")
    m = sorted(x.params["magnitude"] for x in expand(s))
    assert len(m) == 8
    for k, v in enumerate(m):  # stratum k of [0.1, 0.9] split in 8
        assert 0.1 + 0.1 * k <= v <= 0.1 + 0.1 * (k + 1)
    assert [x.id for x in expand(s)] == [x.id for x in expand(spec(
        "[factors]\nmagnitude = {from = 0.1, to = 0.9, num = 2}\n[design]\nkind = \"random\"\nsamples = 8\nseed = 3\n"))]


def test_scenario_id_is_sha256_of_canonical_json():
    import hashlib
    a = scenario_id({"b": 1, "a": [1, 2], "c": 0.5})
    # written independently: sorted keys, no spaces
    assert a == hashlib.sha256(b'{"a":[1,2],"b":1,"c":0.5}').hexdigest()[:12]
    assert scenario_id({"c": 0.5, "a": [1, 2], "b": 1}) == a


def test_expanded_spec_reads_back_to_the_same_scenarios():
    s = builtin_spec()
    again = parse_spec(tomllib.loads(spec_toml(s)), "again")
    assert [x.id for x in expand(again)] == [x.id for x in expand(s)]
    assert 200 <= len(expand(s)) <= 500


def test_component_and_fault_keys_pass_through():
    s = spec('[factors]\n"uio.hold_time" = [0.0, 0.002]\n"faults.s1.value" = [0.1]\n')
    sc = expand(s)
    assert {x.params["uio.hold_time"] for x in sc} == {0.0, 0.002}
    assert all(x.params["faults.s1.value"] == 0.1 for x in sc)
