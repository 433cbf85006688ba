//! e^x over a slice, four values at a time where the processor has AVX2 and
//! FMA: the models' batched evaluations spend most of their time in `exp`,
//! and the C library's takes one value at a time.
//!
//! One algorithm on both paths, so a fit gives the same bits on any x86-64:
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

/// Replaces each value of `xs` by its exponential.
pub fn exp_in_place(xs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(test)]
        let allowed = !tests::SCALAR_ONLY.with(|s| s.get());
        #[cfg(not(test))]
        let allowed = true;
        if allowed && std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the processor has AVX2 and FMA, checked just above.
            unsafe { exp_avx2(xs) };
            return;
        }
    }
    for x in xs {
        *x = exp(*x);
    }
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

    #[test]
    fn the_four_wide_and_the_one_value_paths_give_the_same_bits() {
        let xs = values();
        let mut wide = xs.clone();
        exp_in_place(&mut wide);
        SCALAR_ONLY.with(|s| s.set(true));
        let mut one = xs.clone();
        exp_in_place(&mut one);
        SCALAR_ONLY.with(|s| s.set(false));
        for ((x, a), b) in xs.iter().zip(&wide).zip(&one) {
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "e^{x}: {a:e} vs {b:e}"
            );
        }
    }
}
