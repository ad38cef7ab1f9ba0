"""Slab total reflectance and transmittance against adding-doubling (iadpython) and van de Hulst's tables.

The Monte Carlo total reflectance is ``R = R_specular + R_diffuse`` and total transmittance
``T = T_unscattered + T_diffuse``, for a normally incident pencil beam on a laterally infinite slab (so a pencil
beam and a broad beam give the same totals). Each is a sum of multinomial ledger categories, so its standard
error is binomial, ``sqrt(p (1 - p) / (N - 1))`` (as in :mod:`simulator.result`).

Reference: iadpython 0.5.3 (S. Prahl, https://github.com/scottprahl/iadpython), the Python port of Prahl's
adding-doubling program (Prahl, "The adding-doubling method", in Welch & van Gemert (eds.), Optical-Thermal
Response of Laser-Irradiated Tissue, Plenum 1995, ch. 5). Its API, as read from the installed package
(``iadpython/ad.py``, ``start.py``, ``fresnel.py``) and checked by :func:`test_iadpython_conventions` below:

* ``iadpython.Sample(a=albedo, b=optical thickness mu_t d, g=g, d=thickness in mm, n=slab index,
  n_above=top slide index, n_below=bottom slide index, quad_pts=...)``; ``d`` only converts ``b`` back to
  coefficients (``mu_a()``, ``mu_s()``), the transport depends on ``a, b, g, n`` and the slides.
* ``Sample.rt()`` returns ``(UR1, UT1, URU, UTU)``; UR1 and UT1 are the total reflectance and transmittance for
  collimated light at normal incidence (``nu_0 = 1``), specular reflection and unscattered transmission included
  (the boundary layers carry the Fresnel terms, the unscattered beam is the diagonal of the T matrix).
* The slides are non-absorbing (``b_above = b_below = 0``) glass plates between the sample and AIR; a slide's
  thickness does not enter (its multiple reflections are summed incoherently, ``fresnel.absorbing_glass_RT``).
  A slide of index 1 (air) or of the sample's own index is no slide, so ``n_above = n_below = 1`` with ``n != 1``
  is a bare mismatched sample in air, and ``n = n_above = n_below = 1`` takes the no-boundary shortcut in
  ``Sample.rt_matrices``.
* ``quad_pts`` must be even (it is halved around the critical angle); iadpython needs scipy (``combine.py``
  imports ``scipy.linalg``).

Quadrature bound. The AD result depends on the number of quadrature points: it is computed at 16 and 24 points
and the reference is the 24-point value, with ``bound_AD = |AD(16) - AD(24)| + 5e-4``. The 5e-4 is the project's
stated agreement bound for iadpython at 16-24 points; checked here with iadpython 0.5.3: over cases (a)-(c)
``|AD(16) - AD(24)| <= 1.3e-4``, and for the MCML case AD at 16 to 28 points matches van de Hulst's table within
1e-5. More points do NOT help: at 32 points the MCML case drifts (T: 0.66050, i.e. -4.6e-4), which is why 24 is
the top.

Tolerance: ``|MC - AD| < 4 sigma_MC + bound_AD``. Seeds are fixed, so every run of this file is identical.
"""

import functools
import math

import pytest

from simulator import simulate

EXP_M2 = math.exp(-2.0)


def _slab_scene(mu_a, mu_s, g, d_cm, n_medium, photons, seed, slides=None):
    geometry = {"kind": "slab", "thickness_cm": d_cm, "n_medium": n_medium, "n_above": 1.0, "n_below": 1.0}
    if slides is not None:
        geometry["slides"] = slides
    return {
        "geometry": geometry,
        "medium": {"absorption_per_cm": mu_a, "scattering_per_cm": mu_s, "anisotropy": g},
        "source": {"kind": "pencil", "wavelength_nm": 500},
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
        "photons": photons,
        "seed": seed,
    }


# name: (mu_a cm^-1, mu_s cm^-1, g, d cm, n_medium, slide index or None, photons, seed)
CASES = {
    # (a) MCML manual test case, index matched (Wang, Jacques & Zheng 1995, after van de Hulst 1980)
    "mcml_matched": (10.0, 90.0, 0.75, 0.02, 1.0, None, 1_000_000, 11),
    # (b) index-mismatched slab in air (mu_t d = 10.1, strongly forward scattering)
    "mismatched": (1.0, 100.0, 0.9, 0.1, 1.4, None, 1_000_000, 12),
    # (c) water-like slab between glass slides (1 mm thick, their thickness does not matter), air outside
    "slides": (1.0, 100.0, 0.9, 0.1, 1.33, 1.5, 1_000_000, 13),
}


@functools.cache
def _mc(name):
    mu_a, mu_s, g, d, n, n_slide, photons, seed = CASES[name]
    slides = None if n_slide is None else {"thickness_cm": 0.1, "n": n_slide}
    return simulate(_slab_scene(mu_a, mu_s, g, d, n, photons, seed, slides))


def _totals(result):
    """(R, sigma_R, T, sigma_T) from the photon ledger."""
    led = result.ledger
    n = result.provenance.photons
    r = led["R_specular"] + led["R_diffuse"]
    t = led["T_unscattered"] + led["T_diffuse"]

    def se(p):
        return math.sqrt(max(p * (1.0 - p), 0.0) / (n - 1))

    return r, se(r), t, se(t)


def _ad(mu_a, mu_s, g, d_cm, n, n_slide, quad_pts):
    """(UR1, UT1) of iadpython for the slab; the slides (index ``n_slide``, or none) on both faces."""
    iad = pytest.importorskip("iadpython")
    mu_t = mu_a + mu_s
    ns = 1.0 if n_slide is None else n_slide
    sample = iad.Sample(a=mu_s / mu_t, b=mu_t * d_cm, g=g, d=10.0 * d_cm, n=n, n_above=ns, n_below=ns,
                        quad_pts=quad_pts)
    ur1, ut1, _, _ = sample.rt()
    return float(ur1), float(ut1)


AD_STATED_BOUND = 5e-4  # stated 16-24 point agreement of iadpython (module docstring)


@functools.cache
def _ad_reference(name):
    """(R_AD, bound_R, T_AD, bound_T): the 24-point values and their quadrature bounds."""
    mu_a, mu_s, g, d, n, n_slide, _, _ = CASES[name]
    r16, t16 = _ad(mu_a, mu_s, g, d, n, n_slide, 16)
    r24, t24 = _ad(mu_a, mu_s, g, d, n, n_slide, 24)
    return r24, abs(r16 - r24) + AD_STATED_BOUND, t24, abs(t16 - t24) + AD_STATED_BOUND


# ---------------------------------------------------------------------------------------------- the reference


def test_iadpython_conventions():
    """Check the conventions the comparisons rely on, with non-scattering samples that have exact answers."""
    pytest.importorskip("iadpython")
    # no boundaries: UR1 = 0, UT1 = exp(-b) (the unscattered beam is in UT1)
    r, t = _ad(10.0, 0.0, 0.0, 0.02, 1.0, None, 16)
    assert r == 0.0
    assert abs(t - math.exp(-0.2)) < 1e-6
    # a bare n = 1.5 absorbing plate in air: UR1 includes the specular reflection and the incoherent sum of
    # internal reflections, T = (1-r)^2 t / (1 - r^2 t^2), R = r + r (1-r)^2 t^2 / (1 - r^2 t^2)
    rf = (0.5 / 2.5) ** 2
    tt = math.exp(-0.2)
    r, t = _ad(10.0, 0.0, 0.0, 0.02, 1.5, None, 16)
    assert abs(t - (1 - rf) ** 2 * tt / (1 - rf**2 * tt**2)) < 1e-5
    assert abs(r - (rf + rf * (1 - rf) ** 2 * tt**2 / (1 - rf**2 * tt**2))) < 1e-5
    # a slide of the sample's own index is no slide
    assert _ad(1.0, 100.0, 0.9, 0.1, 1.4, 1.4, 16) == _ad(1.0, 100.0, 0.9, 0.1, 1.4, None, 16)
    # slides change the answer (they are really there when n_slide != n, 1)
    assert _ad(1.0, 100.0, 0.9, 0.1, 1.33, 1.5, 16) != _ad(1.0, 100.0, 0.9, 0.1, 1.33, None, 16)


# ---------------------------------------------------------------------------------------------- Monte Carlo


@pytest.mark.parametrize("name", sorted(CASES))
def test_ledger_sums_to_one(name):
    res = _mc(name)
    led = res.ledger
    assert abs(sum(led[k] for k in ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "escaped_other",
                                     "absorbed", "truncated", "roulette")) - 1.0) < 1e-12
    # a laterally infinite slab has no other faces, and nothing here should be trapped
    assert led["escaped_other"] == 0.0
    assert led["truncated"] == 0.0
    assert not res.warnings


@pytest.mark.parametrize("name", sorted(CASES))
def test_total_reflectance_and_transmittance_match_adding_doubling(name):
    r_ad, bound_r, t_ad, bound_t = _ad_reference(name)
    r, sr, t, st = _totals(_mc(name))
    assert abs(r - r_ad) < 4 * sr + bound_r, f"R: MC {r:.5f} +- {sr:.5f}, AD {r_ad:.5f} (bound {bound_r:.1e})"
    assert abs(t - t_ad) < 4 * st + bound_t, f"T: MC {t:.5f} +- {st:.5f}, AD {t_ad:.5f} (bound {bound_t:.1e})"


def test_mcml_case_matches_van_de_hulst():
    """mu_a = 10, mu_s = 90 cm^-1, g = 0.75, d = 0.02 cm, n = 1 (matched): total diffuse reflectance 0.09739 and
    total transmittance 0.66096 (unscattered exp(-2) = 0.13534 included), van de Hulst, Multiple Light
    Scattering (Academic Press, 1980), as tabulated by Prahl et al., Proc. SPIE IS 5:102 (1989) and the MCML
    manual (Wang, Jacques & Zheng, Comput. Methods Programs Biomed. 47:131, 1995). Tabulated to 5 decimals, so
    the reference carries a rounding half-unit of 5e-6."""
    vdh_r, vdh_t, rounding = 0.09739, 0.66096, 5e-6
    res = _mc("mcml_matched")
    r, sr, t, st = _totals(res)
    assert res.ledger["R_specular"] == 0.0  # n = 1 everywhere: no Fresnel reflection
    assert abs(r - vdh_r) < 4 * sr + rounding, f"R: MC {r:.5f} +- {sr:.5f}, van de Hulst {vdh_r}"
    assert abs(t - vdh_t) < 4 * st + rounding, f"T: MC {t:.5f} +- {st:.5f}, van de Hulst {vdh_t}"
    # the adding-doubling reference agrees with van de Hulst's table (a check of the reference, not the MC)
    r_ad, _, t_ad, _ = _ad_reference("mcml_matched")
    assert abs(r_ad - vdh_r) < 2e-5 and abs(t_ad - vdh_t) < 2e-5


def test_mcml_case_unscattered_is_beer_lambert():
    """Index matched: the unscattered transmission is exactly exp(-mu_t d) = exp(-2) (Beer-Lambert)."""
    res = _mc("mcml_matched")
    t0 = res.ledger["T_unscattered"]
    # binomial sigma of the exact fraction (the null hypothesis), N - 1 as in simulator.result
    sigma = math.sqrt(EXP_M2 * (1 - EXP_M2) / (res.provenance.photons - 1))
    assert abs(t0 - EXP_M2) < 4 * sigma, f"T_unscattered {t0:.5f} vs exp(-2) = {EXP_M2:.5f} (sigma {sigma:.1e})"


@pytest.mark.parametrize("name", ["mismatched", "slides"])
def test_specular_reflection_is_fresnel(name):
    """R_specular is the light that never entered the medium: the air/medium Fresnel reflectance at normal
    incidence, r = ((n - 1) / (n + 1))^2, or with a slide the incoherent air/glass/medium sum
    r_g = r1 + (1 - r1)^2 r2 / (1 - r1 r2) (Prahl's dissertation eq. A2.21, iadpython ``fresnel.glass``)."""
    _, _, _, _, n, n_slide, _, _ = CASES[name]
    res = _mc(name)
    if n_slide is None:
        ref = ((n - 1) / (n + 1)) ** 2
    else:
        r1 = ((n_slide - 1) / (n_slide + 1)) ** 2
        r2 = ((n - n_slide) / (n + n_slide)) ** 2
        ref = r1 + (1 - r1) ** 2 * r2 / (1 - r1 * r2)
    sigma = math.sqrt(ref * (1 - ref) / (res.provenance.photons - 1))
    got = res.ledger["R_specular"]
    assert abs(got - ref) < 4 * sigma, f"R_specular {got:.5f} vs {ref:.5f} (sigma {sigma:.1e})"
