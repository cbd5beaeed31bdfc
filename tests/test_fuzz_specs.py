"""Property tests: randomly mutated shipped specs load or fail with one line, nothing else.

The loader either accepts a spec (and then the spec keeps the promises of a
validated spec) or raises :class:`SpecError` with one line starting with the
file name -- never any other exception.  Mutations: deleted keys, renamed keys,
added keys, values swapped for other types or extreme numbers (structured,
via the parsed TOML), and garbage bytes, deleted or duplicated lines,
truncation and extreme literals in the raw text.  In-process only (an accepted
spec through the CLI would start a tune), plus a handful of known-bad specs
through the CLI.
"""

import json
import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tomltext import toml_dumps
from hsttune.spec.specfile import FREQ_KEYS_NYQUIST, NYQUIST_HZ, SpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("classical", "hinf")
TEXT = {n: (ROOT / "specs" / f"{n}.toml").read_text() for n in NAMES}
DATA = {n: tomllib.loads(t) for n, t in TEXT.items()}
PATH = "specs/fuzzed.toml"
FUZZ = settings(max_examples=250, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --------------------------------------------------------------------------
# the property
# --------------------------------------------------------------------------

def check_load(load, path: str):
    """Run ``load()``: a SpecError must be one line from ``path``; a Spec must hold up."""
    try:
        spec = load()
    except SpecError as e:
        msg = str(e)
        assert "\n" not in msg and "\r" not in msg, repr(msg)
        assert msg.startswith(f"{path}: "), msg
        assert ": " in msg[len(path) + 2:], msg  # FILE: KEY: what is wrong
        return None
    check_accepted(spec)
    return spec


def check_accepted(spec):
    """What an accepted spec promises: finite ordered bounds, frequencies in (0, Nyquist)."""
    for p in spec.params:
        assert all(math.isfinite(v) for v in (p.init, p.lower, p.upper)), p
        assert p.lower <= p.init <= p.upper, p
        leaf = p.name.split(".", 1)[1]
        if leaf.endswith("_hz"):
            assert p.lower > 0, p
            if leaf in FREQ_KEYS_NYQUIST:
                assert p.upper < NYQUIST_HZ, p
    for r in spec.requirements:
        freqs = {"bandwidth": lambda q: [q.target_hz, q.f_top_hz, q.target_hz - q.tol_hz],
                 "low_frequency_gain": lambda q: [q.f_hz],
                 "attenuation": lambda q: list(q.f_hz),
                 "rolloff": lambda q: list(q.band_hz)}.get(r.kind, lambda q: [])(r)
        for f in freqs:
            assert 0 < f < NYQUIST_HZ, (r, f)
        if r.kind == "margins":
            assert 0 < r.pm_deg < 90 and r.gm_db > 0, r
        if r.kind == "rolloff":
            assert r.band_hz[0] < r.band_hz[1], r
    spec.controller().response(2j * np.pi * np.array([0.05, 1.0, 10.0]))  # it builds


# --------------------------------------------------------------------------
# structured mutations (on the parsed TOML)
# --------------------------------------------------------------------------

EXTREME = [0, -0.0, -1, 5e-324, 1e-300, 1e300, 1.7976931348623157e308, math.inf, -math.inf,
           math.nan, 20.0, 19.999999999, 20.000000001, 89.999, 90.0, 2 ** 63 - 1, -2 ** 63,
           10 ** 400, -(10 ** 400)]
WORDS = ["", " ", "a.b", "pid", "notch", "S", "T", "original", "paper", "exact", "log", "linear",
         "margins", "x\ny", "min_ms", "none", "../x", "so2", "lowpass2"]
SCALAR = st.one_of(st.sampled_from(EXTREME), st.integers(), st.floats(), st.booleans(),
                   st.sampled_from(WORDS), st.text(max_size=6))
VALUE = st.one_of(SCALAR, st.lists(SCALAR, max_size=3),
                  st.dictionaries(st.sampled_from(["init", "lower", "upper", "value", "type", "x"]),
                                  SCALAR, max_size=3))


def paths(node, prefix=()):
    """Every (container path, key or index) in a parsed spec."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield prefix, k
        if isinstance(v, (dict, list)):
            yield from paths(v, prefix + (k,))


def at(node, path):
    for k in path:
        node = node[k]
    return node


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(NAMES))
    data = json.loads(json.dumps(DATA[name]))  # a deep copy
    for _ in range(draw(st.integers(1, 3))):
        where, k = draw(st.sampled_from(list(paths(data))))
        node = at(data, where)
        op = draw(st.sampled_from(["delete", "replace", "replace", "rename", "add"]))
        if op == "delete":
            del node[k]
        elif op == "replace":
            node[k] = draw(VALUE)
        elif op == "rename" and isinstance(node, dict):
            new = draw(st.sampled_from([k[:-1], k + "s", k.upper(), k.replace("_", ""), "x" + k]))
            if new and new not in node:
                node[new] = node.pop(k)
        elif op == "add" and isinstance(node, dict):
            node[draw(st.sampled_from(["extra", "pm_dg", "f_hz", "value", "init"])
                      | st.text(min_size=1, max_size=5))] = draw(VALUE)
        if not data:
            break
    return toml_dumps(data)


@FUZZ
@given(text=mutated())
def test_mutated_spec_loads_or_is_one_line_spec_error(text):
    check_load(lambda: parse_spec(text, PATH), PATH)


# --------------------------------------------------------------------------
# mutations of the raw text (comments, layout and bytes included)
# --------------------------------------------------------------------------

NUMBER = re.compile(rb"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?(?![\w.])")
LITERALS = [b"0", b"-0.0", b"nan", b"-inf", b"1e999", b"1" + b"0" * 400, b"20.0", b"5e-324",
            b"true", b'"x"', b"[]", b"{}", b"1_0", b"0x10", b"1979-05-27"]


@st.composite
def mangled(draw):
    raw = TEXT[draw(st.sampled_from(NAMES))].encode()
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["bytes", "number", "number", "dropline", "dupline", "truncate"]))
        if op == "bytes":
            i = draw(st.integers(0, len(raw)))
            raw = raw[:i] + draw(st.binary(min_size=1, max_size=6)) + raw[i:]
        elif op == "number" and NUMBER.search(raw):
            nums = list(NUMBER.finditer(raw))
            m = nums[draw(st.integers(0, len(nums) - 1))]
            raw = raw[:m.start()] + draw(st.sampled_from(LITERALS)) + raw[m.end():]
        elif op != "number":
            lines = raw.split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            if op == "dropline":
                del lines[i]
            elif op == "dupline":
                lines.insert(i, lines[i])
            else:
                lines = lines[:i]
            raw = b"\n".join(lines)
    return raw


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "mangled.toml"


@FUZZ
@given(raw=mangled())
def test_mangled_file_loads_or_is_one_line_spec_error(scratch, raw):
    scratch.write_bytes(raw)
    check_load(lambda: load_spec(scratch), str(scratch))


@pytest.mark.parametrize("name", NAMES)
def test_shipped_specs_pass_the_property_unmutated(name):
    assert check_load(lambda: parse_spec(TEXT[name], PATH), PATH) is not None


# --------------------------------------------------------------------------
# a few known-bad mutations through the CLI: exit 2, one line, folder untouched
# --------------------------------------------------------------------------

def _garbage(raw):
    i = raw.index(b"[[blocks]]") + 40
    return raw[:i] + b"\x00\xfe\x07]]=" + raw[i:]


def _truncated(raw):
    return raw[: raw.index(b"params.kd") + 25]


def _no_blocks(raw):
    return b"\n".join(ln for ln in raw.split(b"\n") if b"[[blocks]]" not in ln)


def _huge_number(raw):
    return re.sub(rb"gm_db = [0-9.]+", b"gm_db = 1" + b"0" * 400, raw, count=1)


def _newline_key(raw):
    return raw.replace(b'type = "margins"', b'type = "margins"\n"pm\\ndeg" = 3', 1)


KNOWN_BAD = [_garbage, _truncated, _no_blocks, _huge_number, _newline_key]


@pytest.mark.parametrize("mutate", KNOWN_BAD, ids=[f.__name__[1:] for f in KNOWN_BAD])
def test_known_bad_mutation_through_cli_exits_2(tmp_path, mutate):
    raw = mutate(TEXT["hinf"].encode())
    assert raw != TEXT["hinf"].encode()
    spec = tmp_path / "mutant.toml"
    spec.write_bytes(raw)
    with pytest.raises(Exception):  # noqa: B017 - rejected in-process somehow: no tune starts
        load_spec(spec)
    out = tmp_path / "out"
    out.mkdir()
    (out / "design.json").write_text("{}\n")
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    p = subprocess.run([sys.executable, "-m", "hsttune", "tune", str(spec), "--out", str(out)],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
                       check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith(f"{spec}: "), p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["design.json"]
    assert (out / "design.json").read_text() == "{}\n"
