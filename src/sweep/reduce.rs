//! From raw counts to radiance factor, BRDF and colour (instrument.md §4).
//!
//! β_s(λ) = (S − D_s)/(W − D_w) · β_w(λ; θi, θv_w) · (g_w t_w)/(g_s t_s), with
//! counts S, W, darks D at the same integration times, gain g = 10^(−range)
//! and integration time t (for a spectroradiometer, whose values are
//! radiances with its own dark subtracted, D = 0 and no t or g); f_r = β/π.
//! Pure arithmetic.

use crate::brdf::PtfeWhite;
use crate::color::Weights;
use crate::units::{phase_angle, sample_angles};

use super::event::{Flag, Measurement, RawScan, SpectrumUnit};

/// Photo-electrons per count of the GSP detector (for counting uncertainty).
pub const ELECTRONS_PER_COUNT: f64 = 4.0;
/// Read noise of the GSP detector, counts RMS.
pub const READ_NOISE: f64 = 8.0;
/// Full scale of the converter.
pub const FULL_SCALE: f64 = 65_535.0;
/// Counts a spectroradiometer's adaptive exposure gives the spectrum's peak
/// channel, for its counting uncertainty: an assumption (the maker publishes
/// no level), the one the simulated PR-655 makes, about 70 % of a 16-bit
/// converter, with the GSP detector's photo-electrons per count and read noise.
pub const RADIANCE_PEAK_COUNTS: f64 = 45_000.0;
/// The channel (560 nm) where the relative uncertainty is reported.
pub const U_CHANNEL: usize = 18;

/// A white reference: the white scan, its dark, and where it was taken.
#[derive(Debug, Clone, PartialEq)]
pub struct WhiteRef {
    /// Reference id.
    pub id: u64,
    /// The white scan.
    pub white: RawScan,
    /// The dark at its integration time.
    pub dark: RawScan,
}

fn gain(range: u8) -> f64 {
    10f64.powi(-i32::from(range))
}

fn variance(counts: f64, dark: f64, avg: u32) -> f64 {
    ((counts - dark).max(0.0) / ELECTRONS_PER_COUNT + 2.0 * READ_NOISE * READ_NOISE) / f64::from(avg.max(1))
}

/// β per channel and its relative counting uncertainty at 560 nm.
pub fn beta(sample: &RawScan, dark: &RawScan, white: &WhiteRef, cal: &PtfeWhite) -> (Vec<f64>, f64) {
    let (w, wd) = (&white.white, &white.dark);
    // Counts grow with gain and time; a radiance is already per unit time.
    let scale = match sample.unit {
        SpectrumUnit::Counts => (gain(w.range) * f64::from(w.int_ms)) / (gain(sample.range) * f64::from(sample.int_ms)),
        SpectrumUnit::Radiance => 1.0,
    };
    let nm = |i: usize| 380.0 + 10.0 * i as f64;
    let beta: Vec<f64> = (0..sample.counts.len())
        .map(|i| {
            let s = sample.counts[i] - dark.counts[i];
            let r = w.counts[i] - wd.counts[i];
            if r <= 0.0 {
                f64::NAN
            } else {
                s / r * cal.beta(nm(i), w.pose.inc, w.pose.rcv) * scale
            }
        })
        .collect();
    let i = U_CHANNEL.min(sample.counts.len().saturating_sub(1));
    let u = match sample.unit {
        SpectrumUnit::Counts => {
            let s = sample.counts[i] - dark.counts[i];
            let r = w.counts[i] - wd.counts[i];
            (variance(sample.counts[i], dark.counts[i], sample.avg) / (s * s)
                + variance(w.counts[i], wd.counts[i], w.avg) / (r * r))
                .sqrt()
        }
        SpectrumUnit::Radiance => {
            // A spectroradiometer's counts stay inside it; each adaptive
            // exposure fills its detector to about RADIANCE_PEAK_COUNTS at the
            // spectrum's peak, so a channel held that share of them, with shot
            // noise and the read noise of the light and dark exposures.
            let rel = |scan: &RawScan| {
                let peak = scan.counts.iter().copied().fold(0.0, f64::max);
                let c = RADIANCE_PEAK_COUNTS * scan.counts[i] / peak;
                variance(c, 0.0, scan.avg) / (c * c)
            };
            (rel(sample) + rel(w)).sqrt()
        }
    };
    (beta, u)
}

/// The quality flags a scan earns by itself.
pub fn scan_flags(sample: &RawScan, saturated: bool, phase: f64, clear: f64) -> Vec<Flag> {
    let mut f = Vec::new();
    let peak = sample.counts.iter().copied().fold(0.0, f64::max);
    if saturated {
        f.push(Flag::Sat);
    } else if peak > 0.9 * FULL_SCALE {
        f.push(Flag::NearSat);
    }
    if phase < clear + 2.0 {
        f.push(Flag::OcclNear);
    }
    if sample.pose.inc > 75.0 || sample.pose.rcv.abs() > 75.0 {
        f.push(Flag::Grazing);
    }
    f
}

/// Everything the CSV row carries, from a sample scan and its references.
#[allow(clippy::too_many_arguments)]
pub fn measurement(
    seq: u64,
    orientation: f64,
    sample: &RawScan,
    dark: &RawScan,
    white: &WhiteRef,
    cal: &PtfeWhite,
    weights: &Weights,
    mut flags: Vec<Flag>,
) -> Measurement {
    let p = sample.pose;
    let (beta, u_beta_rel) = beta(sample, dark, white, cal);
    let finite: Vec<f64> = beta.iter().map(|b| if b.is_finite() { *b } else { 0.0 }).collect();
    let xyz = weights.xyz(&finite);
    flags.sort();
    flags.dedup();
    Measurement {
        seq,
        t_s: sample.t_s,
        orientation,
        pose: p,
        angles: sample_angles(p.inc, p.rcv, p.tilt, p.rot),
        aspecular: p.inc - p.rcv,
        phase: phase_angle(p.inc, p.rcv, p.tilt),
        int_ms: sample.int_ms,
        avg: sample.avg,
        range: sample.range,
        temp_c: sample.temp_c,
        dark_id: dark.id,
        white_id: white.id,
        flags,
        beta,
        u_beta_rel,
        xyz,
        lab: weights.lab(xyz),
        brdf_y: xyz.y / 100.0 / std::f64::consts::PI,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::command::Pose;
    use crate::sweep::event::ScanKind;

    fn scan(kind: ScanKind, counts: f64, int_ms: u32, range: u8) -> RawScan {
        RawScan {
            id: 1,
            kind,
            t_s: 0.0,
            pose: Pose {
                inc: 45.0,
                rcv: 0.0,
                tilt: 0.0,
                rot: 0.0,
            },
            int_ms,
            avg: 1,
            range,
            temp_c: 25.0,
            counts: vec![counts; 41],
            unit: SpectrumUnit::Counts,
        }
    }

    #[test]
    fn beta_scales_by_integration_time_and_gain_range() {
        let white = WhiteRef {
            id: 1,
            white: scan(ScanKind::White, 41_500.0, 100, 0),
            dark: scan(ScanKind::Dark, 1500.0, 100, 0),
        };
        let cal = PtfeWhite {
            beta_380: 1.0,
            beta_780: 1.0,
            angular: 0.0,
        };
        // Half the white's signal at a tenth of the gain and twice the time: β = 0.5 · 10 / 2.
        let s = scan(ScanKind::Sample, 21_500.0, 200, 1);
        let (b, u) = beta(&s, &scan(ScanKind::Dark, 1500.0, 200, 1), &white, &cal);
        assert!((b[0] - 2.5).abs() < 1e-12, "{}", b[0]);
        assert!(u > 0.0 && u < 0.01);
    }

    #[test]
    fn a_radiance_is_as_uncertain_as_the_counts_its_adaptive_exposure_gave_its_channel() {
        let radiance = |kind, peak: f64, at_560: f64, avg| RawScan {
            avg,
            unit: SpectrumUnit::Radiance,
            counts: (0..41).map(|i| if i == U_CHANNEL { at_560 } else { peak }).collect(),
            ..scan(kind, 0.0, 100, 0)
        };
        let dark = radiance(ScanKind::Dark, 0.0, 0.0, 1);
        let cal = PtfeWhite::default();
        // Whatever the radiances' scale: flat spectra hold the peak's counts at 560 nm.
        let rel = |c: f64| (c / ELECTRONS_PER_COUNT + 2.0 * READ_NOISE * READ_NOISE) / (c * c);
        let flat = (2.0 * rel(RADIANCE_PEAK_COUNTS)).sqrt();
        for scale in [1e-4, 1.0, 1e3] {
            let white = WhiteRef {
                id: 1,
                white: radiance(ScanKind::White, 0.2 * scale, 0.2 * scale, 1),
                dark: dark.clone(),
            };
            let s = radiance(ScanKind::Sample, 0.05 * scale, 0.05 * scale, 1);
            let (b, u) = beta(&s, &dark, &white, &cal);
            assert!(b[U_CHANNEL] > 0.0);
            assert!((u - flat).abs() < 1e-12 * flat, "{u} against {flat}");
        }
        assert!((0.003..0.004).contains(&flat), "{flat}");
        // A channel at a quarter of the sample's peak held a quarter of the counts;
        // four averages halve the sample's part.
        let white = WhiteRef {
            id: 1,
            white: radiance(ScanKind::White, 0.2, 0.2, 1),
            dark: dark.clone(),
        };
        let (_, u) = beta(&radiance(ScanKind::Sample, 0.08, 0.02, 4), &dark, &white, &cal);
        let want = (rel(RADIANCE_PEAK_COUNTS / 4.0) / 4.0 + rel(RADIANCE_PEAK_COUNTS)).sqrt();
        assert!((u - want).abs() < 1e-12 * want, "{u} against {want}");
    }
}
