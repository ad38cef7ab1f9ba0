"""Posteriors of mu_a, mu_s' and g for every row of an ``.rxt`` file: emcee on one emulator per instrument.

Method (``docs/sphere.md``):

1. **Pilot box.** Each row is first fitted (least squares) with adding-doubling for a laterally infinite sample
   (iadpython) and IAD's sphere equations, i.e. without the light lost beyond the port. The pilot estimates only
   place the prior box: ``mu_a`` from 1/1.5 to 1.5 times the smallest/largest pilot value, ``mu_s'`` from 1/1.3
   to 1.3 times, ``g`` +-0.12 about the pilot range (within [-0.5, 0.95]); log-uniform priors on ``mu_a`` and
   ``mu_s'``,
   uniform on ``g``. Where a posterior presses against a side of the box (``diagnostics.at_box_edge``), that side
   moves out by a factor 4 and the emulator is rebuilt, at most ``box_retries`` times (``summary["boxes"]``).
2. **Emulator.** One per file, or one per group of rows whose pilots lie within a factor 3 of each other
   (:func:`group_rows`). ``n`` full simulations of the real geometry (:mod:`simulator.sphere.forward`) at \
scrambled-Sobol
   points of the box (independent seeds), each giving the diffuse light into the two ports,
   ``ur1 - ru`` and ``ut1 - tu``, with its binomial variance; the adding-doubling ``uru`` and ``utu`` at the same
   points. Each is interpolated by the calibration package's radial-basis smoother
   (:class:`simulator.calibration.emulator.Smoother`, a linear smoother, so the design's Monte Carlo variance
   propagates exactly: ``Var = sum_j w_j^2 Var_j``). ``m`` hold-out simulations at Latin-hypercube points measure
   (twice the photons) measure the emulator's own error; the excess over the Monte Carlo variances becomes an
   added variance. (A tighter box is a more accurate emulator: on il_A.rxt, 64 points of 1e5 photons, the hold-out
   error was 0.003 in M_R with the margins 2, 1.5, 0.15 and 0.0015 with 1.3, 1.25, 0.1.)
3. **Likelihood.** The readings ``M_R``, ``M_T`` (IAD's equations applied to the emulated port totals) and
   ``M_U`` (closed form) against the measured ones, Gaussian with variance ``sigma_abs^2 + (sigma_rel M)^2``
   (the stated noise model, :class:`NoiseModel`) plus the emulator's variance.
4. **Sampling.** emcee (:func:`simulator.calibration.sampler.run`, differential-evolution moves) per row on the
   same emulator, until the autocorrelation time settles or ``max_steps``.

Rows with M_R, M_T and M_U give (mu_a, mu_s', g); rows with only M_R and M_T give (mu_a, mu_s') with g fixed
(the row's ``g`` column, else ``g_fixed``, default 0 as IAD's ``-g``).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import emcee
import numpy as np
from scipy.optimize import least_squares

from ..calibration.emulator import Smoother, design_points, holdout_points
from ..calibration.sampler import run as run_chain
from .forward import adding_doubling, simulate_readings
from .instrument import readings, unscattered
from .report import write_outputs
from .rxt import RxtFile, read_rxt

QUANTILES = {"p2_5": 2.5, "p16": 16.0, "median": 50.0, "p84": 84.0, "p97_5": 97.5}
G_MAX = 0.95
G_MIN = -0.5
GROUP_SPAN = 3.0
"""Largest spread (factor) of pilot mu_a or mu_s' among the rows that share one emulator."""
GROW = 4.0
"""Factor by which a pressed side of the box moves out (see :func:`_grow_box`)."""
MARGINS = (1.5, 1.3, 0.12)
"""Box margins about the pilot estimates: factors on mu_a and mu_s', an offset on g."""


class SphereInversionError(ValueError):
    """A file the inversion cannot handle (for example only M_R measured)."""


@dataclass(frozen=True)
class NoiseModel:
    """Gaussian reading noise: ``sigma = sqrt(sigma_abs^2 + (sigma_rel * M)^2)`` for each of M_R, M_T, M_U.

    ``.rxt`` files carry no errors; the defaults (0.002 absolute, 1% relative) are a stated choice of the order
    of a spectrophotometer's repeatability, not a measured figure. Set them to what the lab knows."""

    sigma_abs: float = 0.002
    sigma_rel: float = 0.01

    def sigma(self, m):
        return np.sqrt(self.sigma_abs**2 + (self.sigma_rel * np.asarray(m)) ** 2)


@dataclass
class Settings:
    design_points: int | None = None
    """Simulations in the emulator design (default 64 for (mu_a, mu_s', g), 32 for (mu_a, mu_s'))."""
    holdout_points: int = 8
    photons: int = 200_000
    seed: int = 0
    walkers: int = 24
    max_steps: int = 3000
    check_every: int = 250
    g_fixed: float = 0.0
    threads: int | None = None
    box_retries: int = 2
    """Times the box may grow (and the emulator be rebuilt) when posteriors press against it."""


# ------------------------------------------------------------------------------------------------ emulator
@dataclass
class SphereEmulator:
    """Emulated port totals over the box ``[lo, hi]`` of z = (log10 mu_a, log10 mu_s', g) (per cm) or of the
    first two with g fixed."""

    rxt: RxtFile
    lo: np.ndarray
    hi: np.ndarray
    g_fixed: float | None
    smoother: Smoother
    y: np.ndarray
    """Design values, shape (n, 4): ur1 - ru, ut1 - tu (Monte Carlo), uru, utu (adding-doubling)."""
    var: np.ndarray
    """Monte Carlo variances of the first two columns, shape (n, 2)."""
    extra_var: np.ndarray = field(default_factory=lambda: np.zeros(2))
    """Emulator error variance of the two port totals measured on the hold-out points."""
    holdout: dict = field(default_factory=dict)
    simulations: int = 0
    photons: int = 0
    elapsed_s: float = 0.0

    def natural(self, z):
        """(mu_a, mu_s, g) in per cm from z."""
        z = np.atleast_2d(z)
        mu_a, musp = 10.0 ** z[:, 0], 10.0 ** z[:, 1]
        g = z[:, 2] if self.g_fixed is None else np.full(z.shape[0], self.g_fixed)
        return mu_a, musp / (1.0 - g), g

    def totals(self, z):
        """(ur1, ut1, uru, utu, ru, tu, var_ur1, var_ut1) at the rows of z."""
        z = np.atleast_2d(z)
        u = (z - self.lo) / (self.hi - self.lo)
        w = self.smoother.weights(u)
        pred = w @ self.y
        var = (w * w) @ self.var + self.extra_var
        mu_a, mu_s, _ = self.natural(z)
        inst = self.rxt.instrument
        ru, tu = unscattered(inst.n_sample, inst.n_slide, (mu_a + mu_s) * inst.thickness_mm / 10.0)
        return pred[:, 0] + ru, pred[:, 1] + tu, pred[:, 2], pred[:, 3], ru, tu, var[:, 0], var[:, 1]

    def readings(self, z):
        """(M_R, M_T, M_U, var M_R, var M_T) predicted at the rows of z."""
        ur1, ut1, uru, utu, ru, tu, v1, v2 = self.totals(z)
        # the readings are linear in ur1 and ut1 at fixed uru, utu (instrument module), so one call on the point
        # and its two unit steps gives the readings and their exact derivatives (for the variance)
        w = ur1.size
        m_r, m_t = readings(self.rxt.instrument, np.concatenate([ur1, ur1 + 1.0, ur1]),
                            np.concatenate([ut1, ut1, ut1 + 1.0]), np.tile(uru, 3), np.tile(utu, 3), np.tile(ru, 3),
                            np.tile(tu, 3))
        r0, t0 = m_r[:w], m_t[:w]
        drr, dtr = m_r[w:2 * w] - r0, m_t[w:2 * w] - t0
        drt, dtt = m_r[2 * w:] - r0, m_t[2 * w:] - t0
        return r0, t0, tu, drr**2 * v1 + drt**2 * v2, dtr**2 * v1 + dtt**2 * v2


def _sim_point(rxt: RxtFile, z: np.ndarray, g_fixed: float | None, photons: int, seed: int, threads) -> tuple:
    mu_a, musp = 10.0 ** z[0], 10.0 ** z[1]
    g = float(z[2]) if g_fixed is None else g_fixed
    mu_s = musp / (1.0 - g)
    s = simulate_readings(rxt.instrument, mu_a, mu_s, g, photons=photons, seed=seed, threads=threads)
    return (s.ur1 - s.ru, s.ut1 - s.tu, s.uru, s.utu), (s.ur1_se**2, s.ut1_se**2)


def build_emulator(rxt: RxtFile, lo: np.ndarray, hi: np.ndarray, g_fixed: float | None, settings: Settings,
                   progress=None) -> SphereEmulator:
    """Simulate the design and the hold-out points and fit the smoother (see the module docstring)."""
    t0 = time.perf_counter()
    n = settings.design_points or (64 if g_fixed is None else 32)
    pts = design_points(lo, hi, n, settings.seed)
    ys, vs = [], []
    for j, z in enumerate(pts):
        y, v = _sim_point(rxt, z, g_fixed, settings.photons, settings.seed * 100_003 + j, settings.threads)
        ys.append(y)
        vs.append(v)
        if progress:
            progress("design", j + 1, n)
    y, var = np.array(ys), np.array(vs)
    u = (pts - lo) / (hi - lo)
    smoother = Smoother(u, "thin_plate_spline", 1, 0.0)
    emu = SphereEmulator(rxt=rxt, lo=lo, hi=hi, g_fixed=g_fixed, smoother=smoother, y=y, var=var)
    # hold-out: measured emulator error beyond the Monte Carlo variances of design and hold-out
    m = settings.holdout_points
    if m:
        hp = holdout_points(lo, hi, m, settings.seed)
        res, v_sim, v_emu = [], [], []
        for k, z in enumerate(hp):
            yh, vh = _sim_point(rxt, z, g_fixed, 2 * settings.photons, settings.seed * 100_003 + 50_000 + k,
                                settings.threads)
            wk = smoother.weights(((z - lo) / (hi - lo))[None, :])[0]
            res.append(np.array(yh[:2]) - wk @ y[:, :2])
            v_sim.append(vh)
            v_emu.append((wk * wk) @ var)
            if progress:
                progress("holdout", k + 1, m)
        r2, vs_, ve_ = np.array(res) ** 2, np.array(v_sim), np.array(v_emu)
        emu.extra_var = np.maximum(0.0, np.mean(r2 - vs_ - ve_, axis=0))
        emu.holdout = {"points": m, "rms_residual": np.sqrt(np.mean(r2, axis=0)).tolist(),
                       "chi2_per_point": np.mean(r2 / (vs_ + ve_), axis=0).tolist(),
                       "added_sigma": np.sqrt(emu.extra_var).tolist()}
    emu.simulations = n + m
    emu.photons = settings.photons
    emu.elapsed_s = time.perf_counter() - t0
    return emu


# --------------------------------------------------------------------------------------------- pilot box
def _pilot(rxt: RxtFile, row: dict, g_fixed: float | None, start: np.ndarray | None = None) -> np.ndarray:
    """Least-squares (log10 mu_a, log10 mu_s', g) of one row with adding-doubling, no lost light.

    Starts from ``start`` (the previous row's estimate: neighbouring rows are alike) and, when that does not fit
    the readings to 1e-3, also from a fixed default, keeping the better fit."""
    inst = rxt.instrument
    three = g_fixed is None

    def model(z):
        mu_a, musp = 10.0 ** z[0], 10.0 ** z[1]
        g = z[2] if three else g_fixed
        mu_s = musp / (1 - g)
        ur1, ut1, uru, utu = adding_doubling(inst, mu_a, mu_s, g)
        ru, tu = unscattered(inst.n_sample, inst.n_slide, (mu_a + mu_s) * inst.thickness_mm / 10.0)
        m_r, m_t = readings(inst, ur1, ut1, uru, utu, ru, tu)
        out = [m_r - row["m_r"], m_t - row["m_t"]]
        if three:
            out.append(math.log(max(float(tu), 1e-300)) - math.log(row["m_u"]))
        return np.array(out, dtype=float)

    default = np.array([0.0, 1.0, 0.5] if three else [0.0, 1.0])
    lo = np.array([-4.0, -2.0, G_MIN] if three else [-4.0, -2.0])
    hi = np.array([3.0, 3.5, G_MAX] if three else [3.0, 3.5])
    best = None
    for z0 in ([start] if start is not None else []) + [default]:
        fit = least_squares(model, np.clip(z0, lo + 1e-6, hi - 1e-6), bounds=(lo, hi),
                            x_scale=np.array([0.3, 0.3, 0.1][: default.size]), diff_step=1e-4, max_nfev=200)
        if best is None or fit.cost < best.cost:
            best = fit
        if best.cost < 0.5e-6:  # every residual below ~1e-3
            break
    assert best is not None
    return best.x


def group_rows(pilots: np.ndarray, three: bool) -> list[list[int]]:
    """Rows whose pilot estimates lie within ``GROUP_SPAN`` of each other share one emulator (in the order of
    their pilot mu_a); a file whose rows span more (e.g. a dilution series of ink) gets one emulator per group,
    because one emulator over a box of a factor 100 is far less accurate (measured on sevick_A.rxt: hold-out
    error 0.01 in M_R against 0.001 over a factor-4 box)."""
    order = np.argsort(pilots[:, 0], kind="stable")
    groups: list[list[int]] = []
    for i in order:
        if groups:
            g = pilots[groups[-1] + [i]]
            span = g.max(axis=0) - g.min(axis=0)
            if span[0] <= math.log10(GROUP_SPAN) and span[1] <= math.log10(GROUP_SPAN) and (
                    not three or span[2] <= 0.3):
                groups[-1].append(int(i))
                continue
        groups.append([int(i)])
    return [sorted(g) for g in groups]


def prior_box(pilots: np.ndarray, three: bool) -> tuple[np.ndarray, np.ndarray]:
    lo = pilots.min(axis=0).copy()
    hi = pilots.max(axis=0).copy()
    lo[0] -= math.log10(MARGINS[0])
    hi[0] += math.log10(MARGINS[0])
    lo[1] -= math.log10(MARGINS[1])
    hi[1] += math.log10(MARGINS[1])
    if three:
        lo[2] = max(G_MIN, lo[2] - MARGINS[2])
        hi[2] = min(G_MAX, hi[2] + MARGINS[2])
    return lo, hi


def _grow_box(lo: np.ndarray, hi: np.ndarray, rows: list[dict], three: bool) -> tuple | None:
    """A larger box when some row's posterior presses against a side (the pilot misplaced it, e.g. where
    adding-doubling and the real sample disagree), or None: each pressed side moves out by ``GROW`` (a factor on
    mu_a and mu_s', 0.15 on g, within [G_MIN, G_MAX])."""
    lo, hi = lo.copy(), hi.copy()
    grew = False
    names = ["mu_a", "mu_s_prime", "g"][: lo.size]
    keys = {"mu_a": "mu_a_per_cm", "mu_s_prime": "mu_s_prime_per_cm", "g": "g"}
    for k, name in enumerate(names):
        step = math.log10(GROW) if k < 2 else 0.15
        for r in rows:
            if not r["diagnostics"]["at_box_edge"][name]:
                continue
            med = r[keys[name]]["median"]
            x = math.log10(med) if k < 2 else med
            if x - lo[k] < hi[k] - x:
                new = lo[k] - step if k < 2 else max(G_MIN, lo[k] - step)
                grew |= new < lo[k]
                lo[k] = min(lo[k], new)
            else:
                new = hi[k] + step if k < 2 else min(G_MAX, hi[k] + step)
                grew |= new > hi[k]
                hi[k] = max(hi[k], new)
    return (lo, hi) if grew else None


# --------------------------------------------------------------------------------------------- posterior
def _summary(x: np.ndarray) -> dict:
    return {k: float(np.percentile(x, q)) for k, q in QUANTILES.items()}


def invert_row(emu: SphereEmulator, row: dict, noise: NoiseModel, settings: Settings, index: int) -> dict:
    """emcee posterior of one row; returns the row's entry of ``summary.json``."""
    three = emu.g_fixed is None
    obs = np.array([row["m_r"], row["m_t"]] + ([row["m_u"]] if three else []), dtype=float)
    s2 = noise.sigma(obs) ** 2
    lo, hi = emu.lo, emu.hi
    ndim = lo.size

    def log_prob(z):
        z = np.atleast_2d(z)
        inside = np.all((z >= lo) & (z <= hi), axis=1)
        out = np.full(z.shape[0], -np.inf)
        if not np.any(inside):
            return out
        m_r, m_t, m_u, v_r, v_t = emu.readings(z[inside])
        var_r, var_t = s2[0] + v_r, s2[1] + v_t
        lp = -0.5 * ((m_r - obs[0]) ** 2 / var_r + np.log(var_r) + (m_t - obs[1]) ** 2 / var_t + np.log(var_t))
        if three:
            lp = lp - 0.5 * (m_u - obs[2]) ** 2 / s2[2]
        out[inside] = lp
        return out

    rng = np.random.default_rng([settings.seed, index, 7])

    def initial():
        # start near the best of a random scatter over the box
        cand = lo + rng.random((4000, ndim)) * (hi - lo)
        best = cand[np.argsort(log_prob(cand))[-settings.walkers:]]
        return best

    backend = emcee.backends.Backend()
    backend.reset(settings.walkers, ndim)
    chain = run_chain(log_prob, initial, backend=backend, resumed=0, walkers=settings.walkers, ndim=ndim,
                      max_steps=settings.max_steps, check_every=settings.check_every,
                      seed=settings.seed * 1009 + index, tau_multiple=30.0, tau_rtol=0.1, moves="de")
    z = chain.samples
    mu_a, mu_s, g = emu.natural(z)
    musp = mu_s * (1 - g)
    m_r, m_t, _, _, _ = emu.readings(z)
    zm = np.median(z, axis=0)
    fr, ft, fu, vr, vt = emu.readings(zm[None, :])
    span = hi - lo
    edge = [bool(np.mean(z[:, k] < lo[k] + 0.01 * span[k]) > 0.05 or np.mean(z[:, k] > hi[k] - 0.01 * span[k])
                 > 0.05) for k in range(ndim)]
    names = ["mu_a", "mu_s_prime", "g"][:ndim]
    entry = {
        "row": index + 1,
        "line": row["line"],
        "wavelength_nm": row["wavelength_nm"],
        "measured": {"M_R": row["m_r"], "M_T": row["m_t"], "M_U": row["m_u"]},
        "mu_a_per_cm": _summary(mu_a),
        "mu_s_prime_per_cm": _summary(musp),
        "g": _summary(g) if three else {k: float(emu.g_fixed or 0.0) for k in QUANTILES},
        "g_fitted": three,
        "fitted": {"M_R": float(fr[0]), "M_T": float(ft[0]), "M_U": float(fu[0]) if three else None,
                   "M_R_emulator_sigma": float(np.sqrt(vr[0])), "M_T_emulator_sigma": float(np.sqrt(vt[0])),
                   "M_R_posterior": _summary(m_r), "M_T_posterior": _summary(m_t)},
        "diagnostics": {"converged": chain.converged, "steps": chain.steps, "walkers": chain.walkers,
                        "acceptance_fraction": chain.acceptance_fraction,
                        "tau": [float(t) for t in chain.tau], "samples": int(z.shape[0]),
                        "at_box_edge": dict(zip(names, edge, strict=True)),
                        "elapsed_s": chain.elapsed_s},
    }
    return entry


def fixed_g(rxt: RxtFile, default: float = 0.0) -> float | None:
    """The fixed anisotropy of the inversion of ``rxt``, or None where g is fitted (every row has M_R, M_T and
    M_U and no ``g`` column); ``default`` where the rows give none (IAD's ``-g``).

    Raises
    ------
    SphereInversionError
        A row lacks M_T, or the rows give different g values (one emulator per file needs one fixed g).
    """
    if rxt.readings < 2 or any(r["m_t"] is None for r in rxt.rows):
        raise SphereInversionError(f"{rxt.path}: the inversion needs M_R and M_T in every row (this file has "
                                   f"{rxt.readings} reading(s) per row)")
    three = rxt.readings == 3 and all(r["m_u"] is not None for r in rxt.rows) and all(
        r["g"] is None for r in rxt.rows)
    gs = {r["g"] for r in rxt.rows if r["g"] is not None}
    if len(gs) > 1:
        raise SphereInversionError(f"{rxt.path}: rows give different g values ({sorted(gs)[:4]}...); one emulator "
                                   "per file needs one fixed g")
    return None if three else (gs.pop() if gs else default)


def invert(rxt: RxtFile, *, noise: NoiseModel | None = None, settings: Settings | None = None,
           progress=None) -> dict:
    """Posteriors for every row of ``rxt``; returns the ``summary.json`` dict (see the module docstring)."""
    noise = noise or NoiseModel()
    settings = settings or Settings()
    t0 = time.perf_counter()
    g_fixed = fixed_g(rxt, settings.g_fixed)
    three = g_fixed is None
    pilot_list: list[np.ndarray] = []
    for r in rxt.rows:
        pilot_list.append(_pilot(rxt, r, g_fixed, pilot_list[-1] if pilot_list else None))
    pilots = np.array(pilot_list)
    t_pilot = time.perf_counter() - t0
    rows: list[dict] = [{} for _ in rxt.rows]
    emulators: list[dict] = []
    for group in group_rows(pilots, three):
        lo, hi = prior_box(pilots[group], three)
        boxes = []
        for _ in range(1 + settings.box_retries):
            emu = build_emulator(rxt, lo, hi, g_fixed, settings, progress)
            for i in group:
                rows[i] = invert_row(emu, rxt.rows[i], noise, settings, i)
                if progress:
                    progress("rows", sum(bool(r) for r in rows), len(rxt.rows))
            boxes.append({"mu_a_per_cm": [10 ** lo[0], 10 ** hi[0]], "mu_s_prime_per_cm": [10 ** lo[1], 10 ** hi[1]],
                          "g": [float(lo[2]), float(hi[2])] if three else None,
                          "rows_at_edge": sum(any(rows[i]["diagnostics"]["at_box_edge"].values()) for i in group),
                          "design_points": emu.simulations - settings.holdout_points, "holdout": emu.holdout,
                          "elapsed_s": emu.elapsed_s})
            grown = _grow_box(lo, hi, [rows[i] for i in group], three)
            if grown is None:
                break
            lo, hi = grown
        for i in group:
            rows[i]["diagnostics"]["emulator"] = len(emulators)
        emulators.append({"rows": [i + 1 for i in group], "boxes": boxes})
    inst = rxt.instrument
    every = [b for e in emulators for b in e["boxes"]]
    return {
        "file": rxt.path,
        "instrument": {**asdict(inst), "has_slides": inst.has_slides},
        "readings_per_row": rxt.readings,
        "fitted_parameters": ["mu_a", "mu_s_prime", "g"] if three else ["mu_a", "mu_s_prime"],
        "g_fixed": g_fixed,
        "noise_model": {"kind": "gaussian, sigma = sqrt(sigma_abs^2 + (sigma_rel*M)^2) per reading",
                        "sigma_abs": noise.sigma_abs, "sigma_rel": noise.sigma_rel},
        "prior": {"kind": "log-uniform in mu_a and mu_s', uniform in g, in the box of the row's emulator "
                          "(emulators[k].boxes[-1]), placed by an adding-doubling pilot fit"},
        "emulators": emulators,
        "emulator": {"count": len(emulators), "builds": len(every),
                     "simulations": sum(b["design_points"] + settings.holdout_points for b in every),
                     "photons_per_simulation": settings.photons, "elapsed_s": sum(b["elapsed_s"] for b in every),
                     "uru_utu": "adding-doubling (iadpython, laterally infinite sample)"},
        "settings": asdict(settings),
        "rows": rows,
        "elapsed_s": time.perf_counter() - t0,
        "pilot_elapsed_s": t_pilot,
    }


def invert_file(path, out_dir=None, *, noise: NoiseModel | None = None, settings: Settings | None = None,
                progress=None) -> dict:
    """Read an ``.rxt`` file (:func:`simulator.sphere.rxt.read_rxt`), invert every row and, with ``out_dir``,
    write ``summary.json``, ``table.csv``, ``properties.png`` and ``medium.json`` there."""
    summary = invert(read_rxt(path), noise=noise, settings=settings, progress=progress)
    if out_dir is not None:
        summary["files"] = write_outputs(summary, Path(out_dir))
    return summary
