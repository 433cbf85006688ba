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
        Sampled::new(self).eval(l, v)
    }

    /// [`Fabric::eval`] with the thread curves sampled once, for many geometries.
    pub fn evaluator(&self) -> impl Fn(Vec3, Vec3) -> f64 + Send + Sync + 'static {
        let sampled = Sampled::new(self);
        move |l, v| sampled.eval(l, v)
    }
}

/// A fabric with its curves sampled: what an evaluation needs, built once.
struct Sampled {
    eta: f64,
    sets: [(SetTerms, Vec<Frame>); 2],
    gap: f64,
}

/// The parameter-only terms of one thread set.
struct SetTerms {
    /// a_j / N_j.
    weight: f64,
    albedo: f64,
    kd: f64,
    gamma_s: f64,
    gamma_v: f64,
}

/// One sampled thread section: tangent t and normal n in the sample frame.
struct Frame {
    t: Vec3,
    n: Vec3,
    b: Vec3,
}

impl Sampled {
    fn new(f: &Fabric) -> Sampled {
        let (s, c) = f.phi0_deg.to_radians().sin_cos();
        let dirs = [Vec3::new(c, s, 0.0), Vec3::new(-s, c, 0.0)];
        let z = Vec3::new(0.0, 0.0, 1.0);
        let sets = [0, 1].map(|j| {
            let ts = &f.sets[j];
            let u = dirs[j];
            let frames: Vec<Frame> = ts
                .samples()
                .into_iter()
                .map(|psi| {
                    let (sp, cp) = psi.sin_cos();
                    let t = u.scale(cp).plus(z.scale(sp));
                    let n = u.scale(-sp).plus(z.scale(cp));
                    Frame { t, n, b: t.cross(n) }
                })
                .collect();
            let terms = SetTerms {
                weight: if frames.is_empty() {
                    0.0
                } else {
                    ts.coverage / frames.len() as f64
                },
                albedo: ts.albedo,
                kd: ts.kd,
                gamma_s: ts.gamma_s_deg.to_radians(),
                gamma_v: ts.gamma_v_deg.to_radians(),
            };
            (terms, frames)
        });
        Sampled {
            eta: f.eta,
            gap: 1.0 - f.sets[0].coverage - f.sets[1].coverage,
            sets,
        }
    }

    fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        let (mut s, mut q) = (0.0, self.gap * v.z);
        for (terms, frames) in &self.sets {
            let (mut sum_s, mut sum_q) = (0.0, 0.0);
            for fr in frames {
                let (ps, pq) = thread(self.eta, terms, fr, l, v);
                sum_s += ps;
                sum_q += pq;
            }
            s += terms.weight * sum_s;
            q += terms.weight * sum_q;
        }
        if q <= 0.0 { 0.0 } else { s / (q * l.z) }
    }
}

/// g(γ, x): the normalised Gaussian.
fn gauss(gamma: f64, x: f64) -> f64 {
    (-x * x / (2.0 * gamma * gamma)).exp() / (gamma * (2.0 * PI).sqrt())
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

/// The blend of two shadowing or masking factors: their product far apart, their minimum together.
fn blend(x: f64, a: f64, b: f64) -> f64 {
    let u = (-x * x / (2.0 * SIGMA * SIGMA)).exp();
    (1.0 - u) * a * b + u * a.min(b)
}

/// One section's contribution to the numerator, f_t · M · P · cos θi(t), and to Q, P(ωr).
fn thread(eta: f64, st: &SetTerms, fr: &Frame, wi: Vec3, wr: Vec3) -> (f64, f64) {
    let (ti, tr) = (wi.dot(fr.t), wr.dot(fr.t));
    let (ni, nr) = (wi.dot(fr.n), wr.dot(fr.n));
    // ψ(ω) = atan2(ω·t, ω·n): the direction's angle from n in the (t, n) plane.
    let (psi_i, psi_r) = (ti.atan2(ni), tr.atan2(nr));
    let (p_i, p_r) = (psi_i.cos().max(0.0), psi_r.cos().max(0.0));
    let p = blend(psi_i - psi_r, p_i, p_r);
    if p == 0.0 {
        return (0.0, p_r);
    }
    let (theta_i, theta_r) = (ti.clamp(-1.0, 1.0).asin(), tr.clamp(-1.0, 1.0).asin());
    let (phi_i, phi_r) = (wi.dot(fr.b).atan2(ni), wr.dot(fr.b).atan2(nr));
    let mut phi_d = phi_i - phi_r;
    // Wrapped to (−π, π].
    if phi_d > PI {
        phi_d -= 2.0 * PI;
    } else if phi_d <= -PI {
        phi_d += 2.0 * PI;
    }
    let m = blend(phi_d, phi_i.cos().max(0.0), phi_r.cos().max(0.0));
    let (theta_h, theta_d) = (0.5 * (theta_i + theta_r), 0.5 * (theta_i - theta_r));
    let cos2_d = theta_d.cos().powi(2);
    let (cos_i, cos_r) = ((1.0 - ti * ti).max(0.0).sqrt(), (1.0 - tr * tr).max(0.0).sqrt());
    if cos2_d < 1e-12 || cos_i + cos_r < 1e-12 {
        return (0.0, p_r);
    }
    let half_phi = (0.5 * phi_d).cos();
    let f = fresnel(eta, theta_d.cos() * half_phi);
    let f_s = f * half_phi * gauss(st.gamma_s, theta_h);
    let f_v = (1.0 - f).powi(2) * ((1.0 - st.kd) * gauss(st.gamma_v, theta_h) + st.kd) / (cos_i + cos_r) * st.albedo;
    ((f_s + f_v) / cos2_d * m * p * cos_i, p_r)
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
        let f = Sampled::new(&Microcylinder::fabric(p));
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
