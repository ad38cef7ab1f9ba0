"""Fluorescence physics of the forward estimator, against closed-form references.

Setting: a clear (non-scattering) cube cuvette, index-matched everywhere, so that no interface reflects, excited by a
pencil beam at 450 nm along +x through the centre. The fluorophore absorbs only in 400-500 nm and emits only in
550-650 nm, so nothing it emits is reabsorbed (unless a test says otherwise).

References used below
---------------------
* Beer-Lambert law (decadic): the beam is attenuated as 10^(-A), A = eps c l, so the fraction of launched photons
  absorbed by the fluorophore is 1 - 10^(-A) (e.g. Lakowicz, "Principles of Fluorescence Spectroscopy", 3rd ed.,
  section 2.1; the scene model states A = eps c l, mu_a = ln(10) eps c).
* Quantum yield: each absorption is followed by an emission with probability QY (Lakowicz, section 1.4), so the
  fraction of launched photons that leave as fluorescence is QY (1 - 10^-A) when nothing is reabsorbed and every
  emitted photon escapes (index matching: Fresnel reflectance is 0 for n1 = n2, Born & Wolf, section 1.5).
* Photon energy is h c / lambda. A photon absorbed at lambda_x and re-emitted at lambda_m loses the fraction
  1 - lambda_x / lambda_m of its energy (the Stokes loss), so the Stokes part of the energy ledger is
  QY (1 - 10^-A) (1 - lambda_x <1/lambda_m>), the mean over the emission distribution.
* The emission distribution on the grid is the integral of the emission spectrum's linear interpolant over each
  bin, normalised (``simulator.lower`` docstring, ``scene.integrate_bins``); the kernel gives each emitted photon the
  wavelength of its bin centre (``inv_wavelength`` of the bin index), so <1/lambda_m> = sum_b p_b / centre_b.

Every count is a sum of independent Bernoulli trials (one per launched photon: the estimator is analog), so a
fraction p of N photons has sd sqrt(p (1 - p) / N); statistical assertions are |x - ref| < 4 sd with fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from simulator import simulate
from simulator.scene import Scene, integrate_bins

LAMBDA_X = 450.0
EPS = 1.0e4  # M^-1 cm^-1, constant over 400-500 nm
LENGTH_CM = 1.0  # inner x size of the cuvette, along the beam
GRID = {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 2.0}
EMISSION = {"wavelength_nm": [550.0, 570.0, 650.0], "relative": [0.0, 1.0, 0.0]}  # skewed triangle
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


def _cuvette(absorbance: float, qy: float, *, walls: bool = False, photons: int = 100_000, seed: int = 1,
             extinction: dict | None = None, emission: dict | None = None, max_fl=None, detectors=True,
             n: float = 1.0) -> dict:
    geometry = {"kind": "cuvette", "inner_size_cm": [LENGTH_CM, 1.0, 1.0], "n_medium": n, "n_outside": n}
    if walls:
        geometry.update(wall_thickness_cm=0.125, n_wall=n)
    scene = {
        "geometry": geometry,
        "medium": {"fluorophores": [{
            "name": "dye",
            "concentration_M": absorbance / (EPS * LENGTH_CM),
            "quantum_yield": qy,
            "extinction": extinction or {"wavelength_nm": [400.0, 500.0], "per_M_per_cm": [EPS, EPS]},
            "emission": emission or EMISSION,
        }]},
        "source": {"kind": "pencil", "wavelength_nm": LAMBDA_X},
        "spectral_grid": GRID,
        "photons": photons,
        "seed": seed,
        "max_fluorescence_events": max_fl,
    }
    if detectors:
        scene["detectors"] = [{"name": f, "face": f} for f in FACES]
    return scene


def _emission_distribution(scene: dict) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres and the normalised bin-integrated emission distribution of the scene's (first) fluorophore."""
    s = Scene.model_validate(scene)
    grid = s.spectral_grid
    em = s.medium.fluorophores[0].emission
    mass, _ = integrate_bins(em.wavelength_nm, em.relative, grid.edges_nm)
    return grid.centres_nm, mass / mass.sum()


def _sd(p: float, n: int) -> float:
    return math.sqrt(max(p * (1.0 - p), 0.0) / n)


def _counts(per_nm: list[float], photons: int, step: float) -> np.ndarray:
    """Integer counts per bin from a per-nm, per-launched-photon spectrum."""
    c = np.asarray(per_nm) * photons * step
    k = np.rint(c)
    assert np.allclose(c, k, rtol=0, atol=1e-6), "detector spectra should be integer counts / (N step)"
    return k.astype(np.int64)


# ------------------------------------------------------------------------------------------ yield and ledger
@pytest.mark.parametrize("absorbance, qy, walls", [(0.1, 0.5, False), (0.1, 1.0, True), (2.0, 0.5, True),
                                                    (2.0, 1.0, False)])
def test_fluorescence_yield_and_stokes_loss(absorbance, qy, walls):
    n_ph = 100_000
    scene = _cuvette(absorbance, qy, walls=walls, photons=n_ph, n=1.33 if walls else 1.0)
    r = simulate(scene)
    absorbed = 1.0 - 10.0 ** (-absorbance)  # Beer-Lambert
    p_fl = qy * absorbed

    # fluorescence photons escaping: QY (1 - 10^-A)
    got = r.ledger["fluorescence_escaped"]
    assert abs(got - p_fl) < 4 * _sd(p_fl, n_ph), (got, p_fl, _sd(p_fl, n_ph))
    # the unabsorbed beam leaves unscattered through +x: 10^-A
    t = 10.0 ** (-absorbance)
    assert abs(r.ledger["T_unscattered"] - t) < 4 * _sd(t, n_ph)
    # photons absorbed and not re-emitted: (1 - QY)(1 - 10^-A); exactly 0 when QY = 1
    p_abs = (1.0 - qy) * absorbed
    assert abs(r.ledger["absorbed"] - p_abs) < 4 * _sd(p_abs, n_ph) + 1e-15
    # nothing reflects at an index-matched face and no fluorescence is trapped
    assert r.ledger["R_specular"] == 0.0
    assert r.ledger["truncated"] == 0.0

    # Stokes loss: QY (1 - 10^-A) (1 - lambda_x <1/lambda_m>), with the per-photon variance of the loss
    # s = 1 - lambda_x / lambda_m (for photons that fluoresced; 0 otherwise) giving the sd.
    centres, p = _emission_distribution(scene)
    loss = 1.0 - LAMBDA_X / centres
    m1 = float(np.sum(p * loss))
    m2 = float(np.sum(p * loss * loss))
    expected = p_fl * m1
    sd = math.sqrt((p_fl * m2 - expected**2) / n_ph)
    got = r.energy_ledger["stokes_loss"]
    assert abs(got - expected) < 4 * sd, (got, expected, sd)
    # the reported standard error agrees with the independent one (delta method for a line source is exact)
    assert r.energy_ledger_stderr["stokes_loss"] == pytest.approx(sd, rel=0.05)

    # energy carried out by fluorescence: QY (1 - 10^-A) lambda_x <1/lambda_m>
    e_fl = p_fl * (1.0 - m1)
    e2 = p_fl * float(np.sum(p * (1.0 - loss) ** 2))
    sd = math.sqrt((e2 - e_fl**2) / n_ph)
    assert abs(r.energy_ledger["fluorescence_escaped"] - e_fl) < 4 * sd


@pytest.mark.parametrize("absorbance, qy", [(0.1, 0.5), (2.0, 1.0)])
def test_fluorophore_tally(absorbance, qy):
    n_ph = 100_000
    r = simulate(_cuvette(absorbance, qy, photons=n_ph, seed=7, detectors=False))
    tally = r.fluorophores["dye"]
    p_abs = 1.0 - 10.0 ** (-absorbance)
    p_em = qy * p_abs
    # without reabsorption each photon is absorbed at most once: absorbed and emitted are Bernoulli fractions
    assert abs(tally.absorbed - p_abs) < 4 * _sd(p_abs, n_ph), (tally.absorbed, p_abs)
    assert abs(tally.emitted - p_em) < 4 * _sd(p_em, n_ph), (tally.emitted, p_em)
    assert tally.absorbed_stderr == pytest.approx(_sd(tally.absorbed, n_ph), rel=0.01)
    # every emission escapes (nothing absorbs at 550-650 nm, no interface reflects)
    assert tally.emitted == r.ledger["fluorescence_escaped"]
    # a photon is absorbed by the fluorophore exactly when it does not go straight through
    assert tally.absorbed == pytest.approx(1.0 - r.ledger["T_unscattered"], abs=1e-12)


# ------------------------------------------------------------------------------------------ reabsorption
OVERLAP_EXTINCTION = {"wavelength_nm": [400.0, 450.0, 520.0, 600.0], "per_M_per_cm": [1.0e4, 1.0e4, 2.0e3, 0.0]}
OVERLAP_EMISSION = {"wavelength_nm": [480.0, 530.0, 650.0], "relative": [0.0, 1.0, 0.0]}


def _fluorescence_counts(r, photons: int) -> np.ndarray:
    step = GRID["step_nm"]
    return sum(_counts(r.detectors[f].fluorescence_photons_per_nm, photons, step) for f in FACES)


def test_reabsorption_cascades_add_emissions_and_red_shift():
    """max_fluorescence_events = 1 versus unlimited cascades, with emission overlapping absorption.

    Every re-emission is drawn from the same intrinsic emission spectrum, so cascades red-shift the escaped light
    only through *where* later generations are emitted: here the beam is absorbed in a thin layer at the entry face
    (A(450) = 20, i.e. within ~0.05 cm), from where the outward half of the first-generation emission escapes through
    "-x" almost unfiltered, whereas reabsorbed light is re-emitted in the bulk (A(530) ~ 3 over the cell) and must
    cross the absorbing liquid, which removes its blue part. (With A(450) ~ 2 the first generation is already
    emitted in the bulk and the extra shift is < 0.5 nm, not resolvable at 1e5 photons.)
    """
    n_ph = 100_000
    qy = 0.8
    common = dict(absorbance=20.0, qy=qy, photons=n_ph, extinction=OVERLAP_EXTINCTION, emission=OVERLAP_EMISSION)
    single = simulate(_cuvette(max_fl=1, seed=11, **common))
    cascade = simulate(_cuvette(max_fl=None, seed=12, **common))

    # With at most one event, the only emitting absorptions are those of the beam: QY (1 - 10^-A(450)).
    p_em = qy * (1.0 - 10.0**-20.0)
    e1 = single.fluorophores["dye"].emitted
    assert abs(e1 - p_em) < 4 * _sd(p_em, n_ph), (e1, p_em)
    # ... while reabsorbed fluorescence is absorbed for good: fluorophore absorptions exceed emissions / QY
    assert single.fluorophores["dye"].absorbed > e1 / qy

    # Unlimited cascades: more emissions per photon; the difference is many standard errors.
    e2 = cascade.fluorophores["dye"].emitted
    sd = math.hypot(single.fluorophores["dye"].emitted_stderr, cascade.fluorophores["dye"].emitted_stderr)
    assert e2 - e1 > 4 * sd, (e1, e2, sd)
    # and more fluorescence escapes (re-emitted instead of lost)
    f1, f2 = single.ledger["fluorescence_escaped"], cascade.ledger["fluorescence_escaped"]
    assert f2 - f1 > 4 * math.hypot(_sd(f1, n_ph), _sd(f2, n_ph)), (f1, f2)

    # The escaped fluorescence is red-shifted by the cascades (blue emission is reabsorbed, re-emitted redder).
    lam = np.asarray(single.detectors["+y"].wavelength_nm)

    def centroid(counts):
        n = counts.sum()
        mean = float(np.sum(counts * lam) / n)
        var = float(np.sum(counts * (lam - mean) ** 2) / n)
        return mean, math.sqrt(var / n)

    c1, s1 = centroid(_fluorescence_counts(single, n_ph))
    c2, s2 = centroid(_fluorescence_counts(cascade, n_ph))
    assert c2 - c1 > 4 * math.hypot(s1, s2), (c1, c2, s1, s2)
    # both are redder than the intrinsic emission (the inner-filter effect removes blue emission)
    centres, p = _emission_distribution(_cuvette(**common))
    intrinsic = float(np.sum(p * centres))
    assert c1 - intrinsic > 4 * s1, (c1, intrinsic, s1)


def test_no_fluorescence_events():
    n_ph = 50_000
    absorbance, qy = 0.5, 0.9
    r = simulate(_cuvette(absorbance, qy, photons=n_ph, max_fl=0))
    assert r.ledger["fluorescence_escaped"] == 0.0
    assert r.energy_ledger["fluorescence_escaped"] == 0.0
    assert r.energy_ledger["stokes_loss"] == 0.0
    assert r.fluorophores["dye"].emitted == 0.0
    for f in FACES:
        assert not any(r.detectors[f].fluorescence_photons_per_nm)
        assert r.detectors[f].fluorescence_total == 0.0
    # every fluorophore absorption is final: absorbed = 1 - 10^-A
    p_abs = 1.0 - 10.0 ** (-absorbance)
    assert abs(r.ledger["absorbed"] - p_abs) < 4 * _sd(p_abs, n_ph), (r.ledger["absorbed"], p_abs)
    assert r.fluorophores["dye"].absorbed == r.ledger["absorbed"]
    assert r.ledger["T_unscattered"] + r.ledger["absorbed"] == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------------------------------ spectra
def test_fluorescence_spectrum_matches_emission_distribution():
    n_ph = 100_000
    scene = _cuvette(2.0, 1.0, photons=n_ph, seed=3)
    r = simulate(scene)
    step = GRID["step_nm"]
    total = 0.0
    counts = np.zeros(len(r.detectors["+x"].wavelength_nm), dtype=np.int64)
    for f in FACES:
        d = r.detectors[f]
        # the spectrum integrates to the band total
        assert sum(d.fluorescence_photons_per_nm) * step == pytest.approx(d.fluorescence_total, rel=1e-12)
        assert sum(d.photons_per_nm) * step == pytest.approx(d.total, rel=1e-12)
        counts += _counts(d.fluorescence_photons_per_nm, n_ph, step)
        total += d.fluorescence_total
    # six whole-face detectors see every escaping fluorescence photon
    assert total == pytest.approx(r.ledger["fluorescence_escaped"], rel=1e-12)
    assert counts.sum() == round(r.ledger["fluorescence_escaped"] * n_ph)
    # only the +x face sees excitation light, all of it in the 450 nm bin (unscattered beam)
    x_all = _counts(r.detectors["+x"].photons_per_nm, n_ph, step)
    x_fl = _counts(r.detectors["+x"].fluorescence_photons_per_nm, n_ph, step)
    lam = np.asarray(r.detectors["+x"].wavelength_nm)
    excitation = x_all - x_fl
    assert excitation.sum() == excitation[lam == LAMBDA_X].sum() == round(r.ledger["T_unscattered"] * n_ph)

    centres, p = _emission_distribution(scene)
    n_fl = counts.sum()
    assert np.all(counts[p == 0] == 0), "fluorescence outside the emission band"
    expected = n_fl * p
    # per-bin 4 sd (multinomial marginals are binomial)
    sd = np.sqrt(n_fl * p * (1 - p))
    assert np.all(np.abs(counts - expected) <= 4 * sd + 1e-9), np.max(np.abs(counts - expected) / (sd + 1e-300))
    # chi-square goodness of fit (Pearson), pooling bins with expectation < 5 into one
    big = expected >= 5
    small = ~big & (p > 0)
    obs, exp = counts[big], expected[big]
    if small.any():
        obs, exp = np.append(obs, counts[small].sum()), np.append(exp, expected[small].sum())
    chi2 = float(np.sum((obs - exp) ** 2 / exp))
    p_value = stats.chi2.sf(chi2, obs.size - 1)
    assert p_value > 1e-4, (chi2, obs.size - 1, p_value)


# ------------------------------------------------------------------------------------------ ledger sums
LEDGER_SCENES = {
    "cuvette_walls_fluorescence_scattering": {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 2.0], "wall_thickness_cm": 0.125,
                     "n_wall": 1.5, "n_medium": 1.33},
        "medium": {"absorption_per_cm": 0.05, "scattering_per_cm": 5.0, "anisotropy": 0.7,
                   "fluorophores": [{"name": "a", "concentration_M": 1e-4, "quantum_yield": 0.9,
                                     "extinction": OVERLAP_EXTINCTION, "emission": OVERLAP_EMISSION}]},
        "source": {"kind": "beam", "radius_cm": 0.1, "wavelength_nm": 450.0},
        "spectral_grid": GRID,
        "photons": 20_000,
    },
    "slab_slides_spectral_source": {
        "geometry": {"kind": "slab", "thickness_cm": 0.2, "n_medium": 1.4, "slides": {"thickness_cm": 0.1, "n": 1.52}},
        "medium": {"absorption_per_cm": 1.0, "scattering_per_cm": {"at_500nm_per_cm": 30.0, "power": 1.2},
                   "anisotropy": 0.8,
                   "fluorophores": [{"name": "a", "concentration_M": 2e-5, "quantum_yield": 0.6,
                                     "extinction": OVERLAP_EXTINCTION, "emission": OVERLAP_EMISSION}]},
        "source": {"kind": "pencil", "spectrum": {"wavelength_nm": [420.0, 470.0], "values": [1.0, 2.0],
                                                  "quantity": "power"}},
        "spectral_grid": GRID,
        "photons": 20_000,
    },
    "cuvette_oblique_two_fluorophores": {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 0.5, 1.0], "wall_thickness_cm": 0.1,
                     "n_wall": 1.46, "n_medium": 1.6},
        "medium": {"scattering_per_cm": 2.0,
                   "fluorophores": [
                       {"name": "a", "concentration_M": 5e-5, "quantum_yield": 0.7,
                        "extinction": OVERLAP_EXTINCTION, "emission": OVERLAP_EMISSION},
                       {"name": "b", "concentration_M": 5e-5, "quantum_yield": 0.5,
                        "extinction": {"wavelength_nm": [500.0, 600.0], "per_M_per_cm": [2e4, 2e4]},
                        "emission": {"wavelength_nm": [600.0, 690.0], "relative": [1.0, 1.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 460.0, "direction": [1.0, 0.3, 0.2]},
        "spectral_grid": GRID,
        "photons": 20_000,
    },
}


@pytest.mark.parametrize("name", sorted(LEDGER_SCENES))
def test_ledgers_close(name):
    r = simulate(LEDGER_SCENES[name])
    photon = sum(v for k, v in r.ledger.items() if k != "fluorescence_escaped")
    energy = sum(v for k, v in r.energy_ledger.items() if k != "fluorescence_escaped")
    assert abs(photon - 1.0) <= 1e-12, r.ledger
    assert abs(energy - 1.0) <= 1e-9, r.energy_ledger
    assert r.ledger["fluorescence_escaped"] > 0.0
    assert r.energy_ledger["stokes_loss"] > 0.0
    # fluorescence that escaped is part of the escaped photons
    escaped = sum(r.ledger[k] for k in ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "escaped_other"))
    assert r.ledger["fluorescence_escaped"] <= escaped + 1e-15
