#!/usr/bin/env python3
"""Measurements of our card stack against the paper's Zemax stack (issue 11, item 6).

Why this exists: the Zemax frames are the only outside reference for what the card sweep should
look like, and comparing them needs (1) the right geometric correspondence (which way the Zemax
images are oriented, which of their frames is which of ours) and (2) our frames made the way the
Zemax frames were made (full-resolution 8-bit images, registered by a bilinear warp, 4x Lanczos
downsampling), so that only optics is left to differ. Everything here is numpy (+ Pillow, which
matplotlib needs anyway), written from the authors' description of their pipeline
(cosi2016_omnifocus: `omnifocuslib.focal_stack_lens_tilts`, `_get_registered_data`) and
`../shared/zemax-stack/README.md`, not from the renderer's code.

Used by `reference/compare_zemax.py` (the stack comparison), `reference/zemax_report.py` (the
README's orientation finding and the absolute-focus tables) and `reference/test_zemax_measure.py`
(self-tests of the filters and the transforms, and the cheap orientation figures).

Conventions: images are (H, W, 3) arrays of 8-bit code values / 255, rows top to bottom. "Upright"
is ours (CONVENTIONS.md: column grows with −x_I, row with +y_I). Focus measure: the mean
|LoG| (σ = 1.5 px, the fusion's measure) of the Rec. 709 luminance of the code values inside a
card's face box, divided by the mean luminance there (so a pure gain, e.g. a different exposure,
cancels; the issue's measure).
"""
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ZEMAX_DIR = os.path.join(HERE, "zemax-stack")
FRAMES = 13

# Card centres (x, z) from the first lens surface (scenes/cards/cards.toml, paper §4.B).
CARDS = {"queen": (-70.0, -800.0), "king": (0.0, -1000.0), "jack": (70.0, -1200.0)}
CARD_H_MM = 89.0
# Zemax's Image Simulation takes the field height (89 mm) and keeps the bitmap's aspect
# (656 x 1010 px): the cards it imaged are 57.81 mm wide, not the specified 64 mm.
ZEMAX_CARD_W_MM = CARD_H_MM * 656.0 / 1010.0


# ---- small image tools ----------------------------------------------------------------------

def load_png01(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64) / 255.0


def lum(img):
    img = np.asarray(img, dtype=np.float64)
    return 0.2126 * img[..., 0] + 0.7152 * img[..., 1] + 0.0722 * img[..., 2]


def srgb_encode(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def transform(img, name):
    """The whole image turned or flipped: 'identity', 'rot180', 'fliplr' (left-right mirror),
    'flipud' (top-bottom mirror)."""
    if name == "identity":
        return img
    if name == "rot180":
        return img[::-1, ::-1]
    if name == "fliplr":
        return img[:, ::-1]
    if name == "flipud":
        return img[::-1, :]
    raise ValueError(f"unknown transform {name!r}")


def _conv1d(a, k, axis):
    """`a` convolved with the odd-length kernel `k` along `axis`, edges mirrored."""
    r = len(k) // 2
    pad = [(0, 0)] * a.ndim
    pad[axis] = (r, r)
    p = np.pad(a, pad, mode="reflect")
    out = np.zeros_like(a, dtype=np.float64)
    n = a.shape[axis]
    for i, w in enumerate(k):
        sl = [slice(None)] * a.ndim
        sl[axis] = slice(i, i + n)
        out += w * p[tuple(sl)]
    return out


def blur_kernel(kind, s):
    """A normalised blur kernel: `disk` of diameter s px (area-weighted, 8x8 supersampled) or
    `gauss` of sigma s px."""
    r = int(np.ceil(max(s, 0.5) * (1.5 if kind == 'disk' else 3.5))) + 2
    y, x = np.mgrid[-r:r+1, -r:r+1].astype(np.float64)
    if kind == 'disk':
        # area-weighted disk of diameter s (supersampled 8x)
        ss = 8; acc = np.zeros_like(x)
        for i in range(ss):
            for j in range(ss):
                dx = x + (i + 0.5) / ss - 0.5; dy = y + (j + 0.5) / ss - 0.5
                acc += (dx*dx + dy*dy) <= (s/2)**2
        kk = acc if acc.sum() > 0 else (x == 0) & (y == 0)
    else:
        kk = np.exp(-(x*x + y*y) / (2 * max(s, 1e-3)**2))
    kk = kk.astype(np.float64); return kk / kk.sum()

def fft_convolve(a, kk):
    """`a` convolved with the odd-sized kernel `kk` (zero padding), same size as `a`."""
    from numpy.fft import rfft2, irfft2
    sh = (a.shape[0] + kk.shape[0], a.shape[1] + kk.shape[1])
    out = irfft2(rfft2(a, sh) * rfft2(kk, sh), sh)
    r0, r1 = kk.shape[0] // 2, kk.shape[1] // 2
    return out[r0:r0 + a.shape[0], r1:r1 + a.shape[1]]


def abs_log(l, sigma=1.5):
    """|Laplacian of Gaussian| of a 2-D array (kernel truncated at 4σ, sampled Gaussian and its
    second derivative, each normalised: the Gaussian to sum 1, the second derivative to zero sum)."""
    r = int(np.ceil(4 * sigma))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-x * x / (2 * sigma * sigma))
    g /= g.sum()
    g2 = (x * x / sigma**4 - 1 / sigma**2) * g
    g2 -= g2.mean()
    return np.abs(_conv1d(_conv1d(l, g2, 1), g, 0) + _conv1d(_conv1d(l, g, 1), g2, 0))


# ---- geometry -------------------------------------------------------------------------------

def camera_numbers(manifest):
    cam = manifest["camera"]
    lens = cam["lens"]
    return {
        "ep": lens["entrance_pupil_mm"], "xp": lens["exit_pupil_mm"], "mp": lens["pupil_magnification"],
        "zs": cam["sensor_distance_mm"], "piv": cam["pivot_from_reference_mm"],
        "pitch": manifest["pixel_mapping"]["pixel_pitch_mm"],
    }


def card_boxes(cam, w, h, pitch_mm, card_w_mm=ZEMAX_CARD_W_MM, inset=0.8):
    """Card face boxes (x0, y0, x1, y1) in upright pixels of the untilted view: the card corners
    scaled by `inset` about the card centre, projected by the untilted chief-ray map (Eq. 12 with
    no tilts: through the entrance pupil, image-side slope / m_p)."""
    boxes = {}
    for name, (cx, cz) in CARDS.items():
        pts = []
        for dx in (-card_w_mm / 2 * inset, card_w_mm / 2 * inset):
            for dy in (-CARD_H_MM / 2 * inset, CARD_H_MM / 2 * inset):
                vz = (cz - cam["piv"] - cam["ep"]) * cam["mp"]
                s = (cam["zs"] - cam["xp"]) / vz
                pts.append((w / 2 - s * (cx + dx) / pitch_mm, h / 2 + s * dy / pitch_mm))
        pts = np.array(pts)
        x0, y0 = np.clip(pts.min(0), 0, [w - 1, h - 1]).astype(int)
        x1, y1 = np.clip(pts.max(0), 0, [w, h]).astype(int)
        boxes[name] = (int(x0), int(y0), int(x1), int(y1))
    return boxes


def focus(img, box, sigma=1.5, flog=None):
    """Normalised focus measure of one card: mean |LoG| / mean luminance in `box`."""
    l = lum(img)
    f = abs_log(l, sigma) if flog is None else flog
    x0, y0, x1, y1 = box
    return float(f[y0:y1, x0:x1].mean() / max(l[y0:y1, x0:x1].mean(), 1e-9))


def band_profile(img, box, bands=8, sigma=1.5, flog=None):
    """Mean |LoG| in `bands` equal row bands of `box` (top to bottom), each / the box's mean
    luminance."""
    l = lum(img)
    f = abs_log(l, sigma) if flog is None else flog
    x0, y0, x1, y1 = box
    edges = np.linspace(y0, y1, bands + 1).round().astype(int)
    m = max(l[y0:y1, x0:x1].mean(), 1e-9)
    return np.array([f[a:b, x0:x1].mean() / m for a, b in zip(edges[:-1], edges[1:])])


def band_centroid(profile):
    """Where the sharp band sits in a card box: the focus-weighted mean band position above the
    profile's minimum, from −1 (top edge) to +1 (bottom edge)."""
    p = np.asarray(profile, dtype=np.float64)
    p = p - p.min()
    pos = np.linspace(-1, 1, len(p) + 1)
    pos = (pos[:-1] + pos[1:]) / 2
    return float((p * pos).sum() / max(p.sum(), 1e-12))


def ncc(a, b):
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


# ---- our frames, made the way the Zemax frames were made -----------------------------------

def warp_bilinear(img, h_to_ref):
    """`img` (frame pixels) resampled onto the reference frame: out(p) = img(H⁻¹ p), bilinear,
    zero outside — the authors' registration (OpenCV `warpPerspective`, INTER_LINEAR default).
    Pixel coordinates are continuous with centres at half-integers (the manifest's)."""
    hgt, wid = img.shape[:2]
    hinv = np.linalg.inv(np.asarray(h_to_ref, dtype=np.float64))
    out = np.zeros_like(img, dtype=np.float32)
    xs = np.arange(wid, dtype=np.float64) + 0.5
    step = 256
    for r0 in range(0, hgt, step):
        ys = np.arange(r0, min(hgt, r0 + step), dtype=np.float64) + 0.5
        X, Y = np.meshgrid(xs, ys)
        q = hinv[2, 0] * X + hinv[2, 1] * Y + hinv[2, 2]
        u = (hinv[0, 0] * X + hinv[0, 1] * Y + hinv[0, 2]) / q - 0.5
        v = (hinv[1, 0] * X + hinv[1, 1] * Y + hinv[1, 2]) / q - 0.5
        iu, iv = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fu, fv = (u - iu)[..., None], (v - iv)[..., None]
        acc = np.zeros(X.shape + (img.shape[2],), dtype=np.float64)
        for du, dv, wgt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
            cu, cv = iu + du, iv + dv
            ok = (cu >= 0) & (cu < wid) & (cv >= 0) & (cv < hgt)
            vals = np.zeros(X.shape + (img.shape[2],), dtype=np.float64)
            vals[ok] = img[cv[ok], cu[ok]]
            acc += wgt * vals
        out[r0:r0 + len(ys)] = acc
    return out


def to_codes(linear_rgb, tone="srgb", gain=1.0):
    """Linear render → 8-bit code values. 'srgb': our PNG encoding. 'linear': code = 255·gain·x
    (no transfer curve), for renders whose textures were fed in as code values / 255."""
    x = np.asarray(linear_rgb, dtype=np.float64)
    if tone == "srgb":
        c = srgb_encode(x)
    elif tone == "linear":
        c = np.clip(gain * x, 0.0, 1.0)
    else:
        raise ValueError(f"unknown tone {tone!r}")
    return np.round(c * 255.0).astype(np.uint8)


def scene_tone(manifest, dataset=None):
    """The output tone that matches a dataset's textures: "linear" when every textured quad of the
    sweep's scene file has `texture_color_space = "linear"` (Zemax's reading of the bitmap codes,
    so the frame is written as code = 255 x value, as Zemax writes it), else "srgb" (our PNG
    encoding). The manifest's `scene` is the path the sweep was given: tried as is, then relative
    to the dataset's parent and the repository root."""
    import tomllib

    scene = manifest.get("scene", "")
    for base in ("", os.path.dirname(os.path.abspath(dataset)) if dataset else "", ROOT):
        path = os.path.join(base, scene)
        if scene and os.path.isfile(path):
            quads = [q for q in tomllib.load(open(path, "rb")).get("quad", []) if "texture" in q]
            if quads and all(q.get("texture_color_space") == "linear" for q in quads):
                return "linear"
            return "srgb"
    raise FileNotFoundError(f"scene file {scene!r} of the dataset {dataset!r} not found (needed for its texture_color_space)")


def lanczos_down(codes_u8, factor=4):
    from PIL import Image

    im = Image.fromarray(codes_u8, "RGB")
    return np.asarray(im.resize((im.width // factor, im.height // factor), Image.LANCZOS))


def zemax_grid_frame(dataset, manifest, k, tone=None, factor=4):
    """Frame k of our full-resolution sweep (`tiltlens sweep … --scale 1`) made as the Zemax stack
    was made: 8-bit codes at full resolution, registered to the untilted frame by a bilinear warp,
    then downsampled `factor`x with Lanczos. Cached as DATASET/zemax_grid_<tone>/frame_XXX.png.
    `tone` None: the scene's (scene_tone)."""
    from PIL import Image

    from common import read_exr_rgb

    tone = tone or scene_tone(manifest, dataset)
    out_dir = os.path.join(dataset, f"zemax_grid_{tone}")
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"frame_{k:03d}.png")
    if not os.path.isfile(path):
        codes = to_codes(read_exr_rgb(os.path.join(dataset, "frames", f"frame_{k:03d}.exr")), tone)
        warped = warp_bilinear(codes.astype(np.float32), manifest["frames"][k]["homography"]["to_reference_px"])
        codes = np.clip(np.round(warped), 0, 255).astype(np.uint8)
        Image.fromarray(lanczos_down(codes, factor), "RGB").save(path)
    return load_png01(path)


def load_zemax(zemax_dir=ZEMAX_DIR):
    return [load_png01(os.path.join(zemax_dir, f"frame_{k:03d}.png")) for k in range(FRAMES)]
