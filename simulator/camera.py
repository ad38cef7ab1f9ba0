"""Camera images: integer counts per pixel and band, turned into radiance, CIE 1931 XYZ and sRGB.

The camera (:class:`simulator.scene.CameraDetector`) is a thin lens focused on the scene's outer surfaces; the
forward kernel counts, per pixel and spectral band, the photons that leave the outer surface and whose straight
ray crosses the lens disk, in the pixel that holds the perspective projection of their exit point through the lens
centre. This module turns the counts into physical units.

Units
-----
*Counts* are photons per pixel per band (integers, summed over the run). *Spectral radiance* (per watt of source
power) is

    L(pixel, band) = sum over counts of (photon energy / mean launched photon energy) / (N * G * dlambda)

in W sr^-1 m^-2 nm^-1 per W emitted by the light, with N the launched photons, dlambda the band width and G the
pixel's étendue between the lens and the scene, in the ambient medium:

    G = A_lens * integral over the pixel of cos(theta) dOmega = A_lens * integral dx dy / (1 + x^2 + y^2)^2

(x, y the image-plane coordinates at unit distance from the lens; the integral is done in closed form, and is
exact for a lens small compared with its distance to the scene). A count's photon energy is taken at its band's
centre for fluorescence and for a spectral source, and at the exact line for elastic light of a line source (so
10 nm bands move a fluorescence photon's energy by at most +-1% at 500 nm; the mean error is far smaller).

*CIE 1931 XYZ* are the radiance weighted by the 2-degree colour-matching functions (colour-science's
``MSDS_CMFS['CIE 1931 2 Degree Standard Observer']``, integrated over each band of their linear interpolant):
X = sum_b L_b int_b xbar(lambda) dlambda, in W sr^-1 m^-2 per W of source; 683 lm/W x Y is the luminance in
cd m^-2 per W of source.

*sRGB*: an exposure factor k scales XYZ so that the 99th percentile of Y over the lit pixels (Y > 0) of all the
images being exposed together maps to Y = 1 (brighter pixels clip), then ``colour.XYZ_to_sRGB`` (D65, the sRGB
transfer function) and clipping to [0, 1]; monochromatic colours outside the sRGB gamut clip too. The factor is
returned and written into the PNG's text chunks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .checks import mean_launched_energy
from .lower import KernelInputs
from .scene import Scene
from .spectral import integrate_bins
from .stats import binomial_stderr

LUMINOUS_EFFICACY_LM_PER_W = 683.0
EXPOSURE_PERCENTILE = 99.0
CMFS_NAME = "CIE 1931 2 Degree Standard Observer"


class CameraResult(BaseModel):
    """One camera's image: a small summary (in the JSON dump) and the arrays (left out of it; see ``save_npz``)."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    name: str
    pixels: tuple[int, int]
    """Width, height."""
    position_cm: tuple[float, float, float]
    look_at_cm: tuple[float, float, float]
    fov_deg: float
    lens_radius_cm: float
    tan_half_fov: tuple[float, float]
    """Half-width and half-height of the image at unit distance from the lens."""
    band_edges_nm: list[float]
    launched_photons: int
    photons_per_nm: list[float]
    """Image-summed photons per nm per launched photon, per band."""
    photons_per_nm_stderr: list[float]
    fluorescence_photons_per_nm: list[float]
    fluorescence_photons_per_nm_stderr: list[float]
    total: float
    """Photons recorded anywhere in the image per launched photon."""
    total_stderr: float
    fluorescence_total: float
    fluorescence_total_stderr: float
    energy_fraction: float
    """Energy recorded by the camera as a fraction of the energy the light emitted."""
    energy_fraction_stderr: float
    counts: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, bands) int64: all photons (row 0 at the top of the image)."""
    fluorescence_counts: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, bands) int64: photons that fluoresced."""
    energy_per_count: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(2, bands): energy of an elastic (row 0) and a fluorescence (row 1) count, in launched mean photon energies."""
    xyz: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, 3) CIE 1931 XYZ of all light, W sr^-1 m^-2 per W of source."""
    fluorescence_xyz: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, 3) CIE 1931 XYZ of the fluorescence alone."""
    estimator: str | None = Field(None, exclude_if=lambda v: v is None)
    """``"light_tracing"`` (or ``"bidirectional"``: MIS with the lens hits) for an image made by next-event
    estimation (expected photons, floats); left out of
    the JSON for the forward camera (integer counts), whose dumps stay those of before."""
    median_relative_error_lit: float | None = Field(None, exclude_if=lambda v: v is None)
    """Median over the pixels holding at least 1% of the peak luminance of the relative standard error of their
    luminance (light tracing; for a forward image :func:`forward_luminance_error` gives it, left out of its JSON)."""
    counts_stderr: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, bands) standard errors of ``counts`` (light tracing: from the spread of per-chunk images)."""
    fluorescence_counts_stderr: np.ndarray | None = Field(None, exclude=True, repr=False)
    block_counts: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(ceil(height / 8), ceil(width / 8)) photons per launched photon in 8 x 8 pixel blocks, all bands (light
    tracing; their errors in ``block_counts_stderr`` include the correlation between a photon's pixels)."""
    block_counts_stderr: np.ndarray | None = Field(None, exclude=True, repr=False)
    luminance_relative_error: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width) relative standard error of each pixel's luminance (NaN where it is 0; light tracing)."""
    scenery_samples_per_pixel: int | None = Field(None, exclude_if=lambda v: v is None)
    """Camera paths per pixel of the scenery's image (scenes with ``scenery``; left out of the JSON otherwise)."""
    scenery_band_samples: list[int] | None = Field(None, exclude_if=lambda v: v is None)
    """Camera paths per pixel of each band of the scenery's image under ``scenery.band_allocation`` "cie" (left out
    of the JSON otherwise: ``scenery_samples_per_pixel`` in every band)."""
    glow_median_relative_error_lit: float | None = Field(None, exclude_if=lambda v: v is None)
    """``median_relative_error_lit`` of the beam's image alone (scenes with ``scenery``, where
    ``median_relative_error_lit`` is that of the whole image: beam plus scenery)."""
    scenery_radiance: np.ndarray | None = Field(None, exclude=True, repr=False)
    """(height, width, bands) spectral radiance of the scenery lit by its dim light (camera paths), W sr^-1 m^-2
    nm^-1 per W of source; included in :meth:`spectral_radiance` and ``xyz`` (not in ``counts``)."""
    scenery_radiance_stderr: np.ndarray | None = Field(None, exclude=True, repr=False)

    # ------------------------------------------------------------------ derived quantities
    @property
    def band_widths_nm(self) -> np.ndarray:
        """Width of each band (nm)."""
        return np.diff(np.asarray(self.band_edges_nm))

    @property
    def band_centres_nm(self) -> np.ndarray:
        """Centre of each band (nm)."""
        e = np.asarray(self.band_edges_nm)
        return 0.5 * (e[1:] + e[:-1])

    def etendue_cm2_sr(self) -> np.ndarray:
        """(height, width) étendue of each pixel between the lens and the scene, cm^2 sr."""
        return pixel_etendue_cm2_sr(self.tan_half_fov, self.pixels, self.lens_radius_cm)

    def _arrays(self, *names: str) -> list[np.ndarray]:
        """The image arrays ``names`` (attribute names); an error when the counts are not loaded."""
        if self.counts is None:
            raise ValueError(f"camera '{self.name}': the image arrays are not loaded (results read from JSON carry "
                             "only the summary; load the .npz)")
        return [getattr(self, name) for name in names]

    def spectral_radiance(self, fluorescence_only: bool = False) -> np.ndarray:
        """(height, width, bands) spectral radiance, W sr^-1 m^-2 nm^-1 per W of source power."""
        counts, fl_counts, energy_per_count = self._arrays("counts", "fluorescence_counts", "energy_per_count")
        fl = np.asarray(fl_counts, dtype=float)
        energy = fl * energy_per_count[1]
        if not fluorescence_only:
            energy = energy + (counts - fl_counts) * energy_per_count[0]
        g_m2 = self.etendue_cm2_sr() * 1e-4
        radiance = energy / (self.launched_photons * g_m2[:, :, None] * self.band_widths_nm[None, None, :])
        if self.scenery_radiance is not None and not fluorescence_only:
            radiance = radiance + self.scenery_radiance
        return radiance

    def save_npz(self, path: str | Path) -> Path:
        """Write the image arrays and band edges to ``path`` (numpy .npz; keys as the attribute names)."""
        path = Path(path)
        np.savez_compressed(path, counts=self.counts, fluorescence_counts=self.fluorescence_counts,  # type: ignore[arg-type]
                            band_edges_nm=np.asarray(self.band_edges_nm), xyz=self.xyz,  # type: ignore[arg-type]
                            fluorescence_xyz=self.fluorescence_xyz,  # type: ignore[arg-type]
                            etendue_cm2_sr=self.etendue_cm2_sr(),
                            energy_per_count=self.energy_per_count,  # type: ignore[arg-type]
                            launched_photons=self.launched_photons,
                            **{k: getattr(self, k) for k in ("counts_stderr", "fluorescence_counts_stderr",
                                                             "luminance_relative_error", "scenery_radiance",
                                                             "scenery_radiance_stderr")
                               if getattr(self, k) is not None})
        return path


def save_exr(camera: CameraResult, path: str | Path) -> Path:
    """Write ``camera``'s linear images as OpenEXR (the ``openexr`` package): channels ``X``, ``Y``, ``Z`` (CIE 1931
    XYZ, W sr^-1 m^-2 per W of source) and ``L.<centre>nm`` per band (spectral radiance, W sr^-1 m^-2 nm^-1 per W
    of source), float32, row 0 at the top; the units and the photon count in the header."""
    import OpenEXR  # optional dependency, loaded when an EXR is written

    path = Path(path)
    channels = {c: np.ascontiguousarray(camera.xyz[..., i], dtype=np.float32)  # type: ignore[index]
                for i, c in enumerate("XYZ")}
    radiance = camera.spectral_radiance()
    for b, centre in enumerate(camera.band_centres_nm):
        channels[f"L.{centre:g}nm"] = np.ascontiguousarray(radiance[..., b], dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "fluorosim_units": "X, Y, Z: W sr^-1 m^-2 per W of source; L.*: W sr^-1 m^-2 nm^-1 per W of source",
              "fluorosim_photons": str(camera.launched_photons), "fluorosim_camera": camera.name}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))
    return path


def pixel_etendue_cm2_sr(tan_half: tuple[float, float], pixels: tuple[int, int], lens_radius_cm: float
                         ) -> np.ndarray:
    """(height, width) étendue A_lens * integral of dx dy / (1 + x^2 + y^2)^2 over each pixel (cm^2 sr).

    The integral over [0, X] x [0, Y] is (X / 2a) atan(Y / a) + (Y / 2b) atan(X / b), a = sqrt(1 + X^2),
    b = sqrt(1 + Y^2) (odd in X and in Y), so each pixel is four corner terms.
    """
    w, h = pixels
    xs = tan_half[0] * np.linspace(-1.0, 1.0, w + 1)
    ys = tan_half[1] * np.linspace(1.0, -1.0, h + 1)  # row 0 at the top
    x, y = np.meshgrid(xs, ys)
    a = np.sqrt(1.0 + x * x)
    b = np.sqrt(1.0 + y * y)
    f = 0.5 * (x / a * np.arctan(y / a) + y / b * np.arctan(x / b))
    per_pixel = -(f[1:, 1:] - f[1:, :-1] - f[:-1, 1:] + f[:-1, :-1])  # y decreases with the row
    return math.pi * lens_radius_cm**2 * per_pixel


def cmf_band_integrals(band_edges_nm: np.ndarray) -> np.ndarray:
    """(bands, 3) integrals of the CIE 1931 2-degree xbar, ybar, zbar over each band (nm)."""
    import colour

    cmfs = colour.MSDS_CMFS[CMFS_NAME]
    wl = np.asarray(cmfs.wavelengths, dtype=float)
    values = np.asarray(cmfs.values, dtype=float)
    return np.stack([integrate_bins(wl, values[:, i], np.asarray(band_edges_nm, dtype=float))[0]
                     for i in range(3)], axis=1)


def radiance_to_xyz(radiance: np.ndarray, band_edges_nm: np.ndarray) -> np.ndarray:
    """(..., 3) CIE XYZ of a spectral radiance (..., bands) given per nm over the bands."""
    return radiance @ cmf_band_integrals(band_edges_nm)


def exposure_factor(xyz_images: list[np.ndarray], percentile: float = EXPOSURE_PERCENTILE) -> float:
    """Factor that maps the ``percentile`` of Y over the lit pixels of all ``xyz_images`` to 1 (1.0 if none lit)."""
    ys = np.concatenate([np.asarray(im)[..., 1].ravel() for im in xyz_images])
    lit = ys[ys > 0]
    if lit.size == 0:
        return 1.0
    level = float(np.percentile(lit, percentile))
    return 1.0 / level if level > 0 else 1.0


def xyz_to_srgb(xyz: np.ndarray, factor: float) -> np.ndarray:
    """Exposed, display-encoded sRGB in [0, 1]: ``colour.XYZ_to_sRGB(factor * xyz)``, clipped."""
    import colour

    rgb = colour.XYZ_to_sRGB(np.asarray(xyz, dtype=float) * factor)
    return np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)


def write_png(path: str | Path, srgb: np.ndarray, text: dict[str, str] | None = None) -> Path:
    """Write an (height, width, 3) sRGB image in [0, 1] as an 8-bit PNG with ``text`` in its tEXt chunks."""
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    path = Path(path)
    info = PngInfo()
    for k, v in (text or {}).items():
        info.add_text(k, v)
    Image.fromarray(np.round(np.clip(srgb, 0.0, 1.0) * 255.0).astype(np.uint8), mode="RGB").save(path, pnginfo=info)
    return path


def camera_png(camera: CameraResult, path: str | Path, *, fluorescence_only: bool = False,
               factor: float | None = None) -> tuple[Path, float]:
    """Write ``camera``'s sRGB rendering to ``path``; returns the path and the exposure factor used.

    The exposure (unless ``factor`` is given) maps the 99th percentile of the image's luminance over its lit
    pixels to 1; the factor, its definition and the units of XYZ are written into the PNG's text chunks.
    """
    xyz = camera.fluorescence_xyz if fluorescence_only else camera.xyz
    if factor is None:
        factor = exposure_factor([xyz])  # type: ignore[list-item]  # set by camera_results (None: JSON-loaded)
    srgb = xyz_to_srgb(xyz, factor)  # type: ignore[arg-type]
    text = {
        "Software": "fluorosim",
        "Title": f"camera '{camera.name}' ({'fluorescence only' if fluorescence_only else 'all light'})",
        "exposure_factor": f"{factor:.6g}",
        "exposure": (f"sRGB = XYZ_to_sRGB(k * XYZ), k = {factor:.6g} per (W sr^-1 m^-2 per W of source); k maps the "
                     f"{EXPOSURE_PERCENTILE:g}th percentile of luminance Y over the lit pixels to 1"),
        "photons": str(camera.launched_photons),
    }
    return write_png(path, srgb, text), factor


def camera_results(scene: Scene, ki: KernelInputs, tally) -> dict[str, CameraResult]:
    """Per-camera results of a forward run: the summary, the count images, and XYZ (needs colour-science)."""
    cams = scene.cameras
    if not cams:
        return {}

    n = tally.photons
    image = tally.cam_image
    e0 = mean_launched_energy(ki)
    out = {}
    for k, cam in enumerate(cams):
        w, h, nb = (int(v) for v in ki.cam_shape[k])
        cells = w * h * nb
        start = int(ki.cam_offset[k])
        block = image[2 * start: 2 * (start + cells)].reshape(h, w, nb, 2)
        fl = np.ascontiguousarray(block[..., 1])
        total = np.ascontiguousarray(block[..., 0] + block[..., 1])
        _, edges = scene.camera_bands(cam)
        centres = 0.5 * (edges[1:] + edges[:-1])
        widths = np.diff(edges)
        epc = np.empty((2, nb))
        epc[1] = (1.0 / centres) / e0
        epc[0] = (ki.inv_wavelength[ki.source_line] / e0) if ki.source_line >= 0 else epc[1]
        band_total = total.sum(axis=(0, 1))
        band_fl = fl.sum(axis=(0, 1))
        band_el = band_total - band_fl
        energy = (band_el * epc[0] + band_fl * epc[1]).sum() / n
        energy_sq = (band_el * epc[0] ** 2 + band_fl * epc[1] ** 2).sum() / n
        energy_se = math.sqrt(max(energy_sq - energy * energy, 0.0) / max(n - 1, 1))
        res = CameraResult(
            name=cam.name, pixels=(w, h), position_cm=cam.position_cm, look_at_cm=cam.look_at_cm,
            fov_deg=cam.fov_deg, lens_radius_cm=cam.lens_radius_cm, tan_half_fov=cam.tan_half_fov(),
            band_edges_nm=[float(x) for x in edges], launched_photons=n,
            photons_per_nm=(band_total / n / widths).tolist(),
            photons_per_nm_stderr=(binomial_stderr(band_total, n) / widths).tolist(),
            fluorescence_photons_per_nm=(band_fl / n / widths).tolist(),
            fluorescence_photons_per_nm_stderr=(binomial_stderr(band_fl, n) / widths).tolist(),
            total=float(band_total.sum() / n), total_stderr=float(binomial_stderr(band_total.sum(), n)),
            fluorescence_total=float(band_fl.sum() / n),
            fluorescence_total_stderr=float(binomial_stderr(band_fl.sum(), n)),
            energy_fraction=float(energy), energy_fraction_stderr=energy_se,
            counts=total, fluorescence_counts=fl, energy_per_count=epc,
        )
        res.xyz = radiance_to_xyz(res.spectral_radiance(), edges)
        res.fluorescence_xyz = radiance_to_xyz(res.spectral_radiance(fluorescence_only=True), edges)
        out[cam.name] = res
    return out


# ---------------------------------------------------------------------------------------------- light tracing
BLOCK_PX = 8
"""Side of the pixel blocks whose sums a light-traced image carries with their own errors (``block_counts``)."""
LIT_FRACTION = 0.01
"""A pixel is lit when its luminance is at least this fraction of the image's peak (``median_relative_error_lit``)."""


def _energy_per_count(scene: Scene, ki: KernelInputs, cam, e0: float) -> np.ndarray:
    """(2, bands) energy of an elastic (row 0) and a fluorescence (row 1) count, in mean launched photon energies."""
    _, edges = scene.camera_bands(cam)
    centres = 0.5 * (edges[1:] + edges[:-1])
    epc = np.empty((2, centres.size))
    epc[1] = (1.0 / centres) / e0
    epc[0] = (ki.inv_wavelength[ki.source_line] / e0) if ki.source_line >= 0 else epc[1]
    return epc


def luminance_code_weights(scene: Scene, ki: KernelInputs, cam, e0: float) -> np.ndarray:
    """(bands, 2) weight of a count (elastic, fluorescence) in a pixel's luminance, up to the pixel's 1 / (N G):
    its energy times the band's integral of ybar over the band width (so that sum counts x weight / (N G) is the
    CIE Y of the pixel in W sr^-1 m^-2 per W of source)."""
    _, edges = scene.camera_bands(cam)
    ybar = cmf_band_integrals(edges)[:, 1] / np.diff(edges)
    return (_energy_per_count(scene, ki, cam, e0) * ybar[None, :]).T


def fluorescence_count_weights(scene: Scene, ki: KernelInputs, cam) -> tuple[np.ndarray, np.ndarray]:
    """Per band of ``cam``: the weight of one fluorescence count in its pixel's luminance
    (:func:`luminance_code_weights`) and in the camera's energy (mean launched photon energies), as
    :func:`image_groupings` weighs them."""
    e0 = mean_launched_energy(ki)
    return luminance_code_weights(scene, ki, cam, e0)[:, 1], _energy_per_count(scene, ki, cam, e0)[1]


def image_groupings(scene: Scene, ki: KernelInputs) -> dict:
    """Linear reductions of a batch of per-chunk images (rows of codes ``2 * cell + fluoresced``, all cameras):
    ``name -> (reduce(rows) -> (chunks, groups), groups)`` for ``"luminance"`` (per pixel, all cameras, in
    :func:`luminance_code_weights` units), ``"bands"`` and ``"bands_fluorescence"`` (per camera band),
    ``"totals"`` (per camera: all light, fluorescence), ``"energy"`` (per camera, mean launched energies) and
    ``"blocks"`` (photons per block of BLOCK_PX x BLOCK_PX pixels, all bands, row-major per camera)."""
    e0 = mean_launched_energy(ki)
    cams = []
    for k, cam in enumerate(scene.cameras):
        w, h, nb = (int(v) for v in ki.cam_shape[k])
        cams.append((int(ki.cam_offset[k]), w, h, nb, luminance_code_weights(scene, ki, cam, e0).ravel(),
                     _energy_per_count(scene, ki, cam, e0).T.ravel()))

    def blocks(rows: np.ndarray):
        for start, w, h, nb, lw, ew in cams:
            yield rows[:, 2 * start: 2 * (start + w * h * nb)].reshape(rows.shape[0], w * h, nb, 2), lw, ew

    def luminance(rows):
        return np.concatenate([b.reshape(b.shape[0], b.shape[1], -1) @ lw for b, lw, _ in blocks(rows)], axis=1)

    def bands(rows):
        return np.concatenate([b.sum(axis=(1, 3)) for b, _, _ in blocks(rows)], axis=1)

    def bands_fl(rows):
        return np.concatenate([b[..., 1].sum(axis=1) for b, _, _ in blocks(rows)], axis=1)

    def totals(rows):
        return np.concatenate([np.stack((b.sum(axis=(1, 2, 3)), b[..., 1].sum(axis=(1, 2))), axis=1)
                               for b, _, _ in blocks(rows)], axis=1)

    def blocks8(rows):
        out = []
        for (_, w, h, _, _, _), (b, _, _) in zip(cams, blocks(rows), strict=True):
            per_pixel = b.sum(axis=(2, 3)).reshape(rows.shape[0], h, w)
            hb, wb = -(-h // BLOCK_PX), -(-w // BLOCK_PX)
            padded = np.zeros((rows.shape[0], hb * BLOCK_PX, wb * BLOCK_PX))
            padded[:, :h, :w] = per_pixel
            out.append(padded.reshape(rows.shape[0], hb, BLOCK_PX, wb, BLOCK_PX).sum(axis=(2, 4)).reshape(
                rows.shape[0], -1))
        return np.concatenate(out, axis=1)

    def energy(rows):
        return np.stack([b.sum(axis=1).reshape(b.shape[0], -1) @ ew for b, _, ew in blocks(rows)], axis=1)

    n_pix = sum(w * h for _, w, h, _, _, _ in cams)
    n_bands = sum(nb for _, _, _, nb, _, _ in cams)
    n_blocks = sum(-(-w // BLOCK_PX) * -(-h // BLOCK_PX) for _, w, h, _, _, _ in cams)
    return {"blocks": (blocks8, n_blocks), "luminance": (luminance, n_pix), "bands": (bands, n_bands),
            "bands_fluorescence": (bands_fl, n_bands),
            "totals": (totals, 2 * len(cams)), "energy": (energy, len(cams))}


def median_relative_error_lit(y: np.ndarray, y_se: np.ndarray, fraction: float = LIT_FRACTION) -> float | None:
    """Median over the pixels whose luminance ``y`` is at least ``fraction`` of the peak of the relative standard
    error ``y_se / y`` (None when no pixel is lit)."""
    y = np.asarray(y, dtype=float)
    peak = float(y.max()) if y.size else 0.0
    if not peak > 0.0:
        return None
    lit = y >= fraction * peak
    return float(np.median(np.asarray(y_se, dtype=float)[lit] / y[lit]))


def forward_luminance_error(camera: CameraResult, scene: Scene, ki: KernelInputs, k: int) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """(height, width) luminance (in :func:`luminance_code_weights` units, per launched photon) of a forward
    camera's counts and its standard error (each photon adds to one cell: Poisson errors of the counts)."""
    cam = scene.cameras[k]
    lw = luminance_code_weights(scene, ki, cam, mean_launched_energy(ki))
    counts, fl = camera._arrays("counts", "fluorescence_counts")
    el = (counts - fl).astype(float)
    n = camera.launched_photons
    y = (el * lw[:, 0] + fl * lw[:, 1]).sum(axis=2) / n
    var = (el * lw[:, 0] ** 2 + fl * lw[:, 1] ** 2).sum(axis=2) / n**2
    return y, np.sqrt(var)


def camera_results_from_image(scene: Scene, ki: KernelInputs, *, photons: int, image: np.ndarray,
                              image_stderr: np.ndarray, groups: dict,
                              estimator: str = "light_tracing") -> dict[str, CameraResult]:
    """Per-camera results of a light-tracing run (:mod:`simulator.estimators.light_tracing`): ``image`` holds
    expected photons (summed over the run) by code ``2 * cell + fluoresced``, ``image_stderr`` the standard errors
    of image / photons, ``groups`` the per-photon means and errors of :func:`image_groupings`'s reductions."""
    n = photons
    out = {}
    pix0 = band0 = 0
    lum, lum_se = groups["luminance"]
    bands, bands_se = groups["bands"]
    bfl, bfl_se = groups["bands_fluorescence"]
    tot, tot_se = groups["totals"]
    en, en_se = groups["energy"]
    blk, blk_se = groups["blocks"]
    blk0 = 0
    e0 = mean_launched_energy(ki)
    for k, cam in enumerate(scene.cameras):
        w, h, nb = (int(v) for v in ki.cam_shape[k])
        start = int(ki.cam_offset[k])
        block = image[2 * start: 2 * (start + w * h * nb)].reshape(h, w, nb, 2)
        se = image_stderr[2 * start: 2 * (start + w * h * nb)].reshape(h, w, nb, 2) * n
        _, edges = scene.camera_bands(cam)
        widths = np.diff(edges)
        y = lum[pix0: pix0 + w * h].reshape(h, w)
        y_se = lum_se[pix0: pix0 + w * h].reshape(h, w)
        res = CameraResult(
            name=cam.name, pixels=(w, h), position_cm=cam.position_cm, look_at_cm=cam.look_at_cm,
            fov_deg=cam.fov_deg, lens_radius_cm=cam.lens_radius_cm, tan_half_fov=cam.tan_half_fov(),
            band_edges_nm=[float(x) for x in edges], launched_photons=n,
            photons_per_nm=(bands[band0: band0 + nb] / widths).tolist(),
            photons_per_nm_stderr=(bands_se[band0: band0 + nb] / widths).tolist(),
            fluorescence_photons_per_nm=(bfl[band0: band0 + nb] / widths).tolist(),
            fluorescence_photons_per_nm_stderr=(bfl_se[band0: band0 + nb] / widths).tolist(),
            total=float(tot[2 * k]), total_stderr=float(tot_se[2 * k]),
            fluorescence_total=float(tot[2 * k + 1]), fluorescence_total_stderr=float(tot_se[2 * k + 1]),
            energy_fraction=float(en[k]), energy_fraction_stderr=float(en_se[k]),
            counts=block.sum(axis=3), fluorescence_counts=np.ascontiguousarray(block[..., 1]),
            counts_stderr=np.sqrt(se[..., 0] ** 2 + se[..., 1] ** 2), fluorescence_counts_stderr=se[..., 1],
            energy_per_count=_energy_per_count(scene, ki, cam, e0), estimator=estimator,
            luminance_relative_error=np.divide(y_se, y, out=np.full_like(y, np.nan), where=y > 0),
            median_relative_error_lit=median_relative_error_lit(y, y_se),
        )
        hb, wb = -(-h // BLOCK_PX), -(-w // BLOCK_PX)
        res.block_counts = blk[blk0: blk0 + hb * wb].reshape(hb, wb)
        res.block_counts_stderr = blk_se[blk0: blk0 + hb * wb].reshape(hb, wb)
        blk0 += hb * wb
        res.xyz = radiance_to_xyz(res.spectral_radiance(), edges)
        res.fluorescence_xyz = radiance_to_xyz(res.spectral_radiance(fluorescence_only=True), edges)
        out[cam.name] = res
        pix0 += w * h
        band0 += nb
    return out


def add_scenery_image(camera: CameraResult, radiance: np.ndarray, radiance_stderr: np.ndarray, y: np.ndarray,
                      y_stderr: np.ndarray, samples_per_pixel: int, beam_relative_error: np.ndarray) -> None:
    """Add the scenery's image (camera paths: ``radiance`` (height, width, bands) and the luminance ``y`` (height,
    width), W sr^-1 m^-2 (nm^-1) per W of source, with standard errors) to ``camera``'s image of the beam (in
    place): ``xyz``, the luminance errors and ``median_relative_error_lit`` become those of the sum (the two
    estimates are independent: variances add); ``glow_median_relative_error_lit`` keeps the beam's.
    ``beam_relative_error`` is the relative standard error of the beam image's luminance per pixel (NaN where 0)."""
    edges = np.asarray(camera.band_edges_nm)
    y_beam = np.asarray(camera.xyz)[..., 1]
    beam_se = np.nan_to_num(np.asarray(beam_relative_error, dtype=float) * y_beam, nan=0.0)
    camera.glow_median_relative_error_lit = median_relative_error_lit(y_beam, beam_se)
    camera.scenery_radiance = radiance
    camera.scenery_radiance_stderr = radiance_stderr
    camera.scenery_samples_per_pixel = int(samples_per_pixel)
    camera.xyz = radiance_to_xyz(camera.spectral_radiance(), edges)
    y_all = y_beam + y
    se_all = np.sqrt(beam_se**2 + y_stderr**2)
    camera.luminance_relative_error = np.divide(se_all, y_all, out=np.full_like(y_all, np.nan), where=y_all > 0)
    camera.median_relative_error_lit = median_relative_error_lit(y_all, se_all)
