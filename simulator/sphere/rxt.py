"""Reader of Prahl's inverse adding-doubling input files (``.rxt``, version ``IAD1``).

The format, as read by IAD's own parser (``Read_Header``, ``Read_Data_Legend`` and ``Read_Data_Line`` in
``src/iad_io.c`` of https://github.com/scottprahl/iad, v4-0-0): the four characters ``IAD1``, then numbers
separated by white space or comments (``#`` to the end of the line), in this order:

1. sample index, slide index, sample thickness [mm], slide thickness [mm], beam diameter [mm], reflectance of
   the reflectance calibration standard;
2. the number of spheres used at a time (0, 1 or 2);
3. the reflectance sphere: sphere diameter, sample port, entrance port, detector port [mm], wall reflectance;
4. the transmittance sphere: the same five numbers (its third port is the light exit port);
5. the data legend, the rest of one line: either a digit (the number of readings per row: 1 = M_R, 2 = M_R and
   M_T, 3 = M_R, M_T and M_U; a row whose first value exceeds 1 starts with its wavelength in nm), or column
   labels (``L`` wavelength, ``r`` M_R, ``t`` M_T, ``u`` M_U, ``g`` anisotropy given per row);
6. the rows.

IAD's rules kept here: a slide of thickness 0 or index 1 (or 0) is no slide; an M_U of 0 means "not measured".
Not supported (a clear error, not a guess): legends of 4-7 readings and label columns other than ``L r t u g``
(per-row wall reflectances, indices or thicknesses would need one emulator per row).

Every problem raises :class:`RxtError` naming the line and the offending value; the command line turns it into
exit status 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = "IAD1"
SUPPORTED_LABELS = {"L": "wavelength_nm", "r": "m_r", "t": "m_t", "u": "m_u", "g": "g"}


class RxtError(ValueError):
    """A malformed or unsupported ``.rxt`` file; the message names the file, the line and the value."""


@dataclass(frozen=True)
class Sphere:
    """One integrating sphere (lengths in mm), with IAD's port area fractions ``a_x = (d_x / 2 d_sphere)^2``."""

    d_sphere_mm: float
    d_sample_mm: float
    d_third_mm: float
    d_detector_mm: float
    r_wall: float

    @property
    def a_sample(self) -> float:
        return (self.d_sample_mm / (2.0 * self.d_sphere_mm)) ** 2

    @property
    def a_third(self) -> float:
        return (self.d_third_mm / (2.0 * self.d_sphere_mm)) ** 2

    @property
    def a_detector(self) -> float:
        return (self.d_detector_mm / (2.0 * self.d_sphere_mm)) ** 2

    @property
    def a_wall(self) -> float:
        return 1.0 - self.a_sample - self.a_third - self.a_detector


@dataclass(frozen=True)
class Instrument:
    """The sample and the spheres of one file (what the emulator is built for)."""

    n_sample: float
    n_slide: float
    """1.0 when there are no slides (IAD's rule)."""
    thickness_mm: float
    slide_thickness_mm: float
    """0.0 when there are no slides."""
    beam_diameter_mm: float
    r_std: float
    """Reflectance of the reflectance calibration standard."""
    num_spheres: int
    r_sphere: Sphere
    t_sphere: Sphere

    @property
    def has_slides(self) -> bool:
        return self.n_slide != 1.0 and self.slide_thickness_mm > 0.0


@dataclass
class RxtFile:
    """A parsed ``.rxt`` file: the instrument and one dict per row (``m_r``, ``m_t``, ``m_u`` or None,
    ``wavelength_nm`` or None, ``g`` or None, ``line``)."""

    path: str
    instrument: Instrument
    readings: int
    """Readings per row: 1 (M_R), 2 (M_R, M_T) or 3 (M_R, M_T, M_U)."""
    rows: list[dict] = field(default_factory=list)
    comments: list[str] = field(default_factory=list)

    @property
    def has_wavelengths(self) -> bool:
        return all(r["wavelength_nm"] is not None for r in self.rows)


def _tokens(text: str) -> tuple[list[tuple[int, str]], list[list[tuple[int, str]]], list[str]]:
    """(line number, token) in order, the tokens of each line, and the comment texts."""
    flat, by_line, comments = [], [], []
    for no, raw in enumerate(text.splitlines(), start=1):
        body, hash_, comment = raw.partition("#")
        if hash_:
            comments.append(comment.strip())
        toks = [(no, t) for t in body.split()]
        by_line.append(toks)
        flat.extend(toks)
    return flat, by_line, comments


class _Stream:
    def __init__(self, path: str, tokens: list[tuple[int, str]]):
        self.path, self.tokens, self.i = path, tokens, 0

    def error(self, line: int | None, msg: str) -> RxtError:
        where = f"{self.path} line {line}" if line is not None else self.path
        return RxtError(f"{where}: {msg}")

    def number(self, what: str) -> tuple[float, int]:
        if self.i >= len(self.tokens):
            last = self.tokens[-1][0] if self.tokens else None
            raise self.error(last, f"missing line: expected {what} after this line, found the end of the file")
        line, tok = self.tokens[self.i]
        self.i += 1
        try:
            x = float(tok)
        except ValueError:
            raise self.error(line, f"{what}: {tok!r} is not a number") from None
        if not math.isfinite(x):
            raise self.error(line, f"{what}: {tok!r} is not a finite number")
        return x, line


def _check(stream: _Stream, line: int, what: str, x: float, ok: bool, limit: str) -> None:
    if not ok:
        raise stream.error(line, f"{what} = {x:g} must be {limit}")


def _read_sphere(s: _Stream, name: str, third: str, check: bool) -> Sphere:
    d_sphere, l_sphere = s.number(f"{name} sphere diameter [mm]")
    ports = []
    for port in ("sample port", third, "detector port"):
        d, line = s.number(f"{name} sphere {port} diameter [mm]")
        ports.append((port, d, line))
    r_wall, l_wall = s.number(f"{name} sphere wall reflectance")
    if check:
        _check(s, l_sphere, f"{name} sphere diameter", d_sphere, d_sphere > 0, "> 0 mm")
        for port, d, line in ports:
            _check(s, line, f"{name} sphere {port} diameter", d, d >= 0, ">= 0 mm")
            _check(s, line, f"{name} sphere {port} diameter", d, d < d_sphere,
                   f"smaller than the sphere diameter {d_sphere:g} mm")
        _check(s, l_wall, f"{name} sphere wall reflectance", r_wall, 0.0 < r_wall < 1.0, "in (0, 1)")
    sphere = Sphere(d_sphere, ports[0][1], ports[1][1], ports[2][1], r_wall)
    if check and not sphere.a_wall > 0:
        raise s.error(ports[0][2], f"{name} sphere: the ports cover the whole sphere wall (port area fractions sum "
                      f"to {1 - sphere.a_wall:.3g} >= 1)")
    return sphere


def parse_rxt(text: str, path: str = "<rxt>") -> RxtFile:
    """Parse the text of an ``.rxt`` file; raises :class:`RxtError` naming the line and value of any problem."""
    if not text.startswith(MAGIC):
        first = text.splitlines()[0][:20] if text else ""
        raise RxtError(f"{path} line 1: an IAD file must begin with {MAGIC!r} (found {first!r})")
    flat, by_line, comments = _tokens(text[len(MAGIC):])
    s = _Stream(path, flat)
    n_sample, line = s.number("index of refraction of the sample")
    _check(s, line, "index of refraction of the sample", n_sample, 1.0 <= n_sample <= 3.0, "in [1, 3]")
    n_slide, l_ns = s.number("index of refraction of the slides")
    d, l_d = s.number("sample thickness [mm]")
    _check(s, l_d, "sample thickness", d, d > 0, "> 0 mm")
    d_slide, l_ds = s.number("slide thickness [mm]")
    _check(s, l_ds, "slide thickness", d_slide, d_slide >= 0, ">= 0 mm")
    # IAD's rules (Read_Header): thickness 0 or index 1 or 0 means no slide
    if d_slide == 0.0 or n_slide in (0.0, 1.0):
        n_slide, d_slide = 1.0, 0.0
    _check(s, l_ns, "index of refraction of the slides", n_slide, 1.0 <= n_slide <= 3.0, "in [1, 3] (or 0: none)")
    beam, l_b = s.number("beam diameter [mm]")
    _check(s, l_b, "beam diameter", beam, beam > 0, "> 0 mm")
    r_std, l_std = s.number("reflectance of the calibration standard")
    _check(s, l_std, "reflectance of the calibration standard", r_std, 0.0 < r_std <= 1.0, "in (0, 1]")
    spheres, l_sp = s.number("number of spheres")
    _check(s, l_sp, "number of spheres", spheres, spheres in (0.0, 1.0, 2.0), "0, 1 or 2")
    num_spheres = int(spheres)
    r_sphere = _read_sphere(s, "reflectance", "entrance port", num_spheres > 0)
    t_sphere = _read_sphere(s, "transmittance", "exit port", num_spheres > 0)
    if num_spheres > 0:
        for name, sph in (("reflectance", r_sphere), ("transmittance", t_sphere)):
            if beam > sph.d_sample_mm:
                raise s.error(l_b, f"beam diameter = {beam:g} mm must not exceed the {name} sphere's sample port "
                              f"diameter {sph.d_sample_mm:g} mm")
    instrument = Instrument(n_sample, n_slide, d, d_slide, beam, r_std, num_spheres, r_sphere, t_sphere)

    # the data legend: the rest of the line holding the next token
    if s.i >= len(flat):
        raise s.error(flat[-1][0] if flat else None, "missing line: expected the data legend (number of readings "
                      "or column labels), found the end of the file")
    legend_line = flat[s.i][0]
    line_toks = [t for _, t in by_line[legend_line - 1]]
    start = sum(1 for no, _ in flat[:s.i] if no == legend_line)
    legend = "".join(line_toks[start:]).replace("-", "")
    s.i += len(line_toks) - start
    labels: list[str] | None
    if legend[0] in "1234567":
        readings = int(legend[0])
        if readings > 3:
            raise s.error(legend_line, f"number of readings = {readings}: only 1, 2 or 3 (M_R, M_T, M_U) are "
                          "supported (per-row wall and standard reflectances would need one emulator per row)")
        labels = None
    else:
        labels = list(legend)
        bad = [c for c in labels if c not in SUPPORTED_LABELS]
        if bad:
            raise s.error(legend_line, f"data legend {legend!r}: column label {bad[0]!r} is not supported "
                          f"(supported: {' '.join(SUPPORTED_LABELS)})")
        if len(set(labels)) != len(labels):
            raise s.error(legend_line, f"data legend {legend!r}: a column label repeats")
        if "r" not in labels:
            raise s.error(legend_line, f"data legend {legend!r}: needs an 'r' (M_R) column")
        if "u" in labels and "t" not in labels:
            raise s.error(legend_line, f"data legend {legend!r}: a 'u' (M_U) column needs a 't' (M_T) column")
        readings = 1 + ("t" in labels) + ("u" in labels)

    rows: list[dict] = []
    for toks in by_line[legend_line:]:
        if not toks:
            continue
        line = toks[0][0]
        values = []
        for _, tok in toks:
            try:
                x = float(tok)
            except ValueError:
                raise s.error(line, f"row value {tok!r} is not a number") from None
            if not math.isfinite(x):
                raise s.error(line, f"row value {tok!r} is not a finite number")
            values.append(x)
        row: dict[str, float | int | None] = {"line": line, "wavelength_nm": None, "m_r": None, "m_t": None,
                                              "m_u": None, "g": None}
        if labels is None:
            with_wl = values[0] > 1.0  # IAD: a first value above 1 is the wavelength
            want = readings + with_wl
            if len(values) != want:
                raise s.error(line, f"wrong count: expected {want} values ({'wavelength, ' if with_wl else ''}"
                              f"{readings} reading{'s' * (readings > 1)}), found {len(values)}")
            if with_wl:
                row["wavelength_nm"] = values.pop(0)
            for key, x in zip(("m_r", "m_t", "m_u"), values, strict=False):
                row[key] = x
        else:
            if len(values) != len(labels):
                raise s.error(line, f"wrong count: expected {len(labels)} values (columns {' '.join(labels)}), "
                              f"found {len(values)}")
            for c, x in zip(labels, values, strict=True):
                row[SUPPORTED_LABELS[c]] = x
        for key, name in (("m_r", "M_R"), ("m_t", "M_T"), ("m_u", "M_U")):
            v = row[key]
            if v is not None and not 0.0 <= v <= 1.0:
                raise s.error(line, f"{name} = {v:g} must be in [0, 1]")
        g, wl_nm = row["g"], row["wavelength_nm"]
        if g is not None and not -1.0 < g < 1.0:
            raise s.error(line, f"g = {g:g} must be in (-1, 1)")
        if wl_nm is not None and not wl_nm > 0:
            raise s.error(line, f"wavelength = {wl_nm:g} must be > 0 nm")
        if row["m_u"] == 0.0:
            row["m_u"] = None  # IAD: an M_U of 0 is "not measured"
        rows.append(row)
    if not rows:
        raise s.error(legend_line, "missing lines: no data rows after the data legend")
    wl = [r["wavelength_nm"] is not None for r in rows]
    if any(wl) and not all(wl):
        first = rows[wl.index(not wl[0])]["line"]
        raise s.error(int(first or 0), "some rows have a wavelength and some do not")
    return RxtFile(path=path, instrument=instrument, readings=readings, rows=rows, comments=comments)


def read_rxt(path: str | Path) -> RxtFile:
    """Read and parse an ``.rxt`` file (see :func:`parse_rxt`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise RxtError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return parse_rxt(text, str(p))
