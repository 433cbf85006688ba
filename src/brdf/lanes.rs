//! e^x and ln x over a slice, four values at a time where the processor has
//! AVX2 and FMA: the models' batched evaluations spend most of their time in
//! `exp`, the objective in `ln`, and the C library's take one value at a time.
//!
//! ln is fdlibm's (`e_log.c`): x = 2ᵏ m with √½ ≤ m < √2, ln m from
//! s = (m − 1)/(m + 1) by its minimax polynomial in s², and k ln 2 in two
//! parts; within 1 ulp. Zero, negative, subnormal, infinite and NaN inputs are
//! left to the C library's `ln` on both paths.
//!
//! exp has one algorithm on both paths too, so a fit gives the same bits on any x86-64:
//! x = n ln 2 + r with n = round(x / ln 2) and |r| ≤ ln 2 / 2 (ln 2 in two
//! parts, each product fused), e^r by its Taylor series to r¹³ (Horner, fused:
//! the first term left out is below 6e-18 of the sum), and 2ⁿ in two factors
//! built from their exponent bits, so the overflow to ∞ comes out as the
//! correctly rounded one does. Every operation is IEEE rounded (fused
//! multiply–adds included), so the four-wide path and the one-value path agree
//! to the bit; both stay within 2 ulp of the exact value down to e^−707 ≈
//! 1e-307, and give 0 below it: a subnormal result costs the processor a
//! hundred cycles or more, and a model's lobe far from its peak would pay it
//! at every such geometry (Phong's max(0, R·V)ⁿ is e^(n ln 0) over half the sphere).

/// 1/k! for k = 0…13, the Taylor series of e^r.
const TAYLOR: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    0.166_666_666_666_666_66,
    0.041_666_666_666_666_664,
    0.008_333_333_333_333_333,
    0.001_388_888_888_888_889,
    0.000_198_412_698_412_698_4,
    2.480_158_730_158_73e-5,
    2.755_731_922_398_589_3e-6,
    2.755_731_922_398_589e-7,
    2.505_210_838_544_172e-8,
    2.087_675_698_786_81e-9,
    1.605_904_383_682_161_3e-10,
];
/// ln 2's upper part, 0.693 147 180 369 (its low 32 bits zero, so n · LN2_HI
/// is exact), and the rest, 1.908 e-10 (fdlibm's split).
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// Below this e^x is given as 0 (see the module's note); above the other it is ∞
/// however it is rounded. Clamping there keeps n small.
const X_MIN: f64 = -707.0;
const X_MAX: f64 = 710.0;

/// fdlibm's coefficients of ln m's polynomial in s² (Lg1…Lg7).
const LG: [f64; 7] = [
    f64::from_bits(0x3FE5_5555_5555_5593),
    f64::from_bits(0x3FD9_9999_9997_FA04),
    f64::from_bits(0x3FD2_4924_9422_9359),
    f64::from_bits(0x3FCC_71C5_1D8E_78AF),
    f64::from_bits(0x3FC7_4664_96CB_03DE),
    f64::from_bits(0x3FC3_9A09_D078_C69F),
    f64::from_bits(0x3FC2_F112_DF3E_5244),
];

/// Whether this thread may take the four-wide paths (tests turn them off to compare).
fn wide() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(test)]
        let allowed = !tests::SCALAR_ONLY.with(|s| s.get());
        #[cfg(not(test))]
        let allowed = true;
        allowed && std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Replaces each value of `xs` by its exponential.
pub fn exp_in_place(xs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the processor has AVX2 and FMA (`wide`).
        unsafe { exp_avx2(xs) };
        return;
    }
    for x in xs {
        *x = exp(*x);
    }
}

/// Replaces each value of `xs` by its natural logarithm.
pub fn ln_in_place(xs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the processor has AVX2 and FMA (`wide`).
        unsafe { ln_avx2(xs) };
        return;
    }
    for x in xs {
        *x = ln(*x);
    }
}

/// ln x by this module's algorithm, one value.
pub fn ln(x: f64) -> f64 {
    if !(f64::MIN_POSITIVE..=f64::MAX).contains(&x) {
        return x.ln();
    }
    let bits = x.to_bits();
    let m = f64::from_bits(bits & 0x000F_FFFF_FFFF_FFFF | 0x3FF0_0000_0000_0000);
    let k = ((bits >> 52) as i64 - 1023) as f64;
    let (m, k) = if m > std::f64::consts::SQRT_2 {
        (m * 0.5, k + 1.0)
    } else {
        (m, k)
    };
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let t2 = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
}

/// e^x by this module's algorithm, one value.
pub fn exp(x: f64) -> f64 {
    if x < X_MIN {
        return 0.0;
    }
    let x = if x > X_MAX { X_MAX } else { x };
    let n = (x * std::f64::consts::LOG2_E).round_ties_even();
    let r = (-n).mul_add(LN2_HI, x);
    let r = (-n).mul_add(LN2_LO, r);
    let mut p = TAYLOR[13];
    for c in TAYLOR[..13].iter().rev() {
        p = p.mul_add(r, *c);
    }
    // NaN casts to 0; p is NaN then, and so is the result.
    let n = n as i64;
    let (n1, n2) = (n >> 1, n - (n >> 1));
    p * two_to(n1) * two_to(n2)
}

/// 2ⁿ for n in −1022…1023, from its exponent bits.
fn two_to(n: i64) -> f64 {
    f64::from_bits(((n + 1023) as u64) << 52)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp_avx2(xs: &mut [f64]) {
    use std::arch::x86_64::*;
    let mut chunks = xs.chunks_exact_mut(4);
    for c in &mut chunks {
        // SAFETY: `c` holds four f64 (unaligned loads and stores).
        let given = unsafe { _mm256_loadu_pd(c.as_ptr()) };
        let low = _mm256_cmp_pd::<_CMP_LT_OQ>(given, _mm256_set1_pd(X_MIN));
        // max(lo, x) and min(hi, x) return x when it is NaN, as the one-value path does.
        let x = _mm256_min_pd(_mm256_set1_pd(X_MAX), _mm256_max_pd(_mm256_set1_pd(X_MIN), given));
        let n = _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_pd(
            x,
            _mm256_set1_pd(std::f64::consts::LOG2_E),
        ));
        let r = _mm256_fnmadd_pd(n, _mm256_set1_pd(LN2_HI), x);
        let r = _mm256_fnmadd_pd(n, _mm256_set1_pd(LN2_LO), r);
        let mut p = _mm256_set1_pd(TAYLOR[13]);
        for k in (0..13).rev() {
            p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(TAYLOR[k]));
        }
        let n = _mm256_cvtpd_epi32(n);
        let n1 = _mm_srai_epi32::<1>(n);
        let n2 = _mm_sub_epi32(n, n1);
        let two_to = |n: __m128i| {
            let e = _mm256_cvtepi32_epi64(_mm_add_epi32(n, _mm_set1_epi32(1023)));
            _mm256_castsi256_pd(_mm256_slli_epi64::<52>(e))
        };
        let out = _mm256_mul_pd(_mm256_mul_pd(p, two_to(n1)), two_to(n2));
        let out = _mm256_blendv_pd(out, _mm256_setzero_pd(), low);
        // SAFETY: as the load.
        unsafe { _mm256_storeu_pd(c.as_mut_ptr(), out) };
    }
    for x in chunks.into_remainder() {
        *x = exp(*x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn ln_avx2(xs: &mut [f64]) {
    use std::arch::x86_64::*;
    let set = _mm256_set1_pd;
    let mut chunks = xs.chunks_exact_mut(4);
    for c in &mut chunks {
        // SAFETY: `c` holds four f64 (unaligned loads and stores).
        let x = unsafe { _mm256_loadu_pd(c.as_ptr()) };
        let normal = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_GE_OQ>(x, set(f64::MIN_POSITIVE)),
            _mm256_cmp_pd::<_CMP_LE_OQ>(x, set(f64::MAX)),
        );
        let bits = _mm256_castpd_si256(x);
        let m = _mm256_castsi256_pd(_mm256_or_si256(
            _mm256_and_si256(bits, _mm256_set1_epi64x(0x000F_FFFF_FFFF_FFFF)),
            _mm256_set1_epi64x(0x3FF0_0000_0000_0000),
        ));
        // The biased exponent as a double: its bits under 2⁵²'s, less 2⁵².
        let e = _mm256_or_si256(_mm256_srli_epi64::<52>(bits), _mm256_set1_epi64x(0x4330_0000_0000_0000));
        let k = _mm256_sub_pd(
            _mm256_sub_pd(_mm256_castsi256_pd(e), set(4_503_599_627_370_496.0)),
            set(1023.0),
        );
        let high = _mm256_cmp_pd::<_CMP_GT_OQ>(m, set(std::f64::consts::SQRT_2));
        let m = _mm256_blendv_pd(m, _mm256_mul_pd(m, set(0.5)), high);
        let k = _mm256_blendv_pd(k, _mm256_add_pd(k, set(1.0)), high);
        let f = _mm256_sub_pd(m, set(1.0));
        let s = _mm256_div_pd(f, _mm256_add_pd(set(2.0), f));
        let z = _mm256_mul_pd(s, s);
        let w = _mm256_mul_pd(z, z);
        let (add, mul) = (|a, b| _mm256_add_pd(a, b), |a, b| _mm256_mul_pd(a, b));
        let t1 = mul(w, add(set(LG[1]), mul(w, add(set(LG[3]), mul(w, set(LG[5]))))));
        let t2 = mul(
            z,
            add(
                set(LG[0]),
                mul(w, add(set(LG[2]), mul(w, add(set(LG[4]), mul(w, set(LG[6])))))),
            ),
        );
        let r = add(t2, t1);
        let hfsq = mul(mul(set(0.5), f), f);
        let inner = _mm256_sub_pd(hfsq, add(mul(s, add(hfsq, r)), mul(k, set(LN2_LO))));
        let out = _mm256_sub_pd(mul(k, set(LN2_HI)), _mm256_sub_pd(inner, f));
        // SAFETY: as the load.
        unsafe { _mm256_storeu_pd(c.as_mut_ptr(), out) };
        if _mm256_movemask_pd(normal) != 0b1111 {
            for (v, x) in c.iter_mut().zip(as_array(x)) {
                if !(f64::MIN_POSITIVE..=f64::MAX).contains(&x) {
                    *v = x.ln();
                }
            }
        }
    }
    for x in chunks.into_remainder() {
        *x = ln(*x);
    }
}

/// The four values of a vector.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn as_array(v: std::arch::x86_64::__m256d) -> [f64; 4] {
    let mut out = [0.0; 4];
    // SAFETY: `out` holds four f64.
    unsafe { std::arch::x86_64::_mm256_storeu_pd(out.as_mut_ptr(), v) };
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::cell::Cell;

    thread_local! {
        /// Set by a test to take the one-value path on this thread.
        pub(crate) static SCALAR_ONLY: Cell<bool> = const { Cell::new(false) };
    }

    fn values() -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut v: Vec<f64> = (0..200_000).map(|_| rng.random_range(-750.0..712.0)).collect();
        v.extend((0..200_000).map(|_| rng.random_range(-40.0..5.0)));
        v.extend((0..20_000).map(|_| rng.random_range(-1e-6..1e-6)));
        v.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            709.78,
            709.79,
            -707.0,
            -707.000001,
            -708.39,
            -708.40,
            -744.4,
            -745.2,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ]);
        v
    }

    #[test]
    fn exp_is_within_two_ulp_of_the_libraries_everywhere() {
        let xs = values();
        let mut got = xs.clone();
        exp_in_place(&mut got);
        for (x, e) in xs.iter().zip(&got) {
            let want = x.exp();
            if want.is_nan() {
                assert!(e.is_nan(), "e^{x}: {e}");
                continue;
            }
            if want.is_infinite() || *x < X_MIN {
                assert_eq!(*e, if *x < X_MIN { 0.0 } else { want }, "e^{x}");
                continue;
            }
            // ulp at the value (the subnormals' is the smallest positive number).
            let ulp = (f64::from_bits(want.to_bits() + 1) - want).max(f64::from_bits(1));
            assert!((e - want).abs() <= 2.0 * ulp, "e^{x}: {e:e} vs {want:e}");
        }
    }

    fn positives() -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        let mut v: Vec<f64> = (0..200_000).map(|_| rng.random_range(1.0..3.0)).collect();
        v.extend((0..200_000).map(|_| 10f64.powf(rng.random_range(-307.0..308.0))));
        v.extend((0..20_000).map(|_| 1.0 + rng.random_range(-1e-6..1e-6)));
        v.extend([
            1.0,
            2.0,
            std::f64::consts::SQRT_2,
            std::f64::consts::SQRT_2.next_up(),
            f64::MIN_POSITIVE,
            f64::MAX,
            1e-310,
            0.0,
            -0.0,
            -1.0,
            f64::INFINITY,
            f64::NAN,
        ]);
        v
    }

    #[test]
    fn ln_is_within_one_ulp_of_the_libraries_everywhere() {
        let xs = positives();
        let mut got = xs.clone();
        ln_in_place(&mut got);
        for (x, l) in xs.iter().zip(&got) {
            let want = x.ln();
            if !want.is_finite() || want == 0.0 {
                assert!(
                    l.to_bits() == want.to_bits() || (l.is_nan() && want.is_nan()),
                    "ln {x}: {l}"
                );
                continue;
            }
            let ulp = want.abs().next_up() - want.abs();
            assert!((l - want).abs() <= ulp, "ln {x}: {l:e} vs {want:e}");
        }
    }

    /// Asserts that `f` gives the same bits on the four-wide and the one-value path.
    fn same_bits_on_both_paths(xs: &[f64], f: fn(&mut [f64]), name: &str) {
        let mut wide = xs.to_vec();
        f(&mut wide);
        SCALAR_ONLY.with(|s| s.set(true));
        let mut one = xs.to_vec();
        f(&mut one);
        SCALAR_ONLY.with(|s| s.set(false));
        for ((x, a), b) in xs.iter().zip(&wide).zip(&one) {
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{name} {x}: {a:e} vs {b:e}"
            );
        }
    }

    #[test]
    fn the_four_wide_and_the_one_value_paths_give_the_same_bits() {
        same_bits_on_both_paths(&values(), exp_in_place, "exp");
        same_bits_on_both_paths(&positives(), ln_in_place, "ln");
    }
}
