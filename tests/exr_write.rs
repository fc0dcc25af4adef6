//! The EXR writer (src/output/exr_zip.rs, session 8): every file decodes, through the `exr`
//! crate's reader, to exactly the values written, bit for bit — odd sizes, NaN payloads, ±inf,
//! −0, subnormals, incompressible noise — and matches a file written by the old path (the exr
//! crate's own ZIP writer) in header bytes and decoded values. One file is also read by an
//! independent reader, OpenEXR C++ through Mitsuba 3, when its venv is there (skipped with a
//! note otherwise). Two ignored helpers: the CPU of old vs new writes on real files, and a
//! value comparison of every EXR in two output directories (image identity, README "Speed").

use std::path::{Path, PathBuf};
use tiltlens::output::{read_exr_channels, write_exr_channels, write_exr_image};
use tiltlens::raster::Image;

/// A 64-bit LCG (Knuth's MMIX constants): reproducible "random" bits without a dependency.
struct Lcg(u64);
impl Lcg {
    fn next_u32(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 32) as u32
    }
}

/// Values that must survive exactly: NaNs with payloads and signs, infinities, signed zeros,
/// subnormals, extremes.
fn special_values() -> Vec<f32> {
    vec![
        f32::NAN,
        -f32::NAN,
        f32::from_bits(0x7f80_0001), // signalling NaN, smallest payload
        f32::from_bits(0xffc0_1234), // negative quiet NaN with a payload
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        f32::MIN_POSITIVE,
        f32::from_bits(1), // smallest subnormal
        -f32::from_bits(0x007f_ffff),
        f32::MAX,
        f32::MIN,
        1.0,
        -1.0,
        std::f32::consts::PI,
    ]
}

/// Channels like a render's: a smooth ramp (compressible), noise bits (incompressible), a
/// plane with the special values scattered through a ramp, and a constant.
fn test_channels(w: usize, h: usize, seed: u64) -> Vec<(String, Vec<f32>)> {
    let n = w * h;
    let mut rng = Lcg(seed);
    let ramp: Vec<f32> = (0..n).map(|i| ((i % w) as f32 * 0.37 + (i / w) as f32 * 1.3).sin() * 0.5 + 0.5).collect();
    let noise: Vec<f32> = (0..n).map(|_| f32::from_bits(rng.next_u32())).collect();
    let specials = special_values();
    let mixed: Vec<f32> = (0..n).map(|i| if i % 3 == 0 { specials[(i / 3) % specials.len()] } else { ramp[i] * 100.0 }).collect();
    let depth: Vec<f32> = (0..n).map(|i| if i % 7 == 0 { f32::INFINITY } else { 500.0 + (i / w) as f32 * 0.25 }).collect();
    // Unsorted names on purpose: the header sorts them, the payloads must follow that order.
    vec![
        ("variance.R".to_string(), noise),
        ("R".to_string(), ramp.clone()),
        ("Z".to_string(), depth),
        ("B".to_string(), mixed),
        ("G".to_string(), vec![0.25; n]),
        ("N.x".to_string(), ramp.iter().map(|v| -v).collect()),
    ]
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn write_ours(path: &Path, w: usize, h: usize, channels: &[(String, Vec<f32>)]) {
    let refs: Vec<(&str, &[f32])> = channels.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
    write_exr_channels(path, w as u32, h as u32, &refs).unwrap();
}

/// The old write path (before session 8), as it was: the exr crate's own writer, ZIP, 16 lines a
/// block, our `software` attribute, channels sorted by name.
fn write_old_path(path: &Path, w: usize, h: usize, channels: &[(String, Vec<f32>)]) {
    use exr::prelude::traits::WritableImage;
    use exr::prelude::*;
    let list: Vec<AnyChannel<FlatSamples>> = channels.iter().map(|(n, v)| AnyChannel::new(n.as_str(), FlatSamples::F32(v.clone()))).collect();
    let attributes = LayerAttributes { software_name: Text::new_or_none(format!("tiltlens {}", env!("CARGO_PKG_VERSION"))), ..Default::default() };
    let layer = Layer::new((w, h), attributes, Encoding::SMALL_LOSSLESS, AnyChannels::sort(SmallVec::from_vec(list)));
    Image::from_layer(layer).write().to_file(path).unwrap();
}

/// Every channel of `path` decodes to exactly `channels` (by name, bit for bit), at `w x h`.
fn assert_decodes_to(path: &Path, w: usize, h: usize, channels: &[(String, Vec<f32>)]) {
    let back = read_exr_channels(path).unwrap();
    assert_eq!((back.width as usize, back.height as usize), (w, h), "{}", path.display());
    assert_eq!(back.channels.len(), channels.len());
    for (name, values) in channels {
        let got = back.get(name).unwrap_or_else(|| panic!("{}: no channel {name}", path.display()));
        assert!(bits(got) == bits(values), "{}: channel {name} ({w}x{h}) differs", path.display());
    }
}

/// The bytes before the offset table: magic, version and the whole header. Chunks are written
/// in increasing y, so the table's first entry points just past the table: the first position
/// `s` whose u64 is `s + 8 * chunks` is where the table starts.
fn header_bytes(path: &Path) -> Vec<u8> {
    let chunks = exr::meta::MetaData::read_from_file(path, false).unwrap().headers[0].chunk_count;
    let bytes = std::fs::read(path).unwrap();
    let table = (8..bytes.len() - 8)
        .find(|&s| u64::from_le_bytes(bytes[s..s + 8].try_into().unwrap()) == (s + 8 * chunks) as u64)
        .unwrap_or_else(|| panic!("{}: no offset table found", path.display()));
    bytes[..table].to_vec()
}

#[test]
fn round_trip_is_bit_exact_at_odd_sizes() {
    let dir = tempfile::tempdir().unwrap();
    // 1 x 1, fewer lines than a block, a block and one, a wide strip, a tall column, several
    // blocks with a short last one.
    for (k, &(w, h)) in [(1, 1), (7, 5), (5, 17), (3000, 3), (2, 100), (33, 35), (64, 48)].iter().enumerate() {
        let channels = test_channels(w, h, 17 + k as u64);
        let path = dir.path().join(format!("t{w}x{h}.exr"));
        write_ours(&path, w, h, &channels);
        assert_decodes_to(&path, w, h, &channels);
    }
}

#[test]
fn old_path_and_new_path_decode_alike_with_the_same_header() {
    let dir = tempfile::tempdir().unwrap();
    for (w, h) in [(1, 1), (31, 33), (200, 40)] {
        let channels = test_channels(w, h, 99);
        let (old, new) = (dir.path().join(format!("old{w}.exr")), dir.path().join(format!("new{w}.exr")));
        write_old_path(&old, w, h, &channels);
        write_ours(&new, w, h, &channels);
        assert_decodes_to(&old, w, h, &channels);
        assert_decodes_to(&new, w, h, &channels);
        assert_eq!(read_exr_channels(&old).unwrap().channels.iter().map(|c| &c.0).collect::<Vec<_>>(), read_exr_channels(&new).unwrap().channels.iter().map(|c| &c.0).collect::<Vec<_>>());
        assert_eq!(header_bytes(&old), header_bytes(&new), "{w}x{h}: the header bytes differ");
        let m = exr::meta::MetaData::read_from_file(&new, true).unwrap();
        assert_eq!(m.headers[0].compression, exr::compression::Compression::ZIP16);
        assert_eq!(m.headers[0].chunk_count, h.div_ceil(16));
    }
}

#[test]
fn compressible_data_is_deflated_and_noise_is_stored_raw() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (256, 64);
    let smooth: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / w as f32).collect();
    let p = dir.path().join("smooth.exr");
    write_exr_channels(&p, w as u32, h as u32, &[("R", &smooth)]).unwrap();
    let raw = w * h * 4;
    let smooth_len = std::fs::metadata(&p).unwrap().len() as usize;
    assert!(smooth_len < raw / 4, "a ramp of {raw} B took {smooth_len} B");
    assert_decodes_to(&p, w, h, &[("R".into(), smooth)]);

    let mut rng = Lcg(5);
    let noise: Vec<f32> = (0..w * h).map(|_| f32::from_bits(rng.next_u32())).collect();
    let q = dir.path().join("noise.exr");
    write_exr_channels(&q, w as u32, h as u32, &[("R", &noise)]).unwrap();
    let noise_len = std::fs::metadata(&q).unwrap().len() as usize;
    // Stored blocks: the raw samples plus the header, the offset table and 8 B a chunk.
    let header = header_bytes(&q).len();
    assert_eq!(noise_len, header + 4 * 8 + 4 * (8 + raw / 4), "noise blocks must be stored raw");
    assert_decodes_to(&q, w, h, &[("R".into(), noise)]);
}

#[test]
fn image_writer_round_trips_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut img = Image::new(19, 18);
    for (i, p) in img.data.iter_mut().enumerate() {
        *p = [i as f32 * 0.5, -(i as f32), if i % 5 == 0 { f32::NAN } else { 1e-40 }];
    }
    let path = dir.path().join("img.exr");
    write_exr_image(&path, &img).unwrap();
    let back = read_exr_channels(&path).unwrap();
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        assert_eq!(bits(back.get(name).unwrap()), img.data.iter().map(|p| p[c].to_bits()).collect::<Vec<_>>());
    }
    let missing = dir.path().join("no/such/dir/x.exr");
    let err = write_exr_image(&missing, &img).unwrap_err().to_string();
    assert!(err.contains("no/such/dir"), "{err}");
    // No temporary file is left beside a successful write.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("img.exr")]);
}

/// Mitsuba's Python (OpenEXR C++): TILTLENS_MITSUBA_PYTHON, else the worktree's
/// target/venv-mitsuba (reference/setup_venv.sh makes it).
fn mitsuba_python() -> Option<PathBuf> {
    let p = std::env::var_os("TILTLENS_MITSUBA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/venv-mitsuba/bin/python"));
    p.exists().then_some(p)
}

#[test]
fn openexr_cpp_reads_our_values() {
    let Some(py) = mitsuba_python() else {
        eprintln!("skipped: no Mitsuba venv (set TILTLENS_MITSUBA_PYTHON or run reference/setup_venv.sh)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (37, 21);
    let channels = test_channels(w, h, 3);
    let path = dir.path().join("mi.exr");
    write_ours(&path, w, h, &channels);
    let out = dir.path().join("values.bin");
    // Channel names one a line, then the values as float32 bits, channel-major.
    let script = r#"
import sys, numpy as np, mitsuba as mi
mi.set_variant('scalar_rgb')
b = mi.Bitmap(sys.argv[1])
a = np.array(b, copy=False)
names = [b.struct_()[i].name for i in range(b.channel_count())]
with open(sys.argv[2], 'wb') as f:
    f.write(('\n'.join(names) + '\n\n').encode())
    f.write(np.ascontiguousarray(np.moveaxis(a.view(np.uint32), 2, 0)).tobytes())
"#;
    let status = std::process::Command::new(&py).arg("-c").arg(script).arg(&path).arg(&out).status().unwrap();
    assert!(status.success(), "Mitsuba could not read {}", path.display());
    let bytes = std::fs::read(&out).unwrap();
    let split = bytes.windows(2).position(|p| p == b"\n\n").unwrap();
    let names: Vec<&str> = std::str::from_utf8(&bytes[..split]).unwrap().lines().collect();
    let values = &bytes[split + 2..];
    assert_eq!(names.len(), channels.len());
    assert_eq!(values.len(), names.len() * w * h * 4);
    for (k, name) in names.iter().enumerate() {
        let theirs: Vec<u32> = values[k * w * h * 4..(k + 1) * w * h * 4].chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        let ours = &channels.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("Mitsuba names a channel {name}")).1;
        // OpenEXR hands NaNs through as they are, but a reader may quiet them: compare NaN as NaN.
        for (i, (&t, o)) in theirs.iter().zip(ours.iter()).enumerate() {
            let same = t == o.to_bits() || (o.is_nan() && f32::from_bits(t).is_nan());
            assert!(same, "{name}[{i}]: OpenEXR C++ reads {:08x}, we wrote {:08x}", t, o.to_bits());
        }
    }
}

/// Process CPU seconds (user + system) from /proc/self/stat, at the kernel's 100 Hz tick.
fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    (fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap()) / 100.0
}

/// `TILTLENS_EXR_BENCH="a.exr b.exr" cargo test --release --test exr_write -- --ignored
/// --nocapture write_cpu_old_vs_new`: each file is read, then written ROUNDS times (default 3)
/// by the old path and by ours, interleaved; prints process CPU-s and bytes of each. WRITER=old,
/// new or none writes with one path only (none: just the read), for instruction counts of each
/// under `valgrind --tool=callgrind` (old minus none, new minus none).
#[test]
#[ignore]
fn write_cpu_old_vs_new() {
    let files = std::env::var("TILTLENS_EXR_BENCH").expect("set TILTLENS_EXR_BENCH to EXR paths");
    let rounds: usize = std::env::var("ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(3);
    let writer = std::env::var("WRITER").unwrap_or_else(|_| "both".into());
    let (run_old, run_new) = match writer.as_str() {
        "both" => (true, true),
        "old" => (true, false),
        "new" => (false, true),
        "none" => (false, false),
        other => panic!("WRITER={other}: use both, old, new or none"),
    };
    let dir = tempfile::tempdir().unwrap();
    for file in files.split_whitespace() {
        let c = read_exr_channels(Path::new(file)).unwrap();
        let (w, h) = (c.width as usize, c.height as usize);
        let (old, new) = (dir.path().join("old.exr"), dir.path().join("new.exr"));
        let (mut t_old, mut t_new) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            if run_old {
                let t = process_cpu_s();
                write_old_path(&old, w, h, &c.channels);
                t_old.push(process_cpu_s() - t);
            }
            if run_new {
                let t = process_cpu_s();
                write_ours(&new, w, h, &c.channels);
                t_new.push(process_cpu_s() - t);
            }
        }
        // Not under WRITER=new: the read-back would count as the writer's instructions.
        if run_old && run_new {
            assert_decodes_to(&new, w, h, &c.channels);
        }
        let size = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.len());
        println!(
            "{file}: {w}x{h}, {} channels; old {} B, CPU-s {:?}; new {} B, CPU-s {:?}",
            c.channels.len(),
            size(&old),
            t_old,
            size(&new),
            t_new
        );
    }
}

/// `TILTLENS_EXR_DIRS="DIR_A DIR_B" cargo test --release --test exr_write -- --ignored
/// --nocapture same_exr_values_in_two_dirs`: every .exr under DIR_A exists under DIR_B with the
/// same size and channels and the same values bit for bit (the image-identity check of a change
/// that alters EXR bytes only; PNGs are compared by hash, README "Speed").
#[test]
#[ignore]
fn same_exr_values_in_two_dirs() {
    let dirs = std::env::var("TILTLENS_EXR_DIRS").expect("set TILTLENS_EXR_DIRS to two directories");
    let d: Vec<&str> = dirs.split_whitespace().collect();
    assert_eq!(d.len(), 2, "TILTLENS_EXR_DIRS needs two directories");
    fn exrs(root: &Path, rel: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(root.join(rel)).unwrap() {
            let e = e.unwrap();
            let r = rel.join(e.file_name());
            if e.file_type().unwrap().is_dir() {
                exrs(root, &r, out);
            } else if r.extension().is_some_and(|x| x == "exr") {
                out.push(r);
            }
        }
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    exrs(Path::new(d[0]), Path::new(""), &mut a);
    exrs(Path::new(d[1]), Path::new(""), &mut b);
    a.sort();
    b.sort();
    assert_eq!(a, b, "the two directories hold different EXR files");
    let mut samples = 0usize;
    for rel in &a {
        let (x, y) = (read_exr_channels(&Path::new(d[0]).join(rel)).unwrap(), read_exr_channels(&Path::new(d[1]).join(rel)).unwrap());
        assert_eq!((x.width, x.height), (y.width, y.height), "{}", rel.display());
        assert_eq!(x.channels.len(), y.channels.len(), "{}", rel.display());
        for ((na, va), (nb, vb)) in x.channels.iter().zip(&y.channels) {
            assert_eq!(na, nb, "{}", rel.display());
            assert!(bits(va) == bits(vb), "{}: channel {na} differs", rel.display());
            samples += va.len();
        }
    }
    println!("{} EXR files, {samples} samples: identical values", a.len());
}
