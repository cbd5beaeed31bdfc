"""Block formulas against python-control and against their own zpk."""

import control
import numpy as np
import pytest

from hsttune.model.blocks import Block
from hsttune.model.designs import PUBLISHED, published

S = 2j * np.pi * np.geomspace(0.01, 19.0, 300)


def _zpk_response(z, p, k, s):
    return k * np.prod(s[:, None] - z[None, :], axis=1) / np.prod(s[:, None] - p[None, :], axis=1)


def test_dipole_against_python_control():
    z, zeta, p = 2 * np.pi * 0.124, 0.364, 2 * np.pi * 0.12
    tf = control.tf([1 / z**2, 2 * zeta / z, 1], [1 / p**2, 0, 1])
    b = Block("dipole", {"f_zero_hz": 0.124, "zeta_zero": zeta, "f_pole_hz": 0.12})
    assert np.allclose(b.response(S), tf(S), rtol=1e-12)


def test_pid_against_python_control():
    tf = control.tf([7.72 * 0.948, 7.72, 7.72 * 0.492], [1, 0])
    b = Block("pid", {"kp": 7.72, "ki": 0.492, "kd": 0.948})
    assert np.allclose(b.response(S), tf(S), rtol=1e-12)


def test_structural_filter_eq8_against_python_control():
    tf = control.tf([1 / 87**2, 2 * 0.001 / 87, 1], [1 / 45**2, 2 * 0.7 / 45, 1])
    b = Block("so2", {"f_zero_hz": 87 / (2 * np.pi), "zeta_zero": 0.001,
                      "f_pole_hz": 45 / (2 * np.pi), "zeta_pole": 0.7})
    assert np.allclose(b.response(S), tf(S), rtol=1e-12)


def test_fir_has_unit_dc_gain_and_one_sample_delay():
    """[a, 1-2a, a] is linear phase: F(e^{jwT}) = e^{-jwT} (1 - 2a + 2a cos wT)."""
    from hsttune.model.blocks import fir3

    wt = 2 * np.pi * np.array([0.0, 1.0, 14.0]) * 0.025
    f = fir3(np.exp(-1j * wt), 0.3)
    assert np.allclose(f, np.exp(-1j * wt) * (1 - 0.6 + 0.6 * np.cos(wt)))


@pytest.mark.parametrize("name", list(PUBLISHED))
def test_zpk_reproduces_the_formula(name):
    """Exact designs to 1e-10; the FIR's Pade form to 1e-3 below 19 Hz."""
    k = published(name)
    z, p, g = k.zpk()
    rel = np.abs(_zpk_response(z, p, g, S) / k.response(S) - 1)
    assert rel.max() < (1e-10 if k.rational else 1e-3)


def test_hinf_dipole_zeros_are_the_printed_ones():
    """Sec. IV prints the R(s) zeros as -0.267 +- 0.907j and -0.079 +- 3.745j."""
    z, _, _ = published("hinf").blocks[1].zpk()
    assert np.min(np.abs(z - complex(-0.267, 0.907))) < 2e-3
    z, _, _ = published("hinf").blocks[2].zpk()
    assert np.min(np.abs(z - complex(-0.079, 3.745))) < 2e-3


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_design_json_zpk_round_trip(name):
    """A design exported as zpk and read back has the same frequency response."""
    from hsttune.model.designio import controller_from_zpk_json, zpk_json

    k = published(name)
    back = controller_from_zpk_json(zpk_json(*k.zpk()))
    assert np.allclose(back.response(S), k.response(S), rtol=1e-10)


def test_remembered_roots_and_sections_are_the_computed_ones():
    """``Block.zpk`` and ``loop._section`` remember their results (a finite-difference
    search moves one parameter at a time): the same arrays, bit for bit, as computing
    them again, for 200 random blocks, and a caller's edit of a returned array does
    not reach the next caller (copies; the sections' matrices are read-only)."""
    from hsttune.model.blocks import block_kind
    from hsttune.model.loop import _realize, _section

    rng = np.random.default_rng(3)
    for _ in range(200):
        kind = str(rng.choice(["pid", "dipole", "so2", "lowpass2"]))
        names = {"pid": ("kp", "ki", "kd"), "dipole": ("f_zero_hz", "zeta_zero", "f_pole_hz"),
                 "so2": ("f_zero_hz", "zeta_zero", "f_pole_hz", "zeta_pole"),
                 "lowpass2": ("f_hz", "zeta")}[kind]
        b = Block(kind, {n: float(rng.uniform(0.01, 2.0)) for n in names})
        z0, p0, k0 = block_kind(kind).zpk(**b.values)
        for _ in range(2):
            z, p, k = b.zpk()
            assert np.array_equal(z, np.asarray(z0, dtype=complex))
            assert np.array_equal(p, np.asarray(p0, dtype=complex)) and k == float(k0)
            z[:] = 0.0  # the next call must not see this
        if len(z0) > len(p0):  # the PID: improper, not a section
            continue
        ss, direct = _section(np.asarray(z0, dtype=complex), np.asarray(p0, dtype=complex)), \
            _realize(np.asarray(z0, dtype=complex), np.asarray(p0, dtype=complex))
        for m, n in zip((ss.a, ss.b, ss.c, ss.d), (direct.a, direct.b, direct.c, direct.d)):
            assert np.array_equal(m, n) and not m.flags.writeable


def test_compensator_realizations_are_shared_by_equal_controllers_only():
    """Loop.compensator_ss is kept by Controller.key and delay model: two controllers of
    the same block values get the very same realization, equal to realizing it afresh;
    controllers that differ (in a value, or two zpk blocks of other roots: a ZpkBlock's
    key is its roots and gain) get their own."""
    from hsttune.model.blocks import Block, Controller, ZpkBlock
    from hsttune.model.loop import Loop, zpk_to_ss

    def pid(kd):
        return Controller((Block("pid", {"kp": 7.72, "ki": 0.492, "kd": kd}, "pid"),))

    a, b, c = (Loop.of(pid(0.948)), Loop.of(pid(0.948)), Loop.of(pid(0.9480001)))
    assert a.controller is not b.controller and a.compensator_ss() is b.compensator_ss()
    fresh = zpk_to_ss(*a.compensator_zpk())
    np.testing.assert_array_equal(a.compensator_ss().a, fresh.a)
    np.testing.assert_array_equal(a.compensator_ss().c, fresh.c)
    assert c.compensator_ss() is not a.compensator_ss()
    # a ZpkBlock given arrays: its key is hashable, its realization the tuples' own
    arrays = Loop.of(Controller((ZpkBlock(np.array([-1 + 0j]), np.array([-10 + 0j, -20 + 0j]),
                                          2.0),)))
    tuples = Loop.of(Controller((ZpkBlock((-1 + 0j,), (-10 + 0j, -20 + 0j), 2.0),)))
    assert arrays.compensator_ss() is tuples.compensator_ss()
    z1 = Loop.of(Controller((ZpkBlock((-1.0 + 0j,), (-10.0 + 0j,), 2.0),)))
    z2 = Loop.of(Controller((ZpkBlock((-2.0 + 0j,), (-10.0 + 0j,), 2.0),)))
    s1, s2 = z1.compensator_ss(), z2.compensator_ss()
    assert any(not np.array_equal(getattr(s1, m), getattr(s2, m)) for m in "abcd")


def test_clearing_the_model_memos_recomputes_the_same_values():
    """hsttune.model.memos.clear (what nlpcache.clear calls, for a tune that computes as a
    new process would): the next realization is computed anew, equal bit for bit."""
    from hsttune.model import memos
    from hsttune.model.blocks import Block, Controller
    from hsttune.model.loop import Loop

    loop = Loop.of(Controller((Block("pid", {"kp": 7.72, "ki": 0.492, "kd": 0.948}, "pid"),)))
    before, zeros = loop.compensator_ss(), loop.plant.zeros()
    assert loop.compensator_ss() is before
    assert all(n > 0 for n in memos.sizes().values()), memos.sizes()
    memos.clear()
    assert set(memos.sizes().values()) == {0}
    after = loop.compensator_ss()
    assert after is not before
    for m in "abcd":
        np.testing.assert_array_equal(getattr(after, m), getattr(before, m))
    np.testing.assert_array_equal(loop.plant.zeros(), zeros)
