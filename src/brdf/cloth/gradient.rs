//! `microcylinder`'s analytic gradient: f_r and ∂f_r/∂p at each geometry, for
//! the polish's Jacobian ([`Model::grad_batch`](crate::brdf::models::Model::grad_batch)).
//!
//! f_r is a ratio of sums over each set's sections ([`SampledFabric::parts_at`]).
//! Six parameters enter the sections only through their parameter-only terms
//! (the coverage a1, the albedos A1 and A2, kd and the lobe widths γs and γv),
//! so their derivatives are a few more sums of the same section terms. The
//! other three turn the sections' frames: a yarn's tilt ψj the offsets of its
//! set (each sampled offset is ψj times a fixed fraction of the curve), and the
//! yarn axis φ0 both sets about the normal. Each of these is a derivative of
//! the section term along one direction of its six dot products (ω·t, ω·n,
//! ω·b of L and V), carried through every step of [`section`] by the chain
//! rule ([`tangent`]). `f` is written as `eval_batch` writes it, to the bit: the
//! sums are the same terms added in the same order.

use super::*;
use crate::brdf::Geom;

/// Degrees to radians, the parameters' unit to the formulas'.
const PER_DEG: f64 = PI / 180.0;

/// One set's sums over its sections at each geometry: the three of
/// `parts_of` and the ones their derivatives take.
struct SetSums {
    /// Σ f_s w, Σ f_v w and Σ count P(ωr), as `parts_of` sums them.
    surface: Vec<f64>,
    volume: Vec<f64>,
    q: Vec<f64>,
    /// Σ f_s w θh²: with `surface`, ∂/∂γs.
    surface_h2: Vec<f64>,
    /// Σ w (1 − F)² / (cos θi + cos θr): the isotropic share of the volume term.
    diffuse: Vec<f64>,
    /// Σ w (1 − F)² N_v e^(−θh²/2γv²) / (cos θi + cos θr): its lobe, and the lobe times θh².
    lobe: Vec<f64>,
    lobe_h2: Vec<f64>,
    /// ∂ of (surface, volume, q) per degree of the set's tilt ψj and of the yarn axis φ0.
    d_psi: [Vec<f64>; 3],
    d_phi: [Vec<f64>; 3],
}

impl SetSums {
    fn zeros(n: usize) -> SetSums {
        let z = || vec![0.0; n];
        SetSums {
            surface: z(),
            volume: z(),
            q: z(),
            surface_h2: z(),
            diffuse: z(),
            lobe: z(),
            lobe_h2: z(),
            d_psi: [z(), z(), z()],
            d_phi: [z(), z(), z()],
        }
    }
}

/// `microcylinder`'s f_r and gradient at every geometry of `g` (see the module).
pub(super) fn microcylinder(p: &[f64], g: &[Geom], f: &mut [f64], df: &mut [f64]) {
    const NP: usize = 9;
    let fabric = SampledFabric::new(&Microcylinder::fabric(p));
    let dirs = Columns::of(g.iter().map(|g| (g.l, g.v)));
    let sums = fabric.gradient_sums(&dirs, [p[6], p[7]]);
    let a = [p[1], p[2]];
    let w = [fabric.sets[0].0.weight, fabric.sets[1].0.weight];
    // ∂w_j/∂a1: w1 = a1/N1, w2 = (1 − a1)/N2 (the gap, 1 − a1 − (1 − a1), does not move).
    let dw = [0, 1].map(|j| {
        let n: f64 = fabric.sets[j].1.iter().map(|fr| fr.count).sum();
        let sign = if j == 0 { 1.0 } else { -1.0 };
        if n > 0.0 { sign / n } else { 0.0 }
    });
    let kd = p[3];
    let gamma_s = p[4].to_radians();
    let gamma_v = p[5].to_radians();
    for (k, (f, row)) in f.iter_mut().zip(df.chunks_mut(NP)).enumerate() {
        let at = |j: usize| [sums[j].surface[k], sums[j].volume[k], sums[j].q[k]];
        let Some((parts, q, c)) = fabric.parts_at(dirs.lz[k], dirs.vz[k], [at(0), at(1)]) else {
            *f = 0.0;
            row.fill(0.0);
            continue;
        };
        *f = parts.with_albedos(a);
        // f = T c with T = Σj wj (Sj + Aj Vj) and c = 1/(q cos θi): a change dT,
        // dq gives df = c dT − f dq / q.
        let change = |dt: f64, dq: f64| c * dt - *f * dq / q;
        let set = |j: usize| (&sums[j], w[j], a[j]);
        let term = |j: usize| sums[j].surface[k] + a[j] * sums[j].volume[k];
        row[0] = change(
            dw[0] * term(0) + dw[1] * term(1),
            dw[0] * sums[0].q[k] + dw[1] * sums[1].q[k],
        );
        row[1] = w[0] * sums[0].volume[k] * c;
        row[2] = w[1] * sums[1].volume[k] * c;
        // V = (1 − kd) lobe + kd diffuse.
        row[3] = c
            * (0..2)
                .map(|j| {
                    let (s, w, a) = set(j);
                    w * a * (s.diffuse[k] - s.lobe[k])
                })
                .sum::<f64>();
        // A Gaussian of width γ normalised by 1/(γ√2π): ∂/∂γ = (−1/γ + θh²/γ³) per term.
        row[4] = c
            * PER_DEG
            * (0..2)
                .map(|j| {
                    let (s, w, _) = set(j);
                    w * (-s.surface[k] / gamma_s + s.surface_h2[k] / gamma_s.powi(3))
                })
                .sum::<f64>();
        row[5] = c
            * PER_DEG
            * (0..2)
                .map(|j| {
                    let (s, w, a) = set(j);
                    w * a * (1.0 - kd) * (-s.lobe[k] / gamma_v + s.lobe_h2[k] / gamma_v.powi(3))
                })
                .sum::<f64>();
        for j in 0..2 {
            let d = &sums[j].d_psi;
            row[6 + j] = change(w[j] * (d[0][k] + a[j] * d[1][k]), w[j] * d[2][k]);
        }
        let (dt, dq) = (0..2).fold((0.0, 0.0), |(dt, dq), j| {
            let d = &sums[j].d_phi;
            (dt + w[j] * (d[0][k] + a[j] * d[1][k]), dq + w[j] * d[2][k])
        });
        row[8] = change(dt, dq);
    }
}

impl SampledFabric {
    /// Each set's [`SetSums`] at every pair of `dirs`, the sets' tilts `psi_deg`
    /// (the flat yarns' ψj: each sampled offset is ψj times a fixed fraction).
    fn gradient_sums(&self, dirs: &Columns, psi_deg: [f64; 2]) -> [SetSums; 2] {
        let n = dirs.lx.len();
        [0, 1].map(|j| {
            let (st, frames) = &self.sets[j];
            let mut out = SetSums::zeros(n);
            for fr in frames {
                // The offset's change per degree of ψj; at ψj = 0 every offset is 0, one
                // frame whose fractions sum to 0 (the curve is symmetric).
                let kappa = if psi_deg[j] == 0.0 { 0.0 } else { fr.psi / psi_deg[j] };
                frame_sums_dispatch(self.eta, st, fr, kappa, dirs, &mut out);
            }
            out
        })
    }
}

/// [`frame_sums`], compiled a second time for AVX2 and chosen at run time, as
/// `sections` is: the same code four geometries wide, the same bits.
fn frame_sums_dispatch(eta: f64, st: &SetTerms, fr: &Frame, kappa: f64, d: &Columns, out: &mut SetSums) {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the processor has AVX2 (`use_avx2`).
        unsafe { frame_sums_avx2(eta, st, fr, kappa, d, out) };
        return;
    }
    frame_sums(eta, st, fr, kappa, d, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn frame_sums_avx2(eta: f64, st: &SetTerms, fr: &Frame, kappa: f64, d: &Columns, out: &mut SetSums) {
    frame_sums(eta, st, fr, kappa, d, out)
}

/// Adds frame `fr`'s terms to `out` at every pair of `d`: its section's three
/// sums, the parameter-only sums and its changes along the tilt (`kappa`
/// radians of offset per degree of ψj) and along φ0.
#[inline(always)]
fn frame_sums(eta: f64, st: &SetTerms, fr: &Frame, kappa: f64, d: &Columns, out: &mut SetSums) {
    let (sp, cp) = fr.psi.sin_cos();
    let n = out.surface.len();
    // Every column cut to one length up front, so the loop carries no bounds checks.
    let (cx, cy, cz) = (&d.lx[..n], &d.ly[..n], &d.lz[..n]);
    let (wx, wy, wz) = (&d.vx[..n], &d.vy[..n], &d.vz[..n]);
    let (surface, volume, q) = (&mut out.surface[..n], &mut out.volume[..n], &mut out.q[..n]);
    let (surface_h2, diffuse) = (&mut out.surface_h2[..n], &mut out.diffuse[..n]);
    let (lobe_sum, lobe_h2) = (&mut out.lobe[..n], &mut out.lobe_h2[..n]);
    // Three loops, each small enough for the compiler to vectorise (one loop
    // holding all of it stays scalar); each computes the section again, which
    // costs less than the scalar loop did.
    for k in 0..n {
        let s = section(eta, st, fr, [cx[k], cy[k], cz[k]], [wx[k], wy[k], wz[k]]);
        surface[k] += s.f_s * s.w;
        volume[k] += s.f_v * s.w;
        q[k] += fr.count * s.p_r;
        // Masked by a choice, not a product: a masked term may be infinite.
        let g = if s.keep {
            (1.0 - s.f) * (1.0 - s.f) * s.w / s.sum_cos.max(1e-300)
        } else {
            0.0
        };
        let lobe = g * st.norm_v * s.e_v;
        surface_h2[k] += s.f_s * s.w * s.h2;
        diffuse[k] += g;
        lobe_sum[k] += lobe;
        lobe_h2[k] += lobe * s.h2;
    }
    // Tilting the section by dψ turns t towards n: d(ω·t) = ω·n dψ, d(ω·n) = −ω·t dψ.
    turn_sums(eta, st, fr, d, &mut out.d_psi, |s| {
        [s.ni, s.nr, -s.ti, -s.tr, 0.0, 0.0].map(|x| x * kappa)
    });
    // Turning the yarn axis u by dφ0 about the normal: with t = u cos ψ + z sin ψ,
    // n = −u sin ψ + z cos ψ and b = u × z, d(ω·t) = −cos ψ ω·b, d(ω·n) = sin ψ ω·b
    // and d(ω·b) = ω·u = cos ψ ω·t − sin ψ ω·n.
    turn_sums(eta, st, fr, d, &mut out.d_phi, |s| {
        [
            -cp * s.bi,
            -cp * s.br,
            sp * s.bi,
            sp * s.br,
            cp * s.ti - sp * s.ni,
            cp * s.tr - sp * s.nr,
        ]
        .map(|x| x * PER_DEG)
    });
}

/// Adds to `acc` the change of frame `fr`'s (surface, volume, q) at every pair
/// of `d` along the change `dir` of its section's dot products.
#[inline(always)]
fn turn_sums(
    eta: f64,
    st: &SetTerms,
    fr: &Frame,
    d: &Columns,
    acc: &mut [Vec<f64>; 3],
    dir: impl Fn(&Section) -> [f64; 6],
) {
    let [a0, a1, a2] = acc;
    let n = a0.len();
    let (a0, a1, a2) = (&mut a0[..n], &mut a1[..n], &mut a2[..n]);
    let (cx, cy, cz) = (&d.lx[..n], &d.ly[..n], &d.lz[..n]);
    let (wx, wy, wz) = (&d.vx[..n], &d.vy[..n], &d.vz[..n]);
    for k in 0..n {
        let s = section(eta, st, fr, [cx[k], cy[k], cz[k]], [wx[k], wy[k], wz[k]]);
        let t = tangent(eta, st, fr.count, &s, dir(&s));
        a0[k] += t[0];
        a1[k] += t[1];
        a2[k] += t[2];
    }
}

/// The change of a section's (f_s w, f_v w, count P(ωr)) along a change `d`
/// of its dot products (ω·t of L and V, ω·n of L and V, ω·b of L and V): the
/// chain rule through each step of [`section`], one-sided at its kinks (a
/// clamp's flat side, a masked term) as the term itself is.
#[inline(always)]
fn tangent(eta: f64, st: &SetTerms, count: f64, s: &Section, d: [f64; 6]) -> [f64; 3] {
    let [dti, dtr, dni, dnr, dbi, dbr] = d;
    // The angle of (along, across) moves by (along d across − across d along) / r².
    let turn = |along: f64, across: f64, d_along: f64, d_across: f64| {
        let r2 = along * along + across * across;
        if r2 > 0.0 {
            (along * d_across - across * d_along) / r2
        } else {
            0.0
        }
    };
    let (dpsi_i, dpsi_r) = (turn(s.ni, s.ti, dni, dti), turn(s.nr, s.tr, dnr, dtr));
    // P = max(cos ψ, 0).
    let dp_i = if s.ai.0 > 0.0 { -s.ai.1 * dpsi_i } else { 0.0 };
    let dp_r = if s.ar.0 > 0.0 { -s.ar.1 * dpsi_r } else { 0.0 };
    let dq = count * dp_r;
    let dp = blend_tangent(s.psi_d, dpsi_i - dpsi_r, (s.p_i, dp_i), (s.p_r, dp_r));
    let dcos = |c: f64, t: f64, dt: f64| if c > 0.0 { -t * dt / c } else { 0.0 };
    let (dcos_i, dcos_r) = (dcos(s.cos_i, s.ti, dti), dcos(s.cos_r, s.tr, dtr));
    let dcos2_d = 0.5 * (dcos_i * s.cos_r + s.cos_i * dcos_r + dti * s.tr + s.ti * dtr);
    // θh = atan2(y, x) / 2.
    let (y, x) = (s.ti * s.cos_r + s.cos_i * s.tr, s.cos_i * s.cos_r - s.ti * s.tr);
    let dy = dti * s.cos_r + s.ti * dcos_r + dcos_i * s.tr + s.cos_i * dtr;
    let dx = dcos_i * s.cos_r + s.cos_i * dcos_r - dti * s.tr - s.ti * dtr;
    let dtheta_h = 0.5 * turn(x, y, dx, dy);
    let (dphi_i, dphi_r) = (turn(s.ni, s.bi, dni, dbi), turn(s.nr, s.br, dnr, dbr));
    let dmi = if s.ui.0 > 0.0 { -s.ui.1 * dphi_i } else { 0.0 };
    let dmr = if s.ur.0 > 0.0 { -s.ur.1 * dphi_r } else { 0.0 };
    let dm = blend_tangent(s.phi_d, dphi_i - dphi_r, (s.ui.0.max(0.0), dmi), (s.ur.0.max(0.0), dmr));
    // cos(φd/2) = |u_i + u_r| / 2, clamped at 1.
    let (dsx, dsy) = (-s.ui.1 * dphi_i - s.ur.1 * dphi_r, s.ui.0 * dphi_i + s.ur.0 * dphi_r);
    let len = (s.sx * s.sx + s.sy * s.sy).sqrt();
    let dhalf = if len > 0.0 && 0.5 * len < 1.0 {
        0.5 * (s.sx * dsx + s.sy * dsy) / len
    } else {
        0.0
    };
    let root = s.cos2_d.max(0.0).sqrt();
    let droot = if root > 0.0 { dcos2_d / (2.0 * root) } else { 0.0 };
    let df = fresnel_slope(eta, root * s.half_phi) * (droot * s.half_phi + root * dhalf);
    let dh2 = 2.0 * s.theta_h * dtheta_h;
    let df_s = st.norm_s * s.e_s * (df * s.half_phi + s.f * dhalf - s.f * s.half_phi * st.inv2_s * dh2);
    // Kept terms have cos θi + cos θr and cos² θd ≥ 1e-12; the clamps only keep
    // the others (masked below) finite.
    let sum_cos = s.sum_cos.max(1e-300);
    let lobe = (1.0 - st.kd) * st.norm_v * s.e_v;
    let g = 1.0 - s.f;
    let df_v = (-2.0 * g * df * (lobe + st.kd) - g * g * lobe * st.inv2_v * dh2) / sum_cos
        - s.f_v * (dcos_i + dcos_r) / sum_cos;
    let cos2_d = s.cos2_d.max(1e-300);
    let dw = count * (dm * s.p * s.cos_i + s.m * dp * s.cos_i + s.m * s.p * dcos_i) / cos2_d - s.w * dcos2_d / cos2_d;
    // A masked term is 0 on a neighbourhood's masked side: one-sided, as the term.
    let (ds, dv) = if s.keep {
        (df_s * s.w + s.f_s * dw, df_v * s.w + s.f_v * dw)
    } else {
        (0.0, 0.0)
    };
    [ds, dv, dq]
}

/// The change of [`blend`]`(x, a, b)` for changes `dx`, and `da`, `db` beside `a`, `b`.
#[inline(always)]
fn blend_tangent(x: f64, dx: f64, (a, da): (f64, f64), (b, db): (f64, f64)) -> f64 {
    let u = exp(-x * x * INV2_SIGMA);
    let du = -2.0 * INV2_SIGMA * x * u * dx;
    let (least, d_least) = if a < b { (a, da) } else { (b, db) };
    -du * a * b + (1.0 - u) * (da * b + a * db) + du * least + u * d_least
}

/// dF/dc of [`fresnel`]`(eta, c)` (0 where F is 1, beyond the critical angle).
#[inline(always)]
fn fresnel_slope(eta: f64, c: f64) -> f64 {
    let s = eta * eta - 1.0 + c * c;
    let q = s.max(f64::MIN_POSITIVE).sqrt();
    let dq = c / q;
    let a = (q - c) / (q + c);
    let da = 2.0 * (c * dq - q) / ((q + c) * (q + c));
    let (num, den) = (c * (q + c) - 1.0, c * (q - c) + 1.0);
    let (dnum, dden) = ((q + c) + c * (dq + 1.0), (q - c) + c * (dq - 1.0));
    let b = num / den;
    let db = (dnum * den - num * dden) / (den * den);
    if s > 0.0 {
        a * da * (1.0 + b * b) + a * a * b * db
    } else {
        0.0
    }
}
