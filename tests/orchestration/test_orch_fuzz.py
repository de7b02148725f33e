"""Property test: whatever system file, SSD or modelDescription the user gives, the loader and the
checks return a System / CheckedSystem or raise SystemFileError with a one-line message -- never
another exception.  Bounded (max_examples, no deadline) so the suite stays fast.
"""
from __future__ import annotations

import re
import tomllib
import warnings
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftcfmu.orchestration.checks import check_system
from ftcfmu.orchestration.ssp import export_ssp
from ftcfmu.orchestration.system import System, SystemFileError

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                        st.dictionaries(st.text(max_size=5), inner, max_size=3)),
                      max_leaves=6)


def load_and_check(load):
    """Run ``load()`` then the checks; the only allowed failure is a one-line SystemFileError."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            system = load()
            check_system(system)
        except SystemFileError as e:
            assert "\n" not in str(e) and str(e)


def mutate(base: dict, path: list, value):
    """A copy of ``base`` with ``value`` put at ``path`` (creating tables on the way)."""
    if not path:
        return value
    out = dict(base) if isinstance(base, dict) else {}
    out[path[0]] = mutate(out.get(path[0], {}), path[1:], value)
    return out


@pytest.fixture(scope="module")
def toy_mapping(fmus) -> dict:
    return {"name": "toy",
            "connections": ["plant.meas_0 -> ctrl.x[1]", "plant.meas_1 -> ctrl.x[2]", "ctrl.u[1] -> plant.act_cmd_0"],
            "experiment": {"stop": 1.0, "step": 0.01},
            "components": {"ctrl": {"fmu": str(fmus["ftcfix_statefb"]), "parameters": {"K": [[4.0, 2.0]], "g": 1.0}},
                           "plant": {"fmu": str(fmus["ftcfix_cplant"]), "parameters": {"Ad_12": 0.01}}}}


PATHS = st.sampled_from([
    [], ["name"], ["connections"], ["record"], ["experiment"], ["experiment", "start"], ["experiment", "stop"],
    ["experiment", "step"], ["experiment", "algorithm"], ["experiment", "order"], ["components"],
    ["components", "ctrl"], ["components", "ctrl", "fmu"], ["components", "ctrl", "parameters"],
    ["components", "ctrl", "parameters", "K"], ["components", "ctrl", "parameters", "g"],
    ["components", "plant", "parameters", "Ad_12"], ["components", "c.x"], ["extra"],
])


@settings(max_examples=200, **SETTINGS)
@given(edits=st.lists(st.tuples(PATHS, values), min_size=1, max_size=3))
def test_random_system_mappings(toy_mapping, tmp_path, edits):
    data = toy_mapping
    for path, value in edits:
        data = mutate(data, path, value)
    load_and_check(lambda: System.from_dict(data, source=tmp_path / "fuzz.toml"))


@settings(max_examples=150, **SETTINGS)
@given(data=st.data())
def test_random_edits_of_a_system_file(toy_system, tmp_path, data):
    text = Path(toy_system).read_text()
    pos = data.draw(st.integers(0, len(text)))
    cut = data.draw(st.integers(0, 8))
    ins = data.draw(st.text(alphabet='[]{}="., \n0123456789abcinf-+eK_#\'\\', max_size=8))
    p = tmp_path / "fuzz.toml"
    p.write_text(text[:pos] + ins + text[pos + cut:])
    load_and_check(lambda: System.load(p))


def _edit_zip_member(src: Path, dst: Path, member: str, fn) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            raw = zin.read(info)
            zout.writestr(info.filename, fn(raw) if info.filename == member else raw)
    return dst


ATTR = re.compile(rb'(\w+)="([^"]*)"')
attr_values = st.one_of(st.text(alphabet="abc.[]1 -_/\\<&>'0\x00é", max_size=10),
                        st.sampled_from(["", "nan", "inf", "-1", "1e400", "99999999999", "../x.fmu", "/etc/passwd",
                                         "input", "output", "parameter", "Real", "3.0", "1.0"]))


def _replace_attr(raw: bytes, index: int, value: str) -> bytes:
    spots = list(ATTR.finditer(raw))
    m = spots[index % len(spots)]
    text = value.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;").encode("utf-8", "replace")
    return raw[:m.start(2)] + text + raw[m.end(2):]


@pytest.fixture
def toy_ssp(toy_system, tmp_path) -> Path:
    return export_ssp(System.load(toy_system), tmp_path / "toy.ssp")


@settings(max_examples=120, **SETTINGS)
@given(index=st.integers(0, 10_000), value=attr_values, drop=st.booleans())
def test_random_ssd_edits(toy_ssp, tmp_path, index, value, drop):
    def edit(raw: bytes) -> bytes:
        if drop:  # cut the document somewhere
            return raw[:index % len(raw)]
        return _replace_attr(raw, index, value)
    bad = _edit_zip_member(toy_ssp, tmp_path / "fuzz.ssp", "SystemStructure.ssd", edit)
    load_and_check(lambda: System.load(bad))


@settings(max_examples=120, **SETTINGS)
@given(index=st.integers(0, 10_000), value=attr_values, drop=st.booleans())
def test_random_model_description_edits(fmus, toy_system, tmp_path, index, value, drop):
    def edit(raw: bytes) -> bytes:
        if drop:
            return raw[:index % len(raw)]
        return _replace_attr(raw, index, value)
    fmu = _edit_zip_member(Path(fmus["ftcfix_cplant"]), tmp_path / "fuzz.fmu", "modelDescription.xml", edit)
    text = Path(toy_system).read_text().replace(str(fmus["ftcfix_cplant"]), str(fmu))
    p = tmp_path / "fuzz.toml"
    p.write_text(text)
    load_and_check(lambda: System.load(p))


def test_the_valid_cases_are_valid(toy_mapping, toy_system, toy_ssp, tmp_path):
    """The unedited inputs load and check (so the properties above are not vacuous)."""
    check_system(System.from_dict(toy_mapping, source=tmp_path / "x.toml"))
    check_system(System.load(toy_system))
    check_system(System.load(toy_ssp))
    assert tomllib.loads(Path(toy_system).read_text())
