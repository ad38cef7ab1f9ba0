"""Integrating-sphere readings from the sample's reflectances and transmittances, as IAD computes them.

The equations are those of Prahl's iad v4-0-0 (https://github.com/scottprahl/iad, MIT licence), function
``Calculate_Distance_With_Corrections`` and ``Gain`` in ``src/iad_calc.c``, after Pickering et al., "Double-
integrating-sphere system for measuring the optical properties of tissue", Appl. Opt. 32:399 (1993), for the
substitution (single-beam) method with IAD's defaults: baffles in both spheres, detector reflectance 0, no light
hitting the sphere wall first (``f_r = 0``), all unscattered light collected (``-c 1 -C 1``), and a transmittance
standard of 1 (the open port). Port fractions are ``a = (d_port / 2 d_sphere)^2``.

Inputs are the sample's total reflectance and transmittance for the collimated beam *that reach the sample port*
(``ur1``, ``ut1``: the unscattered parts ``ru``, ``tu`` included), and its total reflectance for diffuse light
``uru`` (the sphere wall illuminates the sample diffusely). IAD subtracts Monte Carlo estimates of the light lost
beyond the port from ``ur1``, ``ut1`` and ``uru``; here the simulation counts only the light inside the port, so
no such correction is applied to ``ur1`` and ``ut1`` (``uru`` is the adding-doubling value, see
:mod:`simulator.sphere.forward`).

One sphere (``num_spheres = 1``), with ``G(r_s, r_t) = 1 / (1 - (r_w + (a_t / a_w) r_t) (a_w + (1 - a_t) a_s r_s))``
(baffled gain, detector reflectance 0)::

    M_R = r_std * G(uru) / G(r_std) * (r_w (1 - a_t) (ur1 - ru) + r_w ru) / r_std
    M_T = G_t(uru, r_3) / G_t(0, r_3) * (r_3 tu + (r_w (1 - a_t) + r_3 a_t) (ut1 - tu))

with ``r_3 = r_w`` when the transmittance sphere has no third port and ``r_3 = 1`` (its standard) otherwise.
No sphere: ``M_R = ur1``, ``M_T = ut1``. Two spheres: IAD's ``Two_Sphere_R`` / ``Two_Sphere_T``.
"""

from __future__ import annotations

import numpy as np

from .rxt import Instrument, Sphere

R_DETECTOR = 0.0
"""IAD's default detector reflectance (``Initialize_Measure``)."""
R_STD_T = 1.0
"""IAD's default transmittance standard (``Initialize_Measure``)."""


def gain(sphere: Sphere, r_sample, r_third):
    """IAD's ``Gain`` of a baffled sphere (detector reflectance 0): light multiplied by the wall's reflections."""
    a_s, a_t, a_d, a_w, r_w = sphere.a_sample, sphere.a_third, sphere.a_detector, sphere.a_wall, sphere.r_wall
    inv = (r_w + (a_t / a_w) * r_third) * (a_w + (1 - a_t) * (a_d * R_DETECTOR + a_s * r_sample))
    return 1.0 / (1.0 - inv)


def _r_third_t(sphere: Sphere) -> float:
    return sphere.r_wall if sphere.a_third == 0 else R_STD_T


def one_sphere(inst: Instrument, ur1, ut1, uru, ru, tu):
    """(M_R, M_T) of a single-sphere substitution measurement (IAD's case 1, no lost-light terms)."""
    rs, ts = inst.r_sphere, inst.t_sphere
    r_first = rs.r_wall * (1 - rs.a_third)
    p_std = gain(rs, inst.r_std, 0.0) * inst.r_std
    p = gain(rs, uru, 0.0) * (r_first * np.maximum(ur1 - ru, 0.0) + rs.r_wall * ru)
    m_r = inst.r_std * p / p_std
    r3 = _r_third_t(ts)
    r_first_t = ts.r_wall * (1 - ts.a_third) + r3 * ts.a_third
    m_t = (r3 * tu + r_first_t * np.maximum(ut1 - tu, 0.0)) * gain(ts, uru, r3) / gain(ts, 0.0, r3)
    return m_r, m_t


def _gain_11_22(inst: Instrument, uru, utu):
    rs, ts = inst.r_sphere, inst.t_sphere
    g = gain(rs, uru, 0.0)
    gp = gain(ts, uru, 0.0)
    den = 1 - rs.a_sample * ts.a_sample * rs.a_wall * ts.a_wall * (1 - rs.a_third) * (1 - ts.a_third) * g * gp \
        * utu * utu
    return g / den, gp / den, g, gp


def _two_sphere_r(inst: Instrument, ur1, uru, ut1, utu):
    rs, ts = inst.r_sphere, inst.t_sphere
    g11, _, _, gp = _gain_11_22(inst, uru, utu)
    x = rs.a_detector * (1 - rs.a_third) * rs.r_wall * g11
    return x * (ur1 + ts.a_sample * (1 - ts.a_third) * ts.r_wall * ut1 * utu * gp)


def _two_sphere_t(inst: Instrument, ur1, uru, ut1, utu):
    rs, ts = inst.r_sphere, inst.t_sphere
    _, g22, g, _ = _gain_11_22(inst, uru, utu)
    x = ts.a_detector * (1 - ts.a_third) * ts.r_wall * g22
    return x * (ut1 + (1 - rs.a_third) * rs.r_wall * rs.a_sample * utu * ur1 * g)


def two_sphere(inst: Instrument, ur1, ut1, uru, utu):
    """(M_R, M_T) of a double-sphere measurement (IAD's case 2, ``f_r = 0``, no lost-light terms)."""
    r0 = _two_sphere_r(inst, 0.0, 0.0, 0.0, 0.0)
    t0 = _two_sphere_t(inst, 0.0, 0.0, 0.0, 0.0)
    m_r = inst.r_std * (_two_sphere_r(inst, ur1, uru, ut1, utu) - r0) / (
        _two_sphere_r(inst, inst.r_std, inst.r_std, 0.0, 0.0) - r0)
    m_t = (_two_sphere_t(inst, ur1, uru, ut1, utu) - t0) / (_two_sphere_t(inst, 0.0, 0.0, 1.0, 1.0) - t0)
    return m_r, m_t


def readings(inst: Instrument, ur1, ut1, uru, utu, ru, tu):
    """(M_R, M_T) for the file's number of spheres (arrays broadcast)."""
    if inst.num_spheres == 0:
        return np.asarray(ur1, dtype=float), np.asarray(ut1, dtype=float)
    if inst.num_spheres == 1:
        return one_sphere(inst, ur1, ut1, uru, ru, tu)
    return two_sphere(inst, ur1, ut1, uru, utu)


def readings_jacobian(inst: Instrument, ur1, ut1, uru, utu, ru, tu, eps: float = 1e-6):
    """d(M_R, M_T)/d(ur1, ut1): the readings are linear in ur1 and ut1 at fixed uru, so this is exact up to the
    finite difference; it carries the Monte Carlo standard errors of ur1 and ut1 into the readings."""
    mr0, mt0 = readings(inst, ur1, ut1, uru, utu, ru, tu)
    mr1, mt1 = readings(inst, ur1 + eps, ut1, uru, utu, ru, tu)
    mr2, mt2 = readings(inst, ur1, ut1 + eps, uru, utu, ru, tu)
    return (mr1 - mr0) / eps, (mr2 - mr0) / eps, (mt1 - mt0) / eps, (mt2 - mt0) / eps


def unscattered(n_sample: float, n_slide: float, b):
    """Unscattered reflectance and transmittance ``(Ru, Tu)`` of a slab of optical thickness ``b`` between
    non-absorbing slides in air at normal incidence; incoherent sums of the multiple reflections, as IAD's
    ``Sp_mu_RT`` (``src/iad_util.c``/``ad_frsnl.c``) with non-absorbing slides.

    Each boundary (air|slide|sample) has the two-interface reflectance
    ``R_b = r1 + (1 - r1)^2 r2 / (1 - r1 r2)`` with Fresnel ``r1 = ((n_g - 1)/(n_g + 1))^2`` and
    ``r2 = ((n - n_g)/(n + n_g))^2``; the slab then gives ``Ru = R_b + (1 - R_b)^2 R_b t^2 / (1 - R_b^2 t^2)`` and
    ``Tu = (1 - R_b)^2 t / (1 - R_b^2 t^2)`` with ``t = exp(-b)``.
    """
    r1 = ((n_slide - 1.0) / (n_slide + 1.0)) ** 2
    r2 = ((n_sample - n_slide) / (n_sample + n_slide)) ** 2
    rb = r1 + (1 - r1) ** 2 * r2 / (1 - r1 * r2)
    t = np.exp(-np.asarray(b, dtype=float))
    den = 1 - rb * rb * t * t
    return rb + (1 - rb) ** 2 * rb * t * t / den, (1 - rb) ** 2 * t / den
