"""Every FMI 2.0 type through the master (issue 15): connections, parameters, SSP, CSV.

The fixture ``ftcfix_types`` (native C, tests/fixtures/ftcfix_types.c) has per type a
parameter, an input, a feedthrough output ``x_out = x_in`` and an output driven by its
step counter: ``count = p_int + n``, ``odd = (count odd) xor p_bool``,
``label = p_str + "#" + count``, ``phase = (1, 2, 5)[(n + index of p_enum) % 3]``,
``r_count = p_real * count``.  Three instances a -> b -> c make a chain of every type.
The expectations below are those formulas, the step semantics of
:mod:`ftcfmu.orchestration.schedule`, and ``fmpy.simulate_fmu`` of one FMU.
"""
from __future__ import annotations

import csv
import warnings
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest

from ftcfmu.orchestration.cli import main
from ftcfmu.orchestration.formats import NS
from ftcfmu.orchestration.master import Master, SimulationError, run
from ftcfmu.orchestration.results import read_csv
from ftcfmu.orchestration.ssp import export_ssp
from ftcfmu.orchestration.system import System, SystemFileError


ITEMS = (1, 2, 5)  # the items low, mid, high of the fixture's Enumeration type Phase
P_STR = 'a,"b"\nc\r, d é'  # comma, quotes, LF, CR (every RFC 4180 special character), non-ASCII
P_INT, P_BOOL, P_REAL, P_ENUM = 3, True, 0.25, "mid"
N, H = 10, 0.1
CHAIN = ["a.count -> b.i_in", "a.odd -> b.b_in", "a.label -> b.s_in", "a.phase -> b.e_in",
         "a.r_count -> b.r_in",
         "b.i_out -> c.i_in", "b.b_out -> c.b_in", "b.s_out -> c.s_in", "b.e_out -> c.e_in",
         "a.count -> c.r_in"]  # the last one widens Integer -> Real


def chain_system(fmu, connections=CHAIN, algorithm="gauss-seidel", record=None, **a_params) -> System:
    params = {"p_int": P_INT, "p_bool": P_BOOL, "p_str": P_STR, "p_enum": P_ENUM, "p_real": P_REAL, **a_params}
    data = {"connections": list(connections),
            "experiment": {"stop": N * H, "step": H, "algorithm": algorithm},
            "components": {"a": {"fmu": str(fmu), "parameters": params},
                           "b": {"fmu": str(fmu)}, "c": {"fmu": str(fmu)}}}
    if record is not None:
        data["record"] = record
    return System.from_dict(data)


def expected_a(k: np.ndarray) -> dict:
    """The source's outputs after k steps, from the fixture's formulas."""
    count = P_INT + k
    return {"a.count": count, "a.odd": ((count % 2 == 1) != P_BOOL).astype(float),
            "a.phase": np.array([ITEMS[(j + ITEMS.index(2)) % 3] for j in k], dtype=float),
            "a.r_count": P_REAL * count, "a.label": [f"{P_STR}#{c}" for c in count]}


@pytest.fixture(scope="module")
def types_fmu(fmus):
    return fmus["ftcfix_types"]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_chain_of_every_type_is_bit_exact(types_fmu, algorithm, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(chain_system(types_fmu, algorithm=algorithm), out_dir=tmp_path)
    k = np.arange(N + 1)
    for name, want in expected_a(k).items():  # the counters count, in every type
        got = r[name].tolist()
        assert got == list(want), name
    # feedthrough hops: same instant in Gauss-Seidel, one step later per hop in Jacobi
    lag = 0 if algorithm == "gauss-seidel" else 1
    hops = [("a.count", "b.i_out", "c.i_out"), ("a.odd", "b.b_out", "c.b_out"),
            ("a.label", "b.s_out", "c.s_out"), ("a.phase", "b.e_out", "c.e_out")]
    for src, mid, dst in hops:
        for x, y in ((src, mid), (mid, dst)):
            assert r[y][lag:].tolist() == r[x][:len(k) - lag].tolist(), (x, y)
    assert r["b.r_out"][lag:].tolist() == r["a.r_count"][:len(k) - lag].tolist()
    assert r["c.r_out"][lag:].tolist() == r["a.count"][:len(k) - lag].tolist()  # Integer widened to Real
    assert r.dtype["c.r_out"] == np.float64 and r.dtype["c.s_out"] == object

    # the CSV: integers as integers, Booleans 0/1, Strings quoted; Python's csv reads them back
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N + 1
    assert [row["a.label"] for row in rows] == expected_a(k)["a.label"]
    assert [row["c.s_out"] for row in rows] == r["c.s_out"].tolist()
    assert [row["a.count"] for row in rows] == [str(P_INT + j) for j in k]
    assert {row["a.odd"] for row in rows} == {"0", "1"}
    assert [float(row["a.r_count"]) for row in rows] == r["a.r_count"].tolist()
    back = read_csv(tmp_path / "results.csv", strings=["a.label", "a.s_out", "b.label", "b.s_out", "c.label",
                                                        "c.s_out"])
    for name in r.dtype.names:
        assert back[name].tolist() == r[name].tolist(), name


def test_source_and_feedthrough_match_fmpy_simulate_fmu(types_fmu):
    """One FMU under fmpy.simulate_fmu with the same parameters/inputs gives our rows (fmpy: Jacobi-like)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(chain_system(types_fmu, algorithm="jacobi"))
    ref_a = fmpy.simulate_fmu(str(types_fmu), stop_time=N * H, step_size=H, output_interval=H,
                              start_values={"p_int": P_INT, "p_bool": P_BOOL, "p_str": P_STR, "p_enum": 2,
                                            "p_real": P_REAL},
                              output=["count", "odd", "phase", "r_count"])
    assert ref_a["time"].tolist() == r["time"].tolist()
    for v in ("count", "odd", "phase", "r_count"):
        assert ref_a[v].astype(float).tolist() == r[f"a.{v}"].tolist(), v
    # b fed with a's recorded outputs (fmpy holds each input over the step, as the master does)
    inp = np.zeros(N + 1, dtype=[("time", float), ("i_in", np.int32), ("b_in", np.bool_), ("e_in", np.int32),
                                 ("r_in", float)])
    inp["time"] = r["time"]
    inp["i_in"], inp["b_in"], inp["e_in"], inp["r_in"] = r["a.count"], r["a.odd"], r["a.phase"], r["a.r_count"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_b = fmpy.simulate_fmu(str(types_fmu), stop_time=N * H, step_size=H, output_interval=H, input=inp,
                                  output=["i_out", "b_out", "e_out", "r_out"])
    for v in ("i_out", "b_out", "e_out", "r_out"):
        assert ref_b[v].astype(float).tolist() == r[f"b.{v}"].tolist(), v


def test_one_call_per_fmu_type_and_phase(types_fmu, toy_system):
    """fmi2Get/SetInteger, Boolean, String: once per FMU per resolution and per step (counted by a hook)."""
    calls: dict[tuple[str, int], int] = {}

    def hook(name, fn):
        def counted(c, *args):
            calls[name, c] = calls.get((name, c), 0) + 1
            return fn(c, *args)
        return counted

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = Master(chain_system(types_fmu))
        m.run(hook=hook)
    per = {}
    for (name, c), n in calls.items():
        per.setdefault(c, {})[name] = n
    assert len(per) == 3
    # every instance: its outputs after initialization, at each of the N+1 resolutions (feedthrough), after each step
    for counts in per.values():
        for t in ("Integer", "Boolean", "String"):
            assert counts[f"fmi2Get{t}"] == 1 + (N + 1) + N
    # b and c have connected inputs of every type (set once per resolution, nothing is late); a has none
    sets = sorted(counts.get("fmi2SetInteger", 0) for counts in per.values())
    assert sets == [0, N + 1, N + 1]
    # an all-Real system makes no typed call at all (the C plant would refuse it)
    calls.clear()
    Master(System.load(toy_system)).run(hook=hook)
    assert {name for name, _ in calls} <= {"fmi2GetReal", "fmi2SetReal", "fmi2DoStep"}


def test_integer_enumeration_pairs_and_record(types_fmu):
    """Integer <-> Enumeration travel unchanged; record takes any type, also parameters and connected inputs."""
    conns = ["a.phase -> b.i_in", "b.i_out -> c.e_in"]
    rec = ["a.phase", "b.i_in", "b.i_out", "c.e_out", "a.p_str", "a.p_enum", "a.p_bool"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(chain_system(types_fmu, connections=conns, record=rec))
    assert r.dtype.names == ("time", *rec)
    assert r["b.i_in"].tolist() == r["a.phase"].tolist() == r["c.e_out"].tolist() == r["b.i_out"].tolist()
    assert set(r["a.p_str"]) == {P_STR} and set(r["a.p_enum"]) == {2.0} and set(r["a.p_bool"]) == {1.0}
    # an Integer -> Enumeration connection is not range-checked by the master: the FMU judges each value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SimulationError, match="fmi2SetInteger"):
            run(chain_system(types_fmu, connections=["a.count -> b.e_in"]))


def test_all_real_csv_has_no_typed_formatting(toy_system, tmp_path):
    """A pure-Real system: exact floats only, no quoted field (the all-Real writer)."""
    r = run(System.load(toy_system), out_dir=tmp_path)
    text = (tmp_path / "results.csv").read_text()
    assert '"' not in text and r.dtype == np.dtype([(n, np.float64) for n in r.dtype.names])
    back = read_csv(tmp_path / "results.csv")
    for name in r.dtype.names:
        assert np.array_equal(back[name], r[name])


def test_ssp_and_toml_round_trips_keep_every_type(types_fmu, tmp_path):
    s = chain_system(types_fmu)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = run(s)
        ssp = export_ssp(s, tmp_path / "chain.ssp")
        with zipfile.ZipFile(ssp) as z:
            root = ET.fromstring(z.read("SystemStructure.ssd"))
        a = next(e for e in root.iter(f"{{{NS['ssd']}}}Component") if e.get("name") == "a")
        kinds = {p.get("name"): (p[0].tag.rpartition("}")[2], p[0].get("value"))
                 for p in a.iter(f"{{{NS['ssv']}}}Parameter")}
        assert kinds == {"p_int": ("Integer", "3"), "p_bool": ("Boolean", "true"), "p_str": ("String", P_STR),
                         "p_enum": ("Enumeration", "mid"), "p_real": ("Real", "0.25")}
        items = [(i.get("name"), i.get("value")) for i in root.iter(f"{{{NS['ssc']}}}Item")]
        assert items == [("low", "1"), ("mid", "2"), ("high", "5")]
        back_ssp = run(System.load(ssp))  # fmpy's SSD schema validation included
        toml = s.write_toml(tmp_path / "chain.toml")
        back_toml = run(System.load(toml))
    for back in (back_ssp, back_toml):
        assert back.dtype == ref.dtype
        for name in ref.dtype.names:
            assert back[name].tolist() == ref[name].tolist(), name


def test_enumeration_parameter_by_value_equals_by_name(types_fmu):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        by_name = run(chain_system(types_fmu, p_enum="high"))
        by_value = run(chain_system(types_fmu, p_enum=5))
    assert by_name["a.phase"].tolist() == by_value["a.phase"].tolist()
    assert by_name["a.phase"][:4].tolist() == [5, 1, 2, 5]  # ITEMS[(n + index of high) % 3], n = 0, 1, 2, 3


@pytest.mark.parametrize("change, fragments", [
    ({"connections": ["a.odd -> b.i_in"]}, ["b.i_in", "type mismatch in 'a.odd -> b.i_in': Boolean output to Integer"]),
    ({"connections": ["a.r_count -> b.i_in"]}, ["b.i_in", "Real output to Integer input"]),
    ({"connections": ["a.label -> b.r_in"]}, ["b.r_in", "String output to Real input"]),
    ({"connections": ["a.count -> b.b_in"]}, ["b.b_in", "Integer output to Boolean input"]),
    ({"p_enum": 4}, ["a.p_enum", "value 4 is not an item of its Enumeration type 'Phase' (low=1, mid=2, high=5)"]),
    ({"p_enum": "top"}, ["a.p_enum", "'top' is not an item of its Enumeration type 'Phase'"]),
    ({"p_int": "3"}, ["a.p_int", "value '3' does not fit its type Integer"]),
    ({"p_int": 2.0}, ["a.p_int", "does not fit its type Integer"]),
    ({"p_real": True}, ["a.p_real", "value True does not fit its type Real"]),
    ({"p_bool": "yes"}, ["a.p_bool", "does not fit its type Boolean"]),
    ({"p_str": 7}, ["a.p_str", "value 7 does not fit its type String"]),
    ({"p_int": 1000001}, ["a.p_int", "outside the variable's range [-1000000, 1000000]"]),
    ({"faults": [{"connection": "a.count -> b.i_in", "kind": "bias", "value": 1.0, "onset": 0.5}]},
     ["fault #1 'f1': connection: 'a.count -> b.i_in' ends at an input of type Integer"]),
])
def test_type_errors_are_one_line_before_the_run(types_fmu, tmp_path, capsys, change, fragments):
    conns = change.pop("connections", ["a.count -> b.i_in"])
    faults = change.pop("faults", None)
    s = chain_system(types_fmu, connections=conns, **change)
    if faults:
        s = s.with_faults(faults)
    with pytest.raises(SystemFileError) as e:
        Master(s)
    for f in fragments:
        assert f in str(e.value)
    # the CLI: one line, exit status 2, nothing written
    path = s.write_toml(tmp_path / "bad.toml")
    out = tmp_path / "o"
    assert main(["run", "--system", str(path), "--out", str(out)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip() and "warning" not in ln]
    assert len(err) == 1 and "Traceback" not in err[0] and fragments[-1] in err[0], err
    assert not (out / "results.csv").exists()


def test_keep_rows_false_with_strings(types_fmu, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(chain_system(types_fmu), out_dir=tmp_path, keep_rows=False)
    assert len(r) == 0 and r.dtype["a.label"] == object
    assert len(read_csv(tmp_path / "results.csv")) == N + 1


def test_enumerations_with_other_items_do_not_connect(types_fmu, tmp_path):
    """Two Enumeration types with different items: refused; the SSP keeps both types apart."""
    other = tmp_path / "other.fmu"
    with zipfile.ZipFile(types_fmu) as zin, zipfile.ZipFile(other, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'<Item name="high" value="5"/>', b'<Item name="high" value="6"/>')
            zout.writestr(info, data)
    s = chain_system(types_fmu, connections=["a.phase -> b.e_in"]).with_component("b", fmu=other)
    with pytest.raises(SystemFileError, match=r"b\.e_in: type mismatch in 'a\.phase -> b\.e_in': Enumeration "
                                              r"items differ \(low=1, mid=2, high=5 -> low=1, mid=2, high=6\)"):
        Master(s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = export_ssp(s.with_connections(["a.count -> b.i_in"]), tmp_path / "two.ssp")
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    enums = {e.get("name"): [(i.get("name"), i.get("value")) for i in e]
             for e in root.find("ssd:Enumerations", NS)}
    assert enums == {"Phase": [("low", "1"), ("mid", "2"), ("high", "5")],
                     "b.Phase": [("low", "1"), ("mid", "2"), ("high", "6")]}
    b_conn = next(e for e in root.iter(f"{{{NS['ssd']}}}Component") if e.get("name") == "b")
    assert {c[0].get("name") for c in b_conn.iter(f"{{{NS['ssd']}}}Connector")
            if c[0].tag.endswith("Enumeration")} == {"b.Phase"}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_through_a_pythonfmu_fmu(types_fmu, fmus, algorithm):
    """C source -> pythonfmu FMU (``ftcfix_typespy``) -> C sink: Integer, Boolean, String, Real."""
    conns = ["a.count -> b.k_in", "a.odd -> b.flag_in", "a.label -> b.text_in", "a.count -> b.x_in",
             "b.k_out -> c.i_in", "b.flag_out -> c.b_in", "b.text_out -> c.s_in", "b.x_out -> c.r_in"]
    s = chain_system(types_fmu, connections=conns, algorithm=algorithm).with_component(
        "b", fmu=fmus["ftcfix_typespy"], parameters={"offset": 10, "invert": True, "prefix": "p:"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(s)
    k = np.arange(N + 1)
    want = expected_a(k)
    assert r["a.count"].tolist() == list(want["a.count"]) and r["a.label"].tolist() == want["a.label"]
    lag = 0 if algorithm == "gauss-seidel" else 1  # pythonfmu declares no dependencies: all feedthrough
    m = len(k) - lag
    assert r["b.k_out"][lag:].tolist() == (r["a.count"][:m] + 10).tolist()
    assert r["b.flag_out"][lag:].tolist() == (1 - r["a.odd"][:m]).tolist()
    assert r["b.text_out"][lag:].tolist() == ["p:" + x for x in r["a.label"][:m]]
    assert r["c.i_out"][lag:].tolist() == r["b.k_out"][:m].tolist()
    assert r["c.b_out"][lag:].tolist() == r["b.flag_out"][:m].tolist()
    assert r["c.s_out"][lag:].tolist() == r["b.text_out"][:m].tolist()
    assert r["b.x_out"][lag:].tolist() == r["a.count"][:m].tolist()  # Integer -> Real into a pythonfmu input
    assert r["c.r_out"][lag:].tolist() == r["b.x_out"][:m].tolist()
    assert r["b.steps"].tolist() == list(k)
