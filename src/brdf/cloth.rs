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

/// One distinct sampled thread section: tangent t, normal n and binormal b in
/// the sample frame, and how many samples of the curve share it.
#[derive(Debug, Clone)]
struct Frame {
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
            let mut frames: Vec<(f64, Frame)> = Vec::new();
            for psi in &offsets {
                if let Some((_, fr)) = frames.iter_mut().find(|(o, _)| o == psi) {
                    fr.count += 1.0;
                    continue;
                }
                let (sp, cp) = psi.sin_cos();
                let t = u.scale(cp).plus(z.scale(sp));
                let n = u.scale(-sp).plus(z.scale(cp));
                frames.push((
                    *psi,
                    Frame {
                        t,
                        n,
                        b: t.cross(n),
                        count: 1.0,
                    },
                ));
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
            (terms, frames.into_iter().map(|(_, f)| f).collect())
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
        if l.z <= 0.0 || v.z <= 0.0 {
            return Parts::default();
        }
        let (mut surface, mut volume, mut q) = (0.0, [0.0; 2], self.gap * v.z);
        for (j, (terms, frames)) in self.sets.iter().enumerate() {
            let (mut sum_s, mut sum_v, mut sum_q) = (0.0, 0.0, 0.0);
            for fr in frames {
                let (s, vol, pq) = thread(self.eta, terms, fr, l, v);
                sum_s += fr.count * s;
                sum_v += fr.count * vol;
                sum_q += fr.count * pq;
            }
            surface += terms.weight * sum_s;
            volume[j] = terms.weight * sum_v;
            q += terms.weight * sum_q;
        }
        if q <= 0.0 {
            return Parts::default();
        }
        let k = 1.0 / (q * l.z);
        Parts {
            surface: surface * k,
            volume: volume.map(|x| x * k),
        }
    }
}

/// Unpolarised dielectric Fresnel reflectance at incidence cosine `c` ≥ 0.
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
fn blend(x: f64, a: f64, b: f64) -> f64 {
    let u = (-x * x * INV2_SIGMA).exp();
    (1.0 - u) * a * b + u * a.min(b)
}

/// cos of a direction's angle from n in a plane, from its two coordinates
/// (along n, across): atan2(across, along) would give the angle, and cos(atan2(0, 0)) = 1.
fn cos_from(along: f64, across: f64) -> f64 {
    // Not `hypot`: its care for overflow costs more than the rest of the term; these are unit-scale.
    let r = (along * along + across * across).sqrt();
    if r == 0.0 { 1.0 } else { along / r }
}

/// One section's contribution to the numerator, split into the surface term
/// f_s · M · P · cos θi(t) / cos² θd and the volume term per unit albedo, and to Q, P(ωr).
///
/// The angles of `docs/cloth.md` §1 enter only through differences, sums and
/// cosines, so each difference is one `atan2` of the two directions' coordinates
/// (a rotation's angle), and cosines of single angles are ratios of coordinates.
fn thread(eta: f64, st: &SetTerms, fr: &Frame, wi: Vec3, wr: Vec3) -> (f64, f64, f64) {
    let (ti, tr) = (wi.dot(fr.t), wr.dot(fr.t));
    let (ni, nr) = (wi.dot(fr.n), wr.dot(fr.n));
    // P(ω) = max(cos ψ, 0), ψ = atan2(ω·t, ω·n).
    let (p_i, p_r) = (cos_from(ni, ti).max(0.0), cos_from(nr, tr).max(0.0));
    // Where either factor is 0 the blend is 0 (its product and its minimum both are).
    if p_i == 0.0 || p_r == 0.0 {
        return (0.0, 0.0, p_r);
    }
    // ψd = ψi − ψr, both in [−π/2, π/2]: the angle of (ti, ni) rotated back by (tr, nr).
    let psi_d = (ti * nr - ni * tr).atan2(ni * nr + ti * tr);
    let p = blend(psi_d, p_i, p_r);
    // θ = asin(ω·t), cos θ = √(1 − (ω·t)²) ≥ 0.
    let (cos_i, cos_r) = ((1.0 - ti * ti).max(0.0).sqrt(), (1.0 - tr * tr).max(0.0).sqrt());
    // cos² θd = (1 + cos(θi − θr)) / 2.
    let cos2_d = 0.5 * (1.0 + cos_i * cos_r + ti * tr);
    if cos2_d < 1e-12 || cos_i + cos_r < 1e-12 {
        return (0.0, 0.0, p_r);
    }
    let theta_h = 0.5 * (ti * cos_r + cos_i * tr).atan2(cos_i * cos_r - ti * tr);
    // φ = atan2(ω·b, ω·n); φd = φi − φr wrapped to (−π, π] is the angle between
    // the two projections. f_r depends on φd only through φd² and cos(φd/2), so
    // the sign at exactly ±π does not matter.
    let (bi, br) = (wi.dot(fr.b), wr.dot(fr.b));
    let phi_d = (bi * nr - ni * br).atan2(ni * nr + bi * br);
    let m = blend(phi_d, cos_from(ni, bi).max(0.0), cos_from(nr, br).max(0.0));
    let half_phi = (0.5 * phi_d).cos();
    let f = fresnel(eta, cos2_d.sqrt() * half_phi);
    let h2 = theta_h * theta_h;
    let f_s = f * half_phi * st.norm_s * (-h2 * st.inv2_s).exp();
    let f_v = (1.0 - f).powi(2) * ((1.0 - st.kd) * st.norm_v * (-h2 * st.inv2_v).exp() + st.kd) / (cos_i + cos_r);
    let w = m * p * cos_i / cos2_d;
    (f_s * w, f_v * w, p_r)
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
        for (o, g) in out.iter_mut().zip(g) {
            *o = f.eval(g.l, g.v);
        }
    }
    fn reciprocal(&self) -> bool {
        false
    }
}

/// `sheen`: ρd/π + C · D(θh) · V, the Charlie sheen lobe (Estevez and Kulla 2017)
/// with Ashikhmin's visibility.
pub struct Sheen;

impl Model for Sheen {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::reference::assert_rel;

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
    fn segment_sampling_rounds_half_up_and_skips_empty_segments() {
        let s = set(1.0, 0.1, 0.0, 5.0, 5.0, &[0.0, 10.0, 10.0, 20.0], &[1.0, 0.0, 0.03125]);
        // 16 samples, none, round(0.5) = 1.
        let got = s.samples();
        assert_eq!(got.len(), 17);
        assert!((got[0] - (10.0f64 / 32.0).to_radians()).abs() < 1e-15);
        assert!((got[16] - 15f64.to_radians()).abs() < 1e-15);
    }
}
