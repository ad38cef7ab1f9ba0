"""Lab data: a measured spectrum read from CSV, and its selection against the simulated detector.

Format: one point per line, ``wavelength_nm,value`` or ``wavelength_nm,value,sigma`` (every line the same), an
optional header line naming those columns, blank lines and ``#`` comment lines anywhere. ``value`` is in the
lab's units (any scale: the instrument scale maps the simulation onto it) and ``sigma`` is its standard
deviation in the same units. Without a sigma column the noise level is a sampled parameter.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

COLUMNS = ("wavelength_nm", "value", "sigma")


class LabDataError(ValueError):
    """Lab data that cannot be used; the message names the file, the line and the limit."""


@dataclass
class LabData:
    """A measured spectrum.

    Attributes
    ----------
    wavelength_nm : ndarray
        Strictly increasing wavelengths (nm).
    value : ndarray
        Measured values (lab units).
    sigma : ndarray or None
        Standard deviations (lab units, > 0), or None when the file has no sigma column.
    source : str
        Where the data came from (file name).
    sha256 : str
        SHA-256 of the file's bytes (provenance).
    """

    wavelength_nm: np.ndarray
    value: np.ndarray
    sigma: np.ndarray | None
    source: str = "<data>"
    sha256: str = ""
    lines: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """Line number of each point in the file."""

    @property
    def n(self) -> int:
        """Number of points."""
        return int(self.wavelength_nm.size)


def _number(token: str, what: str, where: str) -> float:
    try:
        x = float(token)
    except ValueError:
        raise LabDataError(f"{where}: {what} {token.strip()!r} is not a number") from None
    if math.isnan(x):
        raise LabDataError(f"{where}: {what} is NaN; remove the point or give a number")
    if math.isinf(x):
        raise LabDataError(f"{where}: {what} is infinite; remove the point or give a finite number")
    return x


def parse_lab_data(text: str, source: str = "<data>") -> LabData:
    """Parse CSV text (see the module docstring); raises :class:`LabDataError` naming the line."""
    rows: list[tuple[int, list[str]]] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens = [t.strip() for t in line.split(",")]
        if not rows and not header_seen:
            try:
                float(tokens[0])
            except ValueError:
                names = [t.lower() for t in tokens]
                if names not in (list(COLUMNS[:2]), list(COLUMNS)):
                    raise LabDataError(f"{source} line {lineno}: the header must be 'wavelength_nm,value' or "
                                       f"'wavelength_nm,value,sigma' (got {line!r})") from None
                header_seen = True
                header_columns = len(names)
                continue
        rows.append((lineno, tokens))
    if not rows:
        raise LabDataError(f"{source}: no data points (expected lines 'wavelength_nm,value[,sigma]')")
    ncol = len(rows[0][1])
    if header_seen and ncol != header_columns:
        raise LabDataError(f"{source} line {rows[0][0]}: {ncol} columns but the header names {header_columns}")
    if ncol not in (2, 3):
        raise LabDataError(f"{source} line {rows[0][0]}: {ncol} columns; expected 2 (wavelength_nm,value) or 3 "
                           "(wavelength_nm,value,sigma)")
    wl: list[float] = []
    val: list[float] = []
    sig: list[float] = []
    lines: list[int] = []
    for lineno, tokens in rows:
        where = f"{source} line {lineno}"
        if len(tokens) != ncol:
            raise LabDataError(f"{where}: {len(tokens)} columns, but line {rows[0][0]} has {ncol}; every line "
                               "needs the same columns")
        w = _number(tokens[0], "wavelength_nm", where)
        v = _number(tokens[1], "value", where)
        if not w > 0:
            raise LabDataError(f"{where}: wavelength_nm must be > 0 nm (got {w:g})")
        if ncol == 3:
            s = _number(tokens[2], "sigma", where)
            if not s > 0:
                raise LabDataError(f"{where}: sigma must be > 0 (got {s:g}); a point with zero or negative "
                                   "uncertainty cannot be fitted")
            sig.append(s)
        if wl:
            if w == wl[-1]:
                raise LabDataError(f"{where}: wavelength {w:g} nm is duplicated (also on line {lines[-1]}); "
                                   "wavelengths must be strictly increasing")
            if w < wl[-1]:
                raise LabDataError(f"{where}: wavelength {w:g} nm after {wl[-1]:g} nm (line {lines[-1]}); "
                                   "wavelengths must be strictly increasing")
        wl.append(w)
        val.append(v)
        lines.append(lineno)
    digest = hashlib.sha256(text.encode()).hexdigest()
    return LabData(wavelength_nm=np.asarray(wl), value=np.asarray(val),
                   sigma=np.asarray(sig) if ncol == 3 else None, source=source, sha256=digest,
                   lines=np.asarray(lines, dtype=int))


def read_lab_data(source: str | Path | LabData) -> LabData:
    """Read lab data from a CSV file (or pass a :class:`LabData` through)."""
    if isinstance(source, LabData):
        return source
    path = Path(source)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LabDataError(f"cannot read lab data {str(path)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LabDataError(f"{path}: not a text (CSV) file") from None
    return parse_lab_data(text, source=str(path))


def write_lab_data(path: str | Path, wavelength_nm, value, sigma=None, comments: Sequence[str] = ()) -> None:
    """Write a spectrum in the CSV format :func:`read_lab_data` reads (``#`` comment lines first)."""
    out = [f"# {c}" for c in comments]
    out.append(",".join(COLUMNS if sigma is not None else COLUMNS[:2]))
    for i, w in enumerate(wavelength_nm):
        row = [repr(float(w)), repr(float(value[i]))]
        if sigma is not None:
            row.append(repr(float(sigma[i])))
        out.append(",".join(row))
    Path(path).write_text("\n".join(out) + "\n")


@dataclass
class Selection:
    """The data points inside the fitted range."""

    data: LabData
    mask: np.ndarray
    lo_nm: float
    hi_nm: float
    dropped: int

    @property
    def wavelength_nm(self) -> np.ndarray:
        return self.data.wavelength_nm[self.mask]

    @property
    def value(self) -> np.ndarray:
        return self.data.value[self.mask]

    @property
    def sigma(self) -> np.ndarray | None:
        return None if self.data.sigma is None else self.data.sigma[self.mask]


def select(data: LabData, *, detector: str, grid_lo_nm: float, grid_hi_nm: float,
           range_nm: tuple[float, float] | None, shift_margin_nm: float, n_parameters: int) -> Selection:
    """Keep the points the model can be compared with; raises :class:`LabDataError` when too few remain.

    Parameters
    ----------
    data : LabData
    detector : str
        Detector name (for messages).
    grid_lo_nm, grid_hi_nm : float
        First and last bin centre of the scene's spectral grid (nm): the model is interpolated between bin
        centres.
    range_nm : (float, float) or None
        The spec's ``observable.range_nm``.
    shift_margin_nm : float
        Largest |wavelength shift| the prior allows: points closer than this to the grid's ends are dropped.
    n_parameters : int
        Sampled parameters; the fit needs more points than that.
    """
    lo, hi = grid_lo_nm + shift_margin_nm, grid_hi_nm - shift_margin_nm
    what = f"detector '{detector}' records {grid_lo_nm:g}-{grid_hi_nm:g} nm"
    if shift_margin_nm > 0:
        what += f" (less the {shift_margin_nm:g} nm the wavelength shift may reach: {lo:g}-{hi:g} nm)"
    if range_nm is not None:
        lo, hi = max(lo, range_nm[0]), min(hi, range_nm[1])
        what += f", observable.range_nm is {range_nm[0]:g}-{range_nm[1]:g} nm"
    w = data.wavelength_nm
    mask = (w >= lo - 1e-9) & (w <= hi + 1e-9)
    n = int(mask.sum())
    if n == 0:
        raise LabDataError(f"{data.source}: no overlap: the data cover {w[0]:g}-{w[-1]:g} nm but {what}")
    if n <= n_parameters:
        raise LabDataError(f"{data.source}: {n} data point{'s' if n != 1 else ''} inside the fitted range "
                           f"{max(lo, w[mask][0]):g}-{min(hi, w[mask][-1]):g} nm but {n_parameters} sampled "
                           f"parameters; the fit needs more points than parameters")
    return Selection(data=data, mask=mask, lo_nm=float(w[mask][0]), hi_nm=float(w[mask][-1]),
                     dropped=int(data.n - n))
