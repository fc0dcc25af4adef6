//! Film statistics (against two-pass formulas computed here) and output files over real files:
//! EXR round trips (bit-exact), PNG sRGB encoding (against the IEC 61966-2-1 formula and known
//! code values), JSON, and atomic writes that leave nothing behind on error.

use glam::Vec3;
use tiltlens::film::{Film, PathSample, PixelAccum};
use tiltlens::output::{
    read_exr_layers, read_exr_rgb, srgb_encode_u8, write_atomic, write_exr, write_exr_image, write_json, write_png_srgb, Layer,
};
use tiltlens::raster::Image;
use tiltlens::Error;

/// A deterministic pseudo-random stream for test data (not the code under test).
fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn hit(rgb: [f32; 3], depth: f32, p: Vec3, n: Vec3) -> PathSample {
    PathSample { rgb, depth_mm: depth, position: p, normal: n }
}

#[test]
fn welford_matches_two_pass_statistics() {
    let mut st = 1u64;
    let mut acc = PixelAccum::default();
    let mut values = Vec::new();
    for _ in 0..1000 {
        let rgb = [lcg(&mut st) as f32, 2.0 * lcg(&mut st) as f32, 10.0 + lcg(&mut st) as f32];
        let w = 0.5 + lcg(&mut st);
        acc.add_sample(w, &PathSample::miss(rgb));
        values.push(rgb.map(|c| w * c as f64));
    }
    let n = values.len() as f64;
    for c in 0..3 {
        let mean = values.iter().map(|v| v[c]).sum::<f64>() / n;
        let var = values.iter().map(|v| (v[c] - mean).powi(2)).sum::<f64>() / (n - 1.0);
        assert!((acc.mean[c] - mean).abs() < 1e-12 * mean.abs().max(1.0), "mean {c}");
        assert!((acc.sample_variance(c) - var).abs() < 1e-9 * var, "var {c}");
        assert!((acc.variance_of_mean(c) - var / n).abs() < 1e-9 * var / n);
    }
    // luminance channel: variance of the luminance of each sample (covariances included)
    let ys: Vec<f64> = values.iter().map(|v| 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2]).collect();
    let my = ys.iter().sum::<f64>() / n;
    let vy = ys.iter().map(|y| (y - my).powi(2)).sum::<f64>() / (n - 1.0);
    assert!((acc.mean[3] - my).abs() < 1e-12 && (acc.sample_variance(3) - vy).abs() < 1e-9 * vy);
    assert_eq!(acc.n, 1000);
    assert_eq!(acc.hits, 0);
    assert!(acc.depth_mm().is_infinite() && acc.position() == [0.0; 3]);
}

#[test]
fn aux_layers_average_hits_only_and_stay_nan_free() {
    let mut f = Film::new(2, 1);
    f.add_sample(0, 0, 1.0, &hit([1.0; 3], 100.0, Vec3::new(1.0, 2.0, 3.0), Vec3::Z));
    f.add_sample(0, 0, 1.0, &PathSample::miss([0.5; 3]));
    f.add_sample(0, 0, 1.0, &hit([1.0; 3], 300.0, Vec3::new(3.0, 2.0, 1.0), Vec3::X));
    f.pixel_mut(0, 0).add_vignetted();
    // a NaN sample must not poison the mean
    f.add_sample(1, 0, 1.0, &PathSample::miss([f32::NAN, 1.0, 1.0]));
    f.add_sample(1, 0, 1.0, &PathSample::miss([2.0, 2.0, 2.0]));
    let p = f.pixel(0, 0);
    assert_eq!(p.n, 4);
    assert_eq!(p.hits, 2);
    assert_eq!(p.depth_mm(), 200.0);
    assert_eq!(p.position(), [2.0, 2.0, 2.0]);
    assert_eq!(p.normal(), [0.5, 0.0, 0.5]);
    for m in p.mean_rgb() {
        assert!((m - 0.625).abs() < 1e-15); // (1 + 0.5 + 1 + 0) / 4
    }
    // the whole non-finite sample counts as zero: mean of {0, 2}
    assert_eq!(f.pixel(1, 0).invalid, 1);
    assert_eq!(f.pixel(1, 0).mean_rgb(), [1.0, 1.0, 1.0]);
    let depth = f.depth_layer();
    assert_eq!(depth[0], 200.0);
    assert!(depth[1].is_infinite());
    for img in [f.mean_image(), f.position_layer(), f.normal_layer(), f.variance_image()] {
        assert!(img.data.iter().flatten().all(|v| !v.is_nan()));
    }
}

#[test]
fn merges_are_deterministic() {
    let mut st = 7u64;
    let mut film = Film::new(5, 4);
    let mut a = Film::new(5, 4);
    let mut b = Film::new(5, 4);
    for s in 0..64 {
        for r in 0..4 {
            for c in 0..5 {
                let v = [lcg(&mut st) as f32, lcg(&mut st) as f32, lcg(&mut st) as f32];
                let smp = hit(v, 10.0 + s as f32, Vec3::ONE, Vec3::Y);
                film.add_sample(c, r, 1.0, &smp);
                if s < 32 { a.add_sample(c, r, 1.0, &smp) } else { b.add_sample(c, r, 1.0, &smp) }
            }
        }
    }
    // Tiles copied out and pasted back in any order reproduce the film bit for bit.
    let tiles = [(0, 0, 3, 2), (3, 0, 2, 2), (0, 2, 5, 2)];
    let mut rebuilt = Film::new(5, 4);
    for &(x, y, w, h) in tiles.iter().rev() {
        rebuilt.paste(x, y, &film.crop(x, y, w, h).unwrap()).unwrap();
    }
    assert_eq!(rebuilt, film);
    assert!(matches!(film.crop(4, 0, 2, 1), Err(Error::InvalidParameter { .. })));
    // Chan merge of two halves: same statistics as one pass (to rounding), and repeatable.
    let mut m1 = a.clone();
    m1.merge(&b).unwrap();
    let mut m2 = a.clone();
    m2.merge(&b).unwrap();
    assert_eq!(m1, m2);
    for (x, y) in m1.pixels.iter().zip(&film.pixels) {
        assert_eq!(x.n, y.n);
        for c in 0..4 {
            assert!((x.mean[c] - y.mean[c]).abs() < 1e-14);
            assert!((x.m2[c] - y.m2[c]).abs() < 1e-12);
        }
        assert_eq!(x.depth_sum_mm, y.depth_sum_mm);
    }
}

#[test]
fn relative_error_follows_its_definition() {
    // Two pixels with known sample sets: {1, 3} and {2, 2, 2, 6} (grey, so Y = value).
    let mut f = Film::new(2, 1);
    for v in [1.0f32, 3.0] {
        f.add_sample(0, 0, 1.0, &PathSample::miss([v; 3]));
    }
    for v in [2.0f32, 2.0, 2.0, 6.0] {
        f.add_sample(1, 0, 1.0, &PathSample::miss([v; 3]));
    }
    // pixel 0: mean 2, s² = 2, var_mean = 1; pixel 1: mean 3, s² = 4, var_mean = 1.
    // ε = 0.01 · (2 + 3)/2 = 0.025.
    let eps2 = 0.025f64 * 0.025;
    let expect = ((1.0 / (4.0 + eps2) + 1.0 / (9.0 + eps2)) / 2.0).sqrt();
    assert!((f.relative_error() - expect).abs() < 1e-12, "{} vs {expect}", f.relative_error());
    let mut g = Film::new(1, 1);
    g.add_sample(0, 0, 1.0, &PathSample::miss([1.0; 3]));
    assert!(g.relative_error().is_infinite(), "one sample: unknown error");
}

fn ramp_image(w: u32, h: u32, salt: f32) -> Image {
    let mut img = Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            img.set(x, y, [x as f32 * 0.1 + salt, y as f32 * -3.7, (x * y) as f32 * 1e-7 + 1e5]);
        }
    }
    img
}

#[test]
fn exr_round_trip_is_bit_exact_with_layers() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.exr");
    let mut f = Film::new(7, 5);
    let mut st = 3u64;
    for s in 0..4 {
        for r in 0..5 {
            for c in 0..7 {
                let v = [lcg(&mut st) as f32, 1e3 * lcg(&mut st) as f32, 1e-3 * lcg(&mut st) as f32];
                if (c + r) % 3 == 0 {
                    f.add_sample(c, r, 0.9, &PathSample::miss(v));
                } else {
                    let p = Vec3::new(c as f32, -(r as f32), 1000.0 + s as f32);
                    f.add_sample(c, r, 0.9, &hit(v, 1234.5 + s as f32, p, Vec3::new(0.0, 0.6, 0.8)));
                }
            }
        }
    }
    write_exr(&path, &f, &Layer::ALL).unwrap();
    let back = read_exr_layers(&path).unwrap();
    let bits = |img: &Image| img.data.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!((back.rgb.width, back.rgb.height), (7, 5));
    assert_eq!(bits(&back.rgb), bits(&f.mean_image()));
    assert_eq!(bits(back.position.as_ref().unwrap()), bits(&f.position_layer()));
    assert_eq!(bits(back.normal.as_ref().unwrap()), bits(&f.normal_layer()));
    assert_eq!(bits(back.variance.as_ref().unwrap()), bits(&f.variance_image()));
    let d: Vec<u32> = back.depth.unwrap().iter().map(|v| v.to_bits()).collect();
    assert_eq!(d, f.depth_layer().iter().map(|v| v.to_bits()).collect::<Vec<_>>());
    // plain RGB, and only RGB comes back
    let img = ramp_image(13, 3, 0.25);
    let p2 = dir.path().join("plain.exr");
    write_exr_image(&p2, &img).unwrap();
    assert_eq!(bits(&read_exr_rgb(&p2).unwrap()), bits(&img));
    let l2 = read_exr_layers(&p2).unwrap();
    assert!(l2.depth.is_none() && l2.position.is_none() && l2.normal.is_none() && l2.variance.is_none());
    // only temp-free results in the directory
    let names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert!(names.iter().all(|n| !n.contains(".tmp-")), "{names:?}");
}

#[test]
fn png_holds_srgb_encoding_of_linear_values() {
    // Independent OETF (IEC 61966-2-1).
    let oetf = |v: f64| if v <= 0.0031308 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
    let values = [-1.0f32, 0.0, 0.001, 0.0031308, 0.01, 0.18, 0.214, 0.5, 0.9, 1.0, 7.5, f32::NAN];
    let mut img = Image::new(values.len() as u32, 1);
    for (i, &v) in values.iter().enumerate() {
        img.set(i as u32, 0, [v, v * 0.5, 0.18]);
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("preview.png");
    write_png_srgb(&path, &img).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back.dimensions(), (values.len() as u32, 1));
    for (i, &v) in values.iter().enumerate() {
        let px = back.get_pixel(i as u32, 0).0;
        for (c, lin) in [v, v * 0.5, 0.18].into_iter().enumerate() {
            let l = if lin.is_nan() { 0.0 } else { (lin as f64).clamp(0.0, 1.0) };
            let expect = (oetf(l) * 255.0).round() as u8;
            assert_eq!(px[c], expect, "value {lin} channel {c}");
        }
    }
    // Well-known code values: 18 % grey is sRGB 118, linear 0.5 is 188, clipping at both ends.
    assert_eq!(srgb_encode_u8(0.18), 118);
    assert_eq!(srgb_encode_u8(0.5), 188);
    assert_eq!(srgb_encode_u8(1.0), 255);
    assert_eq!(srgb_encode_u8(3.0), 255);
    assert_eq!(srgb_encode_u8(-0.5), 0);
}

#[test]
fn json_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("meta.json");
    let v = serde_json::json!({"spp": 64, "tilt_x_deg": 4.5, "frames": ["a.exr", "b.exr"]});
    write_json(&path, &v).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.ends_with('\n'));
    assert_eq!(serde_json::from_str::<serde_json::Value>(&text).unwrap(), v);
}

fn dir_names(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    v.sort();
    v
}

#[test]
fn failed_writes_leave_no_file_and_no_temp() {
    let dir = tempfile::tempdir().unwrap();
    // 1. An error midway through writing: half the bytes are out, then the writer fails.
    let path = dir.path().join("out.json");
    let r = write_atomic(&path, |w| {
        use std::io::Write;
        w.write_all(&[b'x'; 100_000]).unwrap();
        Err(Error::parse(&path, "simulated failure midway"))
    });
    assert!(r.is_err());
    assert!(dir_names(dir.path()).is_empty(), "{:?}", dir_names(dir.path()));
    // 2. The same over an existing file: the old contents survive untouched.
    write_json(&path, &serde_json::json!({"old": true})).unwrap();
    let before = std::fs::read(&path).unwrap();
    let r = write_atomic(&path, |w| {
        use std::io::Write;
        w.write_all(b"{\"new\": ").unwrap();
        Err(Error::parse(&path, "simulated failure"))
    });
    assert!(r.is_err());
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(dir_names(dir.path()), vec!["out.json".to_string()]);
    // 3. A missing directory: an Io error naming the path, nothing created.
    let missing = dir.path().join("no/such/dir/frame.exr");
    match write_exr_image(&missing, &ramp_image(2, 2, 0.0)) {
        Err(Error::Io { path, .. }) => assert!(path.to_string_lossy().contains("no/such/dir")),
        other => panic!("expected an Io error, got {other:?}"),
    }
    // 4. Invalid input is refused before anything is written.
    let bad = Image { width: 3, height: 3, data: vec![[0.0; 3]; 4] };
    assert!(write_png_srgb(&dir.path().join("bad.png"), &bad).is_err());
    assert!(write_exr_image(&dir.path().join("bad.exr"), &Image::new(0, 0)).is_err());
    // 5. Renaming onto a directory fails after the data is written: the temp is removed.
    std::fs::create_dir(dir.path().join("taken.exr")).unwrap();
    assert!(write_exr_image(&dir.path().join("taken.exr"), &ramp_image(2, 2, 0.0)).is_err());
    assert_eq!(dir_names(dir.path()), vec!["out.json".to_string(), "taken.exr".to_string()]);
    // 6. Reading a non-EXR reports a parse error naming the file.
    assert!(matches!(read_exr_rgb(&path), Err(Error::Parse { .. })));
}
