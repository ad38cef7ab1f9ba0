"""Sphere readings against IAD's own forward calculation (``iad -z``, tests/data/sphere/iad_forward.json).

1. The sphere equations (:mod:`simulator.sphere.instrument`) fed with adding-doubling (iadpython 0.5.3, 16
   quadrature points) against ``iad -M 0`` (adding-doubling, no lost light, 16 points): the same equations on
   the same transport, so they agree within iad's printed rounding (5e-5) plus the quadrature spread
   ``|iad(16) - iad(32)|`` plus 5e-5 for iadpython against iad's C adding-doubling at equal points (the project's
   stated iadpython bound is 5e-4; measured here below 1e-4).
2. The Monte Carlo readings of the real geometry (:func:`simulator.sphere.simulate_readings`: beam 2 mm, the
   sample port 20.3 mm, glass slides 1 mm) against ``iad -M 1`` (IAD's Monte Carlo estimate of the light lost
   beyond the port, 1e6 photons): ``|MC - iad| < 4 sigma_MC + bound`` with
   ``bound = |iad(16) - iad(32)| + 5e-5 (rounding) + 4 sqrt(L / 1e6)``, the last term IAD's own Monte Carlo noise
   for a lost fraction ``L ~ |iad(M0) - iad(M1)|`` (binomial, 1e6 photons). Seeds are fixed.
"""

import json
import math
from pathlib import Path

import pytest

from simulator.sphere.forward import adding_doubling, simulate_readings
from simulator.sphere.instrument import readings, unscattered
from simulator.sphere.rxt import read_rxt

DATA = Path(__file__).resolve().parents[1] / "data" / "sphere"
REF = json.loads((DATA / "iad_forward.json").read_text())
ROUND = 5e-5


def _coeffs(case, d_mm):
    mu_t = case["b"] / (d_mm / 10.0)
    return (1 - case["a"]) * mu_t, case["a"] * mu_t, case["g"]


@pytest.mark.parametrize("k", range(len(REF["cases"])))
def test_equations_match_iad_without_lost_light(k):
    case = REF["cases"][k]
    inst = read_rxt(DATA / "il_A.rxt").instrument
    mu_a, mu_s, g = _coeffs(case, inst.thickness_mm)
    ur1, ut1, uru, utu = adding_doubling(inst, mu_a, mu_s, g)
    ru, tu = unscattered(inst.n_sample, inst.n_slide, case["b"])
    m_r, m_t = readings(inst, ur1, ut1, uru, utu, ru, tu)
    ref, ref32 = case["M0_q16"], case["M0_q32"]
    assert abs(ru - ref["R_unscattered"]) <= ROUND and abs(tu - ref["T_unscattered"]) <= ROUND
    for got, name in ((m_r, "M_R"), (m_t, "M_T")):
        bound = ROUND + abs(ref[name] - ref32[name]) + 5e-5
        assert abs(got - ref[name]) < bound, (name, got, ref[name], bound)


def test_two_sphere_equations_match_iad():
    ref, ref32 = REF["two_sphere_M0_q16"], REF["two_sphere_M0_q32"]
    inst = read_rxt(DATA / "sample_E.rxt").instrument
    mu_a, mu_s, g = _coeffs(ref, inst.thickness_mm)
    ur1, ut1, uru, utu = adding_doubling(inst, mu_a, mu_s, g)
    ru, tu = unscattered(inst.n_sample, inst.n_slide, ref["b"])
    m_r, m_t = readings(inst, ur1, ut1, uru, utu, ru, tu)
    assert abs(ru - ref["R_unscattered"]) <= ROUND and abs(tu - ref["T_unscattered"]) <= ROUND
    for got, name in ((m_r, "M_R"), (m_t, "M_T")):
        assert abs(got - ref[name]) < ROUND + abs(ref[name] - ref32[name]) + 5e-5, (name, got, ref[name])


@pytest.mark.parametrize("k", range(len(REF["cases"])))
def test_simulated_readings_match_iad_with_lost_light(k):
    case = REF["cases"][k]
    inst = read_rxt(DATA / "il_A.rxt").instrument
    mu_a, mu_s, g = _coeffs(case, inst.thickness_mm)
    s = simulate_readings(inst, mu_a, mu_s, g, photons=1_000_000, seed=31 + k)
    ref, ref32, ref0 = case["M1_q16"], case["M1_q32"], case["M0_q16"]
    assert s.m_u == pytest.approx(float(unscattered(inst.n_sample, inst.n_slide, case["b"])[1]))
    for got, se, name in ((s.m_r, s.m_r_se, "M_R"), (s.m_t, s.m_t_se, "M_T")):
        lost = abs(ref0[name] - ref[name])
        bound = abs(ref[name] - ref32[name]) + ROUND + 4 * math.sqrt(lost / 1e6)
        assert abs(got - ref[name]) < 4 * se + bound, (name, got, se, ref[name], bound)
