"""Sphere readings of a slab sample simulated in its real geometry.

The sample of an ``.rxt`` file is a slab scene (:class:`simulator.scene.Scene`): the sample layer between its
slides (their thickness and index; laterally infinite), lit by a collimated top-hat beam of the file's diameter
at normal incidence. Two face detectors stand for the sample ports: the reflectance sphere's port on the entry
face and the transmittance sphere's port on the exit face, each a disk of the port's diameter centred on the
beam (``aperture_radius_cm``, full hemisphere of acceptance). Light that leaves the slab beyond the port edge is
not counted, as in the instrument; with no spheres (``num_spheres = 0``) the whole faces count, which is IAD's
reading of such files. The detector totals are ``ur1`` and ``ut1``: total reflectance and transmittance into
the ports, the specular reflection ``ru`` and the unscattered transmission ``tu`` included (both fall inside the
port: the reader checks the beam is not wider than the port).

The sphere then turns these into readings with IAD's equations (:mod:`simulator.sphere.instrument`). The gain
also needs the sample's reflectance ``uru`` (and, with two spheres, transmittance ``utu``) for the diffuse light
that the sphere wall returns to the port; it is taken from adding-doubling (iadpython 0.5.3, 16 quadrature points),
i.e. for a laterally infinite sample. It enters only through ``a_s uru`` in the gain (``a_s`` is the port's
fraction of the sphere wall, 0.25% for ``il_A.rxt``), so the light it loses beyond the port (IAD's "lost diffuse")
changes the readings by much less than their noise. ``M_U`` is the unscattered transmission ``tu`` (closed form,
:func:`simulator.sphere.instrument.unscattered`): the collimated-transmission reading of a narrow acceptance.
"""

from __future__ import annotations

from dataclasses import dataclass

import iadpython
import numpy as np

from ..api import simulate
from .instrument import readings, readings_jacobian, unscattered
from .rxt import Instrument

WAVELENGTH_NM = 500.0
"""Any wavelength: the coefficients are given directly, so the spectral grid is a single bin."""
AD_QUAD_PTS = 16


def slab_scene(inst: Instrument, mu_a_per_cm: float, mu_s_per_cm: float, g: float, *, photons: int,
               seed: int) -> dict:
    """The slab scene of ``inst`` with the given bulk coefficients (a dict for :class:`~simulator.scene.Scene`)."""
    geometry: dict = {"kind": "slab", "thickness_cm": inst.thickness_mm / 10.0, "n_medium": inst.n_sample,
                      "n_above": 1.0, "n_below": 1.0}
    if inst.has_slides:
        geometry["slides"] = {"thickness_cm": inst.slide_thickness_mm / 10.0, "n": inst.n_slide}
    detectors: list[dict]
    if inst.num_spheres == 0:
        detectors = [{"name": "R_port", "face": "top"}, {"name": "T_port", "face": "bottom"}]
    else:
        detectors = [{"name": "R_port", "face": "top", "aperture_radius_cm": inst.r_sphere.d_sample_mm / 20.0},
                     {"name": "T_port", "face": "bottom", "aperture_radius_cm": inst.t_sphere.d_sample_mm / 20.0}]
    return {
        "geometry": geometry,
        "medium": {"absorption_per_cm": float(mu_a_per_cm), "scattering_per_cm": float(mu_s_per_cm),
                   "anisotropy": float(g)},
        "source": {"kind": "beam", "radius_cm": inst.beam_diameter_mm / 20.0, "wavelength_nm": WAVELENGTH_NM},
        "detectors": detectors,
        "spectral_grid": {"start_nm": WAVELENGTH_NM, "stop_nm": WAVELENGTH_NM, "step_nm": 1.0},
        "photons": int(photons),
        "seed": int(seed),
    }


def adding_doubling(inst: Instrument, mu_a_per_cm: float, mu_s_per_cm: float, g: float) -> tuple[float, ...]:
    """``(ur1, ut1, uru, utu)`` of the laterally infinite sample from iadpython (slides non-absorbing)."""
    mu_t = mu_a_per_cm + mu_s_per_cm
    a = mu_s_per_cm / mu_t if mu_t > 0 else 0.0
    b = mu_t * inst.thickness_mm / 10.0
    n_slide = inst.n_slide if inst.has_slides else 1.0
    s = iadpython.Sample(a=a, b=b, g=g, d=inst.thickness_mm, n=inst.n_sample, n_above=n_slide, n_below=n_slide,
                         quad_pts=AD_QUAD_PTS)
    return tuple(float(x) for x in s.rt())


@dataclass
class Simulated:
    """One simulated sample: port totals with standard errors, AD diffuse-light terms and the readings."""

    ur1: float
    ur1_se: float
    ut1: float
    ut1_se: float
    uru: float
    utu: float
    ru: float
    tu: float
    m_r: float
    m_r_se: float
    m_t: float
    m_t_se: float
    m_u: float
    photons: int
    seed: int


def simulate_readings(inst: Instrument, mu_a_per_cm: float, mu_s_per_cm: float, g: float, *, photons: int = 200_000,
                      seed: int = 0, threads: int | None = None) -> Simulated:
    """Simulate the sample of ``inst`` and return its sphere readings with Monte Carlo standard errors.

    The two detector totals come from one simulation and are correlated; the readings' standard errors here
    treat them as independent (each reading depends mainly on one of them), which is what the forward check uses.
    """
    res = simulate(slab_scene(inst, mu_a_per_cm, mu_s_per_cm, g, photons=photons, seed=seed), threads=threads)
    r, t = res.detectors["R_port"], res.detectors["T_port"]
    _, _, uru, utu = adding_doubling(inst, mu_a_per_cm, mu_s_per_cm, g)
    ru, tu = unscattered(inst.n_sample, inst.n_slide, (mu_a_per_cm + mu_s_per_cm) * inst.thickness_mm / 10.0)
    m_r, m_t = readings(inst, r.total, t.total, uru, utu, ru, tu)
    drr, drt, dtr, dtt = readings_jacobian(inst, r.total, t.total, uru, utu, ru, tu)
    return Simulated(ur1=r.total, ur1_se=r.total_stderr, ut1=t.total, ut1_se=t.total_stderr, uru=uru, utu=utu,
                     ru=float(ru), tu=float(tu), m_r=float(m_r),
                     m_r_se=float(np.hypot(drr * r.total_stderr, drt * t.total_stderr)), m_t=float(m_t),
                     m_t_se=float(np.hypot(dtr * r.total_stderr, dtt * t.total_stderr)), m_u=float(tu),
                     photons=res.provenance.photons, seed=seed)
