"""Plant of eq. (1) / Table 1 and the delay models against the paper and each other."""

import numpy as np
import pytest

from hsttune.model.plant import PAPER_ZEROS_RAD_S, delay_model, hst_plant, pade_exp

F_HZ = np.geomspace(1e-3, 19.9, 400)


def test_zeros_match_the_paper():
    """Every zero the paper prints under Table 1 is found within 1e-3 relative."""
    ours = hst_plant().zeros()
    paper = np.array(PAPER_ZEROS_RAD_S)
    paper = np.concatenate([paper, np.conj(paper[paper.imag > 0])])
    assert len(ours) == len(paper) == 18
    for z in paper:
        rel = np.min(np.abs(ours - z)) / abs(z)
        assert rel <= 1e-3, (z, rel)


def test_nonminimum_phase_zero():
    ours = hst_plant().zeros()
    rhp = ours[ours.real > 0]
    assert len(rhp) == 1
    assert rhp[0].real == pytest.approx(59.069, rel=1e-3)


def test_modal_state_space_matches_numpy_response():
    plant = hst_plant()
    g = plant.ss_normalized()
    a, b, c, d = g.a, g.b, g.c, g.d
    s = 2j * np.pi * np.concatenate([F_HZ, np.array(plant.f_modes_hz) * 1.0001])
    ss = np.array([(c @ np.linalg.solve(si * np.eye(a.shape[0]) - a, b) + d)[0, 0] for si in s])
    g = plant.response_normalized(s)
    assert np.max(np.abs(ss - g) / np.abs(g)) < 1e-9


def test_poles_are_rigid_body_and_table1_modes():
    plant = hst_plant()
    p = plant.poles()
    assert np.sum(np.abs(p) < 1e-12) == 2
    w = np.sort(np.abs(p[p.imag > 0]))
    assert np.allclose(w, np.sort(plant.w_modes_rad_s), rtol=1e-12)
    assert np.allclose(-p[p.imag > 0].real / np.abs(p[p.imag > 0]), 0.005)


def test_eq45_is_the_printed_pade_forms():
    """eq45 evaluates eqs. (4) and (5) exactly as printed."""
    s = 2j * np.pi * F_HZ
    x, y = 0.008 * s, 0.025 * s
    want = (x**2 / 12 - x / 2 + 1) / (x**2 / 12 + x / 2 + 1) / (y**2 / 12 + y / 2 + 1)
    assert np.allclose(delay_model("eq45").response(s), want, rtol=1e-13)


@pytest.mark.parametrize("name", ["paper", "exact"])
def test_rational_delay_tracks_exact_below_nyquist(name):
    """The Pade forms used for poles and simulation match the exponentials to 1e-3."""
    dm = delay_model(name)
    s = 2j * np.pi * F_HZ
    num, den = dm.rational()
    rat = np.polyval(num, s) / np.polyval(den, s)
    assert np.max(np.abs(rat / dm.response(s) - 1)) < 1e-3
    assert np.all(np.roots(den).real < 0)


def test_paper_model_is_two_holds_and_a_delay():
    s = 2j * np.pi * np.array([0.5, 3.0, 14.0])
    hold = (1 - np.exp(-0.025 * s)) / (0.025 * s)
    assert np.allclose(delay_model("paper").response(s), np.exp(-0.008 * s) * hold**2)
    assert np.allclose(delay_model("exact").response(s), np.exp(-0.008 * s) * hold)


def test_pade_exp_order2_is_eq4():
    num, den = pade_exp(0.008, 2)
    assert np.allclose(num, [0.008**2 / 12, -0.004, 1.0])
    assert np.allclose(den, [0.008**2 / 12, 0.004, 1.0])


def test_unknown_delay_model_is_named():
    with pytest.raises(ValueError, match="unknown delay model 'pade'"):
        delay_model("pade")


def test_responses_on_a_dense_grid_are_computed_once_and_exactly():
    """A plant's and a delay model's responses on a dense grid (model.gridmemo): the
    second call returns the first's array (read-only), equal bit for bit to the formula
    computed afresh; a root search's few points are not kept; at most SIZE grids are
    kept per model; the memo is not part of a pickled plant (whose copy answers the same)."""
    import pickle

    from hsttune.model import gridmemo
    from hsttune.model.plant import modal_response

    plant, delay = hst_plant(), delay_model("paper")
    s = 2j * np.pi * np.geomspace(1e-3, 100.0, 4000)
    g = plant.response_normalized(s)
    assert plant.response_normalized(s.copy()) is g and not g.flags.writeable
    afresh = modal_response(s, plant.w_modes_rad_s, np.asarray(plant.gains),
                            np.asarray(plant.zeta_modes), True, 1.0)
    assert np.array_equal(g, afresh)
    d = delay.response(s)
    assert delay.response(s) is d and np.array_equal(d, delay._response(s))
    few = s[:gridmemo.MIN_POINTS - 1]
    assert plant.response_normalized(few) is not plant.response_normalized(few)
    for k in range(gridmemo.SIZE + 2):
        plant.response_normalized(s * (1 + 1e-3 * k))
    assert len(plant.__dict__[gridmemo.KEY]) == gridmemo.SIZE
    copy = pickle.loads(pickle.dumps(plant))
    assert gridmemo.KEY not in copy.__dict__
    assert len(pickle.dumps(plant)) < 10_000
    assert np.array_equal(copy.response_normalized(s), afresh)
