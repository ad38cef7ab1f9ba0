"""Long validation runs (``python -m pytest -m slow``): the reference cases at 10-100x the default photons."""

import math

import pytest

from simulator import simulate

# van de Hulst 1980, as tabulated in the MCML manual (Wang, Jacques & Zheng 1995) and by Prahl: the slab
# mu_a = 10, mu_s = 90 cm^-1, g = 0.75, d = 0.02 cm, n = 1: total diffuse reflectance 0.09739, total
# transmittance 0.66096. Five digits: a rounding bound of 5e-6.
VAN_DE_HULST_R = 0.09739
VAN_DE_HULST_T = 0.66096
ROUNDING = 5e-6


@pytest.mark.slow
def test_mcml_slab_at_5e7_photons_against_van_de_hulst():
    r = simulate({
        "geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
        "photons": 50_000_000, "seed": 2026,
    })
    led, se = r.ledger, r.ledger_stderr
    refl = led["R_specular"] + led["R_diffuse"]
    trans = led["T_unscattered"] + led["T_diffuse"]
    # R and T are sums of multinomial fractions; their standard errors follow from the summed counts
    n = r.provenance.photons
    se_r = math.sqrt(refl * (1 - refl) / (n - 1))
    se_t = math.sqrt(trans * (1 - trans) / (n - 1))
    assert abs(refl - VAN_DE_HULST_R) < 4 * se_r + ROUNDING
    assert abs(trans - VAN_DE_HULST_T) < 4 * se_t + ROUNDING
    # Beer-Lambert for the unscattered part: exp(-mu_t d) = exp(-2)
    assert abs(led["T_unscattered"] - math.exp(-2.0)) < 4 * se["T_unscattered"]


@pytest.mark.slow
def test_fluorescence_yield_at_1e7_photons():
    """QY (1 - 10^-A) in a clear, index-matched cuvette, at 1e7 photons (sigma ~ 1e-4)."""
    eps, conc, length, qy = 50_000.0, 2e-5, 1.0, 0.8  # A = eps c l = 1
    r = simulate({
        "geometry": {"kind": "cuvette", "inner_size_cm": [length, 1.0, 1.0], "n_medium": 1.0},
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": conc, "quantum_yield": qy,
            "extinction": {"wavelength_nm": [400.0, 500.0], "per_M_per_cm": [eps, eps]},
            "emission": {"wavelength_nm": [550.0, 600.0, 650.0], "relative": [0.0, 1.0, 0.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "spectral_grid": {"start_nm": 400, "stop_nm": 700, "step_nm": 5},
        "photons": 10_000_000, "seed": 11,
    })
    expected = qy * (1.0 - 10.0 ** (-eps * conc * length))
    got, se = r.ledger["fluorescence_escaped"], r.ledger_stderr["fluorescence_escaped"]
    assert abs(got - expected) < 4 * se, (got, se, expected)
