//! Random OBJ files for the parser tests (`tests/obj_fast_path.rs`: the fast parser against
//! `tobj`; `tests/obj_streaming.rs`: the chunked load against the whole-file load). One
//! generator, two flavours that draw the same way as the two copies they replace, so each test
//! reads the same files as before.

use super::Rng;

/// Which files to make.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum ObjFlavour {
    /// The fast parser's subset (more number notations, leading blanks, `vp` and `s off`
    /// lines, faces of 3–6 corners, an empty object at the end).
    Subset,
    /// For the streaming load: faces of 3–5 corners, sometimes a statement only `tobj` reads
    /// (a relative index) late in the file, sometimes no final newline.
    Streaming,
}

impl Rng {
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// A coordinate in [-1000, 1000) in one of several notations (f32 parsing must round each
    /// the same way in both parsers).
    pub fn obj_number(&mut self, flavour: ObjFlavour) -> String {
        let x = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2000.0 - 1000.0;
        let k = self.below(if flavour == ObjFlavour::Subset { 7 } else { 4 });
        match (flavour, k) {
            (_, 0) => format!("{x:.6}"),
            (ObjFlavour::Subset, 5) => format!("{x:.4}"),
            (ObjFlavour::Subset, 6) => format!("{:.2}", x / 10.0),
            (_, 1) => format!("{x:e}"),
            (_, 2) => format!("{}", x as i64),
            (ObjFlavour::Subset, 3) => format!("{x:.17}"),
            _ => format!("{:.3}", x / 1e3),
        }
    }
}

/// A random OBJ: corner forms mixed within faces (so some models have normals or uvs on only
/// some vertices), objects and materials switched (`Checker`, `Glow` of `quad.mtl`; `Missing`
/// unknown on purpose), CRLF and LF.
pub fn random_obj(rng: &mut Rng, flavour: ObjFlavour) -> String {
    let subset = flavour == ObjFlavour::Subset;
    let mut s = String::from("# generated\n");
    let (mut nv, mut nt, mut nn) = (0usize, 0usize, 0usize);
    let nl = |rng: &mut Rng| if rng.below(4) == 0 { "\r\n" } else { "\n" };
    if rng.below(2) == 0 {
        s += "mtllib quad.mtl\n";
    }
    for _ in 0..rng.below(if subset { 60 } else { 80 }) + 5 {
        match rng.below(if subset { 12 } else { 13 }) {
            0..=2 => {
                s += &format!("v {} {} {}{}", rng.obj_number(flavour), rng.obj_number(flavour), rng.obj_number(flavour), nl(rng));
                nv += 1;
            }
            3 => {
                s += &format!("vn {} {} {}{}", rng.obj_number(flavour), rng.obj_number(flavour), rng.obj_number(flavour), nl(rng));
                nn += 1;
            }
            4 => {
                let lead = if subset && rng.below(3) == 0 { "  " } else { "" };
                s += &format!("{lead}vt {} {}{}", rng.obj_number(flavour), rng.obj_number(flavour), nl(rng));
                nt += 1;
            }
            5..=8 if nv > 0 => {
                let n = 3 + rng.below(if subset { 4 } else { 3 });
                let form = rng.below(5);
                let mut f = String::from("f");
                for _ in 0..n {
                    let v = rng.below(nv) + 1;
                    let t = if nt > 0 { rng.below(nt) + 1 } else { 0 };
                    let m = if nn > 0 { rng.below(nn) + 1 } else { 0 };
                    let pick = if form == 4 { rng.below(4) } else { form };
                    f += &match (pick, t > 0, m > 0) {
                        (1, true, _) => format!(" {v}/{t}"),
                        (2, _, true) => format!(" {v}//{m}"),
                        (3, true, true) => format!(" {v}/{t}/{m}"),
                        _ => format!(" {v}"),
                    };
                }
                s += &f;
                s += nl(rng);
            }
            9 => s += &format!("{} part{}{}", ["o", "g"][rng.below(2)], rng.below(3), nl(rng)),
            10 => s += &format!("usemtl {}{}", ["Checker", "Glow", "Missing"][rng.below(3)], nl(rng)),
            11 if !subset && nv > 2 && rng.below(8) == 0 => s += "f -1 -2 -3\n",
            _ if subset => s += ["s 0\n", "# comment\n", "\n", "s off\n", "vp 0.5\n"][rng.below(5)],
            _ => s += ["s 0\n", "# comment\n", "\n", "   \n"][rng.below(4)],
        }
    }
    if rng.below(3) == 0 {
        if subset {
            s += "o empty_tail\n";
        } else {
            // No final newline.
            s.truncate(s.trim_end().len());
        }
    }
    s
}
