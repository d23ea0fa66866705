"""A camera model for rendered frames (the ``camera`` world, docs/scenes.md "The camera model").

The ray caster's output is a clean, noise-free picture. :func:`expose` turns one rendered
frame into what an RGB-D camera like AVD's (a Kinect v2: 1920×1080 colour, time-of-flight
depth) would store:

1. the rendered BGR is read as sRGB and linearised;
2. slight defocus: a Gaussian blur of :attr:`CameraParams.blur_sigma_1920` px at 1920 wide,
   scaled with the frame's width (optics act before the sensor);
3. auto-exposure: a gain putting the ``ae_percentile`` of luminance at ``ae_target``,
   limited to ``ae_max_gain`` either way, with a small per-frame metering error;
4. sensor noise in linear light: shot noise (Poisson, approximated by a Gaussian of variance
   equal to the electron count) plus Gaussian read noise, clipped at full well;
5. grey-world white balance with a small per-frame random error per channel;
6. sRGB encoding to 8 bits, then JPEG at ``jpeg_quality``: the stored frame *is* the
   decoded JPEG (:func:`develop` returns the bytes, :func:`expose` the decoded pixels);
7. depth like a time-of-flight camera (:mod:`.camera_depth`): noise growing with distance,
   holes at depth edges and on dark or glossy surfaces, no return outside its range.

Deterministic per ``seed`` (:func:`avskit_scenes.synthetic.camera_world.frame_seed` gives
one per scene and pose). Pure numpy + OpenCV.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraParams:
    """Parameters of :func:`expose`; each says where its value comes from (never from a
    method's success rate)."""

    #: metering: the median luminance (robust to a lamp or a window in view; consumer
    #: cameras' average/centre-weighted metering lands close to it in indoor scenes)
    ae_percentile: float = 50.0
    #: linear mid grey: the 18 % reflectance that reflected-light meters are calibrated to
    #: (ISO 2720's K ≈ 12.5 puts a meter's reading at ~18 % grey); sRGB 118
    ae_target: float = 0.18
    #: the exposure gain's limit either way (±2 EV): beyond it the camera runs out of exposure
    #: time (a Kinect v2 runs at 30 or 15 fps: 33–66 ms) or of analogue gain
    ae_max_gain: float = 4.0
    #: per-frame metering error (std, EV): consecutive frames of consumer cameras flicker by
    #: about a tenth of a stop as AE hunts
    ae_error_ev: float = 0.1
    #: per-channel error of the white balance gains (std, relative): grey-world AWB's colour
    #: casts of a few per cent (Barnard et al. 2002, "A comparison of computational colour
    #: constancy algorithms")
    wb_error: float = 0.02
    #: grey-world gains are limited to this factor (AWB presets span ~2800–6500 K)
    wb_max_gain: float = 1.6
    #: electrons a pixel collects at linear 1.0 after exposure: full well of a ~3 µm
    #: consumer CMOS pixel (~6000–10000 e⁻) divided by the analogue gain indoors (ISO ~400,
    #: ×3–4 at 100–300 lux); mid grey then holds ~450 e⁻ (SNR ≈ 21)
    electrons_at_white: float = 2500.0
    #: read noise (std, electrons at that gain): 2–5 e⁻ for consumer CMOS sensors
    read_noise_e: float = 3.0
    #: defocus blur (Gaussian sigma, px at 1920 wide): a fixed-focus lens (Kinect v2's colour
    #: camera) is slightly soft away from its focus distance; 0.5–1 px at 1080p
    blur_sigma_1920: float = 0.7
    #: stored JPEG quality: AVD stores its colour frames as JPEG (``jpg_rgb``) without saying
    #: the quality; 90 is the common "high quality" setting of capture tools, a little below
    #: the ``v1`` world's 92, so that compression is not cleaner than the data it imitates
    jpeg_quality: int = 90
    #: depth noise (std, mm) = ``depth_sigma0_mm`` + ``depth_sigma2_mm`` · z² (z in m):
    #: ~1.5 mm at 1 m to ~1 cm at 4 m, Kinect v2's axial noise (Fankhauser et al. 2015,
    #: "Kinect v2 for mobile robot navigation: evaluation and modeling")
    depth_sigma0_mm: float = 0.93
    depth_sigma2_mm: float = 0.567
    #: Kinect v2's range: no return nearer than 0.5 m or beyond 8 m (the SDK's data sheet)
    depth_min_mm: int = 500
    depth_max_mm: int = 8000
    #: edge holes: a pixel is dropped where depth within one depth-camera pixel jumps by more
    #: than max(``edge_jump_mm``, ``edge_jump_rel`` · z) (the SDK drops "flying pixels"
    #: mixing foreground and background at discontinuities)
    edge_jump_mm: float = 50.0
    edge_jump_rel: float = 0.05
    #: one depth pixel in colour pixels at 1920 wide: Kinect v2 depth is 512 px over 70.6°,
    #: its colour camera 1920 px over 84.1° → 1920 / (512 · 84.1 / 70.6) ≈ 3.15
    depth_px_1920: float = 3.15
    #: dark surfaces: time-of-flight returns fail where the surface reflects little light;
    #: below this linear luminance the chance of a hole grows to 1 at black
    dark_luminance: float = 0.02
    #: glossy objects (glass, glazed mugs, shiny packaging) reflect the IR away: this share
    #: of object instances (by a hash of their id) loses ``glossy_drop`` of its pixels
    glossy_share: float = 0.2
    glossy_drop: float = 0.35
    #: depth stored at the depth camera's own resolution (512×424 for a Kinect v2) instead of
    #: the colour frame's (AVD's ``high_res_depth`` is registered to the colour frames: None)
    depth_size: tuple[int, int] | None = None


_SRGB_TO_LINEAR = None
_LINEAR_TO_SRGB = None
_LUT_BITS = 14


def _luts() -> tuple[np.ndarray, np.ndarray]:
    global _SRGB_TO_LINEAR, _LINEAR_TO_SRGB
    if _SRGB_TO_LINEAR is None:
        v = np.arange(256, dtype=np.float64) / 255.0
        _SRGB_TO_LINEAR = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)
        x = np.arange((1 << _LUT_BITS) + 1, dtype=np.float64) / (1 << _LUT_BITS)
        s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
        _LINEAR_TO_SRGB = np.clip(np.round(s * 255.0), 0, 255).astype(np.uint8)
    return _SRGB_TO_LINEAR, _LINEAR_TO_SRGB


def to_linear(bgr: np.ndarray) -> np.ndarray:
    """uint8 sRGB (…, 3) → float32 linear light."""
    import cv2

    return cv2.LUT(np.ascontiguousarray(bgr, dtype=np.uint8), _luts()[0])


def to_srgb8(lin: np.ndarray) -> np.ndarray:
    """float linear light (clipped to 0..1) → uint8 sRGB (a 14-bit lookup)."""
    idx = np.clip(lin, 0.0, 1.0) * float(1 << _LUT_BITS) + 0.5
    return _luts()[1][idx.astype(np.int32)]


def luminance(lin_bgr: np.ndarray) -> np.ndarray:
    """Linear luminance (Rec. 709 weights) of linear BGR."""
    return lin_bgr[..., 2] * 0.2126 + lin_bgr[..., 1] * 0.7152 + lin_bgr[..., 0] * 0.0722


def exposure_gain(lin: np.ndarray, p: CameraParams, rng: np.random.Generator) -> float:
    """The auto-exposure gain of one frame (metered on a 1/4-resolution lattice)."""
    y = luminance(lin[::4, ::4])
    level = float(np.percentile(y, p.ae_percentile)) if y.size else 0.0
    gain = p.ae_target / level if level > 1e-6 else p.ae_max_gain
    gain = float(np.clip(gain, 1.0 / p.ae_max_gain, p.ae_max_gain))
    return gain * float(2.0 ** (p.ae_error_ev * rng.standard_normal()))


def white_balance(lin: np.ndarray, p: CameraParams, rng: np.random.Generator) -> np.ndarray:
    """Grey-world gains (B, G, R; G = 1 before the error) with a per-channel random error."""
    mean = lin[::4, ::4].reshape(-1, 3).mean(axis=0).astype(np.float64)
    g = np.where(mean > 1e-6, mean[1] / np.maximum(mean, 1e-6), 1.0)
    g = np.clip(g, 1.0 / p.wb_max_gain, p.wb_max_gain)
    return (g * (1.0 + p.wb_error * rng.standard_normal(3))).astype(np.float32)


def sensor_noise(raw: np.ndarray, p: CameraParams, rng: np.random.Generator) -> np.ndarray:
    """Shot + read noise on exposed linear light (0..1 = 0..``electrons_at_white``), clipped at full well."""
    e = np.maximum(raw, 0.0) * np.float32(p.electrons_at_white)
    sd = np.sqrt(e + np.float32(p.read_noise_e ** 2))
    from avskit_scenes.synthetic.camera_depth import gaussian

    noisy = e + sd * gaussian(rng, raw.shape)
    return np.clip(noisy * np.float32(1.0 / p.electrons_at_white), 0.0, 1.0)


def expose_linear(bgr: np.ndarray, p: CameraParams, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1–6 up to the 8-bit image before JPEG: (bgr uint8, clean linear luminance)."""
    import cv2

    lin = to_linear(bgr)
    clean_y = luminance(lin)
    sigma = p.blur_sigma_1920 * bgr.shape[1] / 1920.0
    if sigma >= 0.2:
        lin = cv2.GaussianBlur(lin, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    gain = exposure_gain(lin, p, rng)
    wb = white_balance(lin, p, rng)
    raw = sensor_noise(lin * np.float32(gain), p, rng)
    return to_srgb8(raw * wb), clean_y


def encode_jpeg(bgr: np.ndarray, quality: int) -> bytes:
    """The JPEG bytes of ``bgr`` (OpenCV's encoder, as the AVD writer's ``cv2.imwrite``)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV without a JPEG codec
        raise RuntimeError("OpenCV cannot encode JPEG")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """BGR uint8 of JPEG bytes, as the AVD loader reads a stored frame (``cv2.IMREAD_COLOR``)."""
    import cv2

    return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)


def develop(bgr: np.ndarray, depth_mm: np.ndarray, seed: int, p: CameraParams | None = None,
            ids: np.ndarray | None = None, depth_inputs: tuple | None = None) -> tuple[bytes, np.ndarray]:
    """(JPEG bytes, depth uint16 mm) a camera stores for one rendered frame (module docstring).

    ``bgr`` (H, W, 3) uint8 and ``depth_mm`` (uint16) are the renderer's; ``ids`` its
    instance ids (glossy objects; None: none). ``depth_inputs`` = (bgr, depth, ids) rendered
    at the depth camera's own size (:attr:`CameraParams.depth_size`) replaces the depth
    channel's inputs. Everything random is drawn from ``seed``.
    """
    from avskit_scenes.synthetic.camera_depth import kinect_depth

    p = p if p is not None else CameraParams()
    rng = np.random.default_rng(int(seed) & ((1 << 63) - 1))
    img, clean_y = expose_linear(np.asarray(bgr, dtype=np.uint8), p, rng)
    jpeg = encode_jpeg(img, p.jpeg_quality)
    drng = np.random.default_rng([int(seed) & ((1 << 63) - 1), 1])  # depth: its own stream
    if depth_inputs is not None:
        dbgr, d, dids = depth_inputs
        out = kinect_depth(d, luminance(to_linear(dbgr)), dids, p, drng, depth_px=1.0)
    else:
        px = p.depth_px_1920 * np.shape(depth_mm)[1] / 1920.0
        out = kinect_depth(depth_mm, clean_y, ids, p, drng, depth_px=px)
    return jpeg, out


def expose(bgr: np.ndarray, depth_mm: np.ndarray, seed: int, p: CameraParams | None = None,
           ids: np.ndarray | None = None, depth_inputs: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(bgr uint8, depth uint16 mm) as stored and read back: :func:`develop`'s JPEG decoded."""
    jpeg, depth = develop(bgr, depth_mm, seed, p, ids, depth_inputs)
    return decode_jpeg(jpeg), depth
