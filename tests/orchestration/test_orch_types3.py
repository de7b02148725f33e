"""Every FMI 3.0 scalar type through the master (issue 15, last item): connections, parameters, CSV.

The fixture ``ftcfix_types3`` (native C, tests/fixtures/ftcfix_types3.c) has per type T a
parameter ``p_T``, an input ``in_T``, a feedthrough output ``out_T = in_T`` and a counter
output ``pn_T = f(p_T, n)`` (n = doSteps so far) in T's own C arithmetic: floats
``p*(n+1)``, integers ``(T)(p + n)`` (wrapping), Boolean ``p xor (n odd)``, String
``p + "#" + n``, Binary ``p`` then the byte ``n``, Enumeration ``(1, 2, 5)[(index of p + n) % 3]``.
The expectations are those formulas (numpy's fixed-width types as the reference
arithmetic), the step semantics of :mod:`ftcfmu.orchestration.schedule`, and
``fmpy.simulate_fmu`` of one FMU.
"""
from __future__ import annotations

import csv
import warnings
import zipfile

import fmpy
import numpy as np
import pytest

from ftcfmu.orchestration.cli import main
from ftcfmu.orchestration.master import Master, run
from ftcfmu.orchestration.results import read_csv
from ftcfmu.orchestration.ssp import export_ssp
from ftcfmu.orchestration.system import System, SystemFileError
from tests.fixtures.ftcfix_types3_build import build_types3

N, H = 12, 0.1
NUMERIC = {"f32": np.float32, "f64": np.float64, "i8": np.int8, "u8": np.uint8, "i16": np.int16,
           "u16": np.uint16, "i32": np.int32, "u32": np.uint32, "i64": np.int64, "u64": np.uint64}
TAGS = [*NUMERIC, "bool", "str", "bin", "enum"]
ITEMS = (1, 2, 5)
#: parameters of the source: each integer near its type's top (the counter wraps within N steps),
#: 64-bit ones beyond 2^53 (a double would round them), a Float32 that is no double's short decimal
PARAMS = {"p_f32": 0.3, "p_f64": 0.3, "p_i8": 125, "p_u8": 250, "p_i16": 32765, "p_u16": 65530,
          "p_i32": 2**31 - 5, "p_u32": 2**32 - 5, "p_i64": 2**63 - 5, "p_u64": 2**64 - 5, "p_bool": True,
          "p_str": 'a,"b"\nc é', "p_bin": "0x00ff7f", "p_enum": "mid"}


def expected(k: np.ndarray) -> dict[str, list]:
    """``pn_T`` of the source after k steps, from the fixture's formulas (numpy fixed-width arithmetic)."""
    out = {}
    with np.errstate(over="ignore"):
        for t, dt in NUMERIC.items():
            p = dt(PARAMS[f"p_{t}"])
            if t in ("f32", "f64"):
                out[t] = [float(p * dt(j + 1)) for j in k]
            else:  # wrapping addition in the type, as C's (T)(p + n)
                out[t] = [int((np.array([p], dtype=dt) + np.array([j]).astype(dt))[0]) for j in k]
    out["bool"] = [int(PARAMS["p_bool"] != (j % 2 == 1)) for j in k]
    out["str"] = [f"{PARAMS['p_str']}#{j}" for j in k]
    out["bin"] = [bytes.fromhex(PARAMS["p_bin"][2:]) + bytes([j % 256]) for j in k]
    out["enum"] = [ITEMS[(ITEMS.index(2) + j) % 3] for j in k]
    return out


def chain(fmu, algorithm="gauss-seidel", connections=None, **params) -> System:
    conns = connections if connections is not None else [f"a.pn_{t} -> b.in_{t}" for t in TAGS]
    return System.from_dict({"connections": conns, "experiment": {"stop": N * H, "step": H, "algorithm": algorithm},
                             "components": {"a": {"fmu": str(fmu), "parameters": {**PARAMS, **params}},
                                            "b": {"fmu": str(fmu)}}})


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory):
    return build_types3(tmp_path_factory.mktemp("types3"))


def _run(s, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run(s, **kw)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_chain_of_every_fmi3_type_is_bit_exact(fmu3, algorithm, tmp_path):
    r = _run(chain(fmu3, algorithm), out_dir=tmp_path)
    k = np.arange(N + 1)
    want = expected(k)
    lag = 0 if algorithm == "gauss-seidel" else 1  # feedthrough b.out_T = b.in_T: same row, or one step later
    for t in TAGS:
        got = r[f"a.pn_{t}"].tolist()
        assert got == want[t], t
        assert r[f"b.out_{t}"][lag:].tolist() == got[:len(k) - lag], t
    # 64-bit integers are exact beyond 2^53 and wrap like C (UInt64 2^64-5 + 5 = 0)
    assert r.dtype["a.pn_i64"] == np.int64 and r.dtype["a.pn_u64"] == np.uint64
    assert r["a.pn_u64"][5] == 0 and r["a.pn_i64"][5] == -2**63 and r["a.pn_i8"][3] == -128
    assert r.dtype["a.pn_bin"] == object and isinstance(r["a.pn_bin"][0], bytes)

    # the CSV: integers as decimal integers (64-bit ones exact), Binary as quoted 0x hex
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N + 1
    for t in NUMERIC:
        if t.startswith("f"):
            assert [float(row[f"a.pn_{t}"]) for row in rows] == want[t], t
        else:
            assert [int(row[f"a.pn_{t}"]) for row in rows] == want[t], t
    assert [row["a.pn_bin"] for row in rows] == ["0x" + b.hex() for b in want["bin"]]
    assert [row["a.pn_str"] for row in rows] == want["str"]
    assert [row["a.pn_bool"] for row in rows] == [str(b) for b in want["bool"]]
    text = (tmp_path / "results.csv").read_text(encoding="utf-8")
    assert '"0x00ff7f00"' in text  # quoted: read_csv gives it back as str, never as a number
    back = read_csv(tmp_path / "results.csv", strings=["a.pn_str", "b.out_str", "a.out_str", "b.pn_str"])
    assert back["a.pn_bin"].tolist() == ["0x" + b.hex() for b in want["bin"]]
    for t in ("f32", "f64", "i8", "u16", "u32", "enum"):
        assert back[f"a.pn_{t}"].tolist() == r[f"a.pn_{t}"].tolist(), t


def test_source_and_sink_match_fmpy_simulate_fmu(fmu3):
    """One FMU under fmpy.simulate_fmu with the same parameters gives the master's rows."""
    r = _run(chain(fmu3, "jacobi"))
    starts = {**{n: v for n, v in PARAMS.items() if n not in ("p_bin", "p_enum", "p_str")}, "p_enum": 2}
    ref = fmpy.simulate_fmu(str(fmu3), stop_time=N * H, step_size=H, output_interval=H, start_values=starts,
                            output=[f"pn_{t}" for t in [*NUMERIC, "bool", "enum"]])
    assert ref["time"].tolist() == r["time"].tolist()
    for t in [*NUMERIC, "bool", "enum"]:
        want = ref[f"pn_{t}"]
        got = r[f"a.pn_{t}"]
        if t.startswith("f"):  # fmpy's float32 column, widened: the same doubles
            assert [float(x) for x in want] == got.tolist(), t
        else:  # 64-bit ones compared as Python ints (exact)
            assert [int(x) for x in want] == [int(x) for x in got], t
    # b: fed by fmpy with a's recorded Float32/Int32/Boolean, its feedthrough outputs match the master's
    inp = np.zeros(N + 1, dtype=[("time", float), ("in_f32", np.float32), ("in_i32", np.int32),
                                 ("in_bool", np.bool_), ("in_f64", float)])
    inp["time"] = r["time"]
    for t in ("f32", "i32", "bool", "f64"):
        inp[f"in_{t}"] = r[f"a.pn_{t}"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_b = fmpy.simulate_fmu(str(fmu3), stop_time=N * H, step_size=H, output_interval=H, input=inp,
                                  output=["out_f32", "out_i32", "out_bool", "out_f64"])
    for t in ("f32", "i32", "bool", "f64"):
        assert [float(x) for x in ref_b[f"out_{t}"]] == r[f"b.out_{t}"].tolist(), t


def test_one_fmi3_call_per_fmu_type_and_phase(fmu3):
    """Per instance each typed fmi3Get/fmi3Set is called once per phase (counted by a hook), with nValues."""
    calls: dict[tuple[str, int], int] = {}
    nvalues = set()

    def hook(name, fn):
        def counted(c, vr, nvr, *rest):
            calls[name, c] = calls.get((name, c), 0) + 1
            if name not in ("fmi3DoStep", "fmi3GetFloat64", "fmi3SetFloat64"):  # those take FMI 2.0 arguments
                nvalues.add(rest[-1] == nvr)  # nValues = nValueReferences (scalars)
            return fn(c, vr, nvr, *rest)
        return counted

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Master(chain(fmu3)).run(hook=hook)
    per: dict[int, dict[str, int]] = {}
    for (name, c), n in calls.items():
        per.setdefault(c, {})[name] = n
    assert len(per) == 2 and nvalues == {True}
    gets = 1 + (N + 1) + N  # after initialization, at each resolution (feedthrough), after each step
    for counts in per.values():
        for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "UInt64", "Boolean", "String",
                  "Binary"):
            assert counts[f"fmi3Get{t}"] == gets, t
        assert counts["fmi3GetInt64"] == 2 * gets  # two blocks: the Int64s and the Enumeration (held apart)
    sets = sorted(counts.get("fmi3SetUInt16", 0) for counts in per.values())
    assert sets == [0, N + 1]  # b's inputs once per resolution, a has none connected


def test_mixed_fmi2_fmi3_chain(fmu3, fmus):
    """FMI 2.0 -> FMI 3.0 -> FMI 2.0 where types match (Real/Float64, Integer/Int32, Boolean, String);
    and the exact widenings Int8/UInt32/Float32 -> Float64."""
    t2 = fmus["ftcfix_types"]
    conns = ["a.count -> m.in_i32", "a.odd -> m.in_bool", "a.label -> m.in_str", "a.r_count -> m.in_f64",
             "m.out_i32 -> c.i_in", "m.out_bool -> c.b_in", "m.out_str -> c.s_in", "m.out_f64 -> c.r_in"]
    s = System.from_dict({"connections": conns, "experiment": {"stop": N * H, "step": H},
                          "components": {"a": {"fmu": str(t2), "parameters": {"p_int": 999_990, "p_bool": True,
                                                                               "p_str": "é,\"q\"", "p_real": 0.3}},
                                         "m": {"fmu": str(fmu3)}, "c": {"fmu": str(t2)}}})
    r = _run(s)
    for src, dst in (("a.count", "c.i_out"), ("a.odd", "c.b_out"), ("a.label", "c.s_out"), ("a.r_count", "c.r_out")):
        assert r[dst].tolist() == r[src].tolist(), (src, dst)  # Gauss-Seidel: all feedthrough, same row
    assert r["a.count"].tolist() == [999_990 + j for j in range(N + 1)]
    assert len(set(r["c.b_out"].tolist())) == 2

    for t in ("i8", "u32", "f32"):
        r = _run(chain(fmu3, connections=[f"a.pn_{t} -> b.in_f64"]))
        assert r["b.out_f64"].tolist() == [float(x) for x in expected(np.arange(N + 1))[t]], t


def _with_clock(fmu3, tmp_path):
    """The fixture with one more variable, a Clock (same binary)."""
    out = tmp_path / "clocked.fmu"
    with zipfile.ZipFile(fmu3) as zin, zipfile.ZipFile(out, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b"  </ModelVariables>", b'    <Clock name="tick" valueReference="900" '
                                    b'causality="input" variability="discrete" intervalVariability="triggered"/>\n'
                                    b"  </ModelVariables>")
            zout.writestr(info, data)
    return out


@pytest.mark.parametrize("change, fragments", [
    ({"p_i8": 128}, ["a.p_i8", "value 128 is out of the Int8 range [-128, 127]"]),
    ({"p_u8": -1}, ["a.p_u8", "value -1 is out of the UInt8 range [0, 255]"]),
    ({"p_u64": 2**64}, ["a.p_u64", "out of the UInt64 range [0, 18446744073709551615]"]),
    ({"p_i64": -2**63 - 1}, ["a.p_i64", "out of the Int64 range"]),
    ({"p_i32": 2**31}, ["a.p_i32", "out of the 32-bit Integer range"]),
    ({"p_i16": 1.5}, ["a.p_i16", "value 1.5 does not fit its type Int16"]),
    ({"p_f32": 1e39}, ["a.p_f32", "beyond the Float32 range"]),
    ({"p_f32": "1"}, ["a.p_f32", "value '1' does not fit its type Float32"]),
    ({"p_bin": "0xabc"}, ["a.p_bin", "does not fit its type Binary (a string of hex digits, two per byte)"]),
    ({"p_bin": 5}, ["a.p_bin", "value 5 does not fit its type Binary"]),
    ({"p_str": 5}, ["a.p_str", "value 5 does not fit its type String"]),
    ({"p_enum": "top"}, ["a.p_enum", "'top' is not an item of its Enumeration type 'Phase'"]),
    ({"connections": ["a.pn_i16 -> b.in_i32"]},
     ["b.in_i32", "type mismatch in 'a.pn_i16 -> b.in_i32': Int16 output to Integer input"]),
    ({"connections": ["a.pn_i64 -> b.in_f64"]}, ["b.in_f64", "Int64 output to Real input"]),
    ({"connections": ["a.pn_u64 -> b.in_i64"]}, ["b.in_i64", "UInt64 output to Int64 input"]),
    ({"connections": ["a.pn_f64 -> b.in_f32"]}, ["b.in_f32", "Real output to Float32 input"]),
    ({"connections": ["a.pn_str -> b.in_bin"]}, ["b.in_bin", "String output to Binary input"]),
    ({"connections": ["a.pn_u8 -> b.in_f64"],
      "faults": [{"connection": "a.pn_u8 -> b.in_f64", "kind": "bias", "value": 1.0, "onset": 0.5}]}, None),
])
def test_fmi3_type_errors_are_one_line_before_the_run(fmu3, tmp_path, capsys, change, fragments):
    change = dict(change)
    conns = change.pop("connections", None)
    faults = change.pop("faults", None)
    s = chain(fmu3, connections=conns, **change)
    if faults:  # a fault on a widened input acts on its Real value: allowed
        s = s.with_faults(faults)
        _run(s)
        return
    with pytest.raises(SystemFileError) as e:
        Master(s)
    for f in fragments:
        assert f in str(e.value)
    path = s.write_toml(tmp_path / "bad.toml")
    out = tmp_path / "o"
    assert main(["run", "--system", str(path), "--out", str(out)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip() and "warning" not in ln]
    assert len(err) == 1 and "Traceback" not in err[0] and fragments[-1] in err[0], err
    assert not (out / "results.csv").exists()


def test_clock_is_refused_naming_the_variable(fmu3, tmp_path, capsys):
    s = chain(fmu3).with_component("b", fmu=_with_clock(fmu3, tmp_path))
    with pytest.raises(SystemFileError, match=r"b\.tick: .*FMI 3\.0 clocks are not supported"):
        Master(s)
    path = s.write_toml(tmp_path / "clock.toml")
    assert main(["run", "--system", str(path), "--out", str(tmp_path / "o")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip() and "warning" not in ln]
    assert len(err) == 1 and "tick" in err[0] and "clocks are not supported" in err[0], err


@pytest.mark.parametrize("fmt", ["toml", "ssp"])
def test_toml_and_ssp_round_trips_keep_fmi3_values(fmu3, tmp_path, fmt):
    """The system written and read back runs to the same bits (Float32, 64-bit ints, hex Binary)."""
    s = chain(fmu3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = s.write_toml(tmp_path / "s.toml") if fmt == "toml" else export_ssp(s, tmp_path / "s.ssp")
        back = System.load(path)
    if fmt == "ssp":  # SSP 1.0 types: Float32 -> ssv:Real, integers -> ssv:Integer, Binary -> ssv:Binary
        with zipfile.ZipFile(path) as z:
            ssd = z.read("SystemStructure.ssd").decode()
        assert '<ssv:Binary value="00ff7f"' in ssd and f'<ssv:Integer value="{2**64 - 5}"' in ssd
        assert '<ssc:Binary' in ssd and "Float32" not in ssd and "UInt64" not in ssd
    a, b = _run(s), _run(back)
    for name in a.dtype.names:
        assert a[name].tolist() == b[name].tolist(), name
