//! Independent implementation of the cloth scattering specification
//! (`shared/design/cloth.md`, sections 1, 2, 3 and 5), used as a test oracle for the library's
//! cloth BRDFs: the Sadeghi et al. (2013) microcylinder fabric presets, the `microcylinder` fit
//! model and the Charlie `sheen` fit model.
//!
//! It is written directly from the specification's text and shares no code with the library, so
//! that agreement between the two is evidence that both follow the specification. Its own
//! correctness is anchored by `the_cloth_reference_table_is_reproduced`, which checks every value
//! of the specification's §6 reference table.
//!
//! Conventions: directions are unit vectors in the sample frame (**z** the surface normal, **x**
//! the warp direction), both pointing away from the surface; angles in parameters are in degrees,
//! angles inside the formulas are in radians.

use std::f64::consts::PI;

// ---------------------------------------------------------------------------------------------
// Small vector helpers (the module is self-contained: no crate dependencies).
// ---------------------------------------------------------------------------------------------

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `p·a + q·b`, the only vector combination the thread frames need.
fn comb(p: f64, a: V3, q: f64, b: V3) -> V3 {
    [p * a[0] + q * b[0], p * a[1] + q * b[1], p * a[2] + q * b[2]]
}

const Z: V3 = [0.0, 0.0, 1.0];

/// The unit direction of (theta, phi) in degrees, sample frame.
pub fn dir(theta_deg: f64, phi_deg: f64) -> [f64; 3] {
    let (st, ct) = theta_deg.to_radians().sin_cos();
    let (sp, cp) = phi_deg.to_radians().sin_cos();
    [st * cp, st * sp, ct]
}

// ---------------------------------------------------------------------------------------------
// §1. One thread.
// ---------------------------------------------------------------------------------------------

/// Width σ of the shadowing–masking blend weight u(x) = exp(−x²/(2σ²)): 20°.
const SIGMA_DEG: f64 = 20.0;

/// Normalised Gaussian g(γ, x) = exp(−x²/(2γ²)) / (γ√(2π)); γ and x in radians.
fn gauss(gamma: f64, x: f64) -> f64 {
    (-x * x / (2.0 * gamma * gamma)).exp() / (gamma * (2.0 * PI).sqrt())
}

/// Unpolarised dielectric Fresnel reflectance F(η, c) at incidence cosine c ≥ 0, in the exact
/// algebraic form of §1 (total internal reflection, s < 0, gives 1).
fn fresnel(eta: f64, c: f64) -> f64 {
    let s = eta * eta - 1.0 + c * c;
    if s < 0.0 {
        return 1.0;
    }
    let q = s.sqrt();
    let a = (q - c) / (q + c);
    let b = (c * (q + c) - 1.0) / (c * (q - c) + 1.0);
    0.5 * a * a * (1.0 + b * b)
}

/// Blend weight u(x) = exp(−x²/(2σ²)), σ = 20°, x in radians.
fn blend(x: f64) -> f64 {
    let sigma = SIGMA_DEG.to_radians();
    (-x * x / (2.0 * sigma * sigma)).exp()
}

/// Wrap an angle to (−π, π].
fn wrap_pi(x: f64) -> f64 {
    let mut y = x % (2.0 * PI); // in (−2π, 2π)
    if y > PI {
        y -= 2.0 * PI;
    } else if y <= -PI {
        y += 2.0 * PI;
    }
    y
}

/// The optical constants of one thread set (§3 / §5). Angles in radians.
#[derive(Clone, Copy, Debug)]
struct Thread {
    eta: f64,
    /// Volume albedo A (monochrome).
    a_vol: f64,
    /// Isotropic fraction of the volume term.
    kd: f64,
    gamma_s: f64,
    gamma_v: f64,
}

/// A thread segment's local frame: tangent **t**, normal **n** and **b** = **t** × **n**.
#[derive(Clone, Copy, Debug)]
struct Frame {
    t: V3,
    n: V3,
    b: V3,
}

impl Frame {
    /// The frame of a sample with tangent offset ψ0 (radians) on a set running along `u`:
    /// **t** = cos ψ0 **u** + sin ψ0 **z**, **n** = −sin ψ0 **u** + cos ψ0 **z** (§2).
    fn new(u: V3, psi0: f64) -> Frame {
        let (s, c) = psi0.sin_cos();
        let t = comb(c, u, s, Z);
        let n = comb(-s, u, c, Z);
        Frame { t, n, b: cross(t, n) }
    }

    /// Longitudinal angle θ = asin(ω·**t**). The clamp only guards against rounding pushing a
    /// unit vector's component a hair past ±1.
    fn theta(&self, w: V3) -> f64 {
        dot(w, self.t).clamp(-1.0, 1.0).asin()
    }

    /// Azimuth φ = atan2(ω·**b**, ω·**n**).
    fn phi(&self, w: V3) -> f64 {
        dot(w, self.b).atan2(dot(w, self.n))
    }

    /// ψ(ω) = atan2(ω·**t**, ω·**n**), the direction's angle from **n** in the (**t**, **n**) plane.
    fn psi(&self, w: V3) -> f64 {
        dot(w, self.t).atan2(dot(w, self.n))
    }

    /// One-direction reweighting factor P(ω) = max(cos ψ, 0).
    fn p_one(&self, w: V3) -> f64 {
        self.psi(w).cos().max(0.0)
    }

    /// The thread's longitudinal cosine cos θ(t) = √(1 − (ω·**t**)²).
    fn cos_long(&self, w: V3) -> f64 {
        (1.0 - dot(w, self.t).powi(2)).max(0.0).sqrt()
    }
}

/// Scattering of one thread f_t(ωi, ωr) (§1), without shadowing–masking.
fn thread_scattering(th: &Thread, fr: &Frame, wi: V3, wr: V3) -> f64 {
    let theta_i = fr.theta(wi);
    let theta_r = fr.theta(wr);
    let theta_h = 0.5 * (theta_i + theta_r);
    let theta_d = 0.5 * (theta_i - theta_r);
    let phi_d = wrap_pi(fr.phi(wi) - fr.phi(wr));

    let cos_td = theta_d.cos();
    let cos2_td = cos_td * cos_td;
    // θ ∈ [−π/2, π/2], so these are the non-negative longitudinal cosines.
    let cos_sum = theta_i.cos() + theta_r.cos();
    if cos2_td < 1e-12 || cos_sum < 1e-12 {
        return 0.0;
    }

    // |φd| ≤ π, so cos(φd/2) ≥ 0 and cos_n is a valid incidence cosine for F.
    let cos_half = (0.5 * phi_d).cos();
    let cos_n = cos_td * cos_half;
    let f = fresnel(th.eta, cos_n);

    let f_s = f * cos_half * gauss(th.gamma_s, theta_h);
    let f_v = (1.0 - f).powi(2) * ((1.0 - th.kd) * gauss(th.gamma_v, theta_h) + th.kd) / cos_sum * th.a_vol;
    (f_s + f_v) / cos2_td
}

/// Pair shadowing–masking M(ωi, ωr) · reweighting P(ωi, ωr) of one thread sample (§1).
fn masking_reweighting(fr: &Frame, wi: V3, wr: V3) -> f64 {
    let phi_i = fr.phi(wi);
    let phi_r = fr.phi(wr);
    let phi_d = wrap_pi(phi_i - phi_r);
    let m_i = phi_i.cos().max(0.0);
    let m_r = phi_r.cos().max(0.0);
    let u_m = blend(phi_d);
    let m = (1.0 - u_m) * m_i * m_r + u_m * m_i.min(m_r);

    let psi_i = fr.psi(wi);
    let psi_r = fr.psi(wr);
    // ψd is deliberately not wrapped (§1): where both P factors are non-zero, |ψd| < π already,
    // and where one of them is zero both the product and the min term vanish, so the weight
    // u(ψd) does not matter there.
    let psi_d = psi_i - psi_r;
    let p_i = psi_i.cos().max(0.0);
    let p_r = psi_r.cos().max(0.0);
    let u_p = blend(psi_d);
    let p = (1.0 - u_p) * p_i * p_r + u_p * p_i.min(p_r);

    m * p
}

// ---------------------------------------------------------------------------------------------
// §2. The fabric.
// ---------------------------------------------------------------------------------------------

/// One thread set: its coverage, optics and tangent curve.
#[derive(Clone, Debug)]
struct ThreadSet {
    coverage: f64,
    thread: Thread,
    /// Control offsets o_0 … o_K, degrees.
    offsets_deg: Vec<f64>,
    /// Segment lengths ℓ_1 … ℓ_K.
    lengths: Vec<f64>,
}

/// Round half up, the rule §2 names for n_k = round(16 ℓ_k). (For non-negative lengths it agrees
/// with `f64::round`; spelled out so the rule is visible.)
fn round_half_up(x: f64) -> i64 {
    (x + 0.5).floor() as i64
}

impl ThreadSet {
    /// The tangent offsets ψ0 (radians) of the set's samples: segment k contributes the midpoints
    /// of n_k = round(16 ℓ_k) equal sub-intervals, the offset interpolated linearly from o_{k−1}
    /// to o_k.
    fn sample_offsets(&self) -> Vec<f64> {
        let mut out = Vec::new();
        for (k, &len) in self.lengths.iter().enumerate() {
            let n_k = round_half_up(16.0 * len).max(0);
            let (o0, o1) = (self.offsets_deg[k], self.offsets_deg[k + 1]);
            for m in 0..n_k {
                let s = (m as f64 + 0.5) / n_k as f64;
                out.push((o0 + (o1 - o0) * s).to_radians());
            }
        }
        out
    }
}

/// A fabric: two thread sets, set 1 along **u**1 = (cos φ0, sin φ0, 0), set 2 along
/// **u**2 = (−sin φ0, cos φ0, 0).
#[derive(Clone, Debug)]
struct Fabric {
    sets: [ThreadSet; 2],
}

impl Fabric {
    /// f_r(ωi, ωr) = S / (Q (ωi·z)) of §2, yarn axis φ0 in degrees.
    fn eval(&self, phi0_deg: f64, wi: V3, wr: V3) -> f64 {
        let cos_i = wi[2];
        let cos_r = wr[2];
        if cos_i <= 0.0 || cos_r <= 0.0 {
            return 0.0;
        }
        let (s0, c0) = phi0_deg.to_radians().sin_cos();
        let axes = [[c0, s0, 0.0], [-s0, c0, 0.0]];

        let mut numerator = 0.0;
        let mut q = 0.0;
        let mut gap = 1.0;
        for (set, &u) in self.sets.iter().zip(axes.iter()) {
            let offsets = set.sample_offsets();
            // The spec calls an empty curve a configuration error; the presets never have one.
            assert!(!offsets.is_empty(), "a thread curve must sample at least one point");
            let inv_n = 1.0 / offsets.len() as f64;
            let mut s_sum = 0.0;
            let mut q_sum = 0.0;
            for &psi0 in &offsets {
                let fr = Frame::new(u, psi0);
                s_sum +=
                    thread_scattering(&set.thread, &fr, wi, wr) * masking_reweighting(&fr, wi, wr) * fr.cos_long(wi);
                // Q uses the one-direction P(ωr), not the pair P (§2).
                q_sum += fr.p_one(wr);
            }
            numerator += set.coverage * inv_n * s_sum;
            q += set.coverage * inv_n * q_sum;
            gap -= set.coverage;
        }
        q += gap * cos_r;
        if q <= 0.0 {
            return 0.0;
        }
        numerator / (q * cos_i)
    }
}

// ---------------------------------------------------------------------------------------------
// §3. Presets (monochrome: the Y-weighted volume albedos).
// ---------------------------------------------------------------------------------------------

/// A thread's optics from the table's units (lobe widths in degrees).
fn thread(eta: f64, a_vol: f64, kd: f64, gamma_s_deg: f64, gamma_v_deg: f64) -> Thread {
    Thread {
        eta,
        a_vol,
        kd,
        gamma_s: gamma_s_deg.to_radians(),
        gamma_v: gamma_v_deg.to_radians(),
    }
}

/// A thread set of coverage `coverage` with the given optics and tangent curve.
fn set(coverage: f64, thread: Thread, offsets_deg: &[f64], lengths: &[f64]) -> ThreadSet {
    ThreadSet {
        coverage,
        thread,
        offsets_deg: offsets_deg.to_vec(),
        lengths: lengths.to_vec(),
    }
}

/// The §3 preset `name`, or `None` for an unknown name.
fn preset(name: &str) -> Option<Fabric> {
    let sets = match name {
        "silk-crepe-de-chine" => [
            set(
                0.75,
                thread(1.345, 0.097003, 0.2, 5.0, 10.0),
                &[-35.0, -35.0, 35.0, 35.0],
                &[1.0, 1.0, 1.0],
            ),
            set(0.25, thread(1.345, 0.129337, 0.3, 18.0, 32.0), &[0.0, 0.0], &[1.0]),
        ],
        "silk-shot" => [
            set(
                0.86,
                thread(1.345, 0.129144, 0.1, 4.0, 8.0),
                &[-25.0, -25.0, 25.0, 25.0],
                &[1.33, 2.67, 1.33],
            ),
            set(0.14, thread(1.345, 0.177419, 0.1, 5.0, 10.0), &[0.0, 0.0], &[1.0]),
        ],
        "linen-plain" => [
            set(0.33, thread(1.46, 0.200256, 0.3, 12.0, 24.0), &[-25.0, 25.0], &[1.0]),
            set(0.33, thread(1.46, 0.200256, 0.3, 12.0, 24.0), &[-25.0, 25.0], &[1.0]),
        ],
        "polyester-satin-charmeuse" => [
            set(
                0.9,
                thread(1.539, 0.018666, 0.1, 2.5, 5.0),
                &[-32.0, -32.0, -18.0, 0.0, 0.0, 18.0, 32.0, 32.0],
                &[1.33, 0.66, 2.0, 2.0, 2.0, 0.66, 1.33],
            ),
            set(0.1, thread(1.539, 0.106660, 0.7, 30.0, 60.0), &[0.0, 0.0], &[1.0]),
        ],
        _ => return None,
    };
    Some(Fabric { sets })
}

/// f_r (1/sr) of the Sadeghi fabric preset `name` (one of "silk-crepe-de-chine", "silk-shot",
/// "linen-plain", "polyester-satin-charmeuse"), monochrome (the Y-weighted albedos of §3), yarn
/// axis phi0_deg.
///
/// Panics on an unknown preset name: in a test oracle a typo should fail loudly.
pub fn sadeghi(name: &str, phi0_deg: f64, wi: [f64; 3], wo: [f64; 3]) -> f64 {
    match preset(name) {
        Some(fabric) => fabric.eval(phi0_deg, wi, wo),
        None => panic!("unknown Sadeghi preset {name:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// §5. Cloth models to fit.
// ---------------------------------------------------------------------------------------------

/// f_r of the `microcylinder` fit model of §5;
/// p = [a1, A1, A2, kd, gamma_s_deg, gamma_v_deg, psi1_deg, psi2_deg, phi0_deg].
///
/// η = 1.345 and σ = 20° are fixed; a2 = 1 − a1 (no gap); kd, γs, γv are shared by both sets;
/// set j's curve is −ψj, −ψj, ψj, ψj with lengths 1, 1, 1.
pub fn microcylinder(p: &[f64; 9], wi: [f64; 3], wo: [f64; 3]) -> f64 {
    let [a1, a_vol1, a_vol2, kd, gs, gv, psi1, psi2, phi0] = *p;
    let curve = |psi: f64| [-psi, -psi, psi, psi];
    let lengths = [1.0, 1.0, 1.0];
    let fabric = Fabric {
        sets: [
            set(a1, thread(1.345, a_vol1, kd, gs, gv), &curve(psi1), &lengths),
            set(1.0 - a1, thread(1.345, a_vol2, kd, gs, gv), &curve(psi2), &lengths),
        ],
    };
    fabric.eval(phi0, wi, wo)
}

/// f_r of the `sheen` fit model of §5: ρd/π + C · D(θh) · V, with the Charlie distribution
/// D = (2 + 1/α) (sin θh)^(1/α) / (2π) and Ashikhmin's visibility
/// V = 1 / (4 (cos θi + cos θo − cos θi cos θo)); zero below the horizon.
pub fn sheen(rho_d: f64, c: f64, alpha: f64, wi: [f64; 3], wo: [f64; 3]) -> f64 {
    let cos_i = wi[2];
    let cos_o = wo[2];
    if cos_i <= 0.0 || cos_o <= 0.0 {
        return 0.0;
    }
    // The half vector need not be normalised: sin θh = |H_xy| / |H| as the spec requires (it
    // keeps precision near the mirror direction, where √(1 − H_z²) would cancel).
    let h = [wi[0] + wo[0], wi[1] + wo[1], wi[2] + wo[2]];
    let h_len = dot(h, h).sqrt();
    let sin_h = h[0].hypot(h[1]) / h_len;
    let inv_a = 1.0 / alpha;
    let d = (2.0 + inv_a) * sin_h.powf(inv_a) / (2.0 * PI);
    let v = 1.0 / (4.0 * (cos_i + cos_o - cos_i * cos_o));
    rho_d / PI + c * d * v
}

// ---------------------------------------------------------------------------------------------
// §6. The reference table.
// ---------------------------------------------------------------------------------------------

#[test]
fn the_cloth_reference_table_is_reproduced() {
    // Geometry columns (θi, φi, θo, φo) in degrees; φ0 = 0 throughout.
    let geometries: [[f64; 4]; 6] = [
        [0.0, 0.0, 30.0, 180.0],
        [60.0, 0.0, 60.0, 180.0],
        [60.0, 0.0, 40.0, 0.0],
        [45.0, 0.0, 30.0, 90.0],
        [30.0, 0.0, 30.0, 180.0],
        [30.0, 0.0, 30.0, 0.0],
    ];
    let mc = [0.6, 0.15, 0.3, 0.25, 6.0, 14.0, 30.0, 10.0, 0.0];
    type Model = Box<dyn Fn(V3, V3) -> f64>;
    let rows: Vec<(&str, Model, [f64; 6])> = vec![
        (
            "sadeghi silk-crepe-de-chine",
            Box::new(|i, o| sadeghi("silk-crepe-de-chine", 0.0, i, o)),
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
            "sadeghi silk-shot",
            Box::new(|i, o| sadeghi("silk-shot", 0.0, i, o)),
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
            "sadeghi linen-plain",
            Box::new(|i, o| sadeghi("linen-plain", 0.0, i, o)),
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
            "sadeghi polyester-satin-charmeuse",
            Box::new(|i, o| sadeghi("polyester-satin-charmeuse", 0.0, i, o)),
            [
                0.04123029454,
                0.4454136491,
                0.009722382208,
                0.0275133857,
                0.1473487848,
                0.07824558202,
            ],
        ),
        (
            "microcylinder",
            Box::new(move |i, o| microcylinder(&mc, i, o)),
            [
                0.1219537606,
                0.127211061,
                0.1367366448,
                0.1252358156,
                0.1197931657,
                0.1705362199,
            ],
        ),
        (
            "sheen",
            Box::new(|i, o| sheen(0.1, 1.0, 0.3, i, o)),
            [
                0.03417564734,
                0.03183098862,
                0.130678815,
                0.05125865212,
                0.03183098862,
                0.05326935024,
            ],
        ),
    ];

    let mut failures = Vec::new();
    for (name, model, expected) in &rows {
        for (g, &want) in geometries.iter().zip(expected.iter()) {
            let got = model(dir(g[0], g[1]), dir(g[2], g[3]));
            let rel = ((got - want) / want).abs();
            println!("{name} at {g:?}: {got:.12e} (table {want:.12e}, rel {rel:.2e})");
            if rel.is_nan() || rel > 1e-9 {
                failures.push(format!(
                    "{name} at {g:?}: got {got:.12e}, table {want:.12e}, rel {rel:.2e}"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "§6 values not reproduced:\n{}",
        failures.join("\n")
    );
}
