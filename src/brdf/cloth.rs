//! Woven cloth: the microcylinder model of Sadeghi, Bisker, De Deken and
//! Jensen (ACM TOG 32(2), 2013) in the one exact variant of `docs/cloth.md`,
//! its four measured fabrics, and the two cloth models made for fitting
//! (`microcylinder`, `sheen`).
//!
//! A fabric is two sets of threads, each a curve of tilted cylinder sections
//! along its own direction in the sample plane; f_r sums each section's
//! surface and volume scattering, shadowed and masked, over the sampled curve.
//! None of the analytic models fitted elsewhere contains it, which is why the
//! simulator can use it as an independent sample.

use std::f64::consts::PI;

use super::models::{Model, Param, p};
use crate::units::Vec3;

mod gradient;

/// Width of the shadowing–masking blend between the product and the minimum, radians (20°).
const SIGMA: f64 = 20.0 * PI / 180.0;

/// Sub-intervals per unit of a curve segment's length.
const SAMPLES_PER_LENGTH: f64 = 16.0;

/// One set of threads.
#[derive(Debug, Clone, PartialEq)]
pub struct ThreadSet {
    /// Area coverage a_j.
    pub coverage: f64,
    /// Volume albedo A_j (monochrome: the Y-weighted mean of A_j(λ)).
    pub albedo: f64,
    /// Isotropic fraction of the volume scattering, kd.
    pub kd: f64,
    /// Width of the surface lobe γs, degrees.
    pub gamma_s_deg: f64,
    /// Width of the volume lobe γv, degrees.
    pub gamma_v_deg: f64,
    /// Tangent offsets of the curve's control points o_0 … o_K, degrees.
    pub offsets_deg: Vec<f64>,
    /// Segment lengths ℓ_1 … ℓ_K.
    pub lengths: Vec<f64>,
}

impl ThreadSet {
    /// The tangent offsets (radians) the curve is sampled at: the midpoints of
    /// round(16 ℓ_k) equal sub-intervals of each segment, the offset linear along it.
    pub fn samples(&self) -> Vec<f64> {
        let mut out = Vec::new();
        for (k, len) in self.lengths.iter().enumerate() {
            // `f64::round` rounds half away from zero, which is half up for lengths ≥ 0.
            let n = (SAMPLES_PER_LENGTH * len).round().max(0.0) as usize;
            let (a, b) = (self.offsets_deg[k], self.offsets_deg[k + 1]);
            for m in 0..n {
                let f = (m as f64 + 0.5) / n as f64;
                out.push((a + (b - a) * f).to_radians());
            }
        }
        out
    }
}

/// A woven fabric: two thread sets, set 1 along the yarn axis φ0 from the warp and set 2 across it.
#[derive(Debug, Clone, PartialEq)]
pub struct Fabric {
    /// Refractive index of the fibres.
    pub eta: f64,
    /// The two thread sets.
    pub sets: [ThreadSet; 2],
    /// Yarn-axis offset from the warp, degrees.
    pub phi0_deg: f64,
}

/// The presets of `docs/cloth.md` §3 (Sadeghi et al. 2013, Table II).
pub const PRESETS: [&str; 4] = [
    "silk-crepe-de-chine",
    "silk-shot",
    "linen-plain",
    "polyester-satin-charmeuse",
];

fn set(coverage: f64, albedo: f64, kd: f64, gs: f64, gv: f64, offsets: &[f64], lengths: &[f64]) -> ThreadSet {
    ThreadSet {
        coverage,
        albedo,
        kd,
        gamma_s_deg: gs,
        gamma_v_deg: gv,
        offsets_deg: offsets.to_vec(),
        lengths: lengths.to_vec(),
    }
}

/// A flat yarn's tangent curve −ψ, −ψ, ψ, ψ with unit segments (the fit model's shape).
fn ramp(psi_deg: f64) -> (Vec<f64>, Vec<f64>) {
    (vec![-psi_deg, -psi_deg, psi_deg, psi_deg], vec![1.0, 1.0, 1.0])
}

impl Fabric {
    /// A preset, monochrome (each A_j the D65/10° Y-weighted mean of its
    /// spectrum, exact for the Y channel since f_r is linear in A), yarn axis along the warp.
    pub fn preset(name: &str) -> Option<Fabric> {
        let (eta, sets) = match name {
            "silk-crepe-de-chine" => (
                1.345,
                [
                    set(
                        0.75,
                        0.097003,
                        0.2,
                        5.0,
                        10.0,
                        &[-35.0, -35.0, 35.0, 35.0],
                        &[1.0, 1.0, 1.0],
                    ),
                    set(0.25, 0.129337, 0.3, 18.0, 32.0, &[0.0, 0.0], &[1.0]),
                ],
            ),
            "silk-shot" => (
                1.345,
                [
                    set(
                        0.86,
                        0.129144,
                        0.1,
                        4.0,
                        8.0,
                        &[-25.0, -25.0, 25.0, 25.0],
                        &[1.33, 2.67, 1.33],
                    ),
                    set(0.14, 0.177419, 0.1, 5.0, 10.0, &[0.0, 0.0], &[1.0]),
                ],
            ),
            "linen-plain" => (
                1.46,
                [
                    set(0.33, 0.200256, 0.3, 12.0, 24.0, &[-25.0, 25.0], &[1.0]),
                    set(0.33, 0.200256, 0.3, 12.0, 24.0, &[-25.0, 25.0], &[1.0]),
                ],
            ),
            "polyester-satin-charmeuse" => (
                1.539,
                [
                    set(
                        0.9,
                        0.018666,
                        0.1,
                        2.5,
                        5.0,
                        &[-32.0, -32.0, -18.0, 0.0, 0.0, 18.0, 32.0, 32.0],
                        &[1.33, 0.66, 2.0, 2.0, 2.0, 0.66, 1.33],
                    ),
                    set(0.1, 0.106660, 0.7, 30.0, 60.0, &[0.0, 0.0], &[1.0]),
                ],
            ),
            _ => return None,
        };
        Some(Fabric {
            eta,
            sets,
            phi0_deg: 0.0,
        })
    }

    /// f_r(L, V) in sr⁻¹ for sample-frame unit vectors (ωi = L, ωr = V); 0
    /// below the horizon. Not reciprocal: the normalisation depends on V alone.
    pub fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        SampledFabric::new(self).eval(l, v)
    }

    /// The fabric with its thread curves sampled once, for many geometries.
    pub fn sampled(&self) -> SampledFabric {
        SampledFabric::new(self)
    }
}

/// A preset's thread albedos A_1(λ), A_2(λ) (`docs/cloth.md` §3), as `[nm, A]`
/// points to interpolate linearly: (380, B), (450, B), (550, G), (610, R), (780, R)
/// times the set's scale, from its (R, G, B) of Sadeghi et al.'s Table II.
pub fn preset_albedo_spectra(name: &str) -> Option<[[[f64; 2]; 5]; 2]> {
    let (a, b) = match name {
        "silk-crepe-de-chine" => (([1.0, 0.95, 0.05], 0.12), ([1.0, 0.95, 0.05], 0.16)),
        "silk-shot" => (([0.1, 1.0, 0.4], 0.2), ([1.0, 0.0, 0.1], 0.6)),
        "linen-plain" => (([0.2, 0.8, 1.0], 0.3), ([0.2, 0.8, 1.0], 0.3)),
        "polyester-satin-charmeuse" => (([1.0, 0.37, 0.3], 0.035), ([1.0, 0.37, 0.3], 0.2)),
        _ => return None,
    };
    let spectrum = |(rgb, scale): ([f64; 3], f64)| {
        let [r, g, b] = rgb.map(|c| c * scale);
        [[380.0, b], [450.0, b], [550.0, g], [610.0, r], [780.0, r]]
    };
    Some([spectrum(a), spectrum(b)])
}

/// f_r split by what colours it: f_r = `surface` + Σ_j A_j · `volume[j]`. For a
/// fabric the surface reflection is uncoloured and each set's volume scattering
/// linear in its albedo A_j; a spectral sample evaluates the geometry once and
/// colours it per wavelength. (Any BRDF linear in at most two albedos splits so:
/// `silk-ward` is its lobe plus ρd times its shaped diffuse term.)
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Parts {
    /// The surface term's f_r, sr⁻¹.
    pub surface: f64,
    /// Each set's volume f_r per unit albedo, sr⁻¹.
    pub volume: [f64; 2],
}

impl Parts {
    /// f_r with the sets' albedos `a`.
    pub fn with_albedos(&self, a: [f64; 2]) -> f64 {
        self.surface + a[0] * self.volume[0] + a[1] * self.volume[1]
    }
}

/// A fabric with its curves sampled: what an evaluation needs, built once.
/// Sections at the same tangent offset (a curve's flat stretches) are evaluated
/// once and counted as many times as they occur.
#[derive(Debug, Clone)]
pub struct SampledFabric {
    eta: f64,
    sets: [(SetTerms, Vec<Frame>); 2],
    gap: f64,
}

/// The parameter-only terms of one thread set.
#[derive(Debug, Clone)]
struct SetTerms {
    /// a_j / N_j.
    weight: f64,
    albedo: f64,
    kd: f64,
    /// 1/(2γs²), 1/(2γv²) and the Gaussians' normalisations 1/(γ√(2π)).
    inv2_s: f64,
    inv2_v: f64,
    norm_s: f64,
    norm_v: f64,
}

/// One distinct sampled thread section: its tangent offset ψ (radians),
/// tangent t, normal n and binormal b in the sample frame, and how many
/// samples of the curve share it.
#[derive(Debug, Clone)]
struct Frame {
    psi: f64,
    t: Vec3,
    n: Vec3,
    b: Vec3,
    count: f64,
}

/// 1/(2σ²) of the shadowing–masking blend.
const INV2_SIGMA: f64 = 1.0 / (2.0 * SIGMA * SIGMA);

impl SampledFabric {
    fn new(f: &Fabric) -> SampledFabric {
        let (s, c) = f.phi0_deg.to_radians().sin_cos();
        let dirs = [Vec3::new(c, s, 0.0), Vec3::new(-s, c, 0.0)];
        let z = Vec3::new(0.0, 0.0, 1.0);
        let sets = [0, 1].map(|j| {
            let ts = &f.sets[j];
            let u = dirs[j];
            let offsets = ts.samples();
            let mut frames: Vec<Frame> = Vec::new();
            for psi in &offsets {
                if let Some(fr) = frames.iter_mut().find(|fr| fr.psi == *psi) {
                    fr.count += 1.0;
                    continue;
                }
                let (sp, cp) = psi.sin_cos();
                let t = u.scale(cp).plus(z.scale(sp));
                let n = u.scale(-sp).plus(z.scale(cp));
                frames.push(Frame {
                    psi: *psi,
                    t,
                    n,
                    b: t.cross(n),
                    count: 1.0,
                });
            }
            let (gs, gv) = (ts.gamma_s_deg.to_radians(), ts.gamma_v_deg.to_radians());
            let root = (2.0 * PI).sqrt();
            let terms = SetTerms {
                weight: if offsets.is_empty() {
                    0.0
                } else {
                    ts.coverage / offsets.len() as f64
                },
                albedo: ts.albedo,
                kd: ts.kd,
                inv2_s: 1.0 / (2.0 * gs * gs),
                inv2_v: 1.0 / (2.0 * gv * gv),
                norm_s: 1.0 / (gs * root),
                norm_v: 1.0 / (gv * root),
            };
            (terms, frames)
        });
        SampledFabric {
            eta: f.eta,
            gap: 1.0 - f.sets[0].coverage - f.sets[1].coverage,
            sets,
        }
    }

    /// f_r(L, V), sr⁻¹, with the fabric's own albedos.
    pub fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        self.parts(l, v)
            .with_albedos([self.sets[0].0.albedo, self.sets[1].0.albedo])
    }

    /// f_r(L, V) split into its surface term and each set's volume term per unit albedo.
    pub fn parts(&self, l: Vec3, v: Vec3) -> Parts {
        self.parts_of(std::iter::once((l, v)))[0]
    }

    /// [`SampledFabric::parts`] at every pair (L, V) of `pairs`.
    ///
    /// Sections outer, geometries inner, the directions as columns and the
    /// section term free of branches and calls, a loop a compiler can
    /// vectorise: the baseline x86-64 build keeps it mostly scalar, so it is
    /// compiled for AVX2 too and chosen at run time (2.5× on the default
    /// session's fits, same bits). This is the one implementation, used one
    /// geometry at a time too.
    pub fn parts_of(&self, pairs: impl Iterator<Item = (Vec3, Vec3)>) -> Vec<Parts> {
        let dirs = Columns::of(pairs);
        let n = dirs.lx.len();
        let mut sums = [
            [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        ];
        for ((terms, frames), acc) in self.sets.iter().zip(&mut sums) {
            for fr in frames {
                let [s, vol, q] = acc;
                sections_dispatch(self.eta, terms, fr, &dirs, s, vol, q);
            }
        }
        (0..n)
            .map(|k| {
                let at = |j: usize| sums[j].each_ref().map(|c| c[k]);
                self.parts_at(dirs.lz[k], dirs.vz[k], [at(0), at(1)])
                    .map_or_else(Parts::default, |(p, _, _)| p)
            })
            .collect()
    }

    /// The parts at one geometry (cos θi `lz`, cos θo `vz`) from each set's
    /// sums over its sections (surface, volume, P(ωr)), with q (the visible
    /// projected area, of which f_r is a ratio) and c = 1/(q cos θi); None
    /// where f_r is 0 (either direction below the horizon, or nothing seen).
    fn parts_at(&self, lz: f64, vz: f64, sums: [[f64; 3]; 2]) -> Option<(Parts, f64, f64)> {
        let (w1, w2) = (self.sets[0].0.weight, self.sets[1].0.weight);
        let q = self.gap * vz + w1 * sums[0][2] + w2 * sums[1][2];
        if lz <= 0.0 || vz <= 0.0 || q <= 0.0 {
            return None;
        }
        let c = 1.0 / (q * lz);
        let parts = Parts {
            surface: (w1 * sums[0][0] + w2 * sums[1][0]) * c,
            volume: [w1 * sums[0][1] * c, w2 * sums[1][1] * c],
        };
        Some((parts, q, c))
    }
}

/// Many pairs of directions, one column per coordinate.
#[derive(Default)]
struct Columns {
    lx: Vec<f64>,
    ly: Vec<f64>,
    lz: Vec<f64>,
    vx: Vec<f64>,
    vy: Vec<f64>,
    vz: Vec<f64>,
}

impl Columns {
    /// The columns of `pairs` (L, V).
    fn of(pairs: impl Iterator<Item = (Vec3, Vec3)>) -> Columns {
        let mut dirs = Columns::default();
        for (l, v) in pairs {
            dirs.lx.push(l.x);
            dirs.ly.push(l.y);
            dirs.lz.push(l.z);
            dirs.vx.push(v.x);
            dirs.vy.push(v.y);
            dirs.vz.push(v.z);
        }
        dirs
    }
}

/// [`sections`], compiled a second time for AVX2 and chosen at run time where
/// the processor has it: the loop is the same code, vectorised four geometries
/// wide. Without FMA (which would round differently) and without reordering,
/// both compilations give the same bits.
#[inline]
fn sections_dispatch(
    eta: f64,
    st: &SetTerms,
    fr: &Frame,
    d: &Columns,
    surface: &mut [f64],
    volume: &mut [f64],
    q: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the processor has AVX2 (`use_avx2`).
        unsafe { sections_avx2(eta, st, fr, d, surface, volume, q) };
        return;
    }
    sections(eta, st, fr, d, surface, volume, q)
}

/// Whether the loops compiled twice take their AVX2 compilation: where the
/// processor has it, unless a test asks for the baseline one.
#[cfg(target_arch = "x86_64")]
fn use_avx2() -> bool {
    #[cfg(test)]
    let allowed = !tests::SCALAR_ONLY.load(std::sync::atomic::Ordering::Relaxed);
    #[cfg(not(test))]
    let allowed = true;
    allowed && std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sections_avx2(
    eta: f64,
    st: &SetTerms,
    fr: &Frame,
    d: &Columns,
    surface: &mut [f64],
    volume: &mut [f64],
    q: &mut [f64],
) {
    sections(eta, st, fr, d, surface, volume, q)
}

/// Adds one section's terms at every geometry, `count` times: to `surface`
/// f_s · M · P · cos θi(t) / cos² θd, to `volume` the same of f_v per unit
/// albedo, and to `q` P(ωr) ([`section`]).
#[inline(always)]
fn sections(eta: f64, st: &SetTerms, fr: &Frame, d: &Columns, surface: &mut [f64], volume: &mut [f64], q: &mut [f64]) {
    let n = surface.len();
    // Every column cut to one length up front, so the loop carries no bounds checks
    // (which would keep it from being vectorised).
    let (volume, q) = (&mut volume[..n], &mut q[..n]);
    let (cx, cy, cz) = (&d.lx[..n], &d.ly[..n], &d.lz[..n]);
    let (wx, wy, wz) = (&d.vx[..n], &d.vy[..n], &d.vz[..n]);
    for k in 0..n {
        let s = section(eta, st, fr, [cx[k], cy[k], cz[k]], [wx[k], wy[k], wz[k]]);
        surface[k] += s.f_s * s.w;
        volume[k] += s.f_v * s.w;
        q[k] += fr.count * s.p_r;
    }
}

/// One section's terms at one pair of directions, with the intermediates
/// their derivatives take ([`gradient`]); the loop of [`sections`] keeps only
/// `f_s`, `f_v`, `w` and `p_r`, and the compiler drops the rest.
#[derive(Debug, Clone, Copy)]
struct Section {
    /// ω·t, ω·n and ω·b of L (i) and V (r).
    ti: f64,
    tr: f64,
    ni: f64,
    nr: f64,
    bi: f64,
    br: f64,
    /// The unit vectors along (ω·n, ω·t): (cos ψ, sin ψ) of L and V.
    ai: (f64, f64),
    ar: (f64, f64),
    /// P(ωi), P(ωr) and their blend P.
    p_i: f64,
    p_r: f64,
    psi_d: f64,
    p: f64,
    /// cos θi, cos θr, cos² θd and θh.
    cos_i: f64,
    cos_r: f64,
    cos2_d: f64,
    theta_h: f64,
    /// The unit vectors along (ω·n, ω·b): (cos φ, sin φ) of L and V, φd and the masking M.
    ui: (f64, f64),
    ur: (f64, f64),
    phi_d: f64,
    m: f64,
    /// u_i + u_r, and cos(φd/2).
    sx: f64,
    sy: f64,
    half_phi: f64,
    /// Fresnel's F, θh², the lobes' exponentials and the two terms f_s, f_v.
    f: f64,
    h2: f64,
    e_s: f64,
    f_s: f64,
    sum_cos: f64,
    e_v: f64,
    f_v: f64,
    /// Whether the spec keeps the term, and its weight count · M · P · cos θi / cos² θd (0 if not).
    keep: bool,
    w: f64,
}

/// [`Section`] of frame `fr` at directions `l`, `v` (sample frame).
///
/// The angles of `docs/cloth.md` §1 enter only through differences, sums and
/// cosines, so each difference is one `atan2` of the two directions'
/// coordinates (a rotation's angle) and cosines of single angles are ratios of
/// coordinates. Where the spec sets a term to zero (P = 0, cos² θd or
/// cos θi + cos θr below 1e-12) the term is computed anyway and masked, so a
/// loop over it has no branch.
#[inline(always)]
fn section(eta: f64, st: &SetTerms, fr: &Frame, l: [f64; 3], v: [f64; 3]) -> Section {
    let (t, nv, b) = (fr.t, fr.n, fr.b);
    let [lx, ly, lz] = l;
    let [vx, vy, vz] = v;
    let (ti, tr) = (lx * t.x + ly * t.y + lz * t.z, vx * t.x + vy * t.y + vz * t.z);
    let (ni, nr) = (lx * nv.x + ly * nv.y + lz * nv.z, vx * nv.x + vy * nv.y + vz * nv.z);
    let (bi, br) = (lx * b.x + ly * b.y + lz * b.z, vx * b.x + vy * b.y + vz * b.z);
    // P(ω) = max(cos ψ, 0), ψ = atan2(ω·t, ω·n).
    let (ai, ar) = (unit(ni, ti), unit(nr, tr));
    let p_i = ai.0.max(0.0);
    let p_r = ar.0.max(0.0);
    // ψd = ψi − ψr, both in [−π/2, π/2] where P ≠ 0: the angle of (ti, ni) turned back by (tr, nr).
    let psi_d = atan2(ti * nr - ni * tr, ni * nr + ti * tr);
    let p = blend(psi_d, p_i, p_r);
    // θ = asin(ω·t), cos θ = √(1 − (ω·t)²) ≥ 0; cos² θd = (1 + cos(θi − θr)) / 2.
    let cos_i = (1.0 - ti * ti).max(0.0).sqrt();
    let cos_r = (1.0 - tr * tr).max(0.0).sqrt();
    let cos2_d = 0.5 * (1.0 + cos_i * cos_r + ti * tr);
    let theta_h = 0.5 * atan2(ti * cos_r + cos_i * tr, cos_i * cos_r - ti * tr);
    // φ = atan2(ω·b, ω·n), in the plane across t where ω's projection has length cos θ.
    // φd = φi − φr wrapped to (−π, π] enters only as φd² and cos(φd/2), so its sign at ±π does not matter.
    let (ui, ur) = (unit(ni, bi), unit(nr, br));
    let phi_d = atan2(bi * nr - ni * br, ni * nr + bi * br);
    let m = blend(phi_d, ui.0.max(0.0), ur.0.max(0.0));
    // cos(φd/2) = |u_i + u_r| / 2 for the unit projections u: accurate even near φd = ±π.
    let (sx, sy) = (ui.0 + ur.0, ui.1 + ur.1);
    let half_phi = (0.5 * (sx * sx + sy * sy).sqrt()).min(1.0);
    let f = fresnel(eta, cos2_d.max(0.0).sqrt() * half_phi);
    let h2 = theta_h * theta_h;
    let e_s = exp(-h2 * st.inv2_s);
    let f_s = f * half_phi * st.norm_s * e_s;
    let sum_cos = cos_i + cos_r;
    let e_v = exp(-h2 * st.inv2_v);
    let f_v = (1.0 - f) * (1.0 - f) * ((1.0 - st.kd) * st.norm_v * e_v + st.kd) / sum_cos.max(1e-300);
    let keep = p > 0.0 && cos2_d >= 1e-12 && sum_cos >= 1e-12;
    let w = if keep {
        fr.count * m * p * cos_i / cos2_d.max(1e-300)
    } else {
        0.0
    };
    Section {
        ti,
        tr,
        ni,
        nr,
        bi,
        br,
        ai,
        ar,
        p_i,
        p_r,
        psi_d,
        p,
        cos_i,
        cos_r,
        cos2_d,
        theta_h,
        ui,
        ur,
        phi_d,
        m,
        sx,
        sy,
        half_phi,
        f,
        h2,
        e_s,
        f_s,
        sum_cos,
        e_v,
        f_v,
        keep,
        w,
    }
}

/// The unit vector along (along, across), the direction at angle
/// atan2(across, along); (1, 0) for the zero vector, as atan2(0, 0) = 0.
#[inline(always)]
fn unit(along: f64, across: f64) -> (f64, f64) {
    let r = (along * along + across * across).sqrt();
    if r == 0.0 { (1.0, 0.0) } else { (along / r, across / r) }
}

/// e^x for any x ≤ 709, to within a few units in the last place, inlined and
/// branch-free (libm's `exp` is a call the loop cannot vectorise): x = n ln 2 + r,
/// |r| ≤ ln 2 / 2, e^r by its Taylor series to r¹², 2ⁿ built in the exponent bits.
/// Below −708 it returns e^−708 ≈ 3e-308 instead of the subnormal or zero.
#[inline(always)]
fn exp(x: f64) -> f64 {
    // 1.5 · 2⁵²: adding it rounds to an integer, left in the low bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let x = x.clamp(-708.0, 709.0);
    let t = x * std::f64::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.0 / 479_001_600.0; // 1/12!
    for c in [
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    let k = t.to_bits().wrapping_sub(SHIFT.to_bits()) as i64;
    p * f64::from_bits(((k + 1023) as u64) << 52)
}

/// Unpolarised dielectric Fresnel reflectance at incidence cosine `c` ≥ 0.
#[inline(always)]
pub fn fresnel(eta: f64, c: f64) -> f64 {
    let s = eta * eta - 1.0 + c * c;
    if s < 0.0 {
        return 1.0;
    }
    let q = s.sqrt();
    let a = (q - c) / (q + c);
    let b = (c * (q + c) - 1.0) / (c * (q - c) + 1.0);
    0.5 * a * a * (1.0 + b * b)
}

/// The blend of two shadowing or masking factors a, b ≥ 0 at angle x apart:
/// their product far apart, their minimum together.
#[inline(always)]
fn blend(x: f64, a: f64, b: f64) -> f64 {
    let u = exp(-x * x * INV2_SIGMA);
    (1.0 - u) * a * b + u * a.min(b)
}

/// atan(x) for x ≥ 0 to within a few units in the last place: Cephes' `atan`
/// (S. Moshier), its argument reduced to |x| ≤ 0.66 and a rational
/// approximation there. Inlined and branch-free (both reductions computed, one
/// chosen), unlike libm's `atan2`, which took 40 % of the fabric's evaluation.
#[inline(always)]
fn atan_pos(x: f64) -> f64 {
    const P: [f64; 5] = [
        -8.750_608_600_031_904e-1,
        -1.615_753_718_733_365e1,
        -7.500_855_792_314_705e1,
        -1.228_866_684_490_136e2,
        -6.485_021_904_942_025e1,
    ];
    const Q: [f64; 5] = [
        2.485_846_490_142_306e1,
        1.650_270_098_316_988_6e2,
        4.328_810_604_912_903e2,
        4.853_903_996_359_137e2,
        1.945_506_571_482_614e2,
    ];
    // tan(3π/8), and the low bits of π/2 the reduction adds back.
    const T3P8: f64 = 2.414_213_562_373_095;
    const MOREBITS: f64 = 6.123_233_995_736_766e-17;
    let (big, mid) = (x > T3P8, x > 0.66);
    let (inv, shifted) = (-1.0 / x, (x - 1.0) / (x + 1.0));
    let x = if big {
        inv
    } else if mid {
        shifted
    } else {
        x
    };
    let y0 = if big {
        std::f64::consts::FRAC_PI_2
    } else if mid {
        std::f64::consts::FRAC_PI_4
    } else {
        0.0
    };
    let extra = if big {
        MOREBITS
    } else if mid {
        0.5 * MOREBITS
    } else {
        0.0
    };
    let z = x * x;
    let p = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4];
    let q = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4];
    y0 + (x * (z * p / q) + extra) + x
}

/// atan2(y, x) in [−π, π], as `f64::atan2` to within a few units in the last
/// place, branch-free; atan2(0, 0) = 0, and at exactly ±π the sign of a zero y
/// is not kept (callers use only the square or the cosine there).
#[inline(always)]
fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::PI;
    // x = 0 gives ±∞ and atan_pos(∞) = π/2; 0/0 would be NaN.
    let ratio = if y == 0.0 { 0.0 } else { (y / x).abs() };
    let a = atan_pos(ratio);
    let a = if x > 0.0 || (x == 0.0 && y == 0.0 && x.is_sign_positive()) {
        a
    } else {
        PI - a
    };
    if y < 0.0 { -a } else { a }
}

/// `microcylinder`: a two-set fabric of `docs/cloth.md` §5 with η = 1.345, a2 = 1 − a1, kd and
/// the lobe widths shared by both sets, each set a flat yarn (curve −ψ, −ψ, ψ, ψ). Not reciprocal.
pub struct Microcylinder;

impl Microcylinder {
    /// The fabric a parameter vector describes.
    pub fn fabric(p: &[f64]) -> Fabric {
        let (o1, l1) = ramp(p[6]);
        let (o2, l2) = ramp(p[7]);
        Fabric {
            eta: 1.345,
            sets: [
                ThreadSet {
                    coverage: p[0],
                    albedo: p[1],
                    kd: p[3],
                    gamma_s_deg: p[4],
                    gamma_v_deg: p[5],
                    offsets_deg: o1,
                    lengths: l1,
                },
                ThreadSet {
                    coverage: 1.0 - p[0],
                    albedo: p[2],
                    kd: p[3],
                    gamma_s_deg: p[4],
                    gamma_v_deg: p[5],
                    offsets_deg: o2,
                    lengths: l2,
                },
            ],
            phi0_deg: p[8],
        }
    }
}

impl Model for Microcylinder {
    fn needs(&self) -> super::geom::Needs {
        // Only the directions.
        super::geom::Needs::NONE
    }
    fn name(&self) -> &'static str {
        "microcylinder"
    }
    fn params(&self) -> &'static [Param] {
        const P: &[Param] = &[
            p("a1", 0.0, 1.0, false),
            p("A1", 0.0, 1.0, false),
            p("A2", 0.0, 1.0, false),
            p("kd", 0.0, 1.0, false),
            p("gamma_s_deg", 1.0, 40.0, false),
            p("gamma_v_deg", 1.0, 60.0, false),
            p("psi1_deg", 0.0, 60.0, false),
            p("psi2_deg", 0.0, 60.0, false),
            p("phi0_deg", -90.0, 90.0, false),
        ];
        P
    }
    fn eval(&self, p: &[f64], l: Vec3, v: Vec3) -> f64 {
        Microcylinder::fabric(p).eval(l, v)
    }
    fn eval_batch(&self, p: &[f64], g: &[super::Geom], out: &mut [f64]) {
        // The curves depend on the parameters: sample them once per call, not per geometry.
        let f = SampledFabric::new(&Microcylinder::fabric(p));
        let parts = f.parts_of(g.iter().map(|g| (g.l, g.v)));
        let a = [p[1], p[2]];
        for (o, q) in out.iter_mut().zip(&parts) {
            *o = q.with_albedos(a);
        }
    }
    fn grad_batch(&self, p: &[f64], g: &[super::Geom], f: &mut [f64], df: &mut [f64]) -> bool {
        // At a yarn tilt ψj = 0 the curve is symmetric, so f_r is even in ψj and its
        // derivative there is exactly 0: the polish, steered by first derivatives,
        // would stay on that bound even where the cost falls away from it. There it
        // takes finite differences instead, whose one-sided step sees the fall.
        if p[6] == 0.0 || p[7] == 0.0 {
            return false;
        }
        gradient::microcylinder(p, g, f, df);
        true
    }
    fn reciprocal(&self) -> bool {
        false
    }
}

/// `sheen`: ρd/π + C · D(θh) · V, the Charlie sheen lobe (Estevez and Kulla 2017)
/// with Ashikhmin's visibility.
pub struct Sheen;

impl Model for Sheen {
    fn needs(&self) -> super::geom::Needs {
        // Only the directions.
        super::geom::Needs::NONE
    }
    fn name(&self) -> &'static str {
        "sheen"
    }
    fn params(&self) -> &'static [Param] {
        const P: &[Param] = &[
            p("rho_d", 0.0, 1.0, false),
            p("C", 0.0, 1.0, false),
            p("alpha", 0.01, 1.0, true),
        ];
        P
    }
    fn eval(&self, p: &[f64], l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        let h = l.plus(v);
        // |H_xy| / |H|: √(1 − H_z²) loses its precision near the mirror direction.
        let sin_h = h.x.hypot(h.y) / h.norm();
        let inv = 1.0 / p[2];
        let d = (2.0 + inv) * sin_h.powf(inv) / (2.0 * PI);
        let vis = 1.0 / (4.0 * (l.z + v.z - l.z * v.z));
        p[0] / PI + p[1] * d * vis
    }
    fn grad_batch(&self, p: &[f64], g: &[super::Geom], f: &mut [f64], df: &mut [f64]) -> bool {
        let inv = 1.0 / p[2];
        for ((g, f), row) in g.iter().zip(f.iter_mut()).zip(df.chunks_mut(3)) {
            if !g.above {
                *f = 0.0;
                row.fill(0.0);
                continue;
            }
            // f as `eval` computes it, operation for operation (the batch is `eval`'s).
            let (l, v) = (g.l, g.v);
            let h = l.plus(v);
            let sin_h = h.x.hypot(h.y) / h.norm();
            let power = sin_h.powf(inv);
            let d = (2.0 + inv) * power / (2.0 * PI);
            let vis = 1.0 / (4.0 * (l.z + v.z - l.z * v.z));
            // ∂D/∂(1/α) = sin θh^(1/α) (1 + (2 + 1/α) ln sin θh) / 2π, 0 along the normal
            // (where ln sin θh = −∞), and ∂(1/α)/∂α = −1/α².
            let dd = if power == 0.0 {
                0.0
            } else {
                power * (1.0 + (2.0 + inv) * sin_h.ln()) / (2.0 * PI)
            };
            row[0] = 1.0 / PI;
            row[1] = d * vis;
            row[2] = -p[1] * dd * vis * inv * inv;
            *f = p[0] / PI + p[1] * d * vis;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::reference::assert_rel;

    /// Set by the test that compares the two compilations of [`sections`].
    pub(super) static SCALAR_ONLY: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

    #[test]
    fn the_avx2_and_baseline_compilations_give_the_same_bits() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let pairs: Vec<(Vec3, Vec3)> = (0..500)
            .map(|_| {
                let d = |rng: &mut rand_chacha::ChaCha8Rng| {
                    Vec3::from_polar_deg(rng.random_range(0.0..89.0), rng.random_range(-180.0..180.0))
                };
                (d(&mut rng), d(&mut rng))
            })
            .collect();
        for name in ["silk-crepe-de-chine", "linen-plain"] {
            let f = SampledFabric::new(&Fabric::preset(name).unwrap());
            let dispatched = f.parts_of(pairs.iter().copied());
            SCALAR_ONLY.store(true, std::sync::atomic::Ordering::Relaxed);
            let scalar = f.parts_of(pairs.iter().copied());
            SCALAR_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
            for (a, b) in dispatched.iter().zip(&scalar) {
                let bits = |p: &Parts| [p.surface, p.volume[0], p.volume[1]].map(f64::to_bits);
                assert_eq!(bits(a), bits(b), "{name}");
            }
        }
        // And microcylinder's gradient, whose loops are compiled twice alike.
        let geoms: Vec<super::super::Geom> = pairs.iter().map(|(l, v)| super::super::Geom::new(*l, *v)).collect();
        let p = [0.6, 0.3, 0.2, 0.3, 12.0, 20.0, 25.0, 10.0, 5.0];
        let run = || {
            let (mut f, mut df) = (vec![0.0; geoms.len()], vec![0.0; geoms.len() * 9]);
            assert!(Microcylinder.grad_batch(&p, &geoms, &mut f, &mut df));
            f.iter().chain(&df).map(|x| x.to_bits()).collect::<Vec<u64>>()
        };
        let dispatched = run();
        SCALAR_ONLY.store(true, std::sync::atomic::Ordering::Relaxed);
        let scalar = run();
        SCALAR_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
        assert_eq!(dispatched, scalar, "microcylinder's gradient");
    }

    /// `docs/cloth.md` §6: (θi, φi, θo, φo) in degrees.
    const GEOMETRIES: [[f64; 4]; 6] = [
        [0.0, 0.0, 30.0, 180.0],
        [60.0, 0.0, 60.0, 180.0],
        [60.0, 0.0, 40.0, 0.0],
        [45.0, 0.0, 30.0, 90.0],
        [30.0, 0.0, 30.0, 180.0],
        [30.0, 0.0, 30.0, 0.0],
    ];

    fn at(g: [f64; 4]) -> (Vec3, Vec3) {
        (Vec3::from_polar_deg(g[0], g[1]), Vec3::from_polar_deg(g[2], g[3]))
    }

    #[test]
    fn the_presets_give_the_reference_values() {
        let table: [(&str, [f64; 6]); 4] = [
            (
                "silk-crepe-de-chine",
                [
                    0.04379864837,
                    0.06318627872,
                    0.04957541033,
                    0.05947403613,
                    0.04267445866,
                    0.09195853258,
                ],
            ),
            (
                "silk-shot",
                [
                    0.106020695,
                    0.1921120487,
                    0.05304628604,
                    0.1139104813,
                    0.09674896966,
                    0.1191146022,
                ],
            ),
            (
                "linen-plain",
                [
                    0.07455183319,
                    0.131372876,
                    0.06115508858,
                    0.06644472906,
                    0.083039526,
                    0.0721924066,
                ],
            ),
            (
                "polyester-satin-charmeuse",
                [
                    0.04123029454,
                    0.4454136491,
                    0.009722382208,
                    0.0275133857,
                    0.1473487848,
                    0.07824558202,
                ],
            ),
        ];
        for (name, want) in table {
            let f = Fabric::preset(name).unwrap();
            for (g, w) in GEOMETRIES.iter().zip(want) {
                let (l, v) = at(*g);
                assert_rel(f.eval(l, v), w);
            }
        }
    }

    #[test]
    fn microcylinder_leaves_a_flat_yarn_to_differences_where_its_tilt_derivative_vanishes() {
        // ψ2 = 0: f_r is even in ψ2, so its derivative there is 0 whatever the cost does.
        let mut p = [0.6, 0.3, 0.2, 0.3, 12.0, 20.0, 25.0, 0.0, 5.0];
        let (l, v) = at([30.0, 0.0, 40.0, 170.0]);
        let geoms = [super::super::Geom::new(l, v)];
        let (mut f, mut df) = ([0.0], [0.0; 9]);
        assert!(!Microcylinder.grad_batch(&p, &geoms, &mut f, &mut df));
        let h = 1e-4;
        p[7] = h;
        let up = Microcylinder.eval(&p, l, v);
        p[7] = -h;
        let down = Microcylinder.eval(&p, l, v);
        assert!((up - down).abs() <= 1e-12 * up.abs(), "{up} {down}");
        p[7] = 1.0;
        assert!(Microcylinder.grad_batch(&p, &geoms, &mut f, &mut df));
        assert!(df[7] != 0.0);
    }

    #[test]
    fn the_fit_models_give_the_reference_values() {
        let mc = [0.6, 0.15, 0.3, 0.25, 6.0, 14.0, 30.0, 10.0, 0.0];
        let want_mc = [
            0.1219537606,
            0.127211061,
            0.1367366448,
            0.1252358156,
            0.1197931657,
            0.1705362199,
        ];
        let want_sheen = [
            0.03417564734,
            0.03183098862,
            0.130678815,
            0.05125865212,
            0.03183098862,
            0.05326935024,
        ];
        for (k, g) in GEOMETRIES.iter().enumerate() {
            let (l, v) = at(*g);
            assert_rel(Microcylinder.eval(&mc, l, v), want_mc[k]);
            assert_rel(Sheen.eval(&[0.1, 1.0, 0.3], l, v), want_sheen[k]);
        }
    }

    #[test]
    fn swapping_the_sets_and_turning_the_axis_by_90_degrees_is_the_same_fabric() {
        let p = [0.6, 0.15, 0.3, 0.25, 6.0, 14.0, 30.0, 10.0, 12.0];
        let q = [0.4, 0.3, 0.15, 0.25, 6.0, 14.0, 10.0, 30.0, 102.0];
        for g in GEOMETRIES {
            let (l, v) = at(g);
            let (a, b) = (Microcylinder.eval(&p, l, v), Microcylinder.eval(&q, l, v));
            assert!((a - b).abs() <= 1e-12 * a.abs(), "{a} vs {b}");
        }
    }

    #[test]
    fn the_inlined_atan2_agrees_with_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            // Angles all round the circle, radii over many orders of magnitude.
            let a = -PI + 2.0 * PI * (f64::from(i) + 0.37) / 200_000.0;
            let r = 10f64.powi(i % 13 - 6);
            let (y, x) = (r * a.sin(), r * a.cos());
            let (got, want) = (atan2(y, x), y.atan2(x));
            worst = worst.max((got - want).abs() / want.abs().max(1e-300));
        }
        assert!(worst < 4e-16, "{worst}");
        for (y, x) in [
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 0.0),
            (1e-300, -1.0),
        ] {
            assert!((atan2(y, x) - f64::atan2(y, x)).abs() <= 1e-15, "atan2({y}, {x})");
        }
    }

    #[test]
    fn the_inlined_exp_agrees_with_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            let x = -700.0 + 705.0 * f64::from(i) / 200_000.0;
            worst = worst.max((exp(x) - x.exp()).abs() / x.exp());
        }
        assert!(worst < 1e-15, "{worst}");
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn segment_sampling_rounds_half_up_and_skips_empty_segments() {
        let s = set(1.0, 0.1, 0.0, 5.0, 5.0, &[0.0, 10.0, 10.0, 20.0], &[1.0, 0.0, 0.03125]);
        // 16 samples, none, round(0.5) = 1.
        let got = s.samples();
        assert_eq!(got.len(), 17);
        assert!((got[0] - (10.0f64 / 32.0).to_radians()).abs() < 1e-15);
        assert!((got[16] - 15f64.to_radians()).abs() < 1e-15);
    }
}
