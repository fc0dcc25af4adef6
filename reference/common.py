"""Shared helpers of the Mitsuba cross-check scripts: variant choice, EXR I/O, statistics.

The statistics (Student t distribution, Welch's test) are written out here so the reference
environment needs only mitsuba, numpy and matplotlib; `test_pupil_sensor.py` checks them against
closed forms.
"""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def pick_variant(requested="auto"):
    """Set and return a Mitsuba variant. 'auto' uses $TILTLENS_MITSUBA_VARIANT when set (e.g.
    scalar_rgb, to test the fallback), else tries llvm_ad_rgb (needs a working LLVM: a test
    render compiles a kernel) and falls back to scalar_rgb."""
    import mitsuba as mi

    if requested == "auto" and os.environ.get("TILTLENS_MITSUBA_VARIANT"):
        requested = os.environ["TILTLENS_MITSUBA_VARIANT"]

    if requested not in ("auto", "llvm_ad_rgb", "scalar_rgb"):
        raise SystemExit(f"unknown variant {requested!r} (auto | llvm_ad_rgb | scalar_rgb)")
    if requested != "auto":
        mi.set_variant(requested)
        return requested
    if "llvm_ad_rgb" in mi.variants():
        try:
            mi.set_variant("llvm_ad_rgb")
            import drjit as dr

            x = dr.arange(mi.Float, 8)
            dr.eval(dr.minimum(x, 3.0) + 1)  # forces an LLVM kernel compile
            return "llvm_ad_rgb"
        except Exception as e:  # noqa: BLE001 - any LLVM failure means: use scalar
            log(f"llvm_ad_rgb unavailable ({e}); using scalar_rgb")
    mi.set_variant("scalar_rgb")
    return "scalar_rgb"


def read_exr_rgb(path):
    """(H, W, 3) float32 array of the R, G, B channels of an EXR (other layers ignored)."""
    import mitsuba as mi

    bmp = mi.Bitmap(path)
    names = list(bmp.struct_()) if hasattr(bmp, "struct_") else []
    arr = np.array(bmp, dtype=np.float32)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    chan = [f.name for f in names] if names else None
    if chan and arr.shape[2] == len(chan):
        idx = []
        for want in ("R", "G", "B"):
            if want not in chan:
                raise ValueError(f"{path}: no channel {want} (channels {chan})")
            idx.append(chan.index(want))
        return np.ascontiguousarray(arr[:, :, idx])
    if arr.shape[2] < 3:
        raise ValueError(f"{path}: expected RGB, got {arr.shape[2]} channels")
    return np.ascontiguousarray(arr[:, :, :3])


def write_exr(path, arr):
    import mitsuba as mi

    mi.util.write_bitmap(path, np.ascontiguousarray(arr, dtype=np.float32), write_async=False)


# ---------------------------------------------------------------- statistics

def _betacf(a, b, x, iters=300):
    """Continued fraction of the regularised incomplete beta (modified Lentz), vectorised."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = np.ones_like(x)
    d = 1.0 - qab * x / qap
    d = np.where(np.abs(d) < tiny, tiny, d)
    d = 1.0 / d
    h = d.copy()
    for m in range(1, iters + 1):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        delta = d * c
        h *= delta
        if np.all(np.abs(delta - 1.0) < 1e-14):
            break
    return h


def betainc(a, b, x):
    """Regularised incomplete beta I_x(a, b) for arrays (a, b > 0, 0 <= x <= 1)."""
    from math import lgamma

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    a, b, x = np.broadcast_arrays(a, b, x)
    lg = np.vectorize(lgamma)
    with np.errstate(divide="ignore", invalid="ignore"):
        lbt = lg(a + b) - lg(a) - lg(b) + a * np.log(np.where(x > 0, x, 1)) + b * np.log(np.where(x < 1, 1 - x, 1))
        bt = np.where((x > 0) & (x < 1), np.exp(lbt), 0.0)
        direct = x < (a + 1.0) / (a + b + 2.0)
        xs = np.where(direct, x, 1.0 - x)
        aa = np.where(direct, a, b)
        bb = np.where(direct, b, a)
        cf = _betacf(aa, bb, xs)
        val = bt * cf / aa
        out = np.where(direct, val, 1.0 - val)
    return np.where(x <= 0, 0.0, np.where(x >= 1, 1.0, out))


def t_two_sided_p(t, dof):
    """Two-sided p-value of Student's t with `dof` degrees of freedom: I_{ν/(ν+t²)}(ν/2, 1/2)."""
    t = np.asarray(t, dtype=np.float64)
    dof = np.asarray(dof, dtype=np.float64)
    return betainc(0.5 * dof, 0.5, dof / (dof + t * t))


def welch(a, b):
    """Per-element Welch t-test of batch means. a: (K1, ...) and b: (K2, ...) batch images.
    Returns (t, dof, p, mean_a, mean_b). Elements where both batch variances vanish get p = 1
    when the means agree to 1e-6 (relative) and p = 0 otherwise."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ka, kb = a.shape[0], b.shape[0]
    ma, mb = a.mean(0), b.mean(0)
    va, vb = a.var(0, ddof=1), b.var(0, ddof=1)
    sa, sb = va / ka, vb / kb
    se2 = sa + sb
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ma - mb) / np.sqrt(se2)
        dof = se2 * se2 / (sa * sa / (ka - 1) + sb * sb / (kb - 1))
    degenerate = ~(se2 > 0)
    t = np.where(degenerate, 0.0, t)
    dof = np.where(degenerate | ~np.isfinite(dof), max(ka, kb) - 1.0, dof)
    p = t_two_sided_p(t, dof)
    same = np.abs(ma - mb) <= 1e-6 * np.maximum(np.abs(ma), np.abs(mb)) + 1e-12
    p = np.where(degenerate, np.where(same, 1.0, 0.0), p)
    return t, dof, p, ma, mb


def sidak_alpha(alpha_total, n_tests):
    """Per-test level so that the family-wise error rate is alpha_total (Šidák)."""
    return -np.expm1(np.log1p(-alpha_total) / n_tests)


# Block sizes (pixels per side) of the pooled tests; 0 = the whole image. Pixel tests (1) catch
# local errors; pooled block sums catch small errors spread over a region (a brightness,
# vignetting or radiometry error), whose per-pixel signal is far below the per-pixel noise: a
# block of n pixels has ~√n times the pixel's signal-to-noise ratio for such an error.
DEFAULT_LEVELS = (1, 4, 16, 0)


def block_sums(x, size):
    """Sums of (K, H, W, C) images over size x size blocks (partial blocks at the right and
    bottom edges included); size 0 = the whole image. Returns (K, H', W', C)."""
    k, h, w, c = x.shape
    if size == 0:
        return x.sum(axis=(1, 2), keepdims=True)
    if size == 1:
        return x
    x = np.add.reduceat(x, np.arange(0, h, size), axis=1)
    return np.add.reduceat(x, np.arange(0, w, size), axis=2)


def compare_batches(a, b, alpha_total=0.01, levels=DEFAULT_LEVELS):
    """Welch tests of two stacks of batch images (K, H, W, 3), per channel, on every pixel and on
    the block sums of every size in `levels` (1 = pixels, 0 = whole image). One Šidák correction
    over ALL tests of all levels sets the family-wise false-alarm rate to `alpha_total`: under
    "same expected image" every test passes with probability ≥ 1 − alpha_total (Šidák's
    inequality holds for two-sided tests of jointly normal statistics under any correlation,
    so the overlapping levels and the correlated channels only make it conservative).
    The comparison passes when every test passes.
    A pixel passes when its 3 channels do. Returns summary numbers, per-level counts and the
    per-pixel arrays (min p, relative difference, pass mask)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    per_level = []
    n_tests = 0
    for size in levels:
        _, _, p, ma_l, mb_l = welch(block_sums(a, size), block_sums(b, size))
        per_level.append((size, p, ma_l, mb_l))
        n_tests += p.size
    alpha = sidak_alpha(alpha_total, n_tests)
    lv = []
    pix_pass = None
    for size, p, ma_l, mb_l in per_level:
        fail = p < alpha
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(np.abs(mb_l) > 0, (ma_l - mb_l) / np.abs(mb_l), 0.0)
        # Margin: how far the most significant test of this level is from the threshold, as
        # log10(alpha / min p) (> 0: fails by that many decades; < 0: passes by that many).
        pmin = float(p.min())
        lv.append({
            "block_px": size if size else "image",
            "tests": int(p.size),
            "failing_tests": int(fail.sum()),
            "failing_blocks": int(np.any(fail, axis=-1).sum()),
            "min_p": pmin,
            "log10_alpha_over_min_p": float(np.log10(alpha) - np.log10(max(pmin, 1e-300))),
            "max_abs_rel_diff_of_failing": float(np.abs(rel[fail]).max()) if fail.any() else 0.0,
        })
        if size == 1:
            pix_pass = np.all(~fail, axis=-1)
            pix_minp = p.min(axis=-1)
    ma, mb = a.mean(0), b.mean(0)
    if pix_pass is None:  # no pixel level requested
        pix_pass = np.ones(ma.shape[:2], dtype=bool)
        pix_minp = np.ones(ma.shape[:2])
    tot_a, tot_b = float(ma.sum()), float(mb.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        lum_a, lum_b = ma.mean(-1), mb.mean(-1)
        rel = np.where(np.abs(lum_b) > 0, (lum_a - lum_b) / np.abs(lum_b), 0.0)
    failing_tests = sum(l["failing_tests"] for l in lv)
    return {
        "pixels": int(pix_pass.size),
        "tests": int(n_tests),
        "alpha_total": alpha_total,
        "alpha_per_test": float(alpha),
        "pass_fraction": float(pix_pass.mean()),
        "failing_pixels": int((~pix_pass).sum()),
        "failing_tests": int(failing_tests),
        "levels": lv,
        "passed": failing_tests == 0,
        # Margin of the whole comparison: log10(alpha / smallest p over all tests).
        "log10_alpha_over_min_p": max(l["log10_alpha_over_min_p"] for l in lv),
        # Difference of the image totals relative to b's total (b = the reference side).
        "mean_rel_diff": (tot_a - tot_b) / abs(tot_b) if tot_b != 0 else 0.0,
        "median_abs_pixel_rel_diff": float(np.median(np.abs(rel))),
        "min_p": pix_minp,
        "pixel_pass": pix_pass,
        "rel_diff": rel,
        "mean_a": ma,
        "mean_b": mb,
    }
