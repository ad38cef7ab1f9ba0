"""The scene model: the one validated boundary between users and the kernels.

A scene is JSON (or a dict) validated by :class:`Scene` (pydantic v2, ``extra="forbid"``, no NaN or infinity,
units in field names) and then lowered once to kernel arrays by :func:`simulator.lower.lower_scene`.

Coordinates and units
---------------------
Lengths in cm, wavelengths in nm, coefficients in cm^-1, concentrations in mol/L, molar extinction in
M^-1 cm^-1 (decadic: A = epsilon c l, mu_a = ln(10) epsilon c).

* ``slab``: the turbid medium fills ``0 <= z <= thickness_cm`` and is laterally infinite; light enters through
  the "top" face (the plane z = 0, or z = -slide thickness with slides) travelling towards +z, as in MCML; the
  "bottom" face is the plane z = thickness_cm (+ slide thickness).
* ``cuvette``: the inner (liquid) box is centred on the origin, ``|x| <= Lx/2`` etc.; the glass walls add
  ``wall_thickness_cm`` on every side; faces are named "-x", "+x", "-y", "+y", "-z", "+z" after their outward
  normals. Light enters through "-x" by default.

Detectors are face spectrometers (``kind`` "face", the default) or cameras (``kind`` "camera",
:class:`CameraDetector`, anywhere outside the outer surface; :mod:`simulator.camera`).

Points on faces (``source.position_cm``, ``detectors[].centre_cm``) are 3-vectors on the OUTER surface of that
face, or 2-vectors of the in-plane coordinates (the face's other two axes in x, y, z order: x, y for a slab face),
which validation turns into the 3-vector.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, field_validator, model_validator

# the decay limits and rule are the spectra database's, so a record's lifetime is valid in a scene by construction
from spectra_db.schemas import MAX_LIFETIME_COMPONENTS, MAX_LIFETIME_NS, check_decay

from .errors import flatten_validation_errors
from .solvents import SOLVENT_SCATTERING
from .spectral import integrate_bins

MAX_COEFFICIENT_PER_CM = 1e8
MAX_SPECTRUM_POINTS = 200_000
WAVELENGTH_RANGE_NM = (100.0, 100_000.0)
MAX_BINS = 100_000
MAX_PHOTONS = 10**13
SLAB_FACES = ("top", "bottom")
CUVETTE_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")
ON_FACE_TOLERANCE_CM = 1e-9
OUTSIDE_GRID_TOLERANCE = 1e-6
"""Largest fraction of a source or emission spectrum's area that may fall outside the spectral grid."""
MAX_TIME_BINS = 4096
"""Largest number of bins of one detector's time gate (``time_gate_ns``): 4096, as a TCSPC card's histogram; the
kernel holds 2 int64 counts per bin and chunk."""
MAX_TIME_BANDS = 64
"""Most emission bands of one detector's per-band time histograms (``time_bands_nm``)."""
MAX_TIME_BAND_CELLS = 2**16
"""Most time bins x bands of one detector's per-band histograms: the kernel holds 2 int64 counts per cell and chunk
in flight (at most 1 MiB per detector and chunk; 16 bytes per cell)."""
MAX_MODULATION_FREQUENCIES = 64
MAX_IRF_POINTS = 100_000
SPEED_OF_LIGHT_CM_PER_NS = 29.9792458
"""c in vacuum (cm/ns); a packet's time advances by path length x n / c."""


def _is_none(value: Any) -> bool:
    """``exclude_if`` of the instrument-model fields: left out of dumps when absent, so the scenes that do not use
    them keep their JSON and ``scene_sha256``."""
    return value is None


def _is_cpu(value: Any) -> bool:
    """``exclude_if`` of ``Scene.device``: left out of dumps at its default, ``"cpu"``."""
    return value == "cpu"


def _is_uniform(value: Any) -> bool:
    """``exclude_if`` of ``Scenery.band_allocation``: left out of dumps at its default, ``"uniform"``."""
    return value == "uniform"


def _is_false(value: Any) -> bool:
    """``exclude_if`` of the opt-in solvent-scattering flags: left out of dumps at their default."""
    return value is False


SPECTRUM_KEYS = ("extinction", "emission")
"""The inline spectra of a fluorophore; one named by ``dye`` without them is a reference still to be resolved."""


def has_references(data: dict) -> bool:
    """Whether a raw scene dict names a dye, a solvent or a detector responsivity that still has to be looked up."""
    return first_reference(data) is not None


def first_reference(data: dict) -> tuple[str, str] | None:
    """The field and id of the first unresolved dye, solvent or responsivity reference of a raw scene dict, or
    None."""
    dets = data.get("detectors")
    if isinstance(dets, list):
        for i, d in enumerate(dets):
            if isinstance(d, dict) and isinstance(d.get("responsivity"), str):
                return f"detectors.{i}.responsivity", d["responsivity"]
    medium = data.get("medium")
    if not isinstance(medium, dict):
        return None
    fls = medium.get("fluorophores")
    if isinstance(fls, list):
        for i, f in enumerate(fls):
            if isinstance(f, dict) and f.get("dye") is not None and not all(k in f for k in SPECTRUM_KEYS):
                return f"medium.fluorophores.{i}.dye", str(f["dye"])
    if medium.get("solvent") is not None and medium.get("solvent_absorption_per_cm") is None:
        return "medium.solvent", str(medium["solvent"])
    return None


class StrictModel(BaseModel):
    """Base model: unknown keys, NaN and infinity are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


Index = Annotated[float, Field(ge=1.0, le=5.0, description="Refractive index (real part), 1 to 5.")]
Coefficient = Annotated[float, Field(ge=0.0, le=MAX_COEFFICIENT_PER_CM)]
Vector3 = tuple[float, float, float]
FacePoint = tuple[float, float, float] | tuple[float, float]


def _check_wavelengths(w: list[float]) -> list[float]:
    a = np.asarray(w, dtype=float)
    if a.size < 2:
        raise ValueError("needs at least 2 points")
    if np.any(np.diff(a) <= 0):
        i = int(np.argmax(np.diff(a) <= 0))
        raise ValueError(f"must be strictly increasing (point {i + 1}: {a[i + 1]} after {a[i]})")
    lo, hi = WAVELENGTH_RANGE_NM
    if a[0] < lo or a[-1] > hi:
        raise ValueError(f"must lie within {lo:g}-{hi:g} nm")
    return w


def _check_finite_area(xp: list[float], fp: list[float], field: str, *, times_x: bool = False) -> None:
    """Reject a relative spectrum whose area (or, with ``times_x``, photon flux: power x wavelength) overflows
    double precision: its bin integrals, and so the sampling distribution, would be inf or NaN (values near the
    1e300 cap over ~1e5 nm, or near-coincident wavelengths whose slope overflows). Only the shape matters, so
    rescaling loses nothing."""
    if len(xp) != len(fp) or len(xp) < 2:
        return  # reported by the length checks
    with np.errstate(over="ignore", invalid="ignore"):
        _, total = integrate_bins(xp, fp, np.asarray([xp[0], xp[-1]], dtype=float), times_x=times_x)
    if not math.isfinite(total):
        what = "its photon flux (power x wavelength)" if times_x else "its area"
        raise ValueError(f"'{field}': {what} overflows double precision ({total}); rescale the values (only the "
                         "spectrum's shape matters)")


class _Tabulated(StrictModel):
    """Common checks of a tabulated function of wavelength: sorted, matching lengths."""

    wavelength_nm: Annotated[list[float], Field(max_length=MAX_SPECTRUM_POINTS)]

    values_field: ClassVar[str] = "values"

    @field_validator("wavelength_nm")
    @classmethod
    def _sorted(cls, v: list[float]) -> list[float]:
        return _check_wavelengths(v)

    @model_validator(mode="after")
    def _lengths(self):
        values = getattr(self, self.values_field)
        if len(values) != len(self.wavelength_nm):
            raise ValueError(
                f"'{self.values_field}' has {len(values)} values but 'wavelength_nm' has "
                f"{len(self.wavelength_nm)}"
            )
        return self

    def covers(self, lo_nm: float, hi_nm: float) -> bool:
        """Whether the tabulated range includes ``[lo_nm, hi_nm]``."""
        return self.wavelength_nm[0] <= lo_nm + 1e-9 and self.wavelength_nm[-1] >= hi_nm - 1e-9

    def at(self, wavelength_nm: np.ndarray, *, outside: float | None = None) -> np.ndarray:
        """Linear interpolation at ``wavelength_nm``; ``outside`` (if given) beyond the tabulated range."""
        v = np.interp(wavelength_nm, self.wavelength_nm, getattr(self, self.values_field), left=outside,
                      right=outside)
        return v


class CoefficientSpectrum(_Tabulated):
    """A non-negative coefficient tabulated against wavelength (linear interpolation between points)."""

    values: Annotated[list[Coefficient], Field(max_length=MAX_SPECTRUM_POINTS)]


class AnisotropySpectrum(_Tabulated):
    """Henyey-Greenstein anisotropy g tabulated against wavelength."""

    values: Annotated[list[Annotated[float, Field(gt=-1.0, lt=1.0)]], Field(max_length=MAX_SPECTRUM_POINTS)]


class PowerLaw(StrictModel):
    """Scattering coefficient ``mu_s(lambda) = at_500nm_per_cm * (lambda / 500 nm) ** (-power)``."""

    at_500nm_per_cm: Coefficient
    power: Annotated[float, Field(ge=-10.0, le=10.0)]

    def at(self, wavelength_nm: np.ndarray) -> np.ndarray:
        """Evaluate at ``wavelength_nm`` (cm^-1)."""
        return self.at_500nm_per_cm * (np.asarray(wavelength_nm, dtype=float) / 500.0) ** (-self.power)


class ExtinctionSpectrum(_Tabulated):
    """Decadic molar extinction coefficient (M^-1 cm^-1); zero outside the tabulated range."""

    values_field: ClassVar[str] = "per_M_per_cm"
    per_M_per_cm: Annotated[list[Annotated[float, Field(ge=0.0, le=1e7)]], Field(max_length=MAX_SPECTRUM_POINTS)]


class EmissionSpectrum(_Tabulated):
    """Relative emission spectrum in photons per nm (any scale); zero outside the tabulated range."""

    values_field: ClassVar[str] = "relative"
    relative: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]], Field(max_length=MAX_SPECTRUM_POINTS)]

    @model_validator(mode="after")
    def _positive(self):
        if not any(v > 0 for v in self.relative):
            raise ValueError("'relative' must have at least one positive value")
        _check_finite_area(self.wavelength_nm, self.relative, "relative")
        return self


class SourceSpectrum(_Tabulated):
    """Relative spectrum of the light source (linear interpolation; zero outside the tabulated range).

    ``quantity`` says whether ``values`` are spectral photon flux ("photon", default) or spectral power
    ("power"); power is converted to photons by multiplying by wavelength.
    """

    values: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]], Field(max_length=MAX_SPECTRUM_POINTS)]
    quantity: Literal["photon", "power"] = "photon"

    @model_validator(mode="after")
    def _positive(self):
        if not any(v > 0 for v in self.values):
            raise ValueError("'values' must have at least one positive value")
        _check_finite_area(self.wavelength_nm, self.values, "values")
        if self.quantity == "power":
            _check_finite_area(self.wavelength_nm, self.values, "values", times_x=True)
        return self


def _number_or_table(value) -> str:
    if isinstance(value, dict) or isinstance(value, BaseModel):
        keys = value.keys() if isinstance(value, dict) else type(value).model_fields
        return "power_law" if "at_500nm_per_cm" in keys else "spectrum"
    return "number"


UNION_TAGS = ("number", "spectrum", "power_law", "face_detector", "camera", "record_id")
"""Tags of the number-or-spectrum unions; they appear in validation error locations and are dropped there."""

CoefficientField = Annotated[
    Annotated[Coefficient, Tag("number")] | Annotated[CoefficientSpectrum, Tag("spectrum")],
    Discriminator(_number_or_table),
]
ScatteringField = Annotated[
    Annotated[Coefficient, Tag("number")]
    | Annotated[CoefficientSpectrum, Tag("spectrum")]
    | Annotated[PowerLaw, Tag("power_law")],
    Discriminator(_number_or_table),
]
AnisotropyField = Annotated[
    Annotated[Annotated[float, Field(gt=-1.0, lt=1.0)], Tag("number")] | Annotated[AnisotropySpectrum, Tag("spectrum")],
    Discriminator(_number_or_table),
]


class Parafac(StrictModel):
    """A fluorophore given as a PARAFAC component (drEEM / staRdom / eemR): its excitation and emission loadings
    (any scale, >= 0) and one scale of the excitation loading: the molar extinction at its maximum
    (``peak_extinction_per_M_per_cm``) or the component's absorbance over 1 cm at its maximum in this sample
    (``peak_absorbance``, its share of the sample's measured absorbance). The fluorophore's ``extinction`` is then
    ``loading / max(loading)`` times the peak extinction (``peak_absorbance / concentration_M`` for the second),
    and its ``emission`` the emission loading; validation writes both inline (docs/eem.md)."""

    excitation_nm: Annotated[list[float], Field(min_length=2, max_length=MAX_SPECTRUM_POINTS)]
    excitation_loading: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]],
                                  Field(max_length=MAX_SPECTRUM_POINTS)]
    emission_nm: Annotated[list[float], Field(min_length=2, max_length=MAX_SPECTRUM_POINTS)]
    emission_loading: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]], Field(max_length=MAX_SPECTRUM_POINTS)]
    peak_extinction_per_M_per_cm: Annotated[float, Field(gt=0.0, le=1e7)] | None = Field(None, exclude_if=_is_none)
    peak_absorbance: Annotated[float, Field(gt=0.0, le=100.0)] | None = Field(None, exclude_if=_is_none)

    @field_validator("excitation_nm", "emission_nm")
    @classmethod
    def _sorted(cls, v: list[float]) -> list[float]:
        return _check_wavelengths(v)

    @model_validator(mode="after")
    def _consistent(self):
        for side in ("excitation", "emission"):
            w, v = getattr(self, f"{side}_nm"), getattr(self, f"{side}_loading")
            if len(w) != len(v):
                raise ValueError(f"{side}_loading has {len(v)} values but parafac.{side}_nm has {len(w)}")
            if not any(x > 0 for x in v):
                raise ValueError(f"{side}_loading must have at least one positive value")
        if (self.peak_extinction_per_M_per_cm is None) == (self.peak_absorbance is None):
            raise ValueError("give exactly one scale, 'peak_extinction_per_M_per_cm' or 'peak_absorbance'")
        return self

    def spectra(self, concentration_M: float) -> dict[str, dict[str, list[float]]]:
        """The fluorophore's ``extinction`` and ``emission`` (raw dicts)."""
        load = np.asarray(self.excitation_loading, dtype=float)
        if self.peak_extinction_per_M_per_cm is not None:
            peak = self.peak_extinction_per_M_per_cm
        else:
            if concentration_M <= 0:
                raise ValueError("parafac.peak_absorbance needs concentration_M > 0 (the extinction is "
                                 "peak_absorbance / concentration_M)")
            assert self.peak_absorbance is not None  # exactly one scale (validated)
            peak = self.peak_absorbance / concentration_M
        if peak > 1e7:
            raise ValueError(f"parafac: the peak extinction {peak:g} M^-1 cm^-1 exceeds 1e7; raise concentration_M")
        return {"extinction": {"wavelength_nm": list(self.excitation_nm),
                               "per_M_per_cm": (load / load.max() * peak).tolist()},
                "emission": {"wavelength_nm": list(self.emission_nm), "relative": list(self.emission_loading)}}


class Fluorophore(StrictModel):
    """A fluorescent species: concentration, quantum yield, extinction and emission spectra.

    Given as ``{"dye": ID, "concentration_M": c}`` (optionally ``dye_version``, ``quantum_yield``,
    ``extinction_peak_per_M_per_cm``, ``name``), the rest is filled in from the spectra database before
    validation (:mod:`simulator.resolve`); ``extinction_peak_per_M_per_cm`` then rescales the extinction spectrum
    so that its value at the record's peak wavelength is the given one. Given with ``parafac`` (a PARAFAC
    component, :class:`Parafac`) and no spectra, the spectra are derived from its loadings.
    """

    @model_validator(mode="before")
    @classmethod
    def _from_parafac(cls, data):
        if isinstance(data, dict) and isinstance(data.get("parafac"), dict) and \
                not any(k in data for k in SPECTRUM_KEYS):
            try:
                comp = Parafac.model_validate(data["parafac"])
            except ValidationError as exc:
                # reported here with its path below 'parafac' (the spectra it would give are missing otherwise)
                raise ValueError("; ".join(f"parafac.{p.line}" if p.field else f"parafac: {p.message}"
                                           for p in flatten_validation_errors(exc))) from None
            conc = data.get("concentration_M")
            data = {**data, **comp.spectra(float(conc) if isinstance(conc, (int, float)) else 0.0)}
        return data

    name: Annotated[str, Field(min_length=1, max_length=200)]
    concentration_M: Annotated[float, Field(ge=0.0, le=10.0)]
    quantum_yield: Annotated[float, Field(ge=0.0, le=1.0)]
    extinction: ExtinctionSpectrum
    emission: EmissionSpectrum
    dye: Annotated[str, Field(min_length=1, max_length=100)] | None = None
    dye_version: Annotated[int, Field(ge=1)] | None = None
    extinction_peak_per_M_per_cm: Annotated[float, Field(gt=0.0, le=1e7)] | None = None
    parafac: Parafac | None = Field(None, exclude_if=_is_none)
    """The PARAFAC component the spectra were derived from (left out of dumps when absent)."""
    # ---- time-resolved fluorescence (docs/time.md); absent from dumps when not given
    lifetime_ns: Annotated[float, Field(gt=0.0, le=MAX_LIFETIME_NS)] | None = Field(None, exclude_if=_is_none)
    """Mono-exponential fluorescence lifetime (ns): the emission delay after an absorption is exponential with this
    mean. Used only when the scene has time tallies (a detector's ``time_gate_ns`` or ``max_time_ns``); without a
    lifetime the emission is prompt (0 ns)."""
    lifetimes_ns: Annotated[list[Annotated[float, Field(gt=0.0, le=MAX_LIFETIME_NS)]],
                            Field(min_length=1, max_length=MAX_LIFETIME_COMPONENTS)] | None = Field(
        None, exclude_if=_is_none)
    """Multi-exponential decay: the lifetimes tau_i (ns) of ``I(t) = sum_i a_i exp(-t / tau_i)`` with the
    pre-exponential ``amplitudes`` a_i (summing to 1). The delay is drawn from component i with probability
    a_i tau_i / sum_j a_j tau_j (its fractional intensity), then exponentially with mean tau_i."""
    amplitudes: Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]],
                          Field(min_length=1, max_length=MAX_LIFETIME_COMPONENTS)] | None = Field(
        None, exclude_if=_is_none)
    """Pre-exponential amplitudes a_i of ``lifetimes_ns`` (amplitude-weighted convention, not intensity
    fractions); they must sum to 1."""

    @model_validator(mode="after")
    def _decay(self):
        check_decay(self.lifetime_ns, self.lifetimes_ns, self.amplitudes)
        return self

    def decay_components(self) -> tuple[list[float], list[float]]:
        """Lifetimes (ns) and sampling probabilities (fractional intensities a_i tau_i / sum a_j tau_j) of the
        emission delay; ``([], [])`` for prompt emission."""
        if self.lifetime_ns is not None:
            return [self.lifetime_ns], [1.0]
        if self.lifetimes_ns is None or self.amplitudes is None:
            return [], []
        w = [a * t for a, t in zip(self.amplitudes, self.lifetimes_ns, strict=True)]
        total = math.fsum(w)
        return list(self.lifetimes_ns), [x / total for x in w]


class Medium(StrictModel):
    """The turbid, possibly fluorescent, medium inside the slab or cuvette."""

    absorption_per_cm: CoefficientField = 0.0
    scattering_per_cm: ScatteringField = 0.0
    anisotropy: AnisotropyField = 0.0
    fluorophores: Annotated[list[Fluorophore], Field(max_length=64)] = []
    solvent: Annotated[str, Field(min_length=1, max_length=100)] | None = None
    """A solvent record of the spectra database: adds its absorption and sets ``geometry.n_medium`` if absent."""
    solvent_version: Annotated[int, Field(ge=1)] | None = None
    solvent_absorption_variant: Annotated[str, Field(min_length=1, max_length=100)] | None = None
    solvent_absorption_per_cm: CoefficientSpectrum | None = None
    """Filled in from the database (resampled onto the grid); added to ``absorption_per_cm``."""
    raman: Literal[False, True, "auto"] = Field(False, exclude_if=_is_false)
    """The solvent's Raman scattering (simulator/solvents.py; docs/instrument.md section 7): ``false`` (default:
    not modelled; the plan reports its estimated share), ``true``, or ``"auto"`` (modelled when the planner's
    estimate of its share of the detected light exceeds a quarter of the target error). Needs ``solvent`` to name
    a solvent with a Raman band (water). Left out of dumps when false."""
    solvent_scattering: bool = Field(False, exclude_if=_is_false)
    """The solvent's molecular (Rayleigh) scattering (Morel 1974 for water): phase function ``1 + a cos^2``.
    Left out of dumps when false."""

    @model_validator(mode="after")
    def _unique_names(self):
        names = [f.name for f in self.fluorophores]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"fluorophores: names must be unique; repeated: {sorted(dup)}")
        return self


class Slides(StrictModel):
    """Non-absorbing, non-scattering glass slides on both faces of a slab (as in adding-doubling)."""

    thickness_cm: Annotated[float, Field(gt=0.0, le=100.0)]
    n: Index


class SlabGeometry(StrictModel):
    """A laterally infinite slab between two ambient media."""

    kind: Literal["slab"]
    thickness_cm: Annotated[float, Field(gt=0.0, le=1e3)]
    n_medium: Index | None = None
    n_above: Index = 1.0
    n_below: Index = 1.0
    slides: Slides | None = None

    faces: ClassVar[tuple[str, ...]] = SLAB_FACES
    entry_face: ClassVar[str] = "top"
    """Default face where light enters."""


class CuvetteGeometry(StrictModel):
    """A rectangular glass box holding the medium; walls of equal thickness on all six sides."""

    kind: Literal["cuvette"]
    inner_size_cm: tuple[
        Annotated[float, Field(gt=0.0, le=1e3)],
        Annotated[float, Field(gt=0.0, le=1e3)],
        Annotated[float, Field(gt=0.0, le=1e3)],
    ]
    wall_thickness_cm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    n_wall: Index = 1.5
    n_medium: Index | None = None
    n_outside: Index = 1.0

    faces: ClassVar[tuple[str, ...]] = CUVETTE_FACES
    entry_face: ClassVar[str] = "-x"
    """Default face where light enters."""


Geometry = Annotated[SlabGeometry | CuvetteGeometry, Field(discriminator="kind")]


class Source(StrictModel):
    """A collimated source: a pencil beam, or a uniform (top-hat) circular beam of ``radius_cm``.

    The beam enters through ``face`` (default: the entry face). ``position_cm`` is the point where the beam axis
    meets the outer surface of that face (default: the face centre); ``direction`` is the propagation direction
    (normalised here; default: along the inward normal). The beam's disk is perpendicular to ``direction``.
    """

    kind: Literal["pencil", "beam"]
    wavelength_nm: Annotated[float, Field(ge=WAVELENGTH_RANGE_NM[0], le=WAVELENGTH_RANGE_NM[1])] | None = None
    spectrum: SourceSpectrum | None = None
    radius_cm: Annotated[float, Field(gt=0.0, le=1e3)] | None = None
    position_cm: FacePoint | None = None
    direction: Vector3 | None = None
    face: str | None = None
    bandpass_nm: Annotated[float, Field(gt=0.0, le=1e4)] | None = Field(None, exclude_if=_is_none)
    """Excitation monochromator: a triangular band of this FWHM (nm) centred on ``wavelength_nm`` instead of a
    line (:mod:`simulator.instrument`). Left out of dumps when absent."""

    @model_validator(mode="after")
    def _one_spectrum(self):
        if (self.wavelength_nm is None) == (self.spectrum is None):
            raise ValueError("give exactly one of 'wavelength_nm' (a line) or 'spectrum'")
        if self.bandpass_nm is not None and self.wavelength_nm is None:
            raise ValueError("source.bandpass_nm: needs 'wavelength_nm' (the band's centre); a 'spectrum' has its "
                             "own shape")
        if self.bandpass_nm is not None and self.wavelength_nm - self.bandpass_nm < WAVELENGTH_RANGE_NM[0]:
            raise ValueError(f"source.bandpass_nm {self.bandpass_nm:g}: the band reaches "
                             f"{self.wavelength_nm - self.bandpass_nm:g} nm, below {WAVELENGTH_RANGE_NM[0]:g} nm")
        if self.kind == "beam" and self.radius_cm is None:
            raise ValueError("a 'beam' source needs 'radius_cm' (> 0); use kind 'pencil' for a zero-width beam")
        if self.kind == "pencil" and self.radius_cm is not None:
            raise ValueError("a 'pencil' source has no 'radius_cm'; use kind 'beam'")
        if self.direction is not None:
            norm = math.sqrt(sum(c * c for c in self.direction))
            if not norm > 1e-12:
                raise ValueError("'direction' must be a non-zero vector")
            self.direction = tuple(c / norm for c in self.direction)
        return self


class ResponsivitySpectrum(_Tabulated):
    """Relative spectral responsivity of a detector (any scale; linear interpolation; must cover the grid)."""

    values: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]], Field(max_length=MAX_SPECTRUM_POINTS)]
    record: Annotated[str, Field(min_length=1, max_length=100)] | None = Field(None, exclude_if=_is_none)
    """The spectra-database record it was resolved from (``responsivity: ID``), if any."""

    @model_validator(mode="after")
    def _positive(self):
        if not any(v > 0 for v in self.values):
            raise ValueError("'values' must have at least one positive value")
        return self


ResponsivityField = Annotated[
    Annotated[Annotated[str, Field(min_length=1, max_length=100)], Tag("record_id")]
    | Annotated[ResponsivitySpectrum, Tag("spectrum")],
    Discriminator(lambda v: "record_id" if isinstance(v, str) else "spectrum"),
]
"""A detector responsivity: a spectra-database record id (resolved before validation) or a spectrum."""


class View(StrictModel):
    """The field window of a detector's collection optics (right-angle or front-face viewing).

    A photon leaving the detector's face is recorded when its ray, traced back through the wall into the liquid
    (Snell's law at both interfaces), crosses the plane through ``centre_cm`` parallel to the face inside the
    rectangle ``window_cm`` (its sides along the face's two in-plane axes, in x, y, z order). ``centre_cm``
    defaults to the centre of the liquid.
    """

    window_cm: tuple[Annotated[float, Field(gt=0.0, le=1e3)], Annotated[float, Field(gt=0.0, le=1e3)]]
    centre_cm: Vector3 | None = Field(None, exclude_if=_is_none)


class CollectionAxis(StrictModel):
    """An oblique collection axis (front-face geometries): the axis of a detector's acceptance cone, in the ambient,
    tilted by ``tilt_deg`` from the face's outward normal towards the face's in-plane direction ``toward``
    (``"+y"`` for an x face, say). Without it the cone is about the normal (right-angle viewing)."""

    tilt_deg: Annotated[float, Field(ge=0.0, lt=90.0)]
    toward: Literal["+x", "-x", "+y", "-y", "+z", "-z"]


class TimeGate(StrictModel):
    """Time bins ``[start + k step, start + (k + 1) step)`` (ns) from ``start`` to ``stop`` (at most
    :data:`MAX_TIME_BINS`; ``stop - start`` is rounded up to whole steps)."""

    start: Annotated[float, Field(ge=0.0, le=1e7)] = 0.0
    stop: Annotated[float, Field(gt=0.0, le=1e7)]
    step: Annotated[float, Field(gt=0.0, le=1e7)]

    @model_validator(mode="after")
    def _bins(self):
        if not self.stop > self.start:
            raise ValueError(f"stop: must exceed start ({self.stop:g} <= {self.start:g} ns)")
        n = (self.stop - self.start) / self.step
        if not n <= MAX_TIME_BINS * (1 + 1e-9):
            raise ValueError(f"step: the gate {self.start:g}-{self.stop:g} ns in steps of {self.step:g} ns has "
                             f"{math.ceil(n) if math.isfinite(n) else n} bins; at most {MAX_TIME_BINS} are allowed")
        return self

    @property
    def n_bins(self) -> int:
        """Number of time bins."""
        n = (self.stop - self.start) / self.step
        return max(1, min(MAX_TIME_BINS, math.ceil(n - 1e-9)))

    @property
    def centres_ns(self) -> np.ndarray:
        """Bin centres (ns)."""
        return self.start + self.step * (np.arange(self.n_bins) + 0.5)


class MeasuredIRF(StrictModel):
    """A measured instrument response function: counts at times (ns); linearly interpolated onto the gate's
    step and normalised to unit area."""

    time_ns: Annotated[list[Annotated[float, Field(ge=-1e4, le=1e4)]], Field(min_length=2, max_length=MAX_IRF_POINTS)]
    counts: Annotated[list[Annotated[float, Field(ge=0.0, le=1e300)]], Field(min_length=2, max_length=MAX_IRF_POINTS)]

    @model_validator(mode="after")
    def _shape(self):
        if len(self.counts) != len(self.time_ns):
            raise ValueError(f"counts: {len(self.counts)} values but time_ns has {len(self.time_ns)}")
        if any(b <= a for a, b in zip(self.time_ns, self.time_ns[1:], strict=False)):
            raise ValueError("time_ns: must be strictly increasing")
        if not any(c > 0 for c in self.counts):
            raise ValueError("counts: must have at least one positive value")
        return self


class Detector(StrictModel):
    """Counts photons leaving the outer surface of ``face`` inside a circular aperture and an acceptance cone."""

    kind: Literal["face"] = Field("face", exclude=True)
    """A face spectrometer (the default kind). Left out of dumps, so scene hashes of scenes without cameras are
    those of the scenes before cameras existed, and a dumped scene reads back as the same scene."""
    name: Annotated[str, Field(min_length=1, max_length=200)]
    face: str
    aperture_radius_cm: Annotated[float, Field(gt=0.0, le=1e6)] | None = None
    acceptance_half_angle_deg: Annotated[float, Field(gt=0.0, le=90.0)] = 90.0
    centre_cm: FacePoint | None = None
    # ---- instrument model (simulator/instrument.py, docs/instrument.md); absent from dumps when not given
    bandpass_nm: Annotated[float, Field(gt=0.0, le=1e5)] | None = Field(None, exclude_if=_is_none)
    """Emission monochromator: FWHM (nm) of its triangular slit function; adds ``recorded_photons_per_nm``."""
    responsivity: ResponsivityField | None = Field(None, exclude_if=_is_none)
    """Relative spectral responsivity of the detector (a spectrum, or the id of a spectra-database record with an
    emission correction curve, resolved to a spectrum before validation); adds ``recorded_photons_per_nm``."""
    view: View | None = Field(None, exclude_if=_is_none)
    """Viewing optics: only light whose ray, traced back into the liquid, crosses this field window is recorded."""
    axis: CollectionAxis | None = Field(None, exclude_if=_is_none)
    """Oblique collection axis: the acceptance cone is about this axis instead of the face normal (front-face
    30 / 60 degree geometries; docs/instrument.md). Left out of dumps when absent."""
    raman_units: bool = Field(False, exclude_if=_is_false)
    """Also report the spectrum in Raman units (Lawaetz & Stedmon 2009): divided by the simulated water Raman peak
    area (350 nm excitation, 381-426 nm) of this detector in the same cuvette and instrument
    (:func:`simulator.api.raman_reference`). Left out of dumps when false."""
    # ---- time-resolved detection (docs/time.md); absent from dumps when not given
    time_gate_ns: TimeGate | None = Field(None, exclude_if=_is_none)
    """Histogram of the detected photons' arrival times (TCSPC): band-integrated counts per time bin, total and
    fluorescence, in the result's ``time_ns``, ``time_photons`` and ``time_fluorescence_photons``."""
    irf_fwhm_ns: Annotated[float, Field(gt=0.0, le=1e4)] | None = Field(None, exclude_if=_is_none)
    """Gaussian instrument response of this FWHM (ns): adds the histograms convolved with it (``*_irf``)."""
    irf: MeasuredIRF | None = Field(None, exclude_if=_is_none)
    """A measured instrument response (time, counts): adds the histograms convolved with it (``*_irf``)."""
    modulation_mhz: Annotated[list[Annotated[float, Field(gt=0.0, le=1e5)]],
                              Field(min_length=1, max_length=MAX_MODULATION_FREQUENCIES)] | None = Field(
        None, exclude_if=_is_none)
    """Frequency-domain results at these modulation frequencies (MHz): phase and modulation of the detected
    light's time histogram (``frequency_domain`` of the result)."""

    time_bands_nm: Annotated[list[tuple[Annotated[float, Field(ge=0.0)], Annotated[float, Field(ge=0.0)]]],
                             Field(min_length=1, max_length=MAX_TIME_BANDS)] | None = Field(None, exclude_if=_is_none)
    """Per-band time histograms (opt-in): ``[[lo, hi], ...]`` nm, increasing and not overlapping; a photon counts in
    the band holding its spectral bin's centre (``lo <= centre < hi``). Adds ``time_band_photons`` and
    ``time_band_fluorescence_photons`` (bands x time bins). Memory: 16 bytes per band x time bin per chunk in
    flight, at most :data:`MAX_TIME_BAND_CELLS` cells."""

    @model_validator(mode="after")
    def _time_options(self):
        if self.time_gate_ns is None:
            for f in ("irf_fwhm_ns", "irf", "modulation_mhz", "time_bands_nm"):
                if getattr(self, f) is not None:
                    raise ValueError(f"{f}: needs 'time_gate_ns' (the time histogram it applies to)")
        if self.irf_fwhm_ns is not None and self.irf is not None:
            raise ValueError("irf: give either 'irf_fwhm_ns' (a Gaussian) or 'irf' (measured), not both")
        bands = self.time_bands_nm
        if bands is not None and self.time_gate_ns is not None:
            for i, (lo, hi) in enumerate(bands):
                if not hi > lo:
                    raise ValueError(f"time_bands_nm: band {i} is [{lo:g}, {hi:g}] nm; hi must exceed lo")
                if i and lo < bands[i - 1][1]:
                    raise ValueError(f"time_bands_nm: band {i} starts at {lo:g} nm, inside band {i - 1} (ending at "
                                     f"{bands[i - 1][1]:g} nm); bands must increase and not overlap")
            cells = len(bands) * self.time_gate_ns.n_bins
            if cells > MAX_TIME_BAND_CELLS:
                raise ValueError(f"time_bands_nm: {len(bands)} bands x {self.time_gate_ns.n_bins} time bins = {cells} "
                                 f"cells; at most {MAX_TIME_BAND_CELLS} ({16 * MAX_TIME_BAND_CELLS // 2**20} MiB per "
                                 "chunk) are allowed")
        return self

    def time_band_of(self, centres_nm: np.ndarray) -> np.ndarray:
        """The band index of each spectral bin (by its centre, nm), -1 outside every band (``time_bands_nm``)."""
        out = np.full(centres_nm.shape, -1, dtype=np.int64)
        for i, (lo, hi) in enumerate(self.time_bands_nm or []):
            out[(centres_nm >= lo) & (centres_nm < hi)] = i
        return out


MAX_CAMERA_PIXELS_PER_SIDE = 1024
MAX_CAMERA_CELLS = 2**22
"""Largest pixels x spectral bands of one camera image (4 194 304: 2 x 32 MiB of integer counts)."""
MAX_CAMERAS = 8
MAX_CAMERA_EVENTS_PER_CHUNK = 2**22
"""Largest ``chunk_photons`` x number of cameras: the kernel holds one event slot per photon and camera per chunk."""


def _unit(v: tuple[float, ...]) -> tuple[float, float, float]:
    n = math.sqrt(sum(c * c for c in v))
    x, y, z = (c / n for c in v)
    return x, y, z


class CameraDetector(StrictModel):
    """A thin-lens camera focused on the scene's outer surfaces; records a spectral image (forward estimator).

    A photon leaving the outer surface at ``p`` in direction ``d`` is recorded when its straight ray in the ambient
    medium crosses the lens: the disk of radius ``lens_radius_cm`` centred on ``position_cm``, perpendicular to the
    view axis (``look_at_cm - position_cm``). Its pixel is the perspective projection of ``p`` through the lens
    centre (the image of ``p`` for a lens focused on ``p``: the surfaces are in focus at any distance). ``fov_deg``
    is the full horizontal field of view; the vertical one follows from the pixel aspect (square pixels).
    ``up`` (default +z, or +y when the view axis is along z) fixes the image's vertical. Spectra are recorded in
    bands of ``band_nm`` (rounded to a whole number of grid bins, at least one).
    """

    kind: Literal["camera"]
    name: Annotated[str, Field(min_length=1, max_length=200)]
    position_cm: Vector3
    look_at_cm: Vector3
    fov_deg: Annotated[float, Field(gt=0.0, lt=180.0)]
    pixels: tuple[Annotated[int, Field(ge=1, le=MAX_CAMERA_PIXELS_PER_SIDE)],
                  Annotated[int, Field(ge=1, le=MAX_CAMERA_PIXELS_PER_SIDE)]]
    """Image width and height in pixels."""
    lens_radius_cm: Annotated[float, Field(gt=0.0, le=1e3)] = 0.5
    up: Vector3 | None = None
    band_nm: Annotated[float, Field(gt=0.0, le=1e5)] = 10.0

    @model_validator(mode="after")
    def _axes(self):
        axis = tuple(b - a for a, b in zip(self.position_cm, self.look_at_cm, strict=False))
        if not math.sqrt(sum(c * c for c in axis)) > 1e-9:
            raise ValueError("look_at_cm must differ from position_cm (they define the view axis)")
        if self.up is not None:
            if not math.sqrt(sum(c * c for c in self.up)) > 1e-12:
                raise ValueError("up must be a non-zero vector")
            a, u = _unit(axis), _unit(self.up)
            if abs(sum(x * y for x, y in zip(a, u, strict=False))) > 1.0 - 1e-9:
                raise ValueError("up must not be parallel to the view axis (look_at_cm - position_cm)")
        return self

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit view axis (towards ``look_at_cm``), image right and image up vectors (right-handed)."""
        axis = np.asarray(_unit(tuple(b - a for a, b in zip(self.position_cm, self.look_at_cm, strict=False))))
        if self.up is not None:
            up = np.asarray(_unit(self.up))
        else:
            up = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 1.0 - 1e-9 else np.array([0.0, 1.0, 0.0])
        right = np.cross(axis, up)
        right /= np.linalg.norm(right)
        return axis, right, np.cross(right, axis)

    def tan_half_fov(self) -> tuple[float, float]:
        """Half-widths of the image in the plane at unit distance: horizontal, vertical."""
        tx = math.tan(math.radians(0.5 * self.fov_deg))
        return tx, tx * self.pixels[1] / self.pixels[0]


AnyDetector = Annotated[
    Annotated[Detector, Tag("face_detector")] | Annotated[CameraDetector, Tag("camera")],
    Discriminator(lambda v: "camera" if (v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None))
                  == "camera" else "face_detector"),
]
"""A face spectrometer (``kind`` "face", the default when ``kind`` is absent) or a camera (``kind`` "camera")."""


PATH_CAMERA_MIN_PER_PIXEL = 2
"""Fewest paths from each pixel of a camera with estimator ``path_fluorescence`` (its standard error needs two)."""


# ---------------------------------------------------------------------------------------------- scenery
MAX_SCENERY_RECTANGLES = 16
"""Largest number of surfaces plus area lights of a scene's ``scenery``."""
MAX_SAMPLES_PER_PIXEL = 65_536
MAX_RADIANCE = 1e12
"""Largest spectral radiance of a light (W sr^-1 m^-2 nm^-1 per W of the beam's power)."""


class RadianceSpectrum(_Tabulated):
    """A spectral radiance tabulated against wavelength (W sr^-1 m^-2 nm^-1 per W of the beam's power; linear
    interpolation, 0 outside the table)."""

    values: Annotated[list[Annotated[float, Field(ge=0.0, le=MAX_RADIANCE)]], Field(max_length=MAX_SPECTRUM_POINTS)]


class ReflectanceSpectrum(_Tabulated):
    """A diffuse reflectance (0 to 1) tabulated against wavelength (linear interpolation; the end values beyond
    the table)."""

    values: Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(max_length=MAX_SPECTRUM_POINTS)]


RadianceField = Annotated[
    Annotated[Annotated[float, Field(ge=0.0, le=MAX_RADIANCE)], Tag("number")]
    | Annotated[RadianceSpectrum, Tag("spectrum")],
    Discriminator(_number_or_table),
]
ReflectanceField = Annotated[
    Annotated[Annotated[float, Field(ge=0.0, le=1.0)], Tag("number")] | Annotated[ReflectanceSpectrum, Tag("spectrum")],
    Discriminator(_number_or_table),
]


def _nonzero(v: Vector3, what: str) -> Vector3:
    if not math.sqrt(sum(c * c for c in v)) > 1e-12:
        raise ValueError(f"{what} must be a non-zero vector")
    return v


class _Rectangle(StrictModel):
    """A rectangle (or, without ``size_cm``, an infinite plane) in the ambient medium: its centre, the normal of
    its front side, its width and height, and the in-plane direction of its height (``up``: default the
    projection of +z on the plane, or of +y when the normal is along z)."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    centre_cm: Vector3
    normal: Vector3
    size_cm: tuple[Annotated[float, Field(gt=0.0, le=1e6)], Annotated[float, Field(gt=0.0, le=1e6)]] | None = None
    up: Vector3 | None = None

    @model_validator(mode="after")
    def _frame_ok(self):
        _nonzero(self.normal, "normal")
        if self.up is not None:
            _nonzero(self.up, "up")
            n, u = _unit(self.normal), _unit(self.up)
            if abs(sum(x * y for x, y in zip(n, u, strict=True))) > 1.0 - 1e-9:
                raise ValueError("up must not be parallel to the normal")
        return self

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit normal, width direction and height direction (right-handed: width x height = normal)."""
        n = np.asarray(_unit(self.normal))
        if self.up is not None:
            up = np.asarray(_unit(self.up))
        else:
            up = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 1.0 - 1e-9 else np.array([0.0, 1.0, 0.0])
        up = up - np.dot(up, n) * n
        up /= np.linalg.norm(up)
        return n, np.cross(up, n), up


class Surface(_Rectangle):
    """A diffuse (Lambertian) rectangle or plane, a floor or a backdrop: both sides reflect ``reflectance``."""

    reflectance: ReflectanceField


class AreaLight(_Rectangle):
    """A rectangle that emits the uniform spectral radiance ``radiance`` from its front side (Lambertian); it is
    black on both sides otherwise."""

    size_cm: tuple[Annotated[float, Field(gt=0.0, le=1e6)], Annotated[float, Field(gt=0.0, le=1e6)]]
    radiance: RadianceField


class Environment(StrictModel):
    """A uniform environment: light of spectral radiance ``radiance`` arrives from every direction that reaches
    infinity."""

    radiance: RadianceField


class Scenery(StrictModel):
    """What the cameras see besides the cuvette and its beam: diffuse surfaces (a floor, a backdrop) and a dim
    light (a uniform environment and area lights). Rendered by camera paths (:mod:`simulator.kernels.camera_paths`)
    and added to the camera images of the beam; the beam's own light does not reach the surfaces in this model.

    Radiances are in W sr^-1 m^-2 nm^-1 per W of the beam's power, the units of the camera images."""

    surfaces: Annotated[list[Surface], Field(max_length=MAX_SCENERY_RECTANGLES)] = []
    environment: Environment | None = None
    area_lights: Annotated[list[AreaLight], Field(max_length=MAX_SCENERY_RECTANGLES)] = []
    samples_per_pixel: Annotated[int, Field(ge=2, le=MAX_SAMPLES_PER_PIXEL)] = 64
    """Camera paths per pixel and band (at least 2: a pixel's standard error comes from their spread)."""
    max_bounces: Annotated[int, Field(ge=1, le=10**6)] = 100_000
    """Events (scatterings, interface crossings and reflections, surface bounces) after which a camera path ends;
    paths also end by Russian roulette."""
    band_allocation: Literal["uniform", "cie"] = Field("uniform", exclude_if=_is_uniform)
    """How a pixel's ``samples_per_pixel`` x bands camera paths are shared among its bands: ``"uniform"``,
    ``samples_per_pixel`` per band; ``"cie"``, the same total shared in proportion to each band's weight in the
    CIE 1931 colour matching functions (``sqrt(ybar_b^2 + 0.1 (xbar_b^2 + zbar_b^2))``, at least 2 per band), which
    lowers the variance of the pixel's luminance, X and Z at the same cost (docs/camera.md). Left out of dumps at
    its default."""

    @model_validator(mode="after")
    def _some_light(self):
        if self.environment is None and not self.area_lights:
            raise ValueError("give a light: 'environment' or 'area_lights' (without one the scenery is black)")
        if len(self.surfaces) + len(self.area_lights) > MAX_SCENERY_RECTANGLES:
            raise ValueError(f"at most {MAX_SCENERY_RECTANGLES} surfaces and area lights together")
        names = [r.name for r in (*self.surfaces, *self.area_lights)]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"surface and area-light names must be unique; repeated: {dup}")
        return self


class SpectralGrid(StrictModel):
    """Wavelength bins centred on ``start_nm, start_nm + step_nm, ..., stop_nm`` (each ``step_nm`` wide)."""

    start_nm: Annotated[float, Field(ge=WAVELENGTH_RANGE_NM[0], le=WAVELENGTH_RANGE_NM[1])] = 300.0
    stop_nm: Annotated[float, Field(ge=WAVELENGTH_RANGE_NM[0], le=WAVELENGTH_RANGE_NM[1])] = 850.0
    step_nm: Annotated[float, Field(gt=0.0, le=1e5)] = 1.0

    @model_validator(mode="after")
    def _consistent(self):
        if self.stop_nm < self.start_nm:
            raise ValueError("'stop_nm' must be >= 'start_nm'")
        n = (self.stop_nm - self.start_nm) / self.step_nm
        if not math.isfinite(n):  # a step of ~1e-320 nm overflows the bin count
            raise ValueError(f"'step_nm' {self.step_nm:g} is too small: the grid would have more than {MAX_BINS} "
                             "bins")
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ValueError("'stop_nm' - 'start_nm' must be a whole number of 'step_nm'")
        if round(n) + 1 > MAX_BINS:
            raise ValueError(f"the grid has {round(n) + 1} bins; at most {MAX_BINS} are allowed")
        return self

    @property
    def n_bins(self) -> int:
        """Number of bins."""
        return int(round((self.stop_nm - self.start_nm) / self.step_nm)) + 1

    @property
    def centres_nm(self) -> np.ndarray:
        """Bin centres (nm)."""
        return self.start_nm + self.step_nm * np.arange(self.n_bins)

    @property
    def edges_nm(self) -> np.ndarray:
        """Bin edges (nm), ``n_bins + 1`` values."""
        return self.start_nm - 0.5 * self.step_nm + self.step_nm * np.arange(self.n_bins + 1)

    def bin_of(self, wavelength_nm: float) -> int | None:
        """Index of the bin holding ``wavelength_nm`` (lower edge inclusive), or None when off the grid."""
        i = math.floor((wavelength_nm - (self.start_nm - 0.5 * self.step_nm)) / self.step_nm)
        if i == self.n_bins and abs(wavelength_nm - (self.stop_nm + 0.5 * self.step_nm)) < 1e-9:
            i -= 1
        return i if 0 <= i < self.n_bins else None


class Target(StrictModel):
    """Which signal ``target_relative_error`` applies to (see :mod:`simulator.stopping`)."""

    detector: str | None = None
    """A detector's name; default: every detector (the largest relative error counts)."""
    signal: Literal["total", "fluorescence"] = "total"
    per_bin: bool = False
    """Use the largest relative error of the bins in ``range_nm`` that have a signal, not the band total."""
    range_nm: tuple[float, float] | None = None
    floor_photons_per_nm: Annotated[float, Field(gt=0.0, le=1e12)] | None = Field(None, exclude_if=_is_none)
    """``per_bin`` only: a bin's relative error is its standard error over ``max(value, floor)`` (photons/nm per
    launched photon), so that bins well below the floor need only an absolute error of ``target x floor`` (the EEM's
    peak rule, docs/eem.md). Left out of dumps when absent."""


class Scene(StrictModel):
    """A complete simulation: geometry, medium, light, detectors, spectral grid and Monte Carlo settings."""

    geometry: Geometry
    medium: Medium = Medium()
    source: Source
    detectors: Annotated[list[AnyDetector], Field(max_length=64)] = []
    spectral_grid: SpectralGrid = SpectralGrid()
    photons: Annotated[int, Field(ge=1, le=MAX_PHOTONS)] = 100_000
    """Photons (or paths) to run; with a target error or time budget, the cap of the run (default then 1e9)."""
    target_relative_error: Annotated[float, Field(gt=0.0, lt=1.0)] | None = None
    """Run until the ``target`` signal's relative standard error is at most this (simulator/stopping.py)."""
    quality: Literal["quick", "standard", "reference"] | None = None
    """A preset target: quick 3%, standard 1%, reference 0.3% relative error."""
    target: Target = Target()
    time_budget_s: Annotated[float, Field(gt=0.0, le=1e7)] | None = None
    """Stop at the end of the batch that would pass this wall time (the result records the photons used)."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    max_fluorescence_events: Annotated[int, Field(ge=0, le=10**9)] | None = None
    max_interactions_per_photon: Annotated[int, Field(ge=10, le=10**9)] = 10_000_000
    max_time_ns: Annotated[float, Field(gt=0.0, le=1e7)] | None = Field(None, exclude_if=_is_none)
    """End each packet when its time (path length x n / c plus emission delays) reaches this (ns), as MCX's time
    gate: tallied in the ledgers as ``time_gated``. Left out of dumps when absent."""
    chunk_photons: Annotated[int, Field(ge=1, le=10**8)] = 16_384
    estimator: Literal["forward", "path_fluorescence", "light_tracing", "bidirectional"] = "forward"
    """Which estimator runs the scene (docs/estimators.md): ``"forward"`` traces photons from the light (every
    quantity: ledgers, elastic and fluorescent light); ``"path_fluorescence"`` (Abdellah et al. 2017) estimates the
    detected single-event fluorescence with detector-side paths and a light-side complement (it needs
    ``max_fluorescence_events: 1``, and a detector aperture on a slab); ``"light_tracing"`` is the forward walk
    with next-event estimation to the cameras' lenses from every scattering and emission (docs/camera.md; it needs
    a camera, a cuvette, and no solvent scattering); ``"bidirectional"`` is the forward walk with next-event
    estimation to the face detectors' apertures and the cameras' lenses, combined with the walk's own escapes and
    lens hits by multiple importance sampling (docs/estimators.md; cameras need a cuvette; no solvent scattering,
    viewing windows or time gates)."""
    shortcuts: bool = True
    """Let the planner (simulator/planner.py) compute the scene more cheaply where that changes nothing but the
    noise: the weighted elastic kernel's exact Beer-Lambert flights when nothing fluoresces in a clear medium, one
    fluorescence event when cascades are negligible at the target error. ``false`` runs the full analog model
    (what the shortcuts are tested against)."""
    elastic_kernel: Literal["auto", "analog", "weighted"] = "auto"
    """Kernel of a scene in which nothing fluoresces (ignored otherwise): ``"auto"`` lets the planner choose (the
    weighted kernel in clear media, where it is exact and 50x to 1e6x faster to a given error; the analog one in
    scattering media, where the weighted one measured 0.05x to 1.0x its speed: bench/shortcuts.py);
    ``"weighted"`` forces absorption weighting (for signals the analog kernel rarely sees, such as transmission
    through a thick absorbing sample); ``"analog"`` forces the analog kernel."""
    device: Literal["cpu", "gpu", "auto"] = Field("cpu", exclude_if=_is_cpu)
    """Where the forward analog kernel runs: ``"cpu"`` (the default: a seed gives the same result on every machine),
    ``"gpu"`` (a CUDA GPU through numba-cuda, the ``gpu`` extra; face detectors, fluorescence, walls and Fresnel,
    not cameras, the weighted kernel or the path estimator; the same chunk streams, but the GPU's fused
    multiply-adds and libdevice functions make its results agree with the CPU's statistically, not bit for bit:
    simulator/kernels/cuda_transport.py) or ``"auto"`` (the GPU where numba-cuda finds one and the scene runs on
    it, else the CPU). Left out of dumps at ``"cpu"``, so scene hashes stay those of the scenes before it."""
    records_used: list[dict[str, Any]] = []
    """Database records behind the scene's spectra (filled in by :mod:`simulator.resolve`)."""
    scenery: Scenery | None = Field(None, exclude_if=_is_none)
    """Diffuse surfaces and a dim light for the cameras (:class:`Scenery`; docs/camera.md). Left out of dumps when
    absent, so scene hashes stay those of the scenes before it."""

    # ------------------------------------------------------------------ cross-field checks
    @model_validator(mode="before")
    @classmethod
    def _refuse_references(cls, data):
        # validation never opens a database: references are resolved before it (simulator.resolve)
        if isinstance(data, dict) and has_references(data):
            field, ref = first_reference(data)
            raise ValueError(f"{field}: '{ref}' names a spectra-database record that has not been looked up; "
                             "load the scene with simulator.load_scene (or simulator.resolve.validate_scene), "
                             "which resolves it, instead of validating the Scene model directly")
        return data

    @model_validator(mode="after")
    def _cross_checks(self):
        if self.geometry.n_medium is None:
            raise ValueError("geometry.n_medium: required (a number from 1 to 5), unless medium.solvent names a "
                             "solvent whose refractive index is in the database")
        self._check_faces()
        self._check_spectra()
        self._check_estimator()
        self._check_stopping()
        self._check_cameras()
        self._check_instrument()
        self._check_solvent_scattering()
        self._check_device()
        self._check_time()
        self._check_scenery()
        return self

    def _check_scenery(self) -> None:
        """Scenery needs a camera and a cuvette; the cuvette and every camera lie in front of every surface and
        area light's plane (so nothing the camera paths add can occlude the beam's light on its way to a lens)."""
        sc = self.scenery
        if sc is None:
            return
        if not self.cameras:
            raise ValueError("scenery: only cameras see it; give at least one camera (kind 'camera')")
        if self.geometry.kind != "cuvette":
            raise ValueError("scenery: needs geometry kind 'cuvette' (a slab is infinite and hides the scenery)")
        if self.estimator not in ("forward", "light_tracing", "bidirectional", "path_fluorescence"):
            raise ValueError(f"scenery: not rendered with estimator '{self.estimator}'; use 'light_tracing', "
                             "'bidirectional', 'path_fluorescence' or 'forward'")
        m = self.medium
        for name, on in (("raman", m.raman is not False), ("solvent_scattering", m.solvent_scattering)):
            if on:
                raise ValueError(f"medium.{name}: not modelled by the scenery's camera paths; leave it out with "
                                 "scenery")
        lo, hi = self.outer_box_cm()
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        rects: list[tuple[str, _Rectangle]] = [(f"scenery.surfaces.{i}", r) for i, r in enumerate(sc.surfaces)]
        rects += [(f"scenery.area_lights.{i}", r) for i, r in enumerate(sc.area_lights)]
        for where, r in rects:
            n = np.asarray(_unit(r.normal))
            c = np.asarray(r.centre_cm, dtype=float)
            behind = float(-((corners - c) @ n).min())
            if behind > ON_FACE_TOLERANCE_CM:
                raise ValueError(
                    f"{where}.centre_cm: the cuvette's outer box reaches {behind:.4g} cm behind the plane of "
                    f"'{r.name}' (they intersect); the cuvette must lie on the plane's front side, where its normal "
                    "points (touching is allowed: a cuvette standing on the floor)")
            for j, det in enumerate(self.detectors):
                if det.kind != "camera":
                    continue
                ahead = float((np.asarray(det.position_cm, dtype=float) - c) @ n)
                if not ahead > det.lens_radius_cm:
                    where_cam = "behind" if ahead <= 0 else f"{ahead:.4g} cm in front of"
                    raise ValueError(
                        f"detectors.{j}.position_cm {list(det.position_cm)} is {where_cam} the plane of {where} "
                        f"('{r.name}'); the camera's lens (lens_radius_cm {det.lens_radius_cm:g}) must lie on its "
                        "front side, farther than its radius")

    @property
    def time_tallies(self) -> bool:
        """Whether packets carry a time: a detector has ``time_gate_ns`` or the scene has ``max_time_ns``."""
        return self.max_time_ns is not None or any(d.time_gate_ns is not None for d in self.face_detectors)

    def _check_time(self) -> None:
        """What the time tallies run on: the forward estimator's analog kernel on the CPU."""
        if not self.time_tallies:
            return
        field = "max_time_ns" if self.max_time_ns is not None else next(
            f"detectors.{i}.time_gate_ns" for i, d in enumerate(self.detectors)
            if d.kind == "face" and d.time_gate_ns is not None)
        if self.device == "gpu":
            raise ValueError(f"{field}: time tallies run on the CPU's analog kernel only; use device 'cpu' or 'auto' "
                             "(the GPU kernel carries no photon time)")
        if self.estimator != "forward":
            raise ValueError(f"{field}: time tallies need estimator 'forward' (got '{self.estimator}')")
        if self.elastic_kernel == "weighted":
            raise ValueError(f"{field}: time tallies run on the analog kernel; elastic_kernel 'weighted' has no "
                             "photon time (use 'auto' or 'analog')")
        centres = self.spectral_grid.centres_nm
        for i, d in enumerate(self.detectors):
            if d.kind == "face" and d.time_bands_nm is not None:
                held = d.time_band_of(centres)
                for j, (lo, hi) in enumerate(d.time_bands_nm):
                    if not np.any(held == j):
                        raise ValueError(f"detectors.{i}.time_bands_nm: band {j} ({lo:g}-{hi:g} nm) holds no bin "
                                         f"centre of spectral_grid ({centres[0]:g}-{centres[-1]:g} nm)")

    def _check_device(self) -> None:
        """What device ``gpu`` does not run (simulator/kernels/cuda_transport.py): refused here, naming the field."""
        if self.device != "gpu":
            return
        if self.cameras:
            raise ValueError("device: 'gpu' runs face detectors only; a scene with cameras needs device 'cpu' or "
                             "'auto'")
        if self.estimator != "forward":
            raise ValueError(f"device: 'gpu' runs the forward estimator only (got estimator '{self.estimator}'); "
                             "use device 'cpu' or 'auto'")
        if self.elastic_kernel == "weighted":
            raise ValueError("device: 'gpu' runs the analog kernel only (got elastic_kernel 'weighted'); use device "
                             "'cpu' or 'auto'")
        if self.medium.raman is not False or self.medium.solvent_scattering:
            raise ValueError("device: 'gpu' has no solvent Raman or molecular scattering (medium.raman, "
                             "medium.solvent_scattering); use device 'cpu' or 'auto'")

    def _check_solvent_scattering(self) -> None:
        """``medium.raman`` / ``medium.solvent_scattering`` need a solvent of simulator/solvents.py; the grid must
        hold the Raman band of every source wavelength."""
        m = self.medium
        for name, on in (("raman", m.raman is not False), ("solvent_scattering", m.solvent_scattering)):
            if not on:
                continue
            if m.solvent is None:
                raise ValueError(f"medium.{name}: needs medium.solvent naming a solvent with a Raman band and "
                                 f"molecular scattering (known: {', '.join(sorted(SOLVENT_SCATTERING))})")
            if m.solvent not in SOLVENT_SCATTERING:
                raise ValueError(f"medium.{name}: solvent '{m.solvent}' has no Raman band or molecular scattering "
                                 f"in simulator/solvents.py (known: {', '.join(sorted(SOLVENT_SCATTERING))})")
        if self.estimator == "path_fluorescence":
            for name, on in (("raman", m.raman is not False), ("solvent_scattering", m.solvent_scattering)):
                if on:
                    raise ValueError(f"medium.{name}: not supported by estimator 'path_fluorescence'; use 'forward'")
        if m.raman is False:
            return
        props = SOLVENT_SCATTERING[m.solvent or ""]
        src = self.source
        if src.wavelength_nm is not None:
            b = src.bandpass_nm or 0.0
            lo_x, hi_x = src.wavelength_nm - b, src.wavelength_nm + b
        else:
            assert src.spectrum is not None
            w = np.asarray(src.spectrum.wavelength_nm)
            v = np.asarray(src.spectrum.values)
            nz = w[v > 0] if np.any(v > 0) else w
            lo_x, hi_x = float(nz.min()), float(nz.max())
        lo, hi = props.raman_band_nm(lo_x)[0], props.raman_band_nm(hi_x)[1]
        edges = self.spectral_grid.edges_nm
        if lo < edges[0] or hi > edges[-1]:
            raise ValueError(f"medium.raman: spectral_grid ({edges[0]:g}-{edges[-1]:g} nm) must hold the Raman band "
                             f"of the source, {lo:.1f}-{hi:.1f} nm (shifts {props.band_range_per_cm[0]:g}-"
                             f"{props.band_range_per_cm[1]:g} cm^-1)")

    def _check_instrument(self) -> None:
        """Monochromator bandpasses, responsivities and viewing windows (simulator/instrument.py)."""
        grid = self.spectral_grid
        width = grid.edges_nm[-1] - grid.edges_nm[0]
        src = self.source
        if src.wavelength_nm is not None and grid.bin_of(src.wavelength_nm) is None and self.cameras:
            raise ValueError(f"source.wavelength_nm {src.wavelength_nm:g} is outside spectral_grid "
                             f"({grid.edges_nm[0]:g}-{grid.edges_nm[-1]:g} nm): cameras need the source line inside "
                             "the grid")
        if src.bandpass_nm is not None and self.cameras:
            raise ValueError("source.bandpass_nm: not supported with cameras (give a source 'spectrum' instead)")
        for i, det in enumerate(self.detectors):
            if det.kind != "face":
                continue
            where = f"detectors.{i}"
            if det.bandpass_nm is not None:
                if det.bandpass_nm < grid.step_nm * (1 - 1e-9):
                    raise ValueError(f"{where}.bandpass_nm {det.bandpass_nm:g}: narrower than spectral_grid.step_nm "
                                     f"({grid.step_nm:g} nm), which cannot resolve it; use a finer grid")
                if det.bandpass_nm > width:
                    raise ValueError(f"{where}.bandpass_nm {det.bandpass_nm:g}: wider than spectral_grid "
                                     f"({grid.edges_nm[0]:g}-{grid.edges_nm[-1]:g} nm, {width:g} nm wide)")
            r = det.responsivity
            if isinstance(r, str):
                # a pydantic validator reports ValueError (a TypeError would escape as a traceback)
                raise ValueError(f"{where}.responsivity: '{r}' was not resolved from the spectra database")  # noqa: TRY004
            if r is not None and not r.covers(float(grid.centres_nm[0]), float(grid.centres_nm[-1])):
                raise ValueError(f"{where}.responsivity: the spectrum covers {r.wavelength_nm[0]:g}-"
                                 f"{r.wavelength_nm[-1]:g} nm but spectral_grid has bins at "
                                 f"{grid.centres_nm[0]:g}-{grid.centres_nm[-1]:g} nm")
            if det.view is not None:
                self._check_view(det, where)
            if det.axis is not None:
                self._check_axis(det, where)

    def _check_axis(self, det: Detector, where: str) -> None:
        axis = det.axis
        assert axis is not None  # the caller checks
        normal, _, _ = self.face_plane(det.face)
        lateral = ["+-"[s] + "xyz"[a] for a in range(3) if a != normal for s in (0, 1)]
        if axis.toward not in lateral:
            raise ValueError(f"{where}.axis.toward '{axis.toward}': not a direction in the plane of face "
                             f"'{det.face}'; use one of {lateral}")
        if axis.tilt_deg + det.acceptance_half_angle_deg > 90.0 + 1e-9:
            raise ValueError(
                f"{where}.axis.tilt_deg {axis.tilt_deg:g}: with acceptance_half_angle_deg "
                f"{det.acceptance_half_angle_deg:g} the cone reaches {axis.tilt_deg + det.acceptance_half_angle_deg:g}"
                f" deg from the face normal, past the face's plane (at most 90); give acceptance_half_angle_deg "
                f"<= {90.0 - axis.tilt_deg:g}")
        if self.estimator == "path_fluorescence":
            raise ValueError(f"{where}.axis: not supported by estimator 'path_fluorescence' (its detector-side "
                             "paths start in a cone about the face normal); use 'forward'")

    def _check_view(self, det: Detector, where: str) -> None:
        g = self.geometry
        if g.kind != "cuvette":
            raise ValueError(f"{where}.view: viewing windows are modelled in a cuvette only (the scene is a slab)")
        if self.estimator == "path_fluorescence":
            raise ValueError(f"{where}.view: not supported by estimator 'path_fluorescence'; use 'forward'")
        axis, _, _ = self.face_plane(det.face)
        half = 0.5 * np.asarray(g.inner_size_cm, dtype=float)
        view = det.view
        assert view is not None  # the caller checks
        centre = np.zeros(3) if view.centre_cm is None else np.asarray(view.centre_cm, dtype=float)
        if np.any(np.abs(centre) > half * (1 + 1e-12)):
            raise ValueError(f"{where}.view.centre_cm {centre.tolist()}: outside the liquid (|x|, |y|, |z| must be "
                             f"<= {half.tolist()} cm)")
        others = [a for a in range(3) if a != axis]
        for j, a in enumerate(others):
            lo = centre[a] - 0.5 * view.window_cm[j]
            hi = centre[a] + 0.5 * view.window_cm[j]
            if lo < -half[a] * (1 + 1e-12) or hi > half[a] * (1 + 1e-12):
                raise ValueError(
                    f"{where}.view.window_cm: side {j} ({view.window_cm[j]:g} cm along {'xyz'[a]}, about "
                    f"{centre[a]:g}) reaches {lo:g}..{hi:g} cm, outside the cuvette's liquid "
                    f"(|{'xyz'[a]}| <= {half[a]:g} cm)")

    def _check_stopping(self) -> None:
        if self.quality is not None and self.target_relative_error is not None:
            raise ValueError("give either 'quality' or 'target_relative_error', not both")
        t = self.target
        names = [d.name for d in self.face_detectors]
        if t.detector is not None and t.detector not in names:
            raise ValueError(f"target.detector: no face detector named {t.detector!r} (face detectors: {names})")
        if (self.target_relative_error is not None or self.quality is not None) and not self.face_detectors:
            raise ValueError("target_relative_error / quality: the scene has no detectors to measure the error on")
        if t.range_nm is not None:
            lo, hi = t.range_nm
            grid = self.spectral_grid
            if not lo <= hi:
                raise ValueError("target.range_nm: the first wavelength must not exceed the second")
            centres = grid.centres_nm
            if not ((centres >= lo) & (centres <= hi)).any():
                raise ValueError(f"target.range_nm: [{lo:g}, {hi:g}] holds no bin centre of spectral_grid "
                                 f"({centres[0]:g}-{centres[-1]:g} nm)")
            if not t.per_bin:
                raise ValueError("target.range_nm applies to per_bin targets: set target.per_bin to true")
        if t.floor_photons_per_nm is not None and not t.per_bin:
            raise ValueError("target.floor_photons_per_nm applies to per_bin targets: set target.per_bin to true")

    def _check_estimator(self) -> None:
        if self.estimator == "bidirectional":
            self._check_bidirectional()
            return
        if self.estimator == "light_tracing":
            if not self.cameras:
                raise ValueError("estimator 'light_tracing' traces light to the cameras' lenses: give at least one "
                                 "camera, or use estimator 'forward'")
            if self.geometry.kind == "slab":
                raise ValueError("estimator 'light_tracing' needs geometry kind 'cuvette' (a slab has no finite "
                                 "faces to connect through); use estimator 'forward'")
            m = self.medium
            for name, on in (("raman", m.raman is not False), ("solvent_scattering", m.solvent_scattering)):
                if on:
                    raise ValueError(f"medium.{name}: not supported by estimator 'light_tracing'; use 'forward'")
            return
        if self.estimator != "path_fluorescence":
            return
        if self.max_fluorescence_events != 1:
            raise ValueError(
                "estimator 'path_fluorescence' estimates paths with exactly one fluorescence event (Abdellah et al. "
                f"2017): set max_fluorescence_events to 1 (it is {self.max_fluorescence_events}), or use estimator "
                "'forward'"
            )
        if self.cameras:
            self._check_path_cameras()
        if not self.detectors:
            raise ValueError("estimator 'path_fluorescence' starts its paths at the detectors: give at least one")
        if self.geometry.kind == "slab":
            for i, d in enumerate(self.detectors):
                if isinstance(d, Detector) and d.aperture_radius_cm is None:
                    raise ValueError(
                        f"detectors.{i}.aperture_radius_cm: required with estimator 'path_fluorescence' on a slab "
                        "(paths start on the aperture; a whole infinite face has no finite area)"
                    )

    def _check_path_cameras(self) -> None:
        """Cameras with estimator ``path_fluorescence`` (simulator/estimators/path_camera.py): a cuvette, and
        enough photons for its paths from the pixels (half the photons, at least 2 per pixel)."""
        if self.geometry.kind == "slab":
            raise ValueError("estimator 'path_fluorescence' renders cameras through a cuvette's finite faces: "
                             "geometry kind 'slab' has none (use geometry kind 'cuvette', or estimator 'forward')")
        pixels = sum(c.pixels[0] * c.pixels[1] for c in self.cameras)
        need = 2 * PATH_CAMERA_MIN_PER_PIXEL * pixels
        if self.photons < need:
            raise ValueError(
                f"photons: estimator 'path_fluorescence' with cameras traces half its photons as paths from the "
                f"pixels, at least {PATH_CAMERA_MIN_PER_PIXEL} per pixel: needs photons >= "
                f"{2 * PATH_CAMERA_MIN_PER_PIXEL} x {pixels} pixels = {need} (got {self.photons})")

    def _check_bidirectional(self) -> None:
        """What estimator ``bidirectional`` runs (simulator/kernels/bidirectional.py): refused here, naming the
        field."""
        if not self.detectors:
            raise ValueError("estimator 'bidirectional' connects to the face detectors' apertures and the cameras' "
                             "lenses: give at least one detector, or use estimator 'forward'")
        if self.cameras and self.geometry.kind == "slab":
            raise ValueError("estimator 'bidirectional' renders cameras through a cuvette's finite faces: geometry "
                             "kind 'slab' has none (use geometry kind 'cuvette', or estimator 'forward')")
        for i, d in enumerate(self.detectors):
            if d.kind == "camera":
                continue
            if d.view is not None:
                raise ValueError(f"detectors.{i}.view: not supported by estimator 'bidirectional' (its connections "
                                 "do not trace the field window); use estimator 'forward'")
            # a tilted collection axis (detectors.N.axis) runs without NEE: forward escapes only
            # (simulator.planner.nee_policy)
        m = self.medium
        for name, on in (("raman", m.raman is not False), ("solvent_scattering", m.solvent_scattering)):
            if on:
                raise ValueError(f"medium.{name}: not supported by estimator 'bidirectional'; use 'forward'")

    @property
    def face_detectors(self) -> list[Detector]:
        """The face spectrometers, in scene order (the kernel's detector index)."""
        return [d for d in self.detectors if d.kind == "face"]

    @property
    def cameras(self) -> list[CameraDetector]:
        """The cameras, in scene order (the kernel's camera index)."""
        return [d for d in self.detectors if d.kind == "camera"]

    def outer_box_cm(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high corners of the outer surface (walls or slides included; +-inf for a slab's lateral axes)."""
        g = self.geometry
        if g.kind == "slab":
            ts = g.slides.thickness_cm if g.slides else 0.0
            return np.array([-math.inf, -math.inf, -ts]), np.array([math.inf, math.inf, g.thickness_cm + ts])
        half = 0.5 * np.asarray(g.inner_size_cm, dtype=float) + g.wall_thickness_cm
        return -half, half

    def camera_bands(self, camera: CameraDetector) -> tuple[int, np.ndarray]:
        """Grid bins per band and the band edges (nm) of ``camera``'s spectral image (the last band may be short)."""
        grid = self.spectral_grid
        per_band = max(1, round(camera.band_nm / grid.step_nm))
        n_bands = -(-grid.n_bins // per_band)
        idx = np.minimum(per_band * np.arange(n_bands + 1), grid.n_bins)
        return per_band, grid.edges_nm[idx]

    def _check_cameras(self) -> None:
        cams = self.cameras
        if not cams:
            return
        if len(cams) > MAX_CAMERAS:
            raise ValueError(f"detectors: at most {MAX_CAMERAS} cameras are allowed (got {len(cams)})")
        if self.chunk_photons * len(cams) > MAX_CAMERA_EVENTS_PER_CHUNK:
            raise ValueError(
                f"chunk_photons: with {len(cams)} camera(s), chunk_photons x cameras must be <= "
                f"{MAX_CAMERA_EVENTS_PER_CHUNK} (got {self.chunk_photons})"
            )
        lo, hi = self.outer_box_cm()
        for i, cam in enumerate(self.detectors):
            if cam.kind != "camera":
                continue
            pos = np.asarray(cam.position_cm, dtype=float)
            gap = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
            dist = float(np.sqrt(np.sum(np.where(np.isfinite(gap), gap, 0.0) ** 2)))
            if not dist > cam.lens_radius_cm:
                where = "inside" if dist == 0.0 else f"{dist:g} cm from"
                raise ValueError(
                    f"detectors.{i}.position_cm {list(cam.position_cm)} is {where} the {self.geometry.kind}'s outer "
                    f"surface; the lens (lens_radius_cm {cam.lens_radius_cm:g}) must lie outside it, farther than "
                    "its radius"
                )
            _, edges = self.camera_bands(cam)
            cells = cam.pixels[0] * cam.pixels[1] * (edges.size - 1)
            if cells > MAX_CAMERA_CELLS:
                raise ValueError(
                    f"detectors.{i}: pixels {cam.pixels[0]} x {cam.pixels[1]} x {edges.size - 1} spectral bands = "
                    f"{cells} cells; at most {MAX_CAMERA_CELLS} are allowed (fewer pixels or a wider band_nm)"
                )

    def face_index(self, face: str) -> int:
        """Kernel face code 0..5 (-x, +x, -y, +y, -z, +z) of a face name."""
        if self.geometry.kind == "slab":
            return {"top": 4, "bottom": 5}[face]
        return CUVETTE_FACES.index(face)

    def face_plane(self, face: str) -> tuple[int, float, int]:
        """(axis, coordinate of the outer plane in cm, outward sign) of a face."""
        code = self.face_index(face)
        axis, side = divmod(code, 2)
        g = self.geometry
        if g.kind == "slab":
            ts = g.slides.thickness_cm if g.slides else 0.0
            z = -ts if side == 0 else g.thickness_cm + ts
            return axis, z, (-1 if side == 0 else 1)
        half = 0.5 * g.inner_size_cm[axis] + g.wall_thickness_cm
        return axis, (-half if side == 0 else half), (-1 if side == 0 else 1)

    def face_half_extent(self, axis: int) -> float:
        """Half-extent of the outer box along ``axis`` (inf for a slab's lateral axes)."""
        g = self.geometry
        if g.kind == "slab":
            return math.inf
        return 0.5 * g.inner_size_cm[axis] + g.wall_thickness_cm

    def _check_point_on_face(self, point: Vector3, face: str, what: str) -> None:
        axis, plane, _ = self.face_plane(face)
        if abs(point[axis] - plane) > ON_FACE_TOLERANCE_CM * max(1.0, abs(plane)):
            raise ValueError(
                f"{what} {list(point)} is not on the outer surface of face '{face}' "
                f"(its coordinate {'xyz'[axis]} must be {plane:g} cm)"
            )
        for a in range(3):
            if a != axis and abs(point[a]) > self.face_half_extent(a) * (1 + 1e-12):
                raise ValueError(
                    f"{what} {list(point)} lies outside face '{face}' "
                    f"(|{'xyz'[a]}| must be <= {self.face_half_extent(a):g} cm)"
                )

    def _check_faces(self) -> None:
        faces = self.geometry.faces
        src = self.source
        face = src.face or self.geometry.entry_face
        if face not in faces:
            raise ValueError(f"source.face '{face}' is not a face of a {self.geometry.kind}; use one of {list(faces)}")
        axis, plane, sign = self.face_plane(face)
        if src.position_cm is not None:
            src.position_cm = self._on_face(src.position_cm, face)
            self._check_point_on_face(src.position_cm, face, "source.position_cm")
        if src.direction is not None:
            inward = -sign * src.direction[axis]
            if not inward > 1e-6:
                raise ValueError(
                    f"source.direction {list(src.direction)} must point into the {self.geometry.kind} through face "
                    f"'{face}' (angle to the inward normal < 90 degrees)"
                )
        if src.radius_cm is not None and self.geometry.kind == "cuvette":
            centre = src.position_cm or self.default_face_centre(face)
            d = src.direction or tuple(float(-sign) if a == axis else 0.0 for a in range(3))
            cos_in = abs(d[axis])
            # footprint of a disk perpendicular to d, projected along d: semi-axes r and r/cos
            reach = src.radius_cm / cos_in
            for a in range(3):
                if a != axis and abs(centre[a]) + reach > self.face_half_extent(a) * (1 + 1e-12):
                    raise ValueError(
                        f"source.radius_cm {src.radius_cm:g}: the beam footprint leaves face '{face}' "
                        f"(it must fit within |{'xyz'[a]}| <= {self.face_half_extent(a):g} cm)"
                    )
        names = [d.name for d in self.detectors]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"detectors: names must be unique; repeated: {sorted(dup)}")
        for i, det in enumerate(self.detectors):
            if det.kind != "face":
                continue
            if det.face not in faces:
                raise ValueError(
                    f"detectors.{i}.face '{det.face}' is not a face of a {self.geometry.kind}; use one of {list(faces)}"
                )
            if det.centre_cm is not None:
                det.centre_cm = self._on_face(det.centre_cm, det.face)
                self._check_point_on_face(det.centre_cm, det.face, f"detectors.{i}.centre_cm")

    def _on_face(self, point: FacePoint, face: str) -> Vector3:
        """A 3-vector for a point given in 3-D or by its two in-plane coordinates on ``face``'s outer plane."""
        if len(point) == 3:
            x, y, z = (float(c) for c in point)
            return x, y, z
        axis, plane, _ = self.face_plane(face)
        others = iter(point)
        x, y, z = (plane if a == axis else float(next(others)) for a in range(3))
        return x, y, z

    def default_face_centre(self, face: str) -> Vector3:
        """Centre of the outer surface of ``face`` (cm)."""
        axis, plane, _ = self.face_plane(face)
        x, y, z = (plane if a == axis else 0.0 for a in range(3))
        return x, y, z

    def used_wavelengths_nm(self) -> np.ndarray:
        """Wavelengths a photon can carry: the source line or spectrum's bins, and the fluorescence bins."""
        grid = self.spectral_grid
        centres = grid.centres_nm
        used = np.zeros(grid.n_bins, dtype=bool)
        extra = []
        if self.source.wavelength_nm is not None:
            extra.append(self.source.wavelength_nm)
            if self.source.bandpass_nm is not None:
                # the band's bin centres on the run grid (simulator/instrument.py) lie within half a step of it
                reach = self.source.bandpass_nm + 0.5 * grid.step_nm
                extra.extend((self.source.wavelength_nm - reach, self.source.wavelength_nm + reach))
        else:
            assert self.source.spectrum is not None  # Source validates: a line or a spectrum
            mass, _ = integrate_bins(self.source.spectrum.wavelength_nm, self.source.spectrum.values, grid.edges_nm)
            used |= mass > 0
        if self.max_fluorescence_events != 0:
            for f in self.medium.fluorophores:
                if f.quantum_yield > 0 and f.concentration_M > 0:
                    mass, _ = integrate_bins(f.emission.wavelength_nm, f.emission.relative, grid.edges_nm)
                    used |= mass > 0
        return np.concatenate((centres[used], np.asarray(extra, dtype=float)))

    def _check_spectra(self) -> None:
        src = self.source
        # a line (or band) outside the grid is valid: the grid is what detectors record (simulator/instrument.py
        # carries the light on a grid widened to the band, and records only the scene's own bins)
        if src.wavelength_nm is None:
            assert src.spectrum is not None  # Source validates: a line or a spectrum
            self._check_inside_grid(src.spectrum.wavelength_nm, src.spectrum.values, "source.spectrum")
        if self.max_fluorescence_events != 0:
            for i, f in enumerate(self.medium.fluorophores):
                if f.quantum_yield > 0 and f.concentration_M > 0:
                    self._check_inside_grid(f.emission.wavelength_nm, f.emission.relative,
                                            f"medium.fluorophores.{i}.emission")
        used = self.used_wavelengths_nm()
        lo, hi = float(used.min()), float(used.max())
        for field in ("absorption_per_cm", "solvent_absorption_per_cm", "scattering_per_cm", "anisotropy"):
            value = getattr(self.medium, field)
            if isinstance(value, _Tabulated) and not value.covers(lo, hi):
                raise ValueError(
                    f"medium.{field}: the spectrum covers {value.wavelength_nm[0]:g}-{value.wavelength_nm[-1]:g} nm "
                    f"but the simulation uses {lo:g}-{hi:g} nm (source and fluorescence wavelengths)"
                )

    def _check_inside_grid(self, xp: list[float], fp: list[float], what: str) -> None:
        grid = self.spectral_grid
        mass, total = integrate_bins(xp, fp, grid.edges_nm)
        if total <= 0:
            # a spectrum of isolated positive points has zero area under linear interpolation
            raise ValueError(f"{what}: the spectrum has zero area")
        outside = 1.0 - mass.sum() / total
        if outside > OUTSIDE_GRID_TOLERANCE:
            raise ValueError(
                f"{what}: {100 * outside:.3g}% of the spectrum lies outside spectral_grid "
                f"({grid.edges_nm[0]:g}-{grid.edges_nm[-1]:g} nm); widen the grid"
            )
        if mass.sum() <= 0:
            raise ValueError(f"{what}: the spectrum has no area inside spectral_grid")
